"""The MAVLink mission protocol of one emulated vehicle, and what its mission flies.

:class:`MissionServer` is the vehicle's side of https://mavlink.io/en/services/mission.html
for the mission plan (``mission_type`` 0): upload (``MISSION_COUNT``, then the vehicle asks
for every item with ``MISSION_REQUEST_INT`` until the last arrives, then ``MISSION_ACK``
ACCEPTED; an unanswered request is asked again every :data:`REQUEST_TIMEOUT_S`, at most
:data:`REQUEST_RETRIES` times, then the upload is dropped with ``MISSION_ACK`` ERROR), download
(``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT``; each ``MISSION_REQUEST_INT`` or
``MISSION_REQUEST`` -> ``MISSION_ITEM_INT``), ``MISSION_CLEAR_ALL`` and
``MISSION_SET_CURRENT``. Geofence and rally plans are empty: a download of them counts 0, an
upload is answered ``MAV_MISSION_UNSUPPORTED``. Items keep their MAVLink fields as sent
(``MISSION_ITEM`` floats are stored in the INT form).

:func:`mission_legs` turns the stored items, from the current one on, into the moves the
vehicle flies (pure): ``NAV_WAYPOINT`` a straight leg to its point, ``NAV_TAKEOFF`` a climb,
``NAV_LAND`` a landing, ``NAV_RETURN_TO_LAUNCH`` the return legs (:func:`rtl_legs`),
``DO_CHANGE_SPEED`` the speed of the legs after it; other items are skipped (each item is
reported reached, ``MISSION_ITEM_REACHED``, in its turn, as PX4 reports them). A waypoint's
hold time (param1) is not flown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from transformars.vehicle_links.geodetic import geodetic_to_enu

__all__ = ["MissionItem", "Leg", "MissionServer", "mission_legs", "rtl_legs",
           "REQUEST_TIMEOUT_S", "REQUEST_RETRIES", "MAX_ITEMS"]

REQUEST_TIMEOUT_S = 0.5
"""Wall s before an unanswered MISSION_REQUEST_INT is sent again."""

REQUEST_RETRIES = 5
"""Requests of one item before an upload is given up."""

MAX_ITEMS = 1000
"""Largest mission accepted (MISSION_ACK NO_SPACE beyond)."""

_NAV_WAYPOINT, _NAV_RTL, _NAV_LAND, _NAV_TAKEOFF, _DO_CHANGE_SPEED = 16, 20, 21, 22, 178
_GLOBAL_FRAMES = frozenset((0, 3, 5, 6, 10, 11))
_RELATIVE_FRAMES = frozenset((3, 6))


@dataclass(frozen=True)
class MissionItem:
    """One stored item, in MISSION_ITEM_INT form (x, y: deg * 1e7 in global frames)."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float
    autocontinue: int = 1


@dataclass(frozen=True)
class Leg:
    """One move of an automatic flight.

    Attributes
    ----------
    kind : str
        ``"goto"`` (to ``target``, world ENU m, at ``speed`` m/s), ``"takeoff"`` (climb to
        ``target[2]``), ``"land"``, or ``"item"`` (a mission item that is no move: done, or
        skipped, when it comes).
    target : tuple of float
    speed : float
    seq : int or None
        The mission item it flies (reported with MISSION_ITEM_REACHED when done).
    radius : float
        Acceptance radius, m.
    """

    kind: str
    target: tuple[float, float, float]
    speed: float
    seq: int | None = None
    radius: float = 0.05


