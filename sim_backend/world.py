"""The SITL world: bodies of docked units, stepped by a pure vectorized function.

A *body* is one 4-connected piece of docked units flying as a rigid subassembly, with a
position (its centre of mass), velocity, attitude ``R`` and angular velocity; unit ``u`` of body
``b`` sits at ``pos[b] + R[b] @ (offset[u], 0)``, ``offset = (cell - mean cell of the body) *
spacing``. How bodies move is the business of a dynamics model behind one interface
(:mod:`sim_backend.dynamics`), chosen by ``WorldConfig.physics``: ``point`` (a point mass with a
yaw angle, airworthy while its CM is positive: :mod:`sim_backend.dynamics_point`) or ``rigid``
(a 6-DoF rigid body rotor by rotor with an SE(3) controller and control allocation:
:mod:`sim_backend.dynamics_rigid`). What follows describes the common part and the point model.

Every unit runs its own setpoint source (the "firmware" side: take-off, land and go-to plans as
smooth 7th-order pieces, uploaded Poly4D trajectories, streamed setpoints, hold). A body flies
the mean of its active units' setpoints minus their offsets, through a PD tracking controller
with feed-forward of the setpoint acceleration:

    a_cmd = a_sp + kp (p_sp - p_meas) + kd (v_sp - v_meas)

whose thrust ``F = M (a_cmd + g e_z)`` is bounded by the body's available thrust
``T_max = f_max * sum(active rotor efficiencies)``: ``0 <= F_z <= T_max`` and
``|F_xy| <= sqrt(T_max^2 - F_z^2)``, so the upward acceleration margin is
``(T_max - M g) / M`` (the thrust margin). A body is airworthy only while its controllability
margin (:func:`transformars.cm.controllability_margin` of its cells and efficiencies) is
positive; one that is not, or has no active unit, falls freely, and crashes when it hits the
ground faster than ``crash_speed``.

:func:`step` is pure on the world's state: it returns a new :class:`World` and never writes to
the arrays of the one it is given. The one mutable part is :attr:`World.plans`, the units'
setpoint-plan table (the firmware's memory), shared by successive worlds: written by the
command functions of this module (``start_plan``, ``set_hold``, ...), read by :func:`step`,
which only sets the hold goal of a unit whose plan has just ended (its end point). Topology
changes (:func:`dock`, :func:`undock`, :func:`set_efficiency`) return new worlds too. Indices
are unit indices in swarm-file order.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sim_backend import dynamics_point, dynamics_rigid
from sim_backend.control import cross_rows, physical_columns
from sim_backend.dynamics import BodyTargets, Dynamics, yaw_rotation
from sim_backend.dynamics_rigid import body_inertia
from sim_backend.protocol import EventKind, Mode
from sim_backend.world_state import (  # noqa: F401  (re-exported)
    _PLAN_MODES,
    AIRBORNE_HEIGHT,
    FLYING_MODES,
    PHYSICS,
    Plans,
    World,
    WorldConfig,
    WorldEvent,
)
from transformars.cm import allocation_matrix, controllability_margin
from transformars.grid import components
from transformars.model import Swarm, UnitType

__all__ = [
    "WorldConfig",
    "WorldEvent",
    "Plans",
    "World",
    "FLYING_MODES",
    "make_world",
    "step",
    "unit_positions",
    "unit_velocities",
    "unit_yaws",
    "body_members",
    "smooth_piece",
    "start_plan",
    "set_hold",
    "set_stream",
    "set_mode",
    "dock",
    "undock",
    "begin_release",
    "release_time",
    "set_efficiency",
    "declare_faults",
    "declare_rotors",
    "attitudes",
    "DockRejected",
]

_DYNAMICS: dict[str, Dynamics] = {"point": dynamics_point.advance, "rigid": dynamics_rigid.advance}

# ------------------------------------------------------------------------------ geometry


def _rot(yaw: np.ndarray, xy: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty((len(xy), 2))
    out[:, 0] = c * xy[:, 0] - s * xy[:, 1]
    out[:, 1] = s * xy[:, 0] + c * xy[:, 1]
    return out


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _unit_arms(world: World) -> np.ndarray:
    """Unit centres relative to their body's centre of mass, world frame, shape (n, 3), m."""
    return _arms(world.brot[world.ubody], world.offset)


