"""Crazyflie Poly4D encoding: 132 bytes a piece, as cflib packs it.

cflib (``cflib/crazyflie/mem/trajectory_memory.py``, ``Poly4D.pack``) writes, for each piece,
``struct.pack('<ffffffff', *x)``, then y, z and yaw the same way, then ``struct.pack('<f',
duration)``: 8 little-endian float32 coefficients per axis (ascending powers) and the
duration, 33 float32 in all. This module writes the same bytes without cflib.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trajectories.pieces import Piece
from transformars.vehicle_links.crtp import PIECE_BYTES

__all__ = ["PIECE_BYTES", "pack_poly4d", "unpack_poly4d"]

_DTYPE = np.dtype("<f4")


def pack_poly4d(pieces: Sequence[Piece]) -> bytes:
    """The pieces as consecutive Poly4D records (x[8], y[8], z[8], yaw[8], duration)."""
    out = np.empty((len(pieces), 33), dtype=_DTYPE)
    for k, p in enumerate(pieces):
        out[k, :32] = p.coeffs.reshape(-1)
        out[k, 32] = p.duration
    return out.tobytes()


def unpack_poly4d(data: bytes) -> tuple[Piece, ...]:
    """Decode Poly4D records (float32 values come back as float64)."""
    if len(data) % PIECE_BYTES:
        raise ValueError(f"{len(data)} bytes is not a whole number of {PIECE_BYTES}-byte pieces")
    arr = np.frombuffer(data, dtype=_DTYPE).reshape(-1, 33).astype(float)
    return tuple(Piece(float(r[32]), r[:32].reshape(4, 8)) for r in arr)
