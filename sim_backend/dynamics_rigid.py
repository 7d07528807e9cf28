"""Rigid-body dynamics: every docked piece a 6-DoF rigid body, rotor by rotor (``--physics rigid``).

A body of units has the mass of its units and their inertia about its centre of mass (each
unit's own inertia plus the parallel-axis terms; :func:`body_inertia`). Every rotor gives a
thrust along the body's z axis at its position, ``eta_k * m_k`` with ``eta_k`` its true
efficiency (0 once failed) and ``m_k`` its motor state, which follows the command ``c_k`` to
first order, ``dm/dt = (c_k - m_k) / tau`` (``tau`` the unit type's motor time constant), so
the thrust stays within ``[0, eta_k f_max]``; with it the yaw torque ``s_k k_u eta_k m_k``.
Gravity, a linear drag ``-c M (v - w)`` towards the wind ``w`` (a mean vector plus a seeded
Ornstein-Uhlenbeck gust, the same everywhere), and the rigid-body equations

    M dv/dt = R e3 T - M g e3 - c M (v - w),    J dW/dt = tau - W x J W,    dR/dt = R [W]x

stepped semi-implicitly (velocities first; the attitude by the exact rotation of ``W h``).

The controller of every body (:mod:`sim_backend.control`) sees the measured position and
velocity (noisy when configured), the attitude and rate (with their own noise), and allocates
over the rotors it believes work: the world's ``known`` efficiencies, which lag the true ones
until a fault is declared. Nothing here decides airworthiness: a body whose rotors cannot give
its hover wrench tilts and falls. A body tilted beyond ``WorldConfig.tumble_angle`` counts as
tumbled (the world stops its motors, as the Crazyflie supervisor does).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from sim_backend.control import (
    AttitudeGains,
    allocate,
    cross_rows,
    gram_inverse,
    norm_rows,
    se3_wrench,
)
from sim_backend.dynamics import BodyMotion, BodyTargets

if TYPE_CHECKING:
    from sim_backend.world_state import World

__all__ = ["advance", "body_inertia", "group_frames", "rodrigues", "wind_step"]


def body_inertia(offsets: np.ndarray, unit_mass: float, unit_inertia: np.ndarray) -> np.ndarray:
    """Inertia of docked units about their common centre of mass, body frame, kg m^2.

    Parameters
    ----------
    offsets : ndarray (k, 2)
        Unit centres relative to the centre of mass, m (z = 0: a planar grid).
    unit_mass : float
        kg.
    unit_inertia : ndarray (3,)
        Principal moments of one unit about its centre (axes along the body's), kg m^2.

    Returns
    -------
    ndarray (3, 3)
        ``sum_u diag(I_u) + m (|r_u|^2 I - r_u r_u^T)``.
    """
    r = np.zeros((len(offsets), 3))
    r[:, :2] = offsets
    J = len(offsets) * np.diag(unit_inertia)
    J += unit_mass * (np.einsum("ki,ki->", r, r) * np.eye(3) - r.T @ r)
    return J


def rodrigues(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices of the rotation vectors ``phi`` (B, 3), rad: exp([phi]x)."""
    th = norm_rows(phi)
    small = th < 1e-9
    ts = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    x, y, z = phi[:, 0], phi[:, 1], phi[:, 2]
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -z, y
    K[:, 1, 0], K[:, 1, 2] = z, -x
    K[:, 2, 0], K[:, 2, 1] = -y, x
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def wind_step(gust: np.ndarray, strength: float, time_constant: float, h: float,
              rng: np.random.Generator | None) -> np.ndarray:
    """The gust after ``h`` s: an Ornstein-Uhlenbeck process of standard deviation
    ``strength`` m/s per axis and correlation time ``time_constant`` s (exact discretization)."""
    if strength == 0.0 or rng is None:
        return gust
    a = np.exp(-h / time_constant)
    return a * gust + strength * np.sqrt(1.0 - a * a) * rng.normal(0.0, 1.0, 3)


_GRAM_MEMO: dict[int, tuple] = {}


def _memo_gram_inverse(world: World, believed: np.ndarray, cols: np.ndarray, rb: np.ndarray,
                       n_groups: int) -> np.ndarray:
    """:func:`sim_backend.control.gram_inverse`, remembered while the bodies (the world's
    ``rcol`` array, rebuilt on every topology change), the control groups and the believed
    rotors are the same."""
    key = believed.tobytes()
    hit = _GRAM_MEMO.get(id(world.rcol))
    if (hit is not None and hit[0] is world.rcol and hit[1] is world.uctl
            and hit[2] == key):
        return hit[3]
    Q = gram_inverse(cols, rb, n_groups)
    if len(_GRAM_MEMO) >= 16:
        _GRAM_MEMO.clear()
    _GRAM_MEMO[id(world.rcol)] = (world.rcol, world.uctl, key, Q)
    return Q


def group_frames(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the controllers of the control groups (``World.uctl``) fly: their bodies, masses,
    inertias and rotor columns about their own centres of mass.

    Returns
    -------
    body : ndarray (G,) int
        Body of each group.
    mass : ndarray (G,)
        kg.
    inertia : ndarray (G, 3, 3)
        About the group's centre of mass, body frame, kg m^2.
    rcol : ndarray (n, n_rotors, 4)
        ``[1, y, -x, s k_u]`` of each rotor about its group's centre of mass.
    """
    ut = world.unit_type
    G, B = world.n_groups, world.n_bodies
    if G == B:  # no release under way: the groups are the bodies
        return np.arange(B), world.bcount * ut.mass, world.binertia, world.rcol
    uc = world.uctl
    body = np.empty(G, dtype=int)
    body[uc] = world.ubody
    count = np.bincount(uc, minlength=G)
    centre = np.stack([np.bincount(uc, weights=world.offset[:, k], minlength=G)
                       for k in range(2)], axis=1) / count[:, None]
    inertia = np.empty((G, 3, 3))
    j_unit = ut.unit_inertia()
    for gi in range(G):
        m = uc == gi
        inertia[gi] = body_inertia(world.offset[m] - centre[gi], ut.mass, j_unit)
    shift = np.zeros((world.n_units, 1, 4))  # torque arms about the group's centre
    shift[:, 0, 1] = -centre[uc, 1]
    shift[:, 0, 2] = centre[uc, 0]
    return body, count * ut.mass, inertia, world.rcol + shift * world.rcol[:, :, :1]


@functools.lru_cache(maxsize=16)
def _gains(kp: float, kd: float, att_freq: float, att_damping: float,
           max_tilt: float) -> AttitudeGains:
    """The controller gains of a configuration (frozen: made once, not every step)."""
    return AttitudeGains(kp=kp, kd=kd, att_freq=att_freq, att_damping=att_damping,
                         max_tilt=max_tilt)


def advance(world: World, targets: BodyTargets, h: float) -> BodyMotion:
    """One step of ``h`` s of every body (pure; see the module docstring)."""
    cfg = world.config
    ut = world.unit_type
    g = ut.gravity
    B = world.n_bodies
    n, r = world.eff.shape
    ub = world.ubody
    M = world.bcount * ut.mass
    R, W = world.brot, world.bomega
    rng = None
    if cfg.att_noise > 0 or cfg.gyro_noise > 0 or cfg.gust > 0:
        rng = np.random.default_rng((cfg.seed, world.n_steps, 1))
    Rm, Wm = R, W
    if rng is not None and cfg.att_noise > 0:
        Rm = R @ rodrigues(rng.normal(0.0, cfg.att_noise, (B, 3)))
    if rng is not None and cfg.gyro_noise > 0:
        Wm = W + rng.normal(0.0, cfg.gyro_noise, (B, 3))

    # the controller of every control group (a body, or a piece of a body releasing)
    gbody, gmass, ginertia, gcol = group_frames(world)
    uc, G = world.uctl, world.n_groups
    Rg, Wg = Rm[gbody], Wm[gbody]
    yaw = np.arctan2(Rg[:, 1, 0], Rg[:, 0, 0])
    gains = _gains(cfg.kp, cfg.kd, cfg.att_freq, cfg.att_damping, cfg.max_tilt)
    integ = np.where(targets.powered[:, None], world.binteg, 0.0)
    thrust, torque, integ = se3_wrench(
        Rg, Wg, ginertia, gmass, targets.meas_pos, targets.meas_vel, targets.pos,
        targets.vel, targets.acc, yaw + targets.yaw_err, g, gains, integ, h)
    wrench = np.concatenate([thrust[:, None], torque], axis=1)
    on = targets.unit_active[:, None]
    believed = (world.known * on).reshape(-1)
    cols = gcol.reshape(-1, 4) * believed[:, None]
    rb = np.repeat(uc, r)
    Q = _memo_gram_inverse(world, believed, cols, rb, G)
    cmd = allocate(wrench, cols, rb, ut.max_rotor_thrust, gram_inv=Q).reshape(n, r)
    cmd = np.where(targets.powered[uc][:, None] & on, cmd, 0.0)

    # the motors and the rotors
    a = 1.0 - np.exp(-h / ut.motor_time_constant)
    motor = world.motor + a * (cmd - world.motor)
    uw = np.einsum("nrk,nr->nk", world.rcol, world.eff * motor)  # wrench of each unit
    wsum = np.bincount((ub[:, None] * 4 + np.arange(4)).ravel(), weights=uw.ravel(),
                       minlength=B * 4).reshape(B, 4)
    T, tau = wsum[:, 0], wsum[:, 1:]

    # translation
    gust = wind_step(world.wind, cfg.gust, cfg.gust_time, h, rng)
    wind = np.asarray(cfg.wind, dtype=float) + gust
    acc = R[:, :, 2] * (T / M)[:, None] - cfg.drag * (world.bvel - wind)
    acc[:, 2] -= g
    vel = world.bvel + acc * h
    pos = world.bpos + vel * h
    # rotation
    J, Jinv = world.binertia, world.binertia_inv
    Jw = np.einsum("bij,bj->bi", J, W)
    dW = np.einsum("bij,bj->bi", Jinv, tau - cross_rows(W, Jw))
    omega = W + dW * h
    rot = R @ rodrigues(omega * h)
    powered = np.bincount(gbody, weights=targets.powered, minlength=B) > 0
    return BodyMotion(pos=pos, vel=vel, rot=rot, omega=omega, motor=motor, cmd=cmd,
                      flying=powered, wind=gust, att_integral=integ)
