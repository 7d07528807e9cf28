"""Streaming setpoints of the Crazyflie's generic commander (CRTP port 7), decoded (pure).

The firmware's ``crtp_commander_generic.c`` decodes each packet of channel 0 into a setpoint
whose axes are in absolute or velocity mode; channel 1 carries the meta commands
(``notifySetpointsStop``). This module turns the packets into :class:`StreamSetpoint` values
and advances the reference of the velocity modes in time (:func:`advance`), so that a SITL
body tracking a full-state reference (position, velocity, acceleration, yaw) flies what the
Crazyflie's controller would make of the setpoint.

Packet types (first data byte), as the firmware numbers them:

- 0 stop: motors off;
- 1 velocity world (legacy, yaw rate of the opposite sign), 8 velocity world: ``vx vy vz``
  m/s in the world frame, yaw rate deg/s;
- 5 hover (legacy, yaw rate of the opposite sign), 10 hover: ``vx vy`` m/s in the body frame
  (yaw-rotated), yaw rate deg/s, ``zDistance`` m absolute;
- 6 full state: position mm, velocity mm/s, acceleration mm/s^2 (int16 each), a compressed
  quaternion (uint32) and body rates mrad/s (int16);
- 7 position: ``x y z`` m and yaw in degrees.

Types 2, 3, 4, 9 and 11 command attitudes or thrust directly (no position loop) and are not
emulated: :func:`decode` returns None for them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

import numpy as np

__all__ = [
    "STOP", "VELOCITY_WORLD_LEGACY", "HOVER_LEGACY", "FULL_STATE", "POSITION",
    "VELOCITY_WORLD", "HOVER", "META_NOTIFY_SETPOINTS_STOP",
    "StreamSetpoint", "Reference", "decode", "start", "advance", "decompress_quaternion",
    "yaw_of_quaternion",
]

STOP, VELOCITY_WORLD_LEGACY, HOVER_LEGACY, FULL_STATE, POSITION = 0, 1, 5, 6, 7
VELOCITY_WORLD, HOVER = 8, 10
META_NOTIFY_SETPOINTS_STOP = 0
"""Meta command (channel 1) that hands the setpoints back to the high-level commander."""

_FOUR_F = struct.Struct("<ffff")
_FULL = struct.Struct("<hhhhhhhhhIhhh")


@dataclass(frozen=True)
class StreamSetpoint:
    """One decoded streaming setpoint, and the reference it sets.

    Attributes
    ----------
    kind : int
        Packet type (:data:`POSITION`, :data:`VELOCITY_WORLD`, :data:`HOVER`,
        :data:`FULL_STATE`).
    pos : ndarray, shape (3,) or None
        Absolute position, m (None for the velocity modes: the reference starts where the
        vehicle is and is advanced by :func:`advance`). For hover, x and y are None-like:
        only ``z`` is absolute (``pos`` is None and ``z`` set).
    vel : ndarray, shape (3,)
        Velocity, m/s, world frame (hover: body frame, rotated by the yaw when advanced).
    acc : ndarray, shape (3,)
        Acceleration feed-forward, m/s^2.
    yaw : float or None
        Absolute yaw, rad (None for the yaw-rate modes).
    yaw_rate : float
        rad/s (velocity and hover modes).
    z : float or None
        Absolute height of the hover mode, m.
    """

    kind: int
    pos: np.ndarray | None
    vel: np.ndarray
    acc: np.ndarray
    yaw: float | None
    yaw_rate: float = 0.0
    z: float | None = None

    @property
    def integrates(self) -> bool:
        """True for the modes whose position reference follows the commanded velocity."""
        return self.kind in (VELOCITY_WORLD, HOVER)


def decompress_quaternion(comp: int) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)`` of the firmware's 32-bit compressed form.

    The two top bits name the largest component (which is positive, the sign of a quaternion
    being free); the other three follow in index order, 10 bits each (a sign bit, then 9 bits
    of magnitude on ``[0, 1/sqrt(2)]``, the range of a non-largest component); the largest is
    recovered from the unit norm.
    """
    comp = int(comp) & 0xFFFFFFFF
    largest = comp >> 30
    q = np.zeros(4)
    shift = 20
    for i in range(4):
        if i == largest:
            continue
        field = (comp >> shift) & 0x3FF
        shift -= 10
        mag = (field & 0x1FF) / 511.0 / math.sqrt(2.0)
        q[i] = -mag if field & 0x200 else mag
    q[largest] = math.sqrt(max(0.0, 1.0 - float(np.sum(q * q))))
    return q


