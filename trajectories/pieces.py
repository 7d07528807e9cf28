"""Piecewise 7th-order polynomial trajectories in x, y, z and yaw (pure numpy).

A :class:`Piece` holds a duration (s) and a (4, 8) coefficient array: rows x, y, z (m) and yaw
(rad), columns ascending powers of the local time ``tau`` in [0, duration] (s). This is the
layout of the uav_trajectories CSV files and of the Crazyflie's Poly4D pieces.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from math import comb, factorial

import numpy as np

__all__ = [
    "N_COEFFS",
    "Piece",
    "PiecewisePolynomial",
    "derivative_coeffs",
    "shift_coeffs",
    "hold_piece",
    "offset_piece",
]

N_COEFFS = 8
"""Coefficients per axis (7th order)."""

_SNAP = 1e-9  # s: slice boundaries this close to a joint snap to it


def derivative_coeffs(coeffs: np.ndarray, derivative: int) -> np.ndarray:
    """Coefficients of the ``derivative``-th time derivative, same shape (last axis powers)."""
    c = np.asarray(coeffs, dtype=float)
    if derivative == 0:
        return c
    n = c.shape[-1]
    out = np.zeros_like(c)
    for k in range(derivative, n):
        out[..., k - derivative] = c[..., k] * (factorial(k) // factorial(k - derivative))
    return out


def shift_coeffs(coeffs: np.ndarray, a: float) -> np.ndarray:
    """Coefficients of ``p(tau + a)`` given those of ``p(tau)`` (last axis ascending powers)."""
    c = np.asarray(coeffs, dtype=float)
    n = c.shape[-1]
    m = np.zeros((n, n))
    for k in range(n):
        for j in range(k + 1):
            m[j, k] = comb(k, j) * a ** (k - j)
    return c @ m.T


def _horner(c: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Evaluate coefficient arrays ``c`` (..., 4, 8) at ``tau`` (...,) -> (..., 4)."""
    out = c[..., -1]
    for k in range(c.shape[-1] - 2, -1, -1):
        out = out * tau[..., None] + c[..., k]
    return out


