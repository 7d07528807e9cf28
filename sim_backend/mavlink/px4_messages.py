"""What an emulated PX4 quadrotor tells a ground station beyond its local state.

Pure senders over a pymavlink ``MAVLink`` object (``mav``) and plain values, so that
:mod:`sim_backend.mavlink.bridge` stays the loop and the command handling. Positions come in
the project's ENU world frame (m); the geodetic ones are made with
:func:`transformars.vehicle_links.geodetic.enu_to_geodetic` about the swarm's ``origin_geo``
(the world origin's latitude, longitude and AMSL altitude), so ``GLOBAL_POSITION_INT``,
``GPS_RAW_INT``, ``ALTITUDE``, ``VFR_HUD`` and ``HOME_POSITION`` agree with
``LOCAL_POSITION_NED`` (whose origin is the world origin).

Streams (:data:`STREAMS`): the message id, and its default rate as a function of the
endpoint's options; ``SET_MESSAGE_INTERVAL`` changes a vehicle's rate of any of them and
``REQUEST_MESSAGE`` sends one at once (also ``AUTOPILOT_VERSION``, not streamed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from transformars.vehicle_links.geodetic import enu_to_geodetic
from transformars.vehicle_links.mavlink import enu_to_ned, yaw_enu_to_ned

__all__ = [
    "FLIGHT_SW_VERSION",
    "BATTERY_CELL_MV",
    "BATTERY_CELLS",
    "GPS_SATELLITES",
    "capabilities",
    "send_global_position",
    "send_gps_raw",
    "send_altitude",
    "send_vfr_hud",
    "send_battery",
    "send_home",
    "send_autopilot_version",
    "heading_cdeg",
]

FLIGHT_SW_VERSION = (1, 15, 0)
"""The PX4 release the vehicles say they run (``AUTOPILOT_VERSION.flight_sw_version``: major
<< 24 | minor << 16 | patch << 8 | 255 for a release): the conventions emulated are PX4
v1.15's (modes, offboard rules, parameter names, NAV_TAKEOFF altitude)."""

BATTERY_CELLS = 3
BATTERY_CELL_MV = 4200
"""A full 3S LiPo (12.6 V): the simulated battery never drains."""

GPS_SATELLITES = 12
"""Satellites of the simulated 3D fix (MAVSDK wants at least 8 for a good fix)."""

_UINT16_MAX = 65535
_INT16_MAX = 32767


def capabilities(M: Any, *, mission: bool) -> int:
    """``AUTOPILOT_VERSION.capabilities``: what the endpoints implement (``M`` the pymavlink
    dialect): float parameters, COMMAND_INT, local-position setpoints, MAVLink 2, and the
    mission protocol in its INT form when ``mission``."""
    bits = (M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
    if mission:
        bits |= M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    return int(bits)


def heading_cdeg(yaw_enu: float) -> int:
    """Compass heading (centidegrees 0..35999, clockwise from north) of an ENU yaw (rad)."""
    return int(round(math.degrees(yaw_enu_to_ned(yaw_enu)) * 100.0)) % 36000


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def send_global_position(mav: Any, boot_ms: int, pos: Sequence[float], vel: Sequence[float],
                         yaw: float, origin_geo: Sequence[float], home_z: float) -> None:
    """GLOBAL_POSITION_INT: lat/lon (1e-7 deg), AMSL and home-relative altitude (mm), NED
    velocity (cm/s), heading (cdeg)."""
    lat, lon, alt = enu_to_geodetic(pos, origin_geo)
    v = enu_to_ned(vel)
    mav.global_position_int_send(boot_ms, _e7(lat), _e7(lon), int(round(alt * 1000.0)),
                                 int(round((float(pos[2]) - home_z) * 1000.0)),
                                 int(round(v[0] * 100.0)), int(round(v[1] * 100.0)),
                                 int(round(v[2] * 100.0)), heading_cdeg(yaw))


def send_gps_raw(mav: Any, time_us: int, pos: Sequence[float], vel: Sequence[float],
                 origin_geo: Sequence[float], fix_type: int) -> None:
    """GPS_RAW_INT of a simulated receiver at the true position: ``fix_type`` (3D),
    :data:`GPS_SATELLITES`, HDOP/VDOP 0.8, 0.3 m / 0.5 m accuracy."""
    lat, lon, alt = enu_to_geodetic(pos, origin_geo)
    ground = math.hypot(float(vel[0]), float(vel[1]))
    cog = int(round(math.degrees(math.atan2(float(vel[0]), float(vel[1]))) * 100.0)) % 36000 \
        if ground > 0.05 else _UINT16_MAX
    mav.gps_raw_int_send(time_us, fix_type, _e7(lat), _e7(lon), int(round(alt * 1000.0)), 80, 80,
                         int(round(ground * 100.0)), cog, GPS_SATELLITES,
                         int(round(alt * 1000.0)), 300, 500, 100, 0, 0)


def send_altitude(mav: Any, time_us: int, pos: Sequence[float], origin_geo: Sequence[float],
                  home_z: float) -> None:
    """ALTITUDE: AMSL (monotonic the same), local (world z), above home, above the ground
    under the vehicle (flat, at home height), m."""
    amsl = float(origin_geo[2]) + float(pos[2])
    above = float(pos[2]) - home_z
    mav.altitude_send(time_us, amsl, amsl, float(pos[2]), above, above, above)


def send_vfr_hud(mav: Any, pos: Sequence[float], vel: Sequence[float], yaw: float,
                 origin_geo: Sequence[float], throttle_pct: int) -> None:
    """VFR_HUD: ground speed as airspeed (no wind model), heading (deg), throttle (%), AMSL
    altitude (m), climb rate (m/s)."""
    ground = math.hypot(float(vel[0]), float(vel[1]))
    mav.vfr_hud_send(ground, ground, heading_cdeg(yaw) // 100, int(throttle_pct),
                     float(origin_geo[2]) + float(pos[2]), float(vel[2]))


def send_battery(mav: Any, M: Any) -> None:
    """BATTERY_STATUS of a full, never-draining 3S LiPo (voltages per cell, current and
    consumption unknown, 100 %)."""
    cells = [BATTERY_CELL_MV] * BATTERY_CELLS + [_UINT16_MAX] * (10 - BATTERY_CELLS)
    mav.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, _INT16_MAX,
                            cells, -1, -1, -1, 100)


def send_home(mav: Any, home_enu: Sequence[float], origin_geo: Sequence[float]) -> None:
    """HOME_POSITION: geodetic (1e-7 deg, mm AMSL) and local NED (m) of the vehicle's home."""
    lat, lon, alt = enu_to_geodetic(home_enu, origin_geo)
    n = enu_to_ned(home_enu)
    mav.home_position_send(_e7(lat), _e7(lon), int(round(alt * 1000.0)), float(n[0]),
                           float(n[1]), float(n[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


def send_autopilot_version(mav: Any, caps: int, uid: int) -> None:
    """AUTOPILOT_VERSION: ``caps``, :data:`FLIGHT_SW_VERSION` as a release, ``uid`` (the
    vehicle's system id, so that every vehicle is told apart)."""
    major, minor, patch = FLIGHT_SW_VERSION
    sw = (major << 24) | (minor << 16) | (patch << 8) | 255
    mav.autopilot_version_send(caps, sw, sw, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, int(uid))
