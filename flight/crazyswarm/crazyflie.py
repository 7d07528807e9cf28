"""Crazyswarm2's ``crazyflie_py`` objects over a :class:`flight.transport.Transport`:
:class:`TimeHelper`, :class:`Crazyflie` (one robot) and :class:`CrazyflieServer` (``allcfs``,
the broadcasts).

Names, arguments, defaults and units are Crazyswarm2's: positions m (world frame), yaw rad,
durations s, rates Hz. Every command returns at once (it is sent); ``timeHelper.sleep`` lets
the transport clock run (lock-step: it advances the SITL). High-level commands follow the
Crazyflie firmware: ``relative`` go-tos and trajectories start at the current setpoint, group
masks filter (mask 0 addresses everyone, else a robot acts when its mask shares a bit).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from flight import api as _api
from flight.crazyswarm.separation import Approach, closest_approach
from flight.errors import CommandRejectedError
from flight.transport import LinkStatus, Transport
from trajectories.pieces import PiecewisePolynomial
from transformars.errors import UnsupportedError
from transformars.vehicle_links.crtp import PIECE_BYTES, SupervisorInfo

__all__ = ["TimeHelper", "Crazyflie", "CrazyflieServer", "ParamTable"]

log = logging.getLogger("flight.crazyswarm")


class TimeHelper(_api.TimeHelper):
    """Time on the transport clock (Crazyswarm's ``timeHelper``): :class:`flight.api.TimeHelper`
    with Crazyswarm's names.

    Parameters
    ----------
    transport : Transport
    """

    def __init__(self, transport: Transport) -> None:
        super().__init__(transport)
        self._rate_hz: float | None = None

    def sleep(self, duration: float) -> None:
        """Block for ``duration`` s of transport clock (lock-step: advance the SITL)."""
        super().sleep(duration)

    def sleepForRate(self, rateHz: float) -> None:
        """Block until the next tick of a ``rateHz`` loop (Hz) on the transport clock; the
        ticks are fixed from the first call (a new rate starts them anew)."""
        if rateHz != self._rate_hz:
            self.restart_rate()
            self._rate_hz = rateHz
        self.sleep_for_rate(rateHz)

    def isShutdown(self) -> bool:
        """True once the script should stop: the link to the vehicles is lost."""
        return self._transport.link_status() is LinkStatus.LOST


class ParamTable:
    """Parameters of one robot (``group.name``) where the transport keeps none: what was
    set reads back; a name never set reads None and warns once."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}
        self._warned: set[str] = set()

    def set(self, name: str, value: float) -> None:
        self.values[name] = value

    def get(self, name: str) -> float | None:
        if name not in self.values:
            if name not in self._warned:
                self._warned.add(name)
                log.warning("parameter %s was never set here (the vehicle's value is not "
                            "known on this backend): None", name)
            return None
        return self.values[name]


def _in_group(robot_mask: int, group_mask: int) -> bool:
    """The firmware's ``isInGroup``: mask 0 addresses everyone, else a common bit."""
    return group_mask == 0 or (int(robot_mask) & int(group_mask)) != 0


def _vector(value: Any, what: str) -> tuple[float, float, float]:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise CommandRejectedError(f"{what} must be 3 finite numbers, got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


class Crazyflie:
    """One robot (Crazyswarm2's ``Crazyflie``).

    Attributes
    ----------
    name : str
        Robot name (the unit id), e.g. ``cf231``.
    prefix : str
        ``/`` + name (the ROS namespace in Crazyswarm2).
    id : int or None
        The number in the name.
    uri : str or None
    initialPosition : ndarray, shape (3,)
        m, from the configuration.
    """

    def __init__(self, transport: Transport, name: str, initial_position: Sequence[float],
                 uri: str | None = None, number: int | None = None, *,
                 rearm: bool = False) -> None:
        self._transport = transport
        self._rearm = rearm
        self.name = name
        self.prefix = "/" + name
        self.id = number
        self.uri = uri
        self.initialPosition = np.array(initial_position, dtype=float)
        self.groupMask = 0
        self._params = ParamTable()
        self.uploaded: dict[int, PiecewisePolynomial] = {}  # trajectory id -> what was sent

    def __repr__(self) -> str:
        return f"Crazyflie({self.name!r})"

    @property
    def _ids(self) -> tuple[str, ...]:
        return (self.name,)

    # --- high-level commander -------------------------------------------------------------
    def setGroupMask(self, groupMask: int) -> None:
        """Set the robot's 8-bit group mask (a broadcast or command with a mask acts when
        the masks share a bit; mask 0 addresses everyone). Returns at once. The masks filter
        here, on the flight side (the cflib transport keeps the vehicles' own
        ``hlCommander.groupmask`` for its broadcasts)."""
        self.groupMask = int(groupMask) & 0xFF

    def takeoff(self, targetHeight: float, duration: float, groupMask: int = 0) -> None:
        """Rise vertically to ``targetHeight`` (m, world z) in ``duration`` (s), then hover.
        Returns at once."""
        if _in_group(self.groupMask, groupMask):
            self._transport.takeoff(self._ids, float(targetHeight), float(duration))

    def land(self, targetHeight: float, duration: float, groupMask: int = 0) -> None:
        """Descend vertically to ``targetHeight`` (m) in ``duration`` (s), then stop the
        motors. Returns at once."""
        if _in_group(self.groupMask, groupMask):
            self._transport.land(self._ids, float(targetHeight), float(duration))

    def goTo(self, goal: Sequence[float], yaw: float, duration: float,
             relative: bool = False, groupMask: int = 0) -> None:
        """Fly smoothly to ``goal`` (m; an offset from the current setpoint if ``relative``)
        with ``yaw`` (rad) in ``duration`` (s), then hover. Returns at once."""
        if _in_group(self.groupMask, groupMask):
            self._transport.go_to(self._ids, _vector(goal, "goal"), float(yaw),
                                  float(duration), relative=bool(relative))

    def uploadTrajectory(self, trajectoryId: int, pieceOffset: int, trajectory: Any) -> None:
        """Write ``trajectory`` (a :class:`~flight.crazyswarm.uav_trajectory.Trajectory`)
        into the trajectory memory at piece ``pieceOffset`` (132 bytes a piece) under
        ``trajectoryId``. Blocks until written where the link is slow (a radio)."""
        self._transport.upload_trajectory(self.name, int(trajectoryId), list(trajectory.pieces),
                                          int(pieceOffset) * PIECE_BYTES)
        self.uploaded[int(trajectoryId)] = PiecewisePolynomial.from_pieces(trajectory.pieces)
        if self._transport.slow_uploads:
            self._transport.wait_uploads()

    def startTrajectory(self, trajectoryId: int, timescale: float = 1.0,
                        reverse: bool = False, relative: bool = True,
                        groupMask: int = 0) -> None:
        """Fly an uploaded trajectory; ``timescale`` > 1 flies it slower; ``relative`` (the
        default) shifts it to start at the current setpoint. Returns at once."""
        if _in_group(self.groupMask, groupMask):
            self._transport.start_trajectory(self._ids, int(trajectoryId),
                                             time_scale=float(timescale),
                                             relative=bool(relative), reverse=bool(reverse))

    def arm(self, arm: bool = True) -> None:
        """Arm (or disarm) the motors. A Crazyflie 2.1 with default settings arms by itself
        (its supervisor): a disarm stops the motors and the supervisor arms it again (on the
        SITL, which plays Crazyflie 2.1s here, this layer does). Returns at once."""
        self._transport.arm(self._ids, bool(arm))
        if not arm and self._rearm:
            self._transport.arm(self._ids, True)

    def emergency(self) -> None:
        """Cut this robot's motors and latch (its future commands have no effect; a
        Crazyflie needs a reboot); the others fly on. Returns at once."""
        self._transport.emergency_stop(self._ids)

    # --- streamed setpoints -----------------------------------------------------------------
    def _stream(self, setpoint: Any) -> None:
        if not self._transport.streaming_setpoints:
            raise UnsupportedError(f"this transport ({type(self._transport).__name__}) cannot "
                                   "stream setpoints")
        self._transport.send_setpoint(self.name, setpoint)

    def cmdPosition(self, pos: Sequence[float], yaw: float = 0.0) -> None:
        """Stream a position (m) and yaw (rad) setpoint. Streamed setpoints outrank the
        high-level commands until :meth:`notifySetpointsStop`; send them steadily (the
        firmware levels out after 0.5 s without one, stops after 2 s). Returns at once."""
        from flight.transport import SetpointKind, StreamedSetpoint

        self._stream(StreamedSetpoint(SetpointKind.POSITION, position=_vector(pos, "pos"),
                                      yaw=float(yaw)))

    def cmdFullState(self, pos: Sequence[float], vel: Sequence[float],
                     acc: Sequence[float], yaw: float, omega: Sequence[float]) -> None:
        """Stream a full-state setpoint: position m, velocity m/s, acceleration m/s^2, yaw
        rad, body rates rad/s. Returns at once."""
        from flight.transport import SetpointKind, StreamedSetpoint

        self._stream(StreamedSetpoint(
            SetpointKind.FULL_STATE, position=_vector(pos, "pos"),
            velocity=_vector(vel, "vel"), acceleration=_vector(acc, "acc"), yaw=float(yaw),
            omega=_vector(omega, "omega")))

    def cmdVelocityWorld(self, vel: Sequence[float], yawRate: float) -> None:
        """Stream a world-frame velocity (m/s) and yaw rate (rad/s). Returns at once."""
        from flight.transport import SetpointKind, StreamedSetpoint

        self._stream(StreamedSetpoint(SetpointKind.VELOCITY_WORLD,
                                      velocity=_vector(vel, "vel"), yaw_rate=float(yawRate)))

    def cmdHover(self, vx: float, vy: float, yaw_rate: float, z_distance: float) -> None:
        """Stream a hover setpoint: body-frame velocity ``vx``, ``vy`` (m/s), yaw rate
        (rad/s) and height ``z_distance`` (m). Returns at once."""
        from flight.transport import SetpointKind, StreamedSetpoint

        self._stream(StreamedSetpoint(SetpointKind.HOVER, velocity=(float(vx), float(vy), 0.0),
                                      yaw_rate=float(yaw_rate), z=float(z_distance)))

    def notifySetpointsStop(self, remainValidMillisecs: int = 100,
                            groupMask: int = 0) -> None:
        """Hand the setpoints back to the high-level commander (call it after the last
        streamed setpoint, before a high-level command). Returns at once."""
        if _in_group(self.groupMask, groupMask) and self._transport.streaming_setpoints:
            self._transport.notify_setpoints_stop(self._ids, int(remainValidMillisecs))

    # --- parameters ---------------------------------------------------------------------------
    def setParam(self, name: str, value: float) -> None:
        """Set the onboard parameter ``name`` (``group.name``); a name the vehicle lacks
        warns once and is ignored. Returns once sent."""
        if self._transport.parameters:
            self._transport.set_param(self.name, name, value)
        else:
            self._params.set(name, value)

    def getParam(self, name: str) -> Any:
        """The onboard parameter ``name`` (None, with a warning once, when unknown)."""
        if self._transport.parameters:
            return self._transport.get_param(self.name, name)
        return self._params.get(name)

    # --- state ----------------------------------------------------------------------------------
    def position(self) -> np.ndarray:
        """The latest measured position, m, shape (3,) (Crazyswarm v1's ``position()``)."""
        st = self._transport.states().get(self.name)
        if st is None:
            raise CommandRejectedError(f"{self.name} has not been heard yet")
        return st.position.copy()

    def get_position(self) -> np.ndarray:
        """The latest measured position, m (Crazyswarm2's ``get_position()``)."""
        return self.position()

    def get_status(self) -> dict[str, Any]:
        """The robot's status, as Crazyswarm2's (its ``Status`` message; {} before the robot
        was heard):

        - ``id``: the robot's name; ``timestamp_sec``, ``timestamp_nsec``: the transport
          clock of the state it comes from (whole s, and the ns past them);
        - ``supervisor``: the supervisor's ``supervisor.info`` bits (``SupervisorInfo``:
          1 can be armed, 2 armed, 4 auto-armed, 8 can fly, 16 flying, 32 tumbled, 64
          locked, ...): a Crazyflie's log; on the SITL derived from its state;
        - ``battery``: battery voltage, V (``pm.vbat``; the SITL models no battery: 4.1);
        - ``pm_state``: the power manager's state (0 on battery, 1 charging, 2 charged,
          3 low power, 4 shutdown);
        - ``rssi`` and the radio packet counts (``num_rx_broadcast``, ...): None (not
          logged);
        - beyond Crazyswarm2's: ``flying`` and ``mode``.

        Where the transport does not report a value (MAVLink: no supervisor), it is None.
        """
        st = self._transport.states().get(self.name)
        if st is None:
            return {}
        sec = math.floor(st.t)
        supervisor = st.supervisor
        if supervisor is not None and self._rearm:
            supervisor |= int(SupervisorInfo.IS_AUTO_ARMED)  # this layer arms, as 2.1s do
        return {"id": self.name, "timestamp_sec": int(sec),
                "timestamp_nsec": int((st.t - sec) * 1e9), "supervisor": supervisor,
                "battery": st.battery_v, "pm_state": st.pm_state, "rssi": None,
                "num_rx_broadcast": None, "num_tx_broadcast": None, "num_rx_unicast": None,
                "num_tx_unicast": None, "flying": st.flying, "mode": st.mode}


class CrazyflieServer:
    """All robots, and the broadcasts (Crazyswarm2's ``allcfs``).

    Attributes
    ----------
    crazyflies : list of Crazyflie
        In configuration-file order.
    crazyfliesById : dict of int to Crazyflie
        Keyed by the number in the robot's name (``cf231`` -> 231).
    crazyfliesByName : dict of str to Crazyflie
    near_misses : list of flight.crazyswarm.separation.Approach
        What the dry runs of the broadcast ``startTrajectory`` calls found: robots that would
        come closer than the unit type's spacing (each also logged as a warning).
    """

    def __init__(self, transport: Transport, crazyflies: Sequence[Crazyflie], *,
                 rearm: bool = False, spacing_m: float = 0.3) -> None:
        self._transport = transport
        self._rearm = rearm
        self.spacing_m = float(spacing_m)
        self.near_misses: list[Approach] = []  # what the dry runs of broadcast starts found
        self.crazyflies = list(crazyflies)
        self.crazyfliesById = {cf.id: cf for cf in self.crazyflies if cf.id is not None}
        self.crazyfliesByName = {cf.name: cf for cf in self.crazyflies}

    def _group(self, groupMask: int) -> tuple[str, ...]:
        return tuple(cf.name for cf in self.crazyflies if _in_group(cf.groupMask, groupMask))

    def emergency(self) -> None:
        """Cut every robot's motors now and latch. Returns at once."""
        self._transport.emergency_stop()

    def takeoff(self, targetHeight: float, duration: float, groupMask: int = 0) -> None:
        """Every robot of the group rises to ``targetHeight`` (m) in ``duration`` (s), at the
        same time. Returns at once."""
        ids = self._group(groupMask)
        if ids:
            self._transport.takeoff(ids, float(targetHeight), float(duration))

    def land(self, targetHeight: float, duration: float, groupMask: int = 0) -> None:
        """Every robot of the group descends to ``targetHeight`` (m) in ``duration`` (s).
        Returns at once."""
        ids = self._group(groupMask)
        if ids:
            self._transport.land(ids, float(targetHeight), float(duration))

    def goTo(self, goal: Sequence[float], yaw: float, duration: float,
             groupMask: int = 0) -> None:
        """Every robot of the group moves by the offset ``goal`` (m) from its current
        setpoint, to ``yaw`` (rad), in ``duration`` (s): a broadcast go-to is relative (an
        absolute one would send every robot to one point). Returns at once."""
        ids = self._group(groupMask)
        if ids:
            self._transport.go_to(ids, _vector(goal, "goal"), float(yaw), float(duration),
                                  relative=True)

    def startTrajectory(self, trajectoryId: int, timescale: float = 1.0,
                        reverse: bool = False, relative: bool = True,
                        groupMask: int = 0) -> None:
        """Every robot of the group starts its uploaded trajectory ``trajectoryId`` at the
        same time. Returns at once."""
        ids = self._group(groupMask)
        if not ids:
            return
        if not reverse:
            self._check_separation(ids, int(trajectoryId), bool(relative), float(timescale))
        self._transport.start_trajectory(ids, int(trajectoryId), time_scale=float(timescale),
                                         relative=bool(relative), reverse=bool(reverse))

    def _check_separation(self, ids: Sequence[str], trajectory_id: int, relative: bool,
                          timescale: float) -> None:
        """The dry run of a broadcast start: warn when the robots would come closer than
        the unit type's spacing (a near miss is an event only, never refused)."""
        states = self._transport.states()
        trajs, offsets = {}, {}
        for u in ids:
            traj = self.crazyfliesByName[u].uploaded.get(trajectory_id)
            if traj is None or u not in states:
                continue
            trajs[u] = traj
            offsets[u] = (states[u].position - traj.evaluate(0.0)[:3] if relative
                          else np.zeros(3))
        near = closest_approach(trajs, offsets, time_scale=timescale)
        if near is not None and near.distance < self.spacing_m:
            log.warning("trajectory %d: %s and %s come within %.3f m of each other %.2f s after "
                        "the start (closer than the %.2f m spacing): a near miss", trajectory_id,
                        *near.units, near.distance, near.t, self.spacing_m)
            self.near_misses.append(near)

    def arm(self, arm: bool = True) -> None:
        """Arm (or disarm) every robot (see :meth:`Crazyflie.arm`). Returns at once."""
        ids = tuple(cf.name for cf in self.crazyflies)
        self._transport.arm(ids, bool(arm))
        if not arm and self._rearm:
            self._transport.arm(ids, True)

    def setParam(self, name: str, value: float) -> None:
        """Set parameter ``name`` on every robot."""
        for cf in self.crazyflies:
            cf.setParam(name, value)

    def cmdFullState(self, pos: Sequence[float], vel: Sequence[float],
                     acc: Sequence[float], yaw: float, omega: Sequence[float]) -> None:
        """Stream one full-state setpoint to every robot (see :meth:`Crazyflie.cmdFullState`)."""
        for cf in self.crazyflies:
            cf.cmdFullState(pos, vel, acc, yaw, omega)