def _arms(R: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``R @ (offset, 0)`` row by row: R (n, 3, 3), offset (n, 2) -> (n, 3)."""
    return R[:, :, 0] * offset[:, 0:1] + R[:, :, 1] * offset[:, 1:2]


def unit_positions(world: World) -> np.ndarray:
    """True world positions of the unit centres, shape (n, 3), m."""
    return world.bpos[world.ubody] + _unit_arms(world)


def unit_velocities(world: World) -> np.ndarray:
    """True unit velocities, shape (n, 3), m/s (the point-mass model's small yaw rate is
    neglected; rigid bodies add ``omega x r``)."""
    return _unit_velocities(world, _unit_arms(world))


def _unit_velocities(world: World, arms: np.ndarray) -> np.ndarray:
    v = world.bvel[world.ubody]  # a new array (fancy indexing)
    if world.config.physics == "point":
        return v
    b = world.ubody
    w = np.einsum("nij,nj->ni", world.brot[b], world.bomega[b])
    return v + cross_rows(w, arms)


def attitudes(world: World) -> np.ndarray:
    """Roll, pitch, yaw (ZYX Euler angles, rad) of each unit's body, shape (n, 3)."""
    R = world.brot[world.ubody]
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def unit_yaws(world: World) -> np.ndarray:
    """Yaw of each unit (its body's), shape (n,), rad."""
    return world.byaw[world.ubody].copy()


def body_members(world: World) -> list[np.ndarray]:
    """Unit indices of each body, in body order."""
    order = np.argsort(world.ubody, kind="stable")
    splits = np.cumsum(world.bcount)[:-1]
    return np.split(order, splits)


# ------------------------------------------------------------------------------ CM cache

_CM_CACHE: dict[tuple, float] = {}


def _body_cm(cells: np.ndarray, eff: np.ndarray, unit_type: UnitType, max_units: int) -> float:
    """CM of one body (cached on its normalised shape and efficiencies)."""
    cells = np.asarray(cells, dtype=int).reshape(-1, 2)
    if (eff >= 1.0).all() and len(cells) > max_units:
        return float("nan")
    order = np.lexsort((cells[:, 1], cells[:, 0]))
    c = cells[order] - cells.min(axis=0)
    e = np.round(eff[order], 9)
    key = (unit_type, c.tobytes(), e.tobytes(), len(cells))
    val = _CM_CACHE.get(key)
    if val is None:
        val = float(controllability_margin(c, e, unit_type))
        if len(_CM_CACHE) > 4096:
            _CM_CACHE.clear()
        _CM_CACHE[key] = val
    return val


def _motor_eff(world_eff: np.ndarray, estop: np.ndarray) -> np.ndarray:
    e = world_eff.copy()
    e[estop] = 0.0
    return e


def _rebuild(
    world: World, groups: list[np.ndarray], *, keep_ids: dict[int, int] | None = None,
    cells: np.ndarray | None = None, bpos: np.ndarray | None = None,
    bvel: np.ndarray | None = None, byaw: np.ndarray | None = None,
    brot: np.ndarray | None = None, bomega: np.ndarray | None = None,
) -> World:
    """A world with the bodies ``groups`` (unit index arrays), keeping unit positions.

    Unless given, each new body takes the centroid of its units' current positions, the
    velocity, attitude and angular velocity of the body its first unit was in (``byaw``
    given: that yaw, level). Mass properties and rotor columns are recomputed.
    """
    ut = world.unit_type
    n = world.n_units
    cell = world.cell if cells is None else cells
    upos = unit_positions(world)
    ubody = np.empty(n, dtype=int)
    offset = np.empty((n, 2))
    B = len(groups)
    nbpos, nbvel, nbyaw = np.zeros((B, 3)), np.zeros((B, 3)), np.zeros(B)
    bid = np.empty(B, dtype=int)
    bcm, bthrust, bcount = np.empty(B), np.empty(B), np.empty(B, dtype=int)
    nrot, nom = np.empty((B, 3, 3)), np.zeros((B, 3))
    J = np.empty((B, 3, 3))
    rcol = np.empty((n, ut.n_rotors, 4))
    j_unit = ut.unit_inertia()
    next_id = world.next_body_id
    eff = _motor_eff(world.eff, world.estop)
    for b, g in enumerate(groups):
        g = np.asarray(g, dtype=int)
        ubody[g] = b
        mc = cell[g].mean(axis=0)
        offset[g] = (cell[g] - mc) * ut.spacing
        old = world.ubody[g[0]]
        nbyaw[b] = world.byaw[old] if byaw is None else byaw[b]
        nbvel[b] = world.bvel[old] if bvel is None else bvel[b]
        if brot is not None:
            nrot[b] = brot[b]
        elif byaw is not None:
            nrot[b] = yaw_rotation(np.array(nbyaw[b]))
        else:
            nrot[b] = world.brot[old]
        nom[b] = world.bomega[old] if bomega is None else bomega[b]
        if brot is not None:
            nbyaw[b] = math.atan2(nrot[b, 1, 0], nrot[b, 0, 0])
        J[b] = body_inertia(offset[g], ut.mass, j_unit)
        rcol[g] = physical_columns(
            allocation_matrix(cell[g], np.ones(len(g) * ut.n_rotors), ut)
        ).reshape(len(g), ut.n_rotors, 4)
        if bpos is None:
            nbpos[b] = upos[g].mean(axis=0)
        else:
            nbpos[b] = bpos[b]
        if keep_ids is not None and b in keep_ids:
            bid[b] = keep_ids[b]
        else:
            bid[b] = next_id
            next_id += 1
        bcm[b] = _body_cm(cell[g], eff[g], ut, world.config.cm_max_units)
        bthrust[b] = ut.max_rotor_thrust * float(eff[g].sum())
        bcount[b] = len(g)
    uctl, binteg = _control_groups(world, groups, keep_ids or {})
    return replace(
        world, cell=cell, ubody=ubody, offset=offset, bpos=nbpos, bvel=nbvel, byaw=nbyaw,
        bid=bid, bcm=bcm, bthrust=bthrust, bcount=bcount, next_body_id=next_id, brot=nrot,
        bomega=nom, binertia=J, binertia_inv=np.linalg.inv(J), rcol=rcol,
        uctl=uctl, binteg=binteg,
    )


def _control_groups(world: World, groups: list[np.ndarray],
                    keep_ids: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Control groups and attitude integrals of the bodies ``groups`` (see ``World.uctl``).

    A body that keeps its id and exactly its units keeps its groups (a release under way goes
    on) and their integrals; a new body that is exactly one old control group (a piece whose
    release is over) keeps that group's integral; any other body is one group from 0.
    """
    uctl = np.empty(world.n_units, dtype=int)
    integ: list[np.ndarray] = []
    old_count = np.bincount(world.uctl, minlength=world.n_groups)
    for b, g in enumerate(groups):
        old = world.ubody[g[0]]
        if b in keep_ids and world.bcount[old] == len(g) and (world.ubody[g] == old).all():
            for part in np.unique(world.uctl[g]):
                uctl[g[world.uctl[g] == part]] = len(integ)
                integ.append(world.binteg[part])
            continue
        part = world.uctl[g[0]]
        same = old_count[part] == len(g) and (world.uctl[g] == part).all()
        uctl[g] = len(integ)
        integ.append(world.binteg[part] if same else np.zeros(3))
    return uctl, np.array(integ).reshape(-1, 3)


def _refresh_margins(world: World) -> World:
    """Recompute every body's CM and thrust (after efficiencies or stops changed)."""
    eff = _motor_eff(world.eff, world.estop)
    ut = world.unit_type
    bcm, bthrust = world.bcm.copy(), world.bthrust.copy()
    for b, g in enumerate(body_members(world)):
        bcm[b] = _body_cm(world.cell[g], eff[g], ut, world.config.cm_max_units)
        bthrust[b] = ut.max_rotor_thrust * float(eff[g].sum())
    return replace(world, bcm=bcm, bthrust=bthrust)


# ------------------------------------------------------------------------------ construction


def make_world(swarm: Swarm, config: WorldConfig | None = None) -> World:
    """The world at time 0: every 4-connected piece of the swarm file is one body on the ground.

    Unit ``u`` starts at ``origin + cell * spacing`` (an independent vehicle at the x, y of its
    ``position``; their placeholder cells are never adjacent, so each is its own body) with z
    at the ground, disarmed and idle;
    its efficiencies are the swarm file's (declared faults included). The geofence defaults to
    the swarm file's.
    """
    if config is None:
        config = WorldConfig()
    if config.geofence is None and swarm.flight.geofence is not None:
        config = replace(config, geofence=swarm.flight.geofence)
    ut = swarm.unit_type
    n = len(swarm.units)
    if n == 0:
        raise ValueError("a swarm needs at least one unit")
    cells = swarm.cells()
    pos0 = np.zeros((n, 3))
    pos0[:, :2] = swarm.start_positions()[:, :2]  # cell centres, or independent positions
    pos0[:, 2] = config.ground_z
    groups = [np.array(g) for g in components([tuple(c) for c in cells])]
    plans = Plans.empty(n)
    plans.hold[:, :3] = pos0
    sp = np.zeros((n, 10))
    sp[:, :3] = pos0
    # a provisional world with one body per unit, then the real bodies
    w = World(
        config=config, unit_type=ut, ids=swarm.ids, t=0.0, n_steps=0,
        cell=cells.astype(int), eff=swarm.efficiencies().astype(float),
        mode=np.full(n, int(Mode.IDLE), dtype=int), armed=np.zeros(n, dtype=bool),
        estop=np.zeros(n, dtype=bool), ubody=np.arange(n), offset=np.zeros((n, 2)), sp=sp,
        meas_pos=pos0.copy(), meas_vel=np.zeros((n, 3)), bpos=pos0.copy(),
        bvel=np.zeros((n, 3)), byaw=np.zeros(n), bid=np.arange(n), bcm=np.zeros(n),
        bthrust=np.zeros(n), bcount=np.ones(n, dtype=int), outside=np.zeros(n, dtype=bool),
        colliding=frozenset(), next_body_id=0, brot=yaw_rotation(np.zeros(n)),
        bomega=np.zeros((n, 3)), binertia=np.zeros((n, 3, 3)), binertia_inv=np.zeros((n, 3, 3)),
        motor=np.zeros((n, ut.n_rotors)), cmd=np.zeros((n, ut.n_rotors)),
        known=swarm.efficiencies().astype(float), rcol=np.zeros((n, ut.n_rotors, 4)),
        wind=np.zeros(3), uctl=np.arange(n), binteg=np.zeros((n, 3)), plans=plans,
    )
    return _rebuild(w, groups)


# ------------------------------------------------------------------------------ plans


_M_CACHE: dict[float, np.ndarray] = {}


def smooth_piece(p0: np.ndarray, p1: np.ndarray, duration: float,
                 v0: np.ndarray | None = None, a0: np.ndarray | None = None) -> np.ndarray:
    """One 7th-order piece from (p0, v0, a0, jerk 0) to (p1, at rest) in ``duration`` s.

    Parameters
    ----------
    p0, p1 : array_like, shape (4,)
        Start and goal (x, y, z m, yaw rad).
    duration : float
        s, > 0.
    v0, a0 : array_like, shape (4,), optional
        Start velocity m/s and acceleration m/s^2 (default 0).

    Returns
    -------
    ndarray, shape (4, 8)
        Coefficients per axis in ascending powers of the local time (s).
    """
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    v0 = np.zeros(4) if v0 is None else np.asarray(v0, dtype=float)
    a0 = np.zeros(4) if a0 is None else np.asarray(a0, dtype=float)
    T = float(duration)
    M = _M_CACHE.get(T)
    if M is None:
        M = np.array([
            [T**4, T**5, T**6, T**7],
            [4 * T**3, 5 * T**4, 6 * T**5, 7 * T**6],
            [12 * T**2, 20 * T**3, 30 * T**4, 42 * T**5],
            [24 * T, 60 * T**2, 120 * T**3, 210 * T**4],
        ])
        if len(_M_CACHE) > 256:
            _M_CACHE.clear()
        _M_CACHE[T] = M
    rhs = np.stack([
        p1 - (p0 + v0 * T + 0.5 * a0 * T**2),
        -(v0 + a0 * T),
        -a0,
        np.zeros(4),
    ])
    hi = np.linalg.solve(M, rhs)  # (4 powers, 4 axes)
    coef = np.zeros((4, 8))
    coef[:, 0], coef[:, 1], coef[:, 2] = p0, v0, 0.5 * a0
    coef[:, 4:] = hi.T
    return coef


def start_plan(world: World, units: np.ndarray | list[int], coef: np.ndarray,
               durations: np.ndarray, mode: Mode, *, t0: float | None = None,
               scale: float = 1.0, reverse: bool = False,
               shift: np.ndarray | None = None) -> World:
    """Give ``units`` a piecewise-polynomial plan and a mode (writes :attr:`World.plans`).

    Parameters
    ----------
    units : sequence of int
    coef : ndarray, shape (k, 4, 8) or (len(units), k, 4, 8)
        Pieces (one plan for all units, or one per unit).
    durations : ndarray, shape (k,) or (len(units), k)
        Piece durations, s.
    mode : Mode
        TAKEOFF, GO_TO, TRAJECTORY or LANDING.
    t0 : float, optional
        World time at which the plan starts (default: now).
    scale : float
        Time scale (> 0; 2 flies twice as slow).
    reverse : bool
        Fly it backwards.
    shift : ndarray, shape (4,) or (len(units), 4), optional
        Added to x, y, z, yaw.

    Returns
    -------
    World
        The world with the new modes (plans are written in place).
    """
    units = np.atleast_1d(np.asarray(units, dtype=int))
    coef = np.asarray(coef, dtype=float)
    durations = np.asarray(durations, dtype=float)
    if coef.ndim == 3:
        coef = np.broadcast_to(coef, (len(units),) + coef.shape)
        durations = np.broadcast_to(durations, (len(units),) + durations.shape)
    k = coef.shape[1]
    P = world.plans
    P.ensure_pieces(k)
    P.coef[units] = 0.0
    P.coef[units, :k] = coef
    P.end[units] = np.inf
    P.end[units, :k] = np.cumsum(durations, axis=1)
    P.n[units] = k
    P.t0[units] = world.t if t0 is None else t0
    P.scale[units] = scale
    P.reverse[units] = reverse
    P.shift[units] = 0.0 if shift is None else shift
    m = world.mode.copy()
    m[units] = int(mode)
    return replace(world, mode=m)


def set_hold(world: World, units: np.ndarray | list[int], goal: np.ndarray) -> World:
    """Put ``units`` in HOVER at ``goal`` (x, y, z, yaw), shape (4,) or (len(units), 4)."""
    units = np.atleast_1d(np.asarray(units, dtype=int))
    world.plans.hold[units] = goal
    m = world.mode.copy()
    m[units] = int(Mode.HOVER)
    return replace(world, mode=m)


def set_stream(world: World, units: np.ndarray | list[int], setpoint: np.ndarray) -> World:
    """Put ``units`` in STREAM with the full-state setpoint (pos, vel, acc, yaw), shape (10,)."""
    units = np.atleast_1d(np.asarray(units, dtype=int))
    world.plans.stream[units] = setpoint
    m = world.mode.copy()
    m[units] = int(Mode.STREAM)
    return replace(world, mode=m)


def set_mode(world: World, units: np.ndarray | list[int], mode: Mode, *,
             armed: bool | None = None, estop: bool | None = None) -> World:
    """Set the mode (and optionally the armed and emergency-stop flags) of ``units``."""
    units = np.atleast_1d(np.asarray(units, dtype=int))
    m = world.mode.copy()
    m[units] = int(mode)
    a, e = world.armed, world.estop
    if armed is not None:
        a = a.copy()
        a[units] = armed
    if estop is not None:
        e = e.copy()
        e[units] = estop
    w = replace(world, mode=m, armed=a, estop=e)
    if estop is not None:
        w = _refresh_margins(w)
    return w


# the modes the step compares with, as plain ints (an IntEnum member costs an attribute
# lookup and a conversion in every numpy comparison, and the step makes a dozen per call)
_HOVER, _STREAM, _LANDING, _LANDED = int(Mode.HOVER), int(Mode.STREAM), int(Mode.LANDING), \
    int(Mode.LANDED)
_CRASHED, _FALLING, _IDLE = int(Mode.CRASHED), int(Mode.FALLING), int(Mode.IDLE)

_D1 = np.arange(1, 8, dtype=float)
_D2 = np.arange(2, 8, dtype=float) * np.arange(1, 7, dtype=float)


def _eval_plans(world: World, idx: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Setpoints (len(idx), 10) of the plan units ``idx`` at time t, and which have ended."""
    P = world.plans
    scale = P.scale[idx]
    last = np.maximum(P.n[idx] - 1, 0)  # the last piece
    end = P.end[idx]
    rows = np.arange(len(idx))
    total = end[rows, last]
    tau = (t - P.t0[idx]) / scale
    done = tau >= total
    tau = np.clip(tau, 0.0, total)
    rev = P.reverse[idx]
    backwards = rev.any()
    if backwards:
        tau = np.where(rev, total - tau, tau)
    k = np.minimum((end <= tau[:, None]).sum(axis=1), last)
    start = np.where(k > 0, end[rows, np.maximum(k - 1, 0)], 0.0)
    s = tau - start
    c = P.coef[idx, k]  # (m, 4, 8)
    pw = np.empty((len(idx), 8))
    pw[:, 0] = 1.0
    pw[:, 1:] = s[:, None]
    np.cumprod(pw, axis=1, out=pw)  # s^0 .. s^7
    pos = np.einsum("mak,mk->ma", c, pw) + P.shift[idx]
    vel = np.einsum("mak,mk->ma", c[:, :, 1:] * _D1, pw[:, :7])
    if backwards:
        vel *= np.where(rev, -1.0, 1.0)[:, None]
    vel /= scale[:, None]
    acc = np.einsum("mak,mk->ma", c[:, :, 2:] * _D2, pw[:, :6]) / (scale[:, None] ** 2)
    out = np.empty((len(idx), 10))
    out[:, 0:3] = pos[:, :3]
    out[:, 3:6] = vel[:, :3]
    out[:, 6:9] = acc[:, :3]
    out[:, 9] = pos[:, 3]
    # a plan that has ended holds its end point at rest
    out[done, 3:9] = 0.0
    return out, done


# ------------------------------------------------------------------------------ the step


def _noise(world: World, n: int) -> tuple[np.ndarray, np.ndarray]:
    cfg = world.config
    if cfg.noise == 0.0 and cfg.vel_noise == 0.0:
        return np.zeros((n, 3)), np.zeros((n, 3))
    rng = np.random.default_rng((cfg.seed, world.n_steps))
    pos = rng.normal(0.0, cfg.noise, (n, 3))
    # the velocity noise is drawn after the position noise: without it, nothing to draw
    vel = rng.normal(0.0, cfg.vel_noise, (n, 3)) if cfg.vel_noise > 0 else np.zeros((n, 3))
    return pos, vel


_TRIU: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs_within(pos: np.ndarray, r: float, h: float) -> np.ndarray:
    """Index pairs (i < j) with horizontal distance < r and |dz| < h, shape (k, 2)."""
    n = len(pos)
    if n < 2:
        return np.zeros((0, 2), dtype=int)
    if n <= 256:
        ij = _TRIU.get(n)
        if ij is None:
            ij = _TRIU[n] = np.triu_indices(n, k=1)
        i, j = ij
        d = pos[j] - pos[i]
        ok = (d[:, 0] ** 2 + d[:, 1] ** 2 < r * r) & (np.abs(d[:, 2]) < h)
        if not ok.any():  # the common case: nothing near
            return np.zeros((0, 2), dtype=int)
        return np.stack([i[ok], j[ok]], axis=1)
    from scipy.spatial import cKDTree

    scaled = pos.copy()
    scaled[:, 2] *= r / max(h, 1e-9)
    cand = cKDTree(scaled).query_pairs(r * math.sqrt(2.0), output_type="ndarray")
    if len(cand) == 0:
        return np.zeros((0, 2), dtype=int)
    d = pos[cand[:, 1]] - pos[cand[:, 0]]
    ok = (d[:, 0] ** 2 + d[:, 1] ** 2 < r * r) & (np.abs(d[:, 2]) < h)
    return np.sort(cand[ok], axis=1)


_SUM_INDEX: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _body_sums(ub: np.ndarray, X: np.ndarray, B: int) -> np.ndarray:
    """Per-body column sums of X (n, C): one bincount over (body, column) pairs, (B, C)."""
    C = X.shape[1]
    # the (body, column) index stays the same while the bodies do: remembered for the
    # array ``ub`` (a world's ubody or uctl, replaced, never written, on every topology change)
    hit = _SUM_INDEX.get((id(ub), C))
    if hit is not None and hit[0] is ub:
        idx = hit[1]
    else:
        idx = (ub[:, None] * C + np.arange(C)[None, :]).ravel()
        if len(_SUM_INDEX) >= 16:
            _SUM_INDEX.clear()
        _SUM_INDEX[(id(ub), C)] = (ub, idx)
    return np.bincount(idx, weights=X.ravel(), minlength=B * C).reshape(B, C)


def step(world: World, dt: float | None = None) -> tuple[World, list[WorldEvent]]:
    """Advance the world by one integration step (pure: ``world`` is not modified).

    Parameters
    ----------
    world : World
    dt : float, optional
        Step, s (default ``world.config.dt``; keep it fixed for repeatable runs).

    Returns
    -------
    World
        The world at ``t + dt``.
    list of WorldEvent
        Crashes, landings, collisions and geofence breaches that began in this step.
    """
    cfg = world.config
    ut = world.unit_type
    h = cfg.dt if dt is None else float(dt)
    t = world.t
    n, B = world.n_units, world.n_bodies
    events: list[WorldEvent] = []
    mode = world.mode.copy()
    ub = world.ubody
    arms = _unit_arms(world)
    upos = world.bpos[ub] + arms

    # 1. unit setpoints at t
    sp = np.zeros((n, 10))
    sp[:, 0:3] = upos
    sp[:, 9] = world.byaw[ub]
    plan_units = np.nonzero(_PLAN_MODES[mode])[0]
    if len(plan_units):
        vals, done = _eval_plans(world, plan_units, t)
        sp[plan_units] = vals
        fin = plan_units[done]
        if len(fin):
            landing = fin[mode[fin] == _LANDING]
            moving = fin[mode[fin] != _LANDING]
            world.plans.hold[moving, :3] = sp[moving, 0:3]
            world.plans.hold[moving, 3] = sp[moving, 9]
            mode[moving] = _HOVER
            if len(landing):
                mode[landing] = _LANDED
                events.append(WorldEvent(EventKind.LANDED, t, tuple(int(u) for u in landing),
                                         "landing finished, motors off"))
    hov = np.nonzero(mode == _HOVER)[0]
    if len(hov):
        sp[hov, 0:3] = world.plans.hold[hov, :3]
        sp[hov, 3:9] = 0.0
        sp[hov, 9] = world.plans.hold[hov, 3]
    st = np.nonzero(mode == _STREAM)[0]
    if len(st):
        sp[st] = world.plans.stream[st]

    # 2. measurements
    npos, nvel = _noise(world, n)
    meas_pos = upos + npos
    meas_vel = _unit_velocities(world, arms) + nvel

    # 3. setpoints of every control group (its body, or a piece of a body releasing an
    #    undock): mean over active units of (unit setpoint - offset from the group's centre);
    #    measurements: mean of all its units' measured positions minus those offsets
    active = FLYING_MODES[mode] & ~world.estop
    w_act = active.astype(float)
    uc, G = world.uctl, world.n_groups
    offset, garms = world.offset, arms
    if G > B:  # offsets from the groups' centres
        gcnt = np.bincount(uc, minlength=G).astype(float)
        centre = _body_sums(uc, offset, G) / gcnt[:, None]
        offset = offset - centre[uc]
        R = world.brot[ub]
        garms = R[:, :, 0] * offset[:, 0:1] + R[:, :, 1] * offset[:, 1:2]
    else:
        gcnt = world.bcount.astype(float)
    r = _rot(world.byaw[ub], offset)
    X = np.empty((n, 17))
    X[:, 0] = w_act
    X[:, 1:10] = sp[:, 0:9]
    X[:, 1:3] -= r
    X[:, 10] = _wrap(sp[:, 9] - world.byaw[ub])
    X[:, 1:11] *= w_act[:, None]
    X[:, 11:14] = meas_pos - garms
    X[:, 14:17] = meas_vel
    sums = _body_sums(uc, X, G)
    cnt = sums[:, 0]
    powered = cnt > 0
    safe = np.where(powered, cnt, 1.0)[:, None]
    bsp = sums[:, 1:4] / safe
    bspv = sums[:, 4:7] / safe
    bspa = sums[:, 7:10] / safe
    byaw_err = sums[:, 10] / safe[:, 0]
    bmeas = sums[:, 11:14] / gcnt[:, None]
    bmeasv = sums[:, 14:17] / gcnt[:, None]

    # 4. control and integration: the dynamics model
    targets = BodyTargets(pos=bsp, vel=bspv, acc=bspa, yaw_err=byaw_err, meas_pos=bmeas,
                          meas_vel=bmeasv, powered=powered, unit_active=active)
    motion = _DYNAMICS[cfg.physics](world, targets, h)
    flying = motion.flying
    airworthy = ~(world.bcm <= 0.0)  # for the crash message only
    bpos, bvel, brot, bomega = motion.pos, motion.vel, motion.rot, motion.omega
    byaw = np.arctan2(brot[:, 1, 0], brot[:, 0, 0])

    # 5. the ground (a rigid body resting on it is held level, at rest)
    rigid = cfg.physics == "rigid"
    below = bpos[:, 2] <= cfg.ground_z
    if rigid:  # the lowest unit centre touches the ground (a tilted body: its low edge)
        R = brot[ub]
        low_z = bpos[ub, 2] + R[:, 2, 0] * world.offset[:, 0] + R[:, 2, 1] * world.offset[:, 1]
        lowest = np.full(B, np.inf)
        np.minimum.at(lowest, ub, low_z)
        below = lowest <= cfg.ground_z
    if below.any():
        impact = -bvel[:, 2]
        crash = below & (impact > cfg.crash_speed)
        for b in np.nonzero(crash)[0]:
            members = np.nonzero(ub == b)[0]
            mode[members] = _CRASHED
            events.append(WorldEvent(
                EventKind.CRASH, t + h, tuple(int(u) for u in members),
                f"body {int(world.bid[b])} hit the ground at {impact[b]:.2f} m/s"
                + ("" if airworthy[b] else f" (CM {world.bcm[b]:.4f} <= 0)"),
            ))
        bpos[below, 2] = cfg.ground_z
        bvel[below] = 0.0
        if rigid:
            brot = brot.copy()
            brot[below] = yaw_rotation(byaw[below])
            bomega = bomega.copy()
            bomega[below] = 0.0
        # an unpowered body that came down softly rests there, motors off
        rest = below & ~crash
        fall_units = rest[ub] & (mode == _FALLING)
        mode[fall_units] = _IDLE
    # units of an airborne body that cannot fly are falling
    air = bpos[:, 2] > cfg.ground_z + AIRBORNE_HEIGHT
    lost = ~flying
    if rigid:  # tumbled: the firmware stops the motors (as the Crazyflie supervisor does)
        lost = lost | (brot[:, 2, 2] < math.cos(cfg.tumble_angle))
    falling = (air & lost)[ub] & (mode != _CRASHED)
    mode[falling] = _FALLING

    # 6. collisions and the geofence, on the new positions
    pos = bpos[ub] + _arms(brot[ub], world.offset)
    if B > 1 and air.any():
        pairs = _pairs_within(pos, ut.spacing - cfg.collision_tolerance, cfg.collision_height)
    else:  # units of one body never collide, nor do bodies resting on the ground
        pairs = np.zeros((0, 2), dtype=int)
    now: set[tuple[int, int]] = set()
    if len(pairs):
        nub = ub
        diff = nub[pairs[:, 0]] != nub[pairs[:, 1]]
        pairs = pairs[diff]
        up = air[nub[pairs[:, 0]]] | air[nub[pairs[:, 1]]]
        pairs = pairs[up]
        now = {(int(a), int(b)) for a, b in pairs}
        for a, b in sorted(now - world.colliding):
            d = float(np.hypot(*(pos[b, :2] - pos[a, :2])))
            events.append(WorldEvent(
                EventKind.COLLISION, t + h, (a, b),
                f"{world.ids[a]} and {world.ids[b]} footprints overlap: centres {d:.3f} m "
                f"apart horizontally (spacing {ut.spacing} m)",
            ))
    outside = world.outside
    if cfg.geofence is not None:
        lo, hi = cfg.geofence
        outside = ((pos < lo) | (pos > hi)).any(axis=1)
        fresh = np.nonzero(outside & ~world.outside)[0]
        if len(fresh):
            events.append(WorldEvent(
                EventKind.GEOFENCE, t + h, tuple(int(u) for u in fresh),
                "left the geofence: " + ", ".join(
                    f"{world.ids[u]} at ({pos[u, 0]:.2f}, {pos[u, 1]:.2f}, {pos[u, 2]:.2f})"
                    for u in fresh[:8]),
            ))
    new = _evolve(world, t=t + h, n_steps=world.n_steps + 1, mode=mode, sp=sp,
                  meas_pos=meas_pos, meas_vel=meas_vel, bpos=bpos, bvel=bvel, byaw=byaw,
                  brot=brot, bomega=bomega, motor=motion.motor, cmd=motion.cmd,
                  wind=motion.wind, binteg=motion.att_integral, outside=outside,
                  colliding=world.colliding if now == world.colliding else frozenset(now))
    return new, events


def _evolve(world: World, **changes: object) -> World:
    """``dataclasses.replace(world, **changes)`` without running ``World.__init__`` (which
    checks nothing): :func:`step` makes a new world every step, and ``replace`` of its 37
    fields cost about a tenth of a lock-step flight's step."""
    new = object.__new__(World)
    new.__dict__.update(world.__dict__)  # a frozen dataclass keeps its fields in __dict__
    new.__dict__.update(changes)
    return new


# ------------------------------------------------------------------------------ topology


class DockRejected(ValueError):
    """A dock that cannot be made (not adjacent, too fast, overlapping cells); says why."""


_AXES = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]])