def _point(item: MissionItem, origin_geo: Sequence[float], home_enu: Sequence[float],
           here: Sequence[float]) -> tuple[float, float, float]:
    """World ENU point of an item (its lat/lon/alt; 0/0 lat/lon or NaN alt: here)."""
    if item.frame not in _GLOBAL_FRAMES:
        return (float(here[0]), float(here[1]), float(here[2]))
    if item.x == 0 and item.y == 0:
        x, y = float(here[0]), float(here[1])
    else:
        x, y, _ = geodetic_to_enu((item.x * 1e-7, item.y * 1e-7, 0.0), origin_geo)
    if not math.isfinite(item.z):
        z = float(here[2])
    elif item.frame in _RELATIVE_FRAMES:
        z = float(home_enu[2]) + item.z
    else:
        z = item.z - float(origin_geo[2])
    return (x, y, z)


def rtl_legs(here: Sequence[float], home_enu: Sequence[float], return_alt_m: float,
             speed: float) -> list[Leg]:
    """PX4's return: climb to ``return_alt_m`` above home if lower, fly to above home at
    that height, land there."""
    z = max(float(here[2]), float(home_enu[2]) + return_alt_m)
    return [Leg("goto", (float(here[0]), float(here[1]), z), speed),
            Leg("goto", (float(home_enu[0]), float(home_enu[1]), z), speed),
            Leg("land", tuple(float(c) for c in home_enu), speed)]


def mission_legs(items: Sequence[MissionItem], start: int, here: Sequence[float],
                 origin_geo: Sequence[float], home_enu: Sequence[float], *, speed: float,
                 takeoff_alt_m: float, return_alt_m: float) -> list[Leg]:
    """The legs that fly ``items[start:]`` from ``here`` (world ENU m).

    Parameters
    ----------
    speed : float
        Leg speed before any DO_CHANGE_SPEED, m/s.
    takeoff_alt_m : float
        Climb of a NAV_TAKEOFF without an altitude, m above home.
    return_alt_m : float
        Return altitude of NAV_RETURN_TO_LAUNCH, m above home.
    """
    legs: list[Leg] = []
    pos = tuple(float(c) for c in here)
    for item in items[start:]:
        if item.command not in (_NAV_WAYPOINT, _NAV_TAKEOFF, _NAV_LAND, _NAV_RTL):
            if item.command == _DO_CHANGE_SPEED and math.isfinite(item.params[1]) \
                    and item.params[1] > 0:
                speed = float(item.params[1])
            legs.append(Leg("item", pos, speed, item.seq))  # done (or skipped) at once
        elif item.command == _NAV_WAYPOINT:
            pos = _point(item, origin_geo, home_enu, pos)
            radius = item.params[1] if math.isfinite(item.params[1]) and item.params[1] > 0 \
                else 0.05
            legs.append(Leg("goto", pos, speed, item.seq, radius))
        elif item.command == _NAV_TAKEOFF:
            x, y, z = _point(item, origin_geo, home_enu, pos)
            if not math.isfinite(item.z) or item.frame not in _GLOBAL_FRAMES:
                z = float(home_enu[2]) + takeoff_alt_m
            pos = (pos[0], pos[1], z)
            legs.append(Leg("takeoff", pos, speed, item.seq))
        elif item.command == _NAV_LAND:
            x, y, _ = _point(item, origin_geo, home_enu, pos)
            if (x, y) != pos[:2]:
                legs.append(Leg("goto", (x, y, pos[2]), speed))
            pos = (x, y, float(home_enu[2]))
            legs.append(Leg("land", pos, speed, item.seq))
            break
        elif item.command == _NAV_RTL:
            legs.extend(rtl_legs(pos, home_enu, return_alt_m, speed))
            legs[-1] = Leg("land", legs[-1].target, speed, item.seq)
            break
    return legs


@dataclass
class _Upload:
    count: int
    sysid: int
    compid: int
    items: list[MissionItem] = field(default_factory=list)
    asked: float = 0.0
    tries: int = 0


