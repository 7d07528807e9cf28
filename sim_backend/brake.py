"""The vehicle's hold: a smooth, acceleration- and jerk-limited stop from the current setpoint.

A unit told to hold while its setpoint moves (the flight side's Stop, or the link watchdog's
hold) does not jump its setpoint to rest: a velocity step asks the position loop for
``kd * v`` of acceleration at once (3 m/s^2 at 0.3 m/s, the whole tilt limit of the rigid
body's controller), which a piece with a dead unit, short of torque, cannot turn into a tilt
and back without overshooting. As PX4's hold brakes along a jerk-limited profile, the unit
brakes from its setpoint's position ``p0``, velocity ``v0`` and acceleration ``a0`` to rest
along one smooth piece (:func:`sim_backend.world.smooth_piece`) whose duration keeps the
setpoint's acceleration and jerk within the vehicle's braking limits.

The piece: with the goal ``p0 + v0 T / 2 + a0 T^2 / 10`` the 7th-order piece from
``(p0, v0, a0, jerk 0)`` to that goal at rest is the polynomial of degree 6 whose velocity is
``v0 (1 - s(x)) + a0 T g(x)``, ``x = t / T``, with ``s = 10 x^3 - 15 x^4 + 6 x^5`` (the quintic
smoothstep) and ``g = x - 6 x^3 + 8 x^4 - 3 x^5`` (``g(0) = 0, g'(0) = 1``, at rest at 1): the
velocity falls monotonically along ``v0`` when ``a0 = 0``. Its peak deceleration is
``1.875 |v0| / T`` and its peak jerk ``5.774 |v0| / T^2`` (the maxima of ``s'`` and ``|s''|``),
so ``T = max(1.875 |v0| / a_max, sqrt(5.774 |v0| / j_max))`` meets both limits; with
``a0 != 0`` the duration grows in 1 % steps until the piece, sampled at 65 points, does. Below
``5.774 a_max^2 / (1.875^2 j_max)`` (1.3 m/s with the defaults) the jerk bound decides, and the
stop is 1.2 times as long (in time and distance) as the time-optimal jerk-limited one with the
same limits (``2 sqrt(v / j_max)``).
"""

from __future__ import annotations

import math

import numpy as np

from sim_backend.world import smooth_piece

__all__ = ["BRAKE_ACCELERATION", "BRAKE_JERK", "AT_REST", "brake_piece", "piece_peaks"]

BRAKE_ACCELERATION = 2.0
"""Largest acceleration of the braking setpoint, m/s^2 (PX4's MPC_ACC_HOR defaults to 3; the
shipped swarm files fly their trajectories at 1 m/s^2 and 2 m/s^3 at most)."""

BRAKE_JERK = 5.0
"""Largest jerk of the braking setpoint, m/s^3 (PX4's MPC_JERK_AUTO defaults to 4,
ArduPilot's horizontal position controller to 5)."""

AT_REST = 1e-3
"""A setpoint slower than this (m/s) and accelerating less (m/s^2) is at rest: it holds at
once, where the unit is measured (no piece)."""

_S1_MAX = 1.875  # max of s'(x) = 30 x^2 (1 - x)^2 on [0, 1], at x = 1/2
_S2_MAX = 10.0 / math.sqrt(3.0)  # max of |s''(x)| = |60 x (1 - x) (1 - 2 x)|, 5.774
_SAMPLES = np.linspace(0.0, 1.0, 65)


def piece_peaks(coef: np.ndarray, duration: float) -> tuple[float, float]:
    """Largest acceleration and jerk (norm over x, y, z) of a piece, sampled at 65 points.

    Parameters
    ----------
    coef : ndarray (4, 8)
        Ascending powers of the local time per axis (x, y, z, yaw).
    duration : float
        s.

    Returns
    -------
    (float, float)
        m/s^2 and m/s^3.
    """
    t = _SAMPLES * duration
    k = np.arange(8)
    acc = (coef[:3, 2:] * (k[2:] * (k[2:] - 1))) @ (t[None, :] ** k[:6, None])
    jerk = (coef[:3, 3:] * (k[3:] * (k[3:] - 1) * (k[3:] - 2))) @ (t[None, :] ** k[:5, None])
    return (float(np.linalg.norm(acc, axis=0).max()),
            float(np.linalg.norm(jerk, axis=0).max()))


def brake_piece(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray,
                max_acc: float = BRAKE_ACCELERATION, max_jerk: float = BRAKE_JERK,
                ) -> tuple[np.ndarray, float, np.ndarray]:
    """The smooth stop of a setpoint (module docstring).

    Parameters
    ----------
    p0, v0, a0 : ndarray (4,)
        The setpoint now: x, y, z m and yaw rad; its velocity m/s and acceleration m/s^2
        (yaw rate and acceleration as given, normally 0).
    max_acc, max_jerk : float
        Braking limits, m/s^2 and m/s^3, > 0.

    Returns
    -------
    goal : ndarray (4,)
        Where the setpoint comes to rest.
    duration : float
        s.
    coef : ndarray (4, 8)
        The piece, as :func:`sim_backend.world.smooth_piece` gives it.
    """
    p0, v0, a0 = (np.asarray(x, dtype=float) for x in (p0, v0, a0))
    speed = float(np.linalg.norm(v0[:3]))
    T = max(_S1_MAX * speed / max_acc, math.sqrt(_S2_MAX * speed / max_jerk),
            float(np.linalg.norm(a0[:3])) / max_acc, 0.05)
    # the piece starts at a0: a setpoint accelerating harder than max_acc is let down from it
    acc_lim = max(max_acc, float(np.linalg.norm(a0[:3])))
    for _ in range(500):  # 1 % steps; 1.01^500 = 145: any plausible start state is met
        goal = p0 + v0 * T / 2.0 + a0 * T * T / 10.0
        coef = smooth_piece(p0, goal, T, v0, a0)
        acc, jerk = piece_peaks(coef, T)
        if acc <= acc_lim * (1.0 + 1e-6) and jerk <= max_jerk * (1.0 + 1e-6):
            break
        T *= 1.01
    return goal, T, coef
