"""The uav_trajectories CSV format: one header row, then one row of 33 numbers per piece.

Columns: duration (s), x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7 (ascending powers of the local
time, m and rad). Readers skip exactly one header row, whatever its text.
"""

from __future__ import annotations

import os

import numpy as np

from trajectories.pieces import Piece, PiecewisePolynomial

__all__ = ["HEADER", "N_COLUMNS", "encode_csv", "read_csv", "write_csv"]

N_COLUMNS = 33
HEADER = ",".join(
    ["duration"] + [f"{axis}^{k}" for axis in ("x", "y", "z", "yaw") for k in range(8)]
)


def encode_csv(traj: PiecewisePolynomial) -> bytes:
    """The bytes :func:`write_csv` writes for ``traj`` (full double precision, ASCII)."""
    rows = [HEADER]
    for p in traj.pieces:
        vals = [p.duration, *p.coeffs.reshape(-1)]
        rows.append(",".join(repr(float(v)) for v in vals))
    return ("\n".join(rows) + "\n").encode("ascii")


def write_csv(path: str | os.PathLike, traj: PiecewisePolynomial) -> None:
    """Write ``traj`` as a 33-column CSV (full double precision)."""
    with open(path, "wb") as f:
        f.write(encode_csv(traj))


def read_csv(path: str | os.PathLike) -> PiecewisePolynomial:
    """Read a 33-column trajectory CSV (one header row; a one-piece file works).

    Raises
    ------
    ValueError
        When a row does not have 33 numbers, or the file holds no piece.
    """
    with open(path, encoding="ascii") as f:
        lines = [ln for ln in f.read().splitlines()[1:] if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: no trajectory piece after the header row")
    pieces = []
    for n, line in enumerate(lines, start=2):
        fields = line.split(",")
        if len(fields) != N_COLUMNS:
            raise ValueError(f"{path}:{n}: expected {N_COLUMNS} columns, got {len(fields)}")
        try:
            vals = np.array([float(v) for v in fields])
        except ValueError as exc:
            raise ValueError(f"{path}:{n}: {exc}") from None
        pieces.append(Piece(vals[0], vals[1:].reshape(4, 8)))
    return PiecewisePolynomial(tuple(pieces))
