"""The uav_trajectories CSV format: one header row, then one row of 33 numbers per piece.

Columns: duration (s), x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7 (ascending powers of the local
time, m and rad). Readers skip exactly one header row, whatever its text.
"""

from __future__ import annotations

import os

import numpy as np

from trajectories.pieces import Piece, PiecewisePolynomial

__all__ = ["HEADER", "N_COLUMNS", "MAX_CSV_BYTES", "encode_csv", "read_csv", "write_csv"]

N_COLUMNS = 33
MAX_CSV_BYTES = 64 * 1024 * 1024
"""Largest trajectory CSV read, bytes (a 50-unit plan's longest is about 100 KiB)."""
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
    """Read a 33-column trajectory CSV (one header row; a one-piece file works; a row may end
    with one comma, as uav_trajectories writes them).

    Raises
    ------
    ValueError
        When a row does not have 33 finite numbers (a positive duration first), the file
        holds no piece, is not a regular file or is larger than :data:`MAX_CSV_BYTES`.
    OSError
        When it cannot be read.
    """
    from transformars.swarmfile import read_regular_file

    try:
        text = read_regular_file(path, MAX_CSV_BYTES).decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not ASCII text") from None
    lines = [ln for ln in text.splitlines()[1:] if ln.strip()]
    if not lines:
        raise ValueError(f"{path}: no trajectory piece after the header row")
    pieces = []
    for n, line in enumerate(lines, start=2):
        fields = line.split(",")
        if len(fields) == N_COLUMNS + 1 and not fields[-1].strip():
            fields.pop()  # the trailing comma uav_trajectories writes (Crazyswarm's CSVs)
        if len(fields) != N_COLUMNS:
            raise ValueError(f"{path}:{n}: expected {N_COLUMNS} columns, got {len(fields)}")
        try:
            vals = np.array([float(v) for v in fields])
        except ValueError as exc:
            raise ValueError(f"{path}:{n}: {exc}") from None
        if not np.isfinite(vals).all():
            raise ValueError(f"{path}:{n}: every value must be finite (NaN or infinity found)")
        if not vals[0] > 0:
            raise ValueError(f"{path}:{n}: a piece's duration must be positive, got {vals[0]}")
        pieces.append(Piece(vals[0], vals[1:].reshape(4, 8)))
    return PiecewisePolynomial(tuple(pieces))