def dock(world: World, unit: int, partners: list[int] | np.ndarray) -> tuple[World,
                                                                             list[WorldEvent]]:
    """Merge the body of ``unit`` with the bodies of ``partners`` (pure).

    Each partner must be grid-adjacent to ``unit`` (one spacing along an axis of ``unit``'s
    body grid) within ``dock_tolerance`` (horizontal and vertical), at a relative speed below
    ``dock_speed`` and a yaw difference below ``dock_yaw_tolerance``, and the partner's body
    must fit the grid without overlapping cells. The partner bodies snap to the grid; the
    merged body keeps the total momentum.

    Raises
    ------
    DockRejected
        With the reason; the world is unchanged.
    """
    cfg = world.config
    ut = world.unit_type
    w = ut.spacing
    pos = unit_positions(world)
    ub = world.ubody
    base = int(ub[unit])
    yaw = float(world.byaw[base])
    cells = world.cell.copy()
    members = {base: np.nonzero(ub == base)[0]}
    occupied = {tuple(c) for c in cells[members[base]]}
    merged_bodies = [base]
    for v in np.atleast_1d(np.asarray(partners, dtype=int)):
        v = int(v)
        bv = int(ub[v])
        if bv in merged_bodies:
            continue
        d = pos[v] - pos[unit]
        local = _rot(np.array([-yaw]), d[None, :2])[0]
        errs = np.hypot(local[0] - _AXES[:, 0] * w, local[1] - _AXES[:, 1] * w)
        a = int(np.argmin(errs))
        if errs[a] > cfg.dock_tolerance or abs(d[2]) > cfg.dock_tolerance:
            raise DockRejected(
                f"{world.ids[v]} is not grid-adjacent to {world.ids[unit]}: off by "
                f"{errs[a]:.3f} m horizontally and {abs(d[2]):.3f} m vertically "
                f"(tolerance {cfg.dock_tolerance} m)"
            )
        dv = float(np.linalg.norm(world.bvel[bv] - world.bvel[base]))
        if dv > cfg.dock_speed:
            raise DockRejected(
                f"{world.ids[v]} and {world.ids[unit]} move at {dv:.3f} m/s relative to each "
                f"other (at most {cfg.dock_speed} m/s to dock)"
            )
        dyaw = abs(float(_wrap(world.byaw[bv] - yaw)))
        if dyaw > cfg.dock_yaw_tolerance:
            raise DockRejected(
                f"{world.ids[v]} is turned {dyaw:.3f} rad from {world.ids[unit]} (at most "
                f"{cfg.dock_yaw_tolerance} rad to dock)"
            )
        # rigid attachment once aligned: the two attitudes within the same tolerance
        rel = world.brot[base].T @ world.brot[bv]
        dang = math.acos(max(-1.0, min(1.0, (float(np.trace(rel)) - 1.0) / 2.0)))
        if dang > cfg.dock_tilt_tolerance:
            raise DockRejected(
                f"{world.ids[v]} and {world.ids[unit]} are tilted {dang:.3f} rad from each "
                f"other (at most {cfg.dock_tilt_tolerance} rad to dock)"
            )
        mv = np.nonzero(ub == bv)[0]
        new_cells = cells[unit] + _AXES[a] + (world.cell[mv] - world.cell[v])
        clash = occupied.intersection(map(tuple, new_cells))
        if clash:
            raise DockRejected(
                f"docking {world.ids[v]} to {world.ids[unit]} would put two units in cell "
                f"{sorted(clash)[0]}"
            )
        cells[mv] = new_cells
        occupied.update(map(tuple, new_cells))
        members[bv] = mv
        merged_bodies.append(bv)
    if len(merged_bodies) == 1:
        return world, []
    allm = np.concatenate([members[b] for b in merged_bodies])
    masses = np.array([len(members[b]) for b in merged_bodies], dtype=float)
    vel = (world.bvel[merged_bodies] * masses[:, None]).sum(axis=0) / masses.sum()
    # the merged body's position: keep the base body's units where they are (snap the rest)
    mc = cells[allm].mean(axis=0)
    base_m = members[base]
    off_base = (cells[base_m] - mc) * w
    bp = pos[base_m].copy()
    bp[:, :2] -= _rot(np.full(len(base_m), yaw), off_base)
    new_pos = bp.mean(axis=0)
    # average height of the merged units
    new_pos[2] = float(pos[allm, 2].mean())
    groups, gpos, gvel, grot, gom = [], [], [], [], []
    keep: dict[int, int] = {}
    for b, m in enumerate(body_members(world)):
        if b in merged_bodies[1:]:
            continue
        if b == base:
            groups.append(np.sort(allm))
            gpos.append(new_pos)
            gvel.append(vel)
            gom.append((world.bomega[merged_bodies] * masses[:, None]).sum(axis=0)
                       / masses.sum())
        else:
            keep[len(groups)] = int(world.bid[b])
            groups.append(m)
            gpos.append(world.bpos[b])
            gvel.append(world.bvel[b])
            gom.append(world.bomega[b])
        grot.append(world.brot[b])  # the merged body: the base body's attitude
    new = _rebuild(world, groups, keep_ids=keep, cells=cells, bpos=np.array(gpos),
                   bvel=np.array(gvel), brot=np.array(grot), bomega=np.array(gom))
    ev = WorldEvent(EventKind.DOCK, world.t, tuple(int(u) for u in np.sort(allm)),
                    f"docked {len(allm)} units into body {int(new.bid[new.ubody[unit]])}")
    return new, [ev]


