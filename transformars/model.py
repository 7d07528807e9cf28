"""The unit model: unit types, units with their faults, and swarms (plain frozen data).

Conventions: SI units, ENU world frame, grid cell (i, j) centred at
``origin + (i * spacing, j * spacing)``. Rotor ``k`` of a unit sits at
``arm_length * (cos theta_k, sin theta_k)`` from the unit centre and spins
``s_k = +1`` (counter-clockwise) or ``-1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from transformars.vehicle_links.geodetic import DEFAULT_HOME

__all__ = [
    "GRAVITY",
    "UnitType",
    "MARS_QUAD",
    "CF21",
    "BUILTIN_UNIT_TYPES",
    "Fault",
    "Unit",
    "PlannerParams",
    "FlightParams",
    "MavlinkParams",
    "Swarm",
    "effective_efficiency",
    "combine_faults",
]

GRAVITY = 9.8
"""Gravitational acceleration used by the paper's model, m/s^2."""


@dataclass(frozen=True)
class UnitType:
    """Physical description of one docking drone unit.

    Attributes
    ----------
    name : str
        Key of the type (``mars_quad``, ``cf21`` or a custom key).
    mass : float
        Unit mass, kg (faulty units keep their mass).
    spacing : float
        Grid spacing w, centre to centre of two docked neighbours, m.
    arm_length : float
        Distance d from the unit centre to each rotor, m.
    rotor_angles_deg : tuple of float
        Rotor angles theta_k in the unit frame, degrees from +x.
    rotor_spins : tuple of int
        Spin s_k of each rotor, +1 counter-clockwise, -1 clockwise.
    max_rotor_thrust : float
        Upper thrust bound of one healthy rotor, N (lower bound 0).
    yaw_torque_coeff : float
        Yaw torque / thrust ratio k_u, m.
    gravity : float
        Gravitational acceleration, m/s^2.
    inertia : tuple of 3 float or None
        Principal moments of inertia (Ixx, Iyy, Izz) of one unit about its centre, kg m^2;
        None: the estimate of :meth:`unit_inertia`.
    motor_time_constant : float
        Time constant of the first-order response of a rotor's thrust to its command, s
        (rigid-body SITL).
    """

    name: str
    mass: float
    spacing: float
    arm_length: float
    rotor_angles_deg: tuple[float, ...]
    rotor_spins: tuple[int, ...]
    max_rotor_thrust: float
    yaw_torque_coeff: float
    gravity: float = GRAVITY
    inertia: tuple[float, float, float] | None = None
    motor_time_constant: float = 0.04

    @property
    def n_rotors(self) -> int:
        """Number of rotors of one unit."""
        return len(self.rotor_angles_deg)

    def rotor_offsets(self) -> np.ndarray:
        """Rotor positions relative to the unit centre, shape (n_rotors, 2), m."""
        th = np.deg2rad(np.asarray(self.rotor_angles_deg, dtype=float))
        return self.arm_length * np.stack([np.cos(th), np.sin(th)], axis=1)

    def unit_inertia(self) -> np.ndarray:
        """Principal moments of inertia (Ixx, Iyy, Izz) of one unit about its centre, kg m^2.

        The declared :attr:`inertia`, else an estimate: a uniform thin square plate of side
        ``spacing`` and the unit's mass, ``Ixx = Iyy = m w^2 / 12``, ``Izz = m w^2 / 6``.
        """
        if self.inertia is not None:
            return np.asarray(self.inertia, dtype=float)
        i = self.mass * self.spacing**2 / 12.0
        return np.array([i, i, 2.0 * i])

    @property
    def weight(self) -> float:
        """Weight of one unit, N."""
        return self.mass * self.gravity


MARS_QUAD = UnitType(
    name="mars_quad",
    mass=0.925,
    spacing=0.53,
    arm_length=0.16975,
    rotor_angles_deg=(45.0, 135.0, 225.0, 315.0),
    rotor_spins=(1, -1, 1, -1),
    max_rotor_thrust=5.125,
    yaw_torque_coeff=0.1,
    # Stated estimate (the paper prints none): a 0.925 kg quadrotor of 0.34 m rotor diagonal
    # (a 330-450 mm class frame), Ixx = Iyy = 0.0075, Izz = 0.013 kg m^2, the figures usually
    # identified for frames of that size and mass.
    inertia=(0.0075, 0.0075, 0.013),
    # Stated estimate: 8 to 9 inch propellers on 900-1000 kV motors answer in 30-50 ms.
    motor_time_constant=0.04,
)
"""The paper's simulated module (Huang et al., ICRA 2025 public model)."""

