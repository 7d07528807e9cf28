"""Jerk-limited, time-synchronized rest-to-rest motions from ruckig, as exact pieces.

ruckig's profiles have piecewise-constant jerk, so between the phase boundaries of all axes
every axis is a cubic: the pieces built here are the ruckig profile itself (to rounding), in the
7th-order layout with the upper coefficients zero. :func:`fit_pieces` then merges runs of
pieces into single 7th-order polynomials where the result stays within a tolerance of the
profile (1 mm by default) and within the limits, for moves that would not fit one half of
the Crazyflie's trajectory memory.

Synchronization: ``Synchronization.Phase``, ruckig's time synchronization that also aligns the
phases of all axes. From rest to rest it makes every axis a scaled copy of the same profile,
so the unit moves along the straight segment between start and goal (the routes of
:mod:`trajectories.routes` rely on that for their separation); all axes start and end together.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization, Trajectory

from trajectories.pieces import N_COEFFS, Piece
from transformars.errors import InfeasibleError

__all__ = [
    "Limits",
    "ruckig_trajectory",
    "rest_to_rest",
    "brake_to_rest",
    "fit_pieces",
    "max_deviation",
    "FIT_TOLERANCE",
]

FIT_TOLERANCE = 0.9e-3
"""Largest deviation (m) of a fitted piece from the ruckig profile: 1 mm less float32 room."""

_MIN_PHASE = 1e-9  # s: shorter ruckig phases are absorbed by their neighbour
_MERGE_JERK = 0.75  # runs whose jerk exceeds this fraction of the limit are not refitted


@dataclass(frozen=True)
class Limits:
    """Per-axis motion limits.

    Attributes
    ----------
    max_velocity : float
        m/s.
    max_acceleration : float
        m/s^2.
    max_jerk : float
        m/s^3.
    """

    max_velocity: float
    max_acceleration: float
    max_jerk: float

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "max_jerk"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")

    def scaled(self, factor: float) -> Limits:
        """All three limits times ``factor``."""
        return Limits(self.max_velocity * factor, self.max_acceleration * factor,
                      self.max_jerk * factor)

    def as_array(self) -> np.ndarray:
        """(velocity, acceleration, jerk)."""
        return np.array([self.max_velocity, self.max_acceleration, self.max_jerk])


def ruckig_trajectory(start: Sequence[float], goal: Sequence[float], limits: Limits) -> Trajectory:
    """The ruckig trajectory from rest at ``start`` to rest at ``goal`` (x, y, z in m).

    Raises
    ------
    InfeasibleError
        When ruckig rejects the input.
    """
    start = np.asarray(start, dtype=float).reshape(3)
    goal = np.asarray(goal, dtype=float).reshape(3)
    otg = Ruckig(3)
    inp = InputParameter(3)
    inp.current_position = start.tolist()
    inp.current_velocity = [0.0] * 3
    inp.current_acceleration = [0.0] * 3
    inp.target_position = goal.tolist()
    inp.target_velocity = [0.0] * 3
    inp.target_acceleration = [0.0] * 3
    inp.max_velocity = [limits.max_velocity] * 3
    inp.max_acceleration = [limits.max_acceleration] * 3
    inp.max_jerk = [limits.max_jerk] * 3
    inp.synchronization = Synchronization.Phase
    traj = Trajectory(3)
    res = otg.calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise InfeasibleError(f"ruckig could not plan {start.tolist()} -> {goal.tolist()}: {res}")
    return traj


def rest_to_rest(start: Sequence[float], goal: Sequence[float], limits: Limits,
                 yaw: float = 0.0) -> tuple[Piece, ...]:
    """Exact pieces of the ruckig rest-to-rest motion (empty when start equals goal).

    Parameters
    ----------
    start, goal : sequence of 3 float
        Positions, m.
    limits : Limits
        Per-axis limits.
    yaw : float
        Constant yaw, rad.

    Returns
    -------
    tuple of Piece
        One cubic piece per interval between the phase boundaries of the three axes.
    """
    start = np.asarray(start, dtype=float).reshape(3)
    goal = np.asarray(goal, dtype=float).reshape(3)
    if np.max(np.abs(goal - start)) < 1e-12:
        return ()
    return _exact_pieces(ruckig_trajectory(start, goal, limits), yaw)


def _exact_pieces(traj: Trajectory, yaw: float) -> tuple[Piece, ...]:
    """A ruckig trajectory as one cubic piece per interval between the phase boundaries of
    its three axes (constant jerk within each: exact to rounding), at constant ``yaw``."""
    total = float(traj.duration)
    bounds = {0.0, total}
    for axis in traj.profiles[0]:  # one section; the profile of every axis
        brake = float(axis.brake.duration)  # ruckig's phase bringing a start within limits
        t = np.r_[np.cumsum(np.asarray(axis.brake.t, dtype=float)) if brake > 0 else [],
                  brake + np.cumsum(np.asarray(axis.t, dtype=float))]
        bounds.update(float(x) for x in t if 0.0 < x < total)
    kept = [0.0]
    for b in sorted(bounds)[1:-1]:
        if b - kept[-1] >= _MIN_PHASE and total - b >= _MIN_PHASE:
            kept.append(b)
    kept.append(total)
    pieces = []
    for a, b in zip(kept[:-1], kept[1:]):
        pa, va, aa = (np.asarray(x) for x in traj.at_time(a))
        ab = np.asarray(traj.at_time(b)[2])
        dt = b - a
        jerk = (ab - aa) / dt
        c = np.zeros((4, N_COEFFS))
        c[:3, 0], c[:3, 1], c[:3, 2], c[:3, 3] = pa, va, aa / 2.0, jerk / 6.0
        c[3, 0] = yaw
        pieces.append(Piece(dt, c))
    return tuple(pieces)


def brake_to_rest(position: Sequence[float], velocity: Sequence[float],
                  acceleration: Sequence[float], max_acceleration: float, max_jerk: float, *,
                  yaw: float = 0.0, at_rest: float = 1e-6) -> tuple[Piece, ...]:
    """Exact pieces of ruckig's time-optimal, jerk-limited stop of a moving setpoint.

    From ``position`` (m), ``velocity`` (m/s) and ``acceleration`` (m/s^2) to rest (velocity
    and acceleration 0) wherever that is, as a vehicle's hold brakes (ruckig's velocity
    interface, phase-synchronized: the setpoint decelerates along its velocity when its
    acceleration is parallel to it, as on a straight leg or at rest).

    Limits (of the norms over x, y, z): along the stop the acceleration stays within
    ``max_acceleration`` and the jerk within ``max_jerk``. They are met per axis with
    per-axis limits ``max * w`` for a unit weight vector ``w`` (``w_i`` grows with the axis's
    share of the velocity and of the acceleration), so the norms cannot exceed them. Every
    start whose acceleration is at most half ``max_acceleration``, or along its velocity and
    within it, lies within those per-axis limits; another is first brought within them at
    the jerk limit (ruckig's brake phase), the acceleration never above its start.

    Parameters
    ----------
    position, velocity, acceleration : sequence of 3 float
        The setpoint now.
    max_acceleration, max_jerk : float
        m/s^2 and m/s^3, positive.
    yaw : float
        Held yaw, rad.
    at_rest : float
        Velocity (m/s) and acceleration (m/s^2) norms below which the setpoint is at rest:
        no piece.

    Returns
    -------
    tuple of Piece
        Empty at rest; the last piece ends at rest.

    Raises
    ------
    ValueError
        For limits that are not positive and finite.
    InfeasibleError
        When ruckig rejects the input (non-finite states).
    """
    for name, v in (("max_acceleration", max_acceleration), ("max_jerk", max_jerk)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive, got {v}")
    p = np.asarray(position, dtype=float).reshape(3)
    v = np.asarray(velocity, dtype=float).reshape(3)
    a = np.asarray(acceleration, dtype=float).reshape(3)
    nv, na = float(np.linalg.norm(v)), float(np.linalg.norm(a))
    if nv < at_rest and na < at_rest:
        return ()
    share = np.full(3, 1e-9)  # no axis without a (tiny) limit: ruckig wants positive ones
    if nv >= at_rest:
        share += np.abs(v) / nv
    if na >= at_rest:
        share += np.abs(a) / na
    w = share / np.linalg.norm(share)
    inp = InputParameter(3)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.Phase
    inp.current_position, inp.current_velocity = p.tolist(), v.tolist()
    inp.current_acceleration = a.tolist()
    inp.target_velocity = [0.0] * 3
    inp.target_acceleration = [0.0] * 3
    inp.max_velocity = [max(1.0, 2.0 * nv)] * 3  # not a bound of the velocity interface
    inp.max_acceleration = (float(max_acceleration) * w).tolist()
    inp.max_jerk = (float(max_jerk) * w).tolist()
    traj = Trajectory(3)
    res = Ruckig(3).calculate(inp, traj)
    if res not in (Result.Working, Result.Finished):
        raise InfeasibleError(f"ruckig could not plan a stop from velocity {v.tolist()}, "
                              f"acceleration {a.tolist()}: {res}")
    return _exact_pieces(traj, yaw)


def _samples(pieces: Sequence[Piece], per_piece: int) -> tuple[np.ndarray, np.ndarray]:
    """Times (from the start of the run) and exact poses of a run of pieces."""
    durs = np.array([p.duration for p in pieces])
    starts = np.concatenate([[0.0], np.cumsum(durs)[:-1]])
    tau = durs[:, None] * np.linspace(0.0, 1.0, per_piece)[None, :]  # (P, k)
    c = np.stack([p.coeffs for p in pieces])  # (P, 4, 8)
    out = c[:, None, :, -1]
    for k in range(c.shape[-1] - 2, -1, -1):
        out = out * tau[..., None] + c[:, None, :, k]
    return (starts[:, None] + tau).reshape(-1), out.reshape(-1, 4)


def _deriv_row(x: float, d: int) -> np.ndarray:
    row = np.zeros(N_COEFFS)
    for k in range(d, N_COEFFS):
        f = 1.0
        for m in range(d):
            f *= k - m
        row[k] = f * x ** (k - d)
    return row


def _fit_one(pieces: Sequence[Piece], limits: Limits, tol: float) -> Piece | None:
    """One 7th-order piece for the run, C2-matched at both ends, or None if it is not good."""
    total = float(sum(p.duration for p in pieces))
    t, target = _samples(pieces, 24)
    s = t / total
    A = np.vander(s, N_COEFFS, increasing=True)
    first, last = pieces[0], pieces[-1]
    cons, rhs = [], []
    for d in range(3):
        cons.append(_deriv_row(0.0, d))
        rhs.append(first.evaluate(0.0, d) * total**d)
        cons.append(_deriv_row(1.0, d))
        rhs.append(last.evaluate(last.duration, d) * total**d)
    C = np.array(cons)
    K = np.block([[A.T @ A, C.T], [C, np.zeros((len(C), len(C)))]])
    b = np.concatenate([A.T @ target, np.array(rhs)])
    try:
        sol = np.linalg.solve(K, b)
    except np.linalg.LinAlgError:
        return None
    coeffs = (sol[:N_COEFFS] / total ** np.arange(N_COEFFS)[:, None]).T
    cand = Piece(total, coeffs)
    tc, exact = _samples(pieces, 48)
    if np.max(np.abs(cand.evaluate(tc) - exact)) > tol:
        return None
    lim = limits.as_array()
    for d in (1, 2, 3):
        vals = cand.evaluate(tc, d)[:, :3]
        if np.max(np.abs(vals)) > lim[d - 1] * (1.0 - 1e-9):
            return None
    return cand


def fit_pieces(pieces: Sequence[Piece], limits: Limits, *, tol: float = FIT_TOLERANCE
               ) -> tuple[Piece, ...]:
    """Merge runs of consecutive pieces into single 7th-order pieces where that is safe.

    A run becomes one piece when a least-squares 7th-order fit, matching position, velocity
    and acceleration at both ends (so continuity is kept), stays within ``tol`` of the run and
    within ``limits`` everywhere. Greedy from the start; pieces that cannot merge are kept.

    Parameters
    ----------
    pieces : sequence of Piece
        A continuous run (e.g. one rest-to-rest motion).
    limits : Limits
        Limits the merged pieces must respect.
    tol : float
        Largest position deviation, m.
    """
    pieces = list(pieces)
    # a 7th-order fit overshoots a jerk profile that touches its limit by about a third, so
    # runs whose jerk comes near the limit are not tried (it saves the failing fits)
    jerk = np.array([np.abs(6.0 * p.coeffs[:3, 3]).max() + np.abs(p.coeffs[:3, 4:]).max()
                     for p in pieces])
    mergeable = jerk <= _MERGE_JERK * limits.max_jerk
    out: list[Piece] = []
    i = 0
    while i < len(pieces):
        best, end = pieces[i], i + 1
        j = i + 2
        while j <= len(pieces) and mergeable[i:j].all():
            cand = _fit_one(pieces[i:j], limits, tol)
            if cand is None:
                break
            best, end = cand, j
            j += 1
        out.append(best)
        i = end
    return tuple(out)


def max_deviation(a: Sequence[Piece], b: Sequence[Piece], per_piece: int = 64) -> float:
    """Largest position distance (m) between two runs of pieces of equal total duration."""
    ta, _ = _samples(a, per_piece)
    tb, _ = _samples(b, per_piece)
    t = np.union1d(ta, tb)

    def ev(ps: Sequence[Piece], tt: np.ndarray) -> np.ndarray:
        starts = np.concatenate([[0.0], np.cumsum([p.duration for p in ps])[:-1]])
        idx = np.clip(np.searchsorted(starts, tt, side="right") - 1, 0, len(ps) - 1)
        out = np.empty((len(tt), 4))
        for k in np.unique(idx):
            m = idx == k
            tau = np.clip(tt[m] - starts[k], 0.0, ps[k].duration)
            out[m] = ps[k].evaluate(tau)
        return out

    return float(np.max(np.linalg.norm(ev(a, t)[:, :3] - ev(b, t)[:, :3], axis=1)))