def _split(world: World, group: list[int] | np.ndarray
           ) -> tuple[list[np.ndarray], dict[int, int], list[int]]:
    """The bodies after splitting ``group`` off: (unit groups, kept body ids, split units)."""
    members = set(int(u) for u in np.atleast_1d(np.asarray(group, dtype=int)))
    affected = {int(world.ubody[u]) for u in members}
    groups: list[np.ndarray] = []
    keep: dict[int, int] = {}
    split_units: list[int] = []
    for b, m in enumerate(body_members(world)):
        if b not in affected:
            keep[len(groups)] = int(world.bid[b])
            groups.append(m)
            continue
        parts = [np.array([u for u in m if u in members]),
                 np.array([u for u in m if u not in members])]
        pieces = []
        for part in parts:
            if len(part) == 0:
                continue
            for comp in components([tuple(c) for c in world.cell[part]]):
                pieces.append(part[comp])
        if len(pieces) == 1:
            keep[len(groups)] = int(world.bid[b])
        else:
            split_units.extend(int(u) for u in m)
        groups.extend(pieces)
    return groups, keep, split_units


def undock(world: World, group: list[int] | np.ndarray) -> tuple[World, list[WorldEvent]]:
    """Split ``group``'s units from the rest of their bodies (pure).

    Every affected body becomes the 4-connected components of its units in the group and of
    those not in it; the pieces keep their positions and velocity (and, after a
    :func:`begin_release` of the same split, their controllers' state).
    """
    groups, keep, split_units = _split(world, group)
    if not split_units:
        return world, []
    new = _rebuild(world, groups, keep_ids=keep)
    n_pieces = len({int(new.ubody[u]) for u in split_units})
    ev = WorldEvent(EventKind.UNDOCK, world.t, tuple(sorted(split_units)),
                    f"undocked into {n_pieces} bodies")
    return new, [ev]


