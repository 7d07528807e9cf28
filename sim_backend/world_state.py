"""The state of the SITL world: its configuration, events, trajectory plans and the arrays of
units and bodies (:class:`World`). Plain frozen data; :mod:`sim_backend.world` holds the
functions that step and change it, and the dynamics models (:mod:`sim_backend.dynamics`) read
it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_backend.protocol import EventKind, Mode
from transformars.model import UnitType

__all__ = ["PHYSICS", "WorldConfig", "WorldEvent", "Plans", "World", "FLYING_MODES",
           "AIRBORNE_HEIGHT"]

PHYSICS = ("point", "rigid")
"""The dynamics models a world can fly: point masses or rigid bodies."""

FLYING_MODES = np.array(
    [m in (Mode.TAKEOFF, Mode.HOVER, Mode.GO_TO, Mode.TRAJECTORY, Mode.STREAM, Mode.LANDING)
     for m in range(max(Mode) + 1)]
)
"""FLYING_MODES[mode] is True for the modes in which a unit's motors run and track a setpoint."""

_PLAN_MODES = np.array(
    [m in (Mode.TAKEOFF, Mode.GO_TO, Mode.TRAJECTORY, Mode.LANDING) for m in range(max(Mode) + 1)]
)

AIRBORNE_HEIGHT = 0.02
"""A body whose z is more than this above the ground is airborne, m."""


@dataclass(frozen=True)
class WorldConfig:
    """Physical and numerical parameters of the SITL world.

    Attributes
    ----------
    dt : float
        Fixed integration step, s.
    kp, kd : float
        Position (1/s^2) and velocity (1/s) gains of the tracking controller.
    yaw_gain : float
        Yaw tracking gain, 1/s.
    max_yaw_rate : float
        rad/s.
    noise : float
        Standard deviation of the position measurement noise, m (seen by the controllers and
        in the published states).
    vel_noise : float
        Standard deviation of the velocity measurement noise, m/s.
    seed : int
        Seed of the noise; with the same seed and inputs a run repeats exactly.
    ground_z : float
        Height of the ground, m.
    crash_speed : float
        Vertical impact speed above which hitting the ground is a crash, m/s.
    dock_tolerance : float
        Largest position error of two units to dock from their grid-adjacent place, m.
    dock_speed : float
        Largest relative speed of two bodies to dock, m/s.
    dock_yaw_tolerance : float
        Largest yaw difference of two bodies to dock, rad.
    dock_tilt_tolerance : float
        Largest angle between two bodies' attitudes to dock, rad (rigid physics; a piece at
        the edge of its margin hovers a little tilted).
    collision_tolerance : float
        Two units of different bodies collide when their centres are closer than one spacing
        minus this in the horizontal plane, m ...
    collision_height : float
        ... and their heights differ by less than this, m.
    geofence : tuple or None
        ``((xmin, ymin, zmin), (xmax, ymax, zmax))``, m; None for no fence.
    cm_max_units : int
        Bodies of more units than this without a faulty (or stopped) unit skip the exact CM
        (reported NaN): a healthy assembly always hovers (its CM is positive).
    physics : str
        ``point`` or ``rigid`` (:data:`sim_backend.dynamics.PHYSICS`).
    wind : tuple of 3 float
        Mean wind, m/s (rigid physics).
    gust : float
        Standard deviation of the gust per axis, m/s (seeded; rigid physics).
    gust_time : float
        Correlation time of the gust, s.
    drag : float
        Linear drag per unit mass, 1/s (rigid physics: ``-drag M (v - wind)``).
    att_noise, gyro_noise : float
        Standard deviations of the attitude (rad) and angular-rate (rad/s) measurement noise
        seen by the rigid bodies' controllers.
    att_freq, att_damping, max_tilt : float
        Attitude loop of the rigid bodies' SE(3) controller: natural frequency rad/s, damping
        ratio, largest commanded tilt rad (:class:`sim_backend.control.AttitudeGains`).
    tumble_angle : float
        A rigid body tilted more than this has tumbled: its motors stop, it falls, rad.
    """

    dt: float = 0.01
    kp: float = 25.0
    kd: float = 10.0
    yaw_gain: float = 4.0
    max_yaw_rate: float = 2.0
    noise: float = 0.0
    vel_noise: float = 0.0
    seed: int = 0
    ground_z: float = 0.0
    crash_speed: float = 0.5
    dock_tolerance: float = 0.04
    dock_speed: float = 0.1
    dock_yaw_tolerance: float = 0.05
    dock_tilt_tolerance: float = 0.12
    collision_tolerance: float = 0.03
    collision_height: float = 0.2
    geofence: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    cm_max_units: int = 64
    physics: str = "point"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: float = 0.0
    gust_time: float = 1.0
    drag: float = 0.1
    att_noise: float = 0.0
    gyro_noise: float = 0.0
    att_freq: float = 20.0
    att_damping: float = 0.9
    max_tilt: float = 0.35
    tumble_angle: float = 1.0

    def __post_init__(self) -> None:
        if self.physics not in PHYSICS:
            raise ValueError(f"physics is one of {', '.join(PHYSICS)}, got {self.physics!r}")
        if len(self.wind) != 3 or not all(math.isfinite(float(v)) for v in self.wind):
            raise ValueError(f"wind is a vector of 3 finite numbers (m/s), got {self.wind!r}")
        if self.gust < 0 or self.gust_time <= 0 or self.drag < 0:
            raise ValueError("gust must be >= 0 m/s, gust_time > 0 s and drag >= 0 1/s")
        if self.att_noise < 0 or self.gyro_noise < 0:
            raise ValueError("attitude and gyro noise must be >= 0")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"integration step dt must be > 0 s, got {self.dt}")
        if self.kp <= 0 or self.kd <= 0:
            raise ValueError("controller gains kp and kd must be > 0")
        if self.noise < 0 or self.vel_noise < 0:
            raise ValueError("noise must be >= 0")