class MissionServer:
    """One vehicle's mission store and protocol (see the module docstring).

    ``M`` is the pymavlink dialect; every answer goes out through the ``mav`` passed in.
    """

    def __init__(self, M: Any) -> None:
        self.M = M
        self.items: tuple[MissionItem, ...] = ()
        self.current = 0
        self.upload: _Upload | None = None
        self.changed = False  # set when a new plan is stored or cleared (the owner resets)

    def on_message(self, mav: Any, msg: Any, now: float) -> bool:
        """Handle a mission message; False if ``msg`` is not one."""
        M, ty = self.M, msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if ty == "MISSION_COUNT":
            if mtype != M.MAV_MISSION_TYPE_MISSION:
                mav.mission_ack_send(*src, M.MAV_MISSION_UNSUPPORTED, mtype)
            elif msg.count > MAX_ITEMS:
                mav.mission_ack_send(*src, M.MAV_MISSION_NO_SPACE, mtype)
            elif msg.count == 0:
                self._store(())
                mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, mtype)
            else:
                self.upload = _Upload(int(msg.count), *src)
                self._ask(mav, now)
        elif ty in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self.upload
            if up is None or msg.seq != len(up.items) or mtype != M.MAV_MISSION_TYPE_MISSION:
                return True  # a duplicate or a stray item: the request stands
            if ty == "MISSION_ITEM" and msg.frame in _GLOBAL_FRAMES:
                x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            else:
                x, y = int(msg.x), int(msg.y)
            up.items.append(MissionItem(int(msg.seq), int(msg.frame), int(msg.command),
                                        (msg.param1, msg.param2, msg.param3, msg.param4), x, y,
                                        float(msg.z), int(msg.autocontinue)))
            if len(up.items) == up.count:
                self._store(tuple(up.items))
                self.upload = None
                mav.mission_ack_send(up.sysid, up.compid, M.MAV_MISSION_ACCEPTED, mtype)
            else:
                up.tries = 0
                self._ask(mav, now)
        elif ty == "MISSION_REQUEST_LIST":
            n = len(self.items) if mtype == M.MAV_MISSION_TYPE_MISSION else 0
            mav.mission_count_send(*src, n, mtype)
        elif ty in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mtype != M.MAV_MISSION_TYPE_MISSION or not 0 <= msg.seq < len(self.items):
                mav.mission_ack_send(*src, M.MAV_MISSION_INVALID_SEQUENCE, mtype)
                return True
            it = self.items[msg.seq]
            mav.mission_item_int_send(*src, it.seq, it.frame, it.command,
                                      int(it.seq == self.current), it.autocontinue, *it.params,
                                      it.x, it.y, it.z, mtype)
        elif ty == "MISSION_CLEAR_ALL":
            if mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
                self._store(())
            mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, mtype)
        elif ty == "MISSION_SET_CURRENT":
            if 0 <= msg.seq < len(self.items):
                self.current = int(msg.seq)
                self.send_current(mav)
            else:
                mav.mission_ack_send(*src, M.MAV_MISSION_INVALID_SEQUENCE, 0)
        elif ty == "MISSION_ACK":
            pass  # the end of a download
        else:
            return False
        return True

    def tick(self, mav: Any, now: float) -> None:
        """Ask again for an item not delivered in time; give up after the retries."""
        up = self.upload
        if up is None or now - up.asked < REQUEST_TIMEOUT_S:
            return
        if up.tries >= REQUEST_RETRIES:
            self.upload = None
            mav.mission_ack_send(up.sysid, up.compid, self.M.MAV_MISSION_ERROR, 0)
            return
        self._ask(mav, now)

    def send_current(self, mav: Any, state: int = 0) -> None:
        """MISSION_CURRENT: the current item, the total, the mission state."""
        mav.mission_current_send(self.current, len(self.items), state)

    def _ask(self, mav: Any, now: float) -> None:
        up = self.upload
        up.asked, up.tries = now, up.tries + 1
        mav.mission_request_int_send(up.sysid, up.compid, len(up.items), 0)

    def _store(self, items: tuple[MissionItem, ...]) -> None:
        self.items, self.current, self.changed = items, 0, True