RELEASE_TIME_CONSTANTS = 4.0
"""A rigid body releases an undock for this many motor time constants before it splits
(:func:`release_time`): its rotors then carry each piece to within ``exp(-4)``, 2 %."""


def release_time(world: World) -> float:
    """How long before an undock's split its release begins, s (0 under point physics, whose
    bodies have no motors to settle)."""
    if world.config.physics != "rigid":
        return 0.0
    return RELEASE_TIME_CONSTANTS * world.unit_type.motor_time_constant


def begin_release(world: World, group: list[int] | np.ndarray) -> World:
    """The world in which the bodies that :func:`undock` of ``group`` would split fly each of
    their future pieces under a controller of its own while still latched (pure).

    Why: at the split every piece needs its own rotors to carry its own weight about its own
    centre of mass; the whole body's allocation shares the load differently (a piece with a
    dead unit is partly carried by its neighbours), and the motors cannot change their thrust
    at once (first order, the unit type's time constant). Allocating each piece's own wrench
    to its own rotors for :func:`release_time` first, the latch carrying the difference, leaves
    nothing to change when it opens. The release lasts until the next topology change of
    the body (normally the :func:`undock` of the same group); nothing else is changed.
    """
    if world.config.physics != "rigid":
        return world
    pieces, _, split_units = _split(world, group)
    if not split_units:
        return world
    by_body: dict[int, list[np.ndarray]] = {}
    for g in pieces:
        by_body.setdefault(int(world.ubody[g[0]]), []).append(g)
    uctl = np.empty(world.n_units, dtype=int)
    integ: list[np.ndarray] = []
    split = {int(world.ubody[u]) for u in split_units}
    for b, m in enumerate(body_members(world)):
        if b in split:
            parts = by_body[b]
        else:  # another body keeps its groups (its own release, if any, goes on)
            parts = [m[world.uctl[m] == part] for part in np.unique(world.uctl[m])]
        for g in parts:
            uctl[g] = len(integ)
            integ.append(world.binteg[world.uctl[g[0]]])
    return replace(world, uctl=uctl, binteg=np.array(integ).reshape(-1, 3))


def set_efficiency(world: World, unit: int, efficiency: np.ndarray, *,
                   declared: bool = True) -> World:
    """The world with unit ``unit``'s rotor efficiencies replaced (a fault); CMs recomputed.

    ``declared``: the body's controller knows it at once (else only after
    :func:`declare_faults`; until then it keeps allocating to the failed rotors).
    """
    eff = world.eff.copy()
    eff[unit] = efficiency
    known = world.known
    if declared:
        known = known.copy()
        known[unit] = efficiency
    return _refresh_margins(replace(world, eff=eff, known=known))


def declare_faults(world: World, unit: int) -> World:
    """The world in which unit ``unit``'s controller knows its true rotor efficiencies (a
    declared fault: the allocation excludes its failed rotors from now on)."""
    known = world.known.copy()
    known[unit] = np.minimum(known[unit], world.eff[unit])
    return replace(world, known=known)


def declare_rotors(world: World, unit: int, rotors: list[int] | tuple[int, ...]) -> World:
    """The world in which unit ``unit``'s controller believes ``rotors`` failed (the flight
    side declared them): its allocation leaves them out from now on, whatever their true
    efficiency (pure)."""
    known = world.known.copy()
    known[unit, list(rotors)] = 0.0
    return replace(world, known=known)