@dataclass(frozen=True)
class WorldEvent:
    """Something :func:`step` or a topology change observed.

    Attributes
    ----------
    kind : EventKind
    t : float
        World time, s.
    units : tuple of int
        Unit indices involved.
    text : str
    """

    kind: EventKind
    t: float
    units: tuple[int, ...]
    text: str = ""


@dataclass
class Plans:
    """The units' setpoint plans (the one mutable part of a world; see the module docstring).

    A plan is a piecewise 7th-order polynomial in x, y, z, yaw: ``coef[u, k, axis, power]``
    for piece ``k`` of unit ``u``, ``end[u, k]`` the plan time at which piece ``k`` ends
    (cumulative durations, +inf past the last piece), ``n[u]`` its piece count. The plan
    started at world time ``t0[u]``, runs ``scale[u]`` times slower (time scale),
    backwards when ``reverse[u]``, and is shifted by ``shift[u]`` (x, y, z, yaw).

    Also ``hold[u]`` (x, y, z, yaw), the goal held in HOVER, and ``stream[u]`` (10 floats:
    pos, vel, acc, yaw), the last streamed setpoint.
    """

    coef: np.ndarray
    end: np.ndarray
    n: np.ndarray
    t0: np.ndarray
    scale: np.ndarray
    reverse: np.ndarray
    shift: np.ndarray
    hold: np.ndarray
    stream: np.ndarray

    @classmethod
    def empty(cls, n_units: int, n_pieces: int = 1) -> Plans:
        """Plans for ``n_units`` units with room for ``n_pieces`` pieces each."""
        return cls(
            coef=np.zeros((n_units, n_pieces, 4, 8)),
            end=np.full((n_units, n_pieces), np.inf),
            n=np.zeros(n_units, dtype=int),
            t0=np.zeros(n_units),
            scale=np.ones(n_units),
            reverse=np.zeros(n_units, dtype=bool),
            shift=np.zeros((n_units, 4)),
            hold=np.zeros((n_units, 4)),
            stream=np.zeros((n_units, 10)),
        )

    def ensure_pieces(self, n_pieces: int) -> None:
        """Grow the piece dimension to at least ``n_pieces``."""
        have = self.coef.shape[1]
        if n_pieces <= have:
            return
        n = self.coef.shape[0]
        coef = np.zeros((n, n_pieces, 4, 8))
        coef[:, :have] = self.coef
        end = np.full((n, n_pieces), np.inf)
        end[:, :have] = self.end
        self.coef, self.end = coef, end