CF21 = UnitType(
    name="cf21",
    # Bitcraze Crazyflie 2.1 datasheet: 27 g take-off weight; with the usual Lighthouse/Flow
    # deck and markers a lab unit weighs about 34 g.
    mass=0.034,
    # 0.25 m leaves one propeller diameter (45 mm props on a 92 mm motor-to-motor diagonal)
    # plus margin for downwash between neighbours; Crazyswarm demos use 0.3 m or more.
    spacing=0.30,
    # 92 mm motor-to-motor diagonal (datasheet) -> 46 mm centre to rotor, X layout.
    arm_length=0.046,
    rotor_angles_deg=(45.0, 135.0, 225.0, 315.0),
    # Alternating spins as on every quadrotor; the CM only depends on the alternation.
    rotor_spins=(1, -1, 1, -1),
    # Förster, "System identification of the Crazyflie 2.0" (ETH, 2015): about 0.15 N
    # (roughly 15 g) maximum thrust per motor.
    max_rotor_thrust=0.15,
    # Förster (2015): torque/thrust ratio about 0.006 m.
    yaw_torque_coeff=0.006,
    # Förster (2015), identified for the Crazyflie 2.0 (27 g): Ixx 1.657e-5, Iyy 1.666e-5,
    # Izz 2.926e-5 kg m^2; a deck on top adds little about the centre, so kept as they are.
    inertia=(1.657171e-5, 1.6655602e-5, 2.9261652e-5),
    # Stated estimate: the 7x16 mm brushed motors with 45 mm propellers reach a thrust step
    # in a few tens of ms (Förster 2015 fits the rotor speed with a time constant of that
    # order); 0.03 s.
    motor_time_constant=0.03,
)
"""Bitcraze Crazyflie 2.1, the paper's real-world unit (flown without docking)."""

BUILTIN_UNIT_TYPES: dict[str, UnitType] = {MARS_QUAD.name: MARS_QUAD, CF21.name: CF21}

Fault = Literal["none", "unit"] | tuple[int, ...]
"""``"none"``, ``"unit"`` (the whole unit failed) or the indices of failed rotors."""


def effective_efficiency(
    fault: Fault, efficiency: tuple[float, ...] | None, n_rotors: int
) -> tuple[float, ...]:
    """Per-rotor thrust efficiency after the fault, each in [0, 1] (0 = no thrust).

    Parameters
    ----------
    fault : Fault
        ``"none"``, ``"unit"`` or failed rotor indices.
    efficiency : tuple of float or None
        Declared per-rotor efficiency (None means all 1).
    n_rotors : int
        Rotor count of the unit type.
    """
    eff = [1.0] * n_rotors if efficiency is None else [float(e) for e in efficiency]
    if fault == "unit":
        return tuple(0.0 for _ in eff)
    if isinstance(fault, tuple):
        for k in fault:
            eff[k] = 0.0
    return tuple(eff)


def combine_faults(old: Fault, new: Fault) -> Fault:
    """The fault of a unit that had ``old`` and then suffers ``new``: ``"unit"`` if either is,
    else the union of the failed rotors (sorted)."""
    if old == "unit" or new == "unit":
        return "unit"
    rotors = set(old if isinstance(old, tuple) else ()) | set(new if isinstance(new, tuple)
                                                              else ())
    return tuple(sorted(rotors)) if rotors else "none"


@dataclass(frozen=True)
class Unit:
    """One unit of a swarm.

    Attributes
    ----------
    id : str
        Unique name from the swarm file.
    cell : tuple of int
        Grid cell (i, j).
    fault : Fault
        The declared fault.
    efficiency : tuple of float
        Effective per-rotor thrust efficiency (failed rotors are 0).
    uri : str or None
        Transport address (``radio://...``, ``udp://...``, ``udpout:...``), if any.
    position : tuple of float or None
        Start position ``(x, y, z)`` in m (world frame) of an independent vehicle, one that
        is not docked into an assembly (its ``cell`` is then a placeholder, never adjacent
        to another unit's); None for a unit of a MARS, placed by its cell.
    """

    id: str
    cell: tuple[int, int]
    fault: Fault = "none"
    efficiency: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    uri: str | None = None
    position: tuple[float, float, float] | None = None

    @property
    def faulty(self) -> bool:
        """True when a rotor failed, the whole unit failed, or any efficiency is below 1."""
        return self.fault != "none" or any(e < 1.0 for e in self.efficiency)


