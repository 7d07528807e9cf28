"""Split a move into uploads that each fit one half of the Crazyflie trajectory memory.

The Crazyflie keeps uploaded trajectories in a 4096-byte memory. Split in two halves (bytes 0
and 2048), an executor can fly one upload while it writes the next into the other half
(double buffering). One uncompressed piece takes 132 bytes, so a half holds 15 pieces.

Where a move needs more, it is cut preferably at joints where the unit is at rest (the
transfer is a chain of rest-to-rest segments), so that a late start of the next upload only
lengthens a hover. The generator (:mod:`trajectories.generate`) first fits fewer, longer
pieces within 1 mm where a move would not fit one half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajectories.pieces import Piece, PiecewisePolynomial
from trajectories.poly4d import PIECE_BYTES
from transformars.vehicle_links.crtp import TRAJECTORY_MEMORY_BYTES

__all__ = ["MEMORY_BYTES", "Upload", "pieces_per_half", "split_uploads"]

MEMORY_BYTES = TRAJECTORY_MEMORY_BYTES
"""Trajectory memory of a Crazyflie 2.x, bytes (the default budget of an upload set)."""

_REST_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Upload:
    """One trajectory upload.

    Attributes
    ----------
    start_time : float
        Time on the trajectory clock (s from take-off) at which its first piece starts.
    pieces : tuple of Piece
        Local time from 0.
    n_bytes : int
        Poly4D size, 132 bytes a piece.
    byte_offset : int
        Where it goes in the trajectory memory (the start of its half).
    """

    start_time: float
    pieces: tuple[Piece, ...]
    n_bytes: int
    byte_offset: int

    @property
    def duration(self) -> float:
        """Flight time of the upload, s."""
        return float(sum(p.duration for p in self.pieces))

    @property
    def end_time(self) -> float:
        """Time on the trajectory clock at which its last piece ends, s."""
        return self.start_time + self.duration


def pieces_per_half(memory_bytes: int = MEMORY_BYTES, halves: int = 2) -> int:
    """How many 132-byte pieces fit one part of the memory."""
    if halves < 1:
        raise ValueError(f"halves must be at least 1, got {halves}")
    return (memory_bytes // halves) // PIECE_BYTES


def _at_rest(piece: Piece) -> bool:
    """True when the piece ends with zero velocity and acceleration."""
    tau = piece.duration
    ks = np.arange(8)
    vel = piece.coeffs[:, 1:] @ (ks[1:] * tau ** (ks[1:] - 1))
    acc = piece.coeffs[:, 2:] @ (ks[2:] * (ks[2:] - 1) * tau ** (ks[2:] - 2))
    return bool(np.all(np.abs(vel) < _REST_TOL) and np.all(np.abs(acc) < _REST_TOL))


def split_uploads(
    traj: PiecewisePolynomial, t0: float, t1: float, *, memory_bytes: int = MEMORY_BYTES,
    halves: int = 2,
) -> list[Upload]:
    """Uploads covering ``traj`` between ``t0`` and ``t1``, each fitting its part of memory.

    Parameters
    ----------
    traj : PiecewisePolynomial
        A unit's whole trajectory (t = 0 at take-off).
    t0, t1 : float
        The move, s on the trajectory clock.
    memory_bytes : int
        Trajectory memory size, bytes.
    halves : int
        Parts the memory is split into; upload k goes to part ``k % halves``.

    Returns
    -------
    list of Upload
        In time order; consecutive uploads alternate between the parts.

    Raises
    ------
    ValueError
        When not even one piece fits a part.
    """
    cap = pieces_per_half(memory_bytes, halves)
    if cap < 1:
        raise ValueError(f"a {memory_bytes}-byte memory in {halves} parts holds no piece")
    part_bytes = memory_bytes // halves
    pieces = list(traj.slice(t0, t1).pieces)
    out: list[Upload] = []
    start = max(0.0, float(t0))
    k = 0
    while k < len(pieces):
        n = min(cap, len(pieces) - k)
        if k + n < len(pieces):
            rest = [m for m in range(1, n + 1) if _at_rest(pieces[k + m - 1])]
            if rest:
                n = rest[-1]
        chunk = tuple(pieces[k:k + n])
        out.append(Upload(start, chunk, PIECE_BYTES * len(chunk),
                          (len(out) % halves) * part_bytes))
        start += sum(p.duration for p in chunk)
        k += n
    return out