@dataclass(frozen=True)
class World:
    """State of the simulated swarm (plain numpy arrays; n units, B bodies).

    Attributes
    ----------
    config : WorldConfig
    unit_type : UnitType
    ids : tuple of str
        Unit ids, in swarm-file order (the unit index order).
    t : float
        World time, s.
    n_steps : int
        Integration steps done.
    cell : ndarray (n, 2) int
        Grid cell of each unit in its body's grid.
    eff : ndarray (n, n_rotors)
        Rotor efficiencies after faults (0 = failed).
    mode : ndarray (n,) int
        :class:`Mode` of each unit.
    armed, estop : ndarray (n,) bool
        Armed; emergency-stopped (motors off until re-armed on the ground).
    ubody : ndarray (n,) int
        Body index of each unit.
    offset : ndarray (n, 2)
        Unit centre relative to its body's position, body frame, m.
    sp : ndarray (n, 10)
        Each unit's setpoint at time ``t``: pos (3) m, vel (3) m/s, acc (3) m/s^2, yaw rad.
    meas_pos, meas_vel : ndarray (n, 3)
        Measured (noisy) unit position m and velocity m/s at time ``t``.
    bpos, bvel : ndarray (B, 3)
        Body position (centroid of its unit centres) m and velocity m/s.
    byaw : ndarray (B,)
        Body yaw, rad.
    bid : ndarray (B,) int
        Stable body ids (new ids whenever bodies merge or split).
    bcm : ndarray (B,)
        Controllability margin of each body (NaN: not computed, healthy and large).
    bthrust : ndarray (B,)
        Available thrust of each body, N.
    bcount : ndarray (B,) int
        Units per body.
    outside : ndarray (n,) bool
        Unit is outside the geofence.
    colliding : frozenset of (int, int)
        Unit pairs whose footprints overlap now.
    next_body_id : int
    brot : ndarray (B, 3, 3)
        Body attitude, body to world (point physics: the yaw rotation).
    bomega : ndarray (B, 3)
        Body angular velocity, body frame, rad/s.
    binertia, binertia_inv : ndarray (B, 3, 3)
        Inertia about the body's centre of mass (body frame), kg m^2, and its inverse.
    motor : ndarray (n, n_rotors)
        Rotor thrust state before the efficiency, N (point physics: the reported share).
    cmd : ndarray (n, n_rotors)
        Rotor thrust commands the body's controller allocated, N.
    known : ndarray (n, n_rotors)
        Rotor efficiencies as the body's controller believes them: declared faults only.
    rcol : ndarray (n, n_rotors, 4)
        Wrench ``[1, y, -x, s k_u]`` of each rotor per newton, about its body's centre of
        mass (from :func:`transformars.cm.allocation_matrix`).
    wind : ndarray (3,)
        Gust part of the wind, m/s.
    uctl : ndarray (n,) int
        Control group of each unit (G groups): the unit's body, except while a rigid body
        releases an undock (:func:`sim_backend.world.begin_release`): then every piece it is
        about to split into is a group of its own, with its own SE(3) controller and
        allocation, so that each piece's rotors carry that piece before the latches open.
        Groups are numbered in body order, so ``G == B`` means ``uctl == ubody``.
    binteg : ndarray (G, 3)
        Attitude-error integral of each control group's controller, rad s (a body that keeps
        its units keeps it; a piece split off after its release keeps its group's; other new
        bodies start at 0).
    plans : Plans
        Setpoint plans (mutable, shared between successive worlds).
    """

    config: WorldConfig
    unit_type: UnitType
    ids: tuple[str, ...]
    t: float
    n_steps: int
    cell: np.ndarray
    eff: np.ndarray
    mode: np.ndarray
    armed: np.ndarray
    estop: np.ndarray
    ubody: np.ndarray
    offset: np.ndarray
    sp: np.ndarray
    meas_pos: np.ndarray
    meas_vel: np.ndarray
    bpos: np.ndarray
    bvel: np.ndarray
    byaw: np.ndarray
    bid: np.ndarray
    bcm: np.ndarray
    bthrust: np.ndarray
    bcount: np.ndarray
    outside: np.ndarray
    colliding: frozenset
    next_body_id: int
    brot: np.ndarray
    bomega: np.ndarray
    binertia: np.ndarray
    binertia_inv: np.ndarray
    motor: np.ndarray
    cmd: np.ndarray
    known: np.ndarray
    rcol: np.ndarray
    wind: np.ndarray
    uctl: np.ndarray
    binteg: np.ndarray
    plans: Plans = field(repr=False)

    @property
    def n_units(self) -> int:
        """Number of units."""
        return len(self.ids)

    @property
    def n_bodies(self) -> int:
        """Number of bodies."""
        return len(self.bpos)

    @property
    def n_groups(self) -> int:
        """Number of control groups (more than :attr:`n_bodies` only while a body releases an
        undock)."""
        return len(self.binteg)

    def index(self, uid: str) -> int:
        """Index of the unit with id ``uid`` (KeyError if none)."""
        try:
            return self.ids.index(uid)
        except ValueError:
            raise KeyError(uid) from None

    @property
    def active(self) -> np.ndarray:
        """Units whose motors run (flying mode, not emergency-stopped), shape (n,)."""
        return FLYING_MODES[self.mode] & ~self.estop

    @property
    def airborne(self) -> np.ndarray:
        """Bodies above the ground, shape (B,)."""
        return self.bpos[:, 2] > self.config.ground_z + AIRBORNE_HEIGHT