@dataclass(frozen=True)
class PlannerParams:
    """Planner weights of objective (5a) and the safety margin.

    Attributes
    ----------
    c1 : float
        Weight of the squared CM deviation.
    c2 : float
        Weight of the A* path length (negative: longer paths cost more).
    min_cm : float
        CM that every piece holding a faulty unit must keep above, N (or N m).
    """

    c1: float = 2.0
    c2: float = -0.1
    min_cm: float = 0.0


@dataclass(frozen=True)
class FlightParams:
    """Flight limits; velocity, acceleration and jerk limits are per axis.

    Attributes
    ----------
    altitude : float
        Hover altitude of the assembly, m.
    max_velocity : float
        m/s per axis.
    max_acceleration : float
        m/s^2 per axis.
    max_jerk : float
        m/s^3 per axis.
    clearance : float
        Gap kept between bodies beyond one spacing, m.
    geofence : tuple or None
        ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` in m, or None for no fence.
    """

    altitude: float = 1.0
    max_velocity: float = 0.5
    max_acceleration: float = 1.0
    max_jerk: float = 2.0
    clearance: float = 0.05
    geofence: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


@dataclass(frozen=True)
class MavlinkParams:
    """What a swarm's MAVLink vehicles share (the swarm file's ``mavlink`` section).

    Attributes
    ----------
    home : tuple of float
        ``(latitude_deg, longitude_deg, altitude_m)``: where the world origin ``(0, 0, 0)``
        is on the Earth (WGS-84, altitude above mean sea level); default
        :data:`transformars.vehicle_links.geodetic.DEFAULT_HOME`, PX4 SITL's home.
    signing_key_file : str or None
        The MAVLink 2 signing key file (an absolute path, or relative to the working
        directory; the swarm file's own relative paths are resolved against its folder),
        or None for unsigned links.
    """

    home: tuple[float, float, float] = DEFAULT_HOME
    signing_key_file: str | None = None


@dataclass(frozen=True)
class Swarm:
    """A loaded swarm file.

    Attributes
    ----------
    name : str
        Free text.
    unit_type : UnitType
        Type of every unit.
    units : tuple of Unit
        In file order.
    origin : tuple of float
        World position of cell (0, 0), m.
    target : str or tuple
        ``"same_shape"``, ``"free"`` or a tuple of cells.
    planner : PlannerParams
    flight : FlightParams
    mission : dict or None
        The optional mission section, as plain data.
    mavlink : MavlinkParams
        The MAVLink vehicles' geodetic home and signing key.
    path : str
        Where it was loaded from.
    """

    name: str
    unit_type: UnitType
    units: tuple[Unit, ...]
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target: str | tuple[tuple[int, int], ...] = "same_shape"
    planner: PlannerParams = field(default_factory=PlannerParams)
    flight: FlightParams = field(default_factory=FlightParams)
    mission: dict | None = None
    path: str = "<memory>"
    mavlink: MavlinkParams = field(default_factory=MavlinkParams)

    @property
    def ids(self) -> tuple[str, ...]:
        """Unit ids in file order."""
        return tuple(u.id for u in self.units)

    def cells(self) -> np.ndarray:
        """Grid cells of the units in file order, shape (n, 2), int."""
        return np.array([u.cell for u in self.units], dtype=int).reshape(-1, 2)

    @property
    def independent(self) -> bool:
        """True when the units are independent vehicles (each with a ``position``, never
        docked), False for a MARS (one assembly of cells)."""
        return bool(self.units) and all(u.position is not None for u in self.units)

    def start_positions(self) -> np.ndarray:
        """World start position of every unit, m, shape (n, 3): an independent vehicle's
        ``position``, else its cell centre ``origin + cell * spacing`` at the origin's z."""
        origin = np.asarray(self.origin, dtype=float)
        out = np.zeros((len(self.units), 3))
        for k, u in enumerate(self.units):
            if u.position is not None:
                out[k] = u.position
            else:
                out[k, :2] = origin[:2] + np.asarray(u.cell, float) * self.unit_type.spacing
                out[k, 2] = origin[2]
        return out

    def efficiencies(self) -> np.ndarray:
        """Effective rotor efficiencies, shape (n, n_rotors)."""
        return np.array([u.efficiency for u in self.units], dtype=float).reshape(
            -1, self.unit_type.n_rotors
        )

    def faulty_mask(self) -> np.ndarray:
        """Boolean mask of faulty units in file order, shape (n,)."""
        return np.array([u.faulty for u in self.units], dtype=bool)

    def unit(self, uid: str) -> Unit:
        """The unit with this id (KeyError if none)."""
        for u in self.units:
            if u.id == uid:
                return u
        raise KeyError(uid)