def yaw_of_quaternion(q: np.ndarray) -> float:
    """Yaw (rad, about world z) of the quaternion ``(x, y, z, w)``."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def decode(data: bytes) -> StreamSetpoint | None:
    """The setpoint of one channel-0 packet (``data`` without the CRTP header).

    Returns None for a stop setpoint (type 0) and for the types that are not emulated.

    Raises
    ------
    struct.error
        When the packet is shorter than its type needs.
    """
    kind = data[0]
    body = data[1:]
    zero = np.zeros(3)
    if kind == POSITION:
        x, y, z, yaw_deg = _FOUR_F.unpack_from(body)
        return StreamSetpoint(kind, np.array([x, y, z]), zero, zero, math.radians(yaw_deg))
    if kind in (VELOCITY_WORLD, VELOCITY_WORLD_LEGACY):
        vx, vy, vz, rate = _FOUR_F.unpack_from(body)
        sign = -1.0 if kind == VELOCITY_WORLD_LEGACY else 1.0
        return StreamSetpoint(VELOCITY_WORLD, None, np.array([vx, vy, vz]), zero, None,
                              sign * math.radians(rate))
    if kind in (HOVER, HOVER_LEGACY):
        vx, vy, rate, z = _FOUR_F.unpack_from(body)
        sign = -1.0 if kind == HOVER_LEGACY else 1.0
        return StreamSetpoint(HOVER, None, np.array([vx, vy, 0.0]), zero, None,
                              sign * math.radians(rate), z=float(z))
    if kind == FULL_STATE:
        v = _FULL.unpack_from(body)
        pos = np.array(v[0:3], dtype=float) / 1000.0
        vel = np.array(v[3:6], dtype=float) / 1000.0
        acc = np.array(v[6:9], dtype=float) / 1000.0
        yaw = yaw_of_quaternion(decompress_quaternion(v[9]))
        return StreamSetpoint(kind, pos, vel, acc, yaw, yaw_rate=v[12] / 1000.0)
    return None


@dataclass(frozen=True)
class Reference:
    """The full-state reference a streamed setpoint makes: position m, velocity m/s (world),
    acceleration m/s^2, yaw rad."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float


def start(sp: StreamSetpoint, previous: Reference | None, position: np.ndarray,
          yaw: float) -> Reference:
    """The reference right after ``sp`` arrives.

    Parameters
    ----------
    sp : StreamSetpoint
    previous : Reference or None
        The reference the previous streamed setpoint made (None: none, or it was not
        streamed); the velocity modes continue from it.
    position : ndarray, shape (3,)
        The vehicle's measured position, m (where a velocity mode starts without a previous
        reference).
    yaw : float
        The vehicle's yaw, rad.
    """
    if sp.pos is not None:
        return Reference(np.array(sp.pos, float), np.array(sp.vel, float),
                         np.array(sp.acc, float), float(sp.yaw if sp.yaw is not None else yaw))
    base = previous if previous is not None else Reference(
        np.array(position, float), np.zeros(3), np.zeros(3), float(yaw))
    ref = replace(base, vel=_world_velocity(sp, base.yaw), acc=np.zeros(3))
    if sp.z is not None:
        ref = replace(ref, pos=np.array([ref.pos[0], ref.pos[1], sp.z]))
    return ref


def advance(sp: StreamSetpoint, ref: Reference, dt: float) -> Reference:
    """The reference ``dt`` s later under the velocity mode of ``sp`` (unchanged for the
    absolute modes). The yaw turns at ``sp.yaw_rate``; hover holds its absolute height."""
    if not sp.integrates or dt <= 0:
        return ref
    yaw = ref.yaw + sp.yaw_rate * dt
    vel = _world_velocity(sp, 0.5 * (ref.yaw + yaw))  # mid-step heading for the body frame
    pos = ref.pos + vel * dt
    if sp.z is not None:
        pos[2] = sp.z
        vel[2] = 0.0
    return Reference(pos, vel, np.zeros(3), float(yaw))


def _world_velocity(sp: StreamSetpoint, yaw: float) -> np.ndarray:
    if sp.kind != HOVER:
        return np.array(sp.vel, float)
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = float(sp.vel[0]), float(sp.vel[1])
    return np.array([c * vx - s * vy, s * vx + c * vy, 0.0])
