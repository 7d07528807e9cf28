"""Point-mass dynamics: every body a point mass with a yaw angle (``--physics point``).

A body flies its setpoint through a PD tracking controller with feed-forward of the setpoint
acceleration,

    a_cmd = a_sp + kp (p_sp - p_meas) + kd (v_sp - v_meas),

whose thrust ``F = M (a_cmd + g e_z)`` is bounded by the body's available thrust
``T_max = f_max * sum(active rotor efficiencies)``: ``0 <= F_z <= T_max`` and
``|F_xy| <= sqrt(T_max^2 - F_z^2)``. A body is airworthy only while its controllability margin
is positive (a rule: this model has no attitude); one that is not, or has no active unit,
falls freely. Yaw follows its setpoint at a bounded rate. No drag and no wind. Every rotor of an
active unit is reported at an equal share of the thrust.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sim_backend.dynamics import BodyMotion, BodyTargets, yaw_rotation

if TYPE_CHECKING:
    from sim_backend.world_state import World

__all__ = ["advance"]


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def advance(world: World, targets: BodyTargets, h: float) -> BodyMotion:
    """One semi-implicit Euler step of ``h`` s of every body (pure; see the module docstring)."""
    cfg = world.config
    ut = world.unit_type
    g = ut.gravity
    B = world.n_bodies
    airworthy = ~(world.bcm <= 0.0)  # NaN (not computed, healthy) counts as airworthy
    flying = targets.powered & airworthy
    a_cmd = (targets.acc + cfg.kp * (targets.pos - targets.meas_pos)
             + cfg.kd * (targets.vel - targets.meas_vel))
    M = world.bcount * ut.mass
    F = M[:, None] * (a_cmd + np.array([0.0, 0.0, g]))
    Tm = world.bthrust
    Fz = np.clip(F[:, 2], 0.0, Tm)
    fh_max = np.sqrt(np.maximum(Tm**2 - Fz**2, 0.0))
    fh = np.hypot(F[:, 0], F[:, 1])
    k = np.where(fh > fh_max, fh_max / np.maximum(fh, 1e-12), 1.0)
    acc = np.zeros((B, 3))
    acc[:, 0] = F[:, 0] * k / M
    acc[:, 1] = F[:, 1] * k / M
    acc[:, 2] = Fz / M - g
    acc[~flying] = (0.0, 0.0, -g)
    bvel = world.bvel + acc * h
    bpos = world.bpos + bvel * h
    yaw_rate = np.clip(cfg.yaw_gain * targets.yaw_err, -cfg.max_yaw_rate, cfg.max_yaw_rate)
    yaw_rate = np.where(flying, yaw_rate, 0.0)
    byaw = _wrap(world.byaw + yaw_rate * h)
    omega = np.zeros((B, 3))
    omega[:, 2] = yaw_rate
    # telemetry: an equal share of the body's thrust on every working rotor of an active unit
    ub = world.ubody
    on = (world.eff > 0.0) & targets.unit_active[:, None]
    n_on = np.bincount(ub, weights=on.sum(axis=1), minlength=B)
    share = np.where(flying & (n_on > 0), np.hypot(Fz, fh * k) / np.maximum(n_on, 1), 0.0)
    cmd = np.where(on, np.minimum(share[ub][:, None], ut.max_rotor_thrust), 0.0)
    return BodyMotion(pos=bpos, vel=bvel, rot=yaw_rotation(byaw), omega=omega, motor=cmd,
                      cmd=cmd, flying=flying, wind=world.wind, att_integral=world.binteg)
