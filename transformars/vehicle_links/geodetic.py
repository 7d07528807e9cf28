"""The geodetic frame of a MAVLink swarm: where the ENU world origin is on the Earth.

A MAVLink ground station shows vehicles on a map, so a vehicle reports latitude, longitude
and altitude (``GLOBAL_POSITION_INT``, ``GPS_RAW_INT``, ``HOME_POSITION``) beside its local
position (``LOCAL_POSITION_NED``). Both come from one map, fixed per swarm: the world origin
``(0, 0, 0)`` (ENU, m) is the geodetic point ``home = (lat_deg, lon_deg, alt_m)`` (WGS-84
latitude and longitude, altitude above mean sea level) of the swarm file's
``mavlink: {home: [lat, lon, alt]}`` (default :data:`DEFAULT_HOME`, PX4 SITL's default home).

The map is the local tangent plane at ``home``: north and east offsets scale by the WGS-84
meridional radius ``R_N`` and prime-vertical radius ``R_E`` at the origin's latitude::

    lat = lat0 + north / (R_N + alt0)            (rad)
    lon = lon0 + east / ((R_E + alt0) cos lat0)  (rad)
    alt = alt0 + up

It is linear and exactly invertible, so local and global positions agree to the
quantisation of the MAVLink fields (1e-7 deg, about 1.1 cm; 1 mm in altitude). Against the
ellipsoid it is accurate to ``d^2 / (2 R)`` (about 8 cm at 1 km from the origin), far below a
GPS fix's error, for the few hundred metres a lab swarm spans. Pure Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = [
    "DEFAULT_HOME",
    "HOME_LIMITS",
    "home_problem",
    "enu_to_geodetic",
    "geodetic_to_enu",
]

DEFAULT_HOME: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
"""Geodetic position of the world origin when the swarm file names none: latitude and
longitude (deg, WGS-84) and altitude above mean sea level (m) of PX4 SITL's default home
(Zurich), where PX4 users' ground stations expect a simulated vehicle."""

HOME_LIMITS: dict[str, tuple[float, float]] = {
    "latitude": (-85.0, 85.0),
    "longitude": (-180.0, 180.0),
    "altitude": (-500.0, 10000.0),
}
"""Accepted range of each home coordinate (deg, deg, m): the tangent plane needs
``cos(lat)`` well away from 0, and altitudes from the Dead Sea shore to well above any
airfield."""

_A = 6378137.0  # WGS-84 semi-major axis, m
_E2 = 6.69437999014e-3  # WGS-84 first eccentricity squared


def home_problem(home: Sequence[float]) -> str | None:
    """None when ``home`` is ``(lat_deg, lon_deg, alt_m)`` inside :data:`HOME_LIMITS`,
    else what is wrong (a sentence fragment)."""
    if len(home) != 3:
        return f"expected [latitude, longitude, altitude], got {len(home)} numbers"
    for (name, (lo, hi)), value, unit in zip(HOME_LIMITS.items(), home, ("deg", "deg", "m")):
        if not (math.isfinite(value) and lo <= value <= hi):
            return f"{name} must be in {lo:g}..{hi:g} {unit}, got {value!r}"
    return None


def _radii(lat0_deg: float, alt0_m: float) -> tuple[float, float]:
    s = math.sin(math.radians(lat0_deg))
    w = math.sqrt(1.0 - _E2 * s * s)
    r_n = _A * (1.0 - _E2) / (w * w * w)
    r_e = _A / w
    return r_n + alt0_m, (r_e + alt0_m) * math.cos(math.radians(lat0_deg))


def enu_to_geodetic(enu: Sequence[float], home: Sequence[float] = DEFAULT_HOME
                    ) -> tuple[float, float, float]:
    """World position ``(x east, y north, z up)`` (m) -> ``(lat_deg, lon_deg, alt_m)``."""
    lat0, lon0, alt0 = (float(c) for c in home)
    k_n, k_e = _radii(lat0, alt0)
    return (lat0 + math.degrees(float(enu[1]) / k_n), lon0 + math.degrees(float(enu[0]) / k_e),
            alt0 + float(enu[2]))


def geodetic_to_enu(geo: Sequence[float], home: Sequence[float] = DEFAULT_HOME
                    ) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_m)`` -> world position ``(x east, y north, z up)`` (m); the
    inverse of :func:`enu_to_geodetic`."""
    lat0, lon0, alt0 = (float(c) for c in home)
    k_n, k_e = _radii(lat0, alt0)
    return (math.radians(float(geo[1]) - lon0) * k_e, math.radians(float(geo[0]) - lat0) * k_n,
            float(geo[2]) - alt0)