@dataclass(frozen=True, eq=False)
class Piece:
    """One polynomial piece.

    Attributes
    ----------
    duration : float
        Length of the piece, s (> 0).
    coeffs : ndarray, shape (4, 8)
        Rows x, y, z (m) and yaw (rad); columns ascending powers of local time (s). Read-only.
    """

    duration: float
    coeffs: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.coeffs, dtype=float)
        if c.shape != (4, N_COEFFS):
            raise ValueError(f"piece coefficients must have shape (4, 8), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError("piece coefficients must be finite")
        d = float(self.duration)
        if not (d > 0.0 and np.isfinite(d)):
            raise ValueError(f"piece duration must be positive and finite, got {d}")
        c.setflags(write=False)
        object.__setattr__(self, "coeffs", c)
        object.__setattr__(self, "duration", d)

    def evaluate(self, tau: float | np.ndarray, derivative: int = 0) -> np.ndarray:
        """Value at local time ``tau`` (s, not clipped), shape (4,) or (m, 4)."""
        t = np.asarray(tau, dtype=float)
        return _horner(derivative_coeffs(self.coeffs, derivative), t)


def hold_piece(pose: Sequence[float], duration: float) -> Piece:
    """A piece that holds ``pose`` (x, y, z, yaw) for ``duration`` s."""
    c = np.zeros((4, N_COEFFS))
    c[:, 0] = np.asarray(pose, dtype=float).reshape(4)
    return Piece(duration, c)


def offset_piece(piece: Piece, offset: Sequence[float]) -> Piece:
    """The same motion translated by ``offset`` (x, y, z, yaw)."""
    c = piece.coeffs.copy()
    c[:, 0] += np.asarray(offset, dtype=float).reshape(4)
    return Piece(piece.duration, c)


@dataclass(frozen=True, eq=False)
class PiecewisePolynomial:
    """A trajectory made of consecutive pieces, starting at t = 0.

    Attributes
    ----------
    pieces : tuple of Piece
        At least one piece, in time order.
    """

    pieces: tuple[Piece, ...]

    def __post_init__(self) -> None:
        pieces = tuple(self.pieces)
        if not pieces:
            raise ValueError("a trajectory needs at least one piece")
        for p in pieces:
            if not isinstance(p, Piece):
                raise TypeError(f"pieces must be Piece instances, got {type(p).__name__}")
        object.__setattr__(self, "pieces", pieces)

    @classmethod
    def from_pieces(cls, pieces: Iterable[Piece]) -> PiecewisePolynomial:
        """Build from any iterable of pieces."""
        return cls(tuple(pieces))

    @cached_property
    def durations(self) -> np.ndarray:
        """Piece durations, s, shape (P,)."""
        return np.array([p.duration for p in self.pieces])

    @cached_property
    def start_times(self) -> np.ndarray:
        """Start time of every piece, s, shape (P,)."""
        return np.concatenate([[0.0], np.cumsum(self.durations)[:-1]])

    @cached_property
    def coeff_array(self) -> np.ndarray:
        """All coefficients, shape (P, 4, 8)."""
        return np.stack([p.coeffs for p in self.pieces])

    @property
    def duration(self) -> float:
        """Total duration, s."""
        return float(np.sum(self.durations))

    def evaluate(self, t: float | np.ndarray, derivative: int = 0) -> np.ndarray:
        """Pose (or a derivative) at global time ``t``.

        Parameters
        ----------
        t : float or array_like, shape (m,)
            Time, s. Before 0 the first pose holds, after the end the last one (derivatives
            are zero there).
        derivative : int
            0 position, 1 velocity, 2 acceleration, 3 jerk (per axis).

        Returns
        -------
        ndarray, shape (4,) or (m, 4)
        """
        scalar = isinstance(t, (float, int, np.floating, np.integer)) or np.ndim(t) == 0
        if scalar and derivative in (0, 1, 2, 3) and float(t) == float(t):  # not NaN
            return self._evaluate_at(float(t), derivative)
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        starts = self.start_times
        idx = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, len(starts) - 1)
        tau = np.clip(ts - starts[idx], 0.0, self.durations[idx])
        c = derivative_coeffs(self.coeff_array, derivative)[idx]
        out = _horner(c, tau)
        if derivative > 0:
            outside = (ts < 0.0) | (ts > self.duration)
            out[outside] = 0.0
        return out[0] if scalar else out

    @cached_property
    def _scalar_tables(self) -> tuple[list[float], list[float], float, list[list]]:
        """Start times, durations, total duration and the coefficient rows of every piece
        for derivatives 0..3, as Python floats (for :meth:`_evaluate_at`)."""
        c = self.coeff_array
        return (self.start_times.tolist(), self.durations.tolist(), self.duration,
                [derivative_coeffs(c, d).tolist() for d in range(4)])

    def _evaluate_at(self, t: float, derivative: int) -> np.ndarray:
        """:meth:`evaluate` at one time, in Python floats: the flight side evaluates every
        unit's plan every tick, and a dozen numpy calls on (4,) arrays cost ten times more.
        The same operations in the same order as :func:`_horner` (no fused multiply-add
        there either), so the same result to the bit."""
        starts, durations, total, coeffs = self._scalar_tables
        k = min(max(bisect_right(starts, t) - 1, 0), len(starts) - 1)
        tau = t - starts[k]
        tau = 0.0 if tau <= 0.0 else min(tau, durations[k])  # as np.clip: -0.0 becomes 0.0
        out = []
        for row in coeffs[derivative][k]:
            v = row[7]
            for j in range(6, -1, -1):
                v = v * tau + row[j]
            out.append(v)
        if derivative > 0 and (t < 0.0 or t > total):
            return np.zeros(4)
        return np.array(out)

    def sample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """Poses at ``rate_hz`` from 0 to the end (the end included).

        Returns
        -------
        times : ndarray, shape (m,), s
        poses : ndarray, shape (m, 4)
        """
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        end = self.duration
        times = np.arange(0.0, end, 1.0 / rate_hz)
        if len(times) == 0 or times[-1] < end:
            times = np.append(times, end)
        return times, self.evaluate(times)

    def slice(self, t0: float, t1: float) -> PiecewisePolynomial:
        """The part between ``t0`` and ``t1`` (s), with its local time starting at 0.

        Pieces cut in the middle are re-expanded about the cut (exact); bounds within 1 ns of
        a joint snap to it, so no sliver pieces appear.
        """
        t0 = max(0.0, float(t0))
        t1 = min(self.duration, float(t1))
        if not t1 > t0:
            raise ValueError(f"empty slice [{t0}, {t1}] of a {self.duration} s trajectory")
        out: list[Piece] = []
        for start, p in zip(self.start_times, self.pieces):
            end = start + p.duration
            a = max(t0 - start, 0.0)
            b = min(t1 - start, p.duration)
            if a < _SNAP:
                a = 0.0
            if p.duration - b < _SNAP:
                b = p.duration
            if b - a <= _SNAP or end <= t0 or start >= t1:
                continue
            c = p.coeffs if a == 0.0 else shift_coeffs(p.coeffs, a)
            out.append(Piece(b - a, c))
        if not out:
            raise ValueError(f"slice [{t0}, {t1}] holds no piece longer than 1 ns")
        return PiecewisePolynomial(tuple(out))

    def joints(self) -> np.ndarray:
        """Gaps at every joint: end of piece k minus start of piece k+1.

        Returns
        -------
        ndarray, shape (P - 1, 3, 4)
            For position, velocity and acceleration, per axis.
        """
        c = self.coeff_array
        if len(c) < 2:
            return np.zeros((0, 3, 4))
        gaps = []
        for d in range(3):
            cd = derivative_coeffs(c, d)
            end = _horner(cd[:-1], self.durations[:-1])
            start = cd[1:, :, 0]
            gaps.append(end - start)
        return np.stack(gaps, axis=1)
