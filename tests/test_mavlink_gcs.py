"""A generic ground station (pymavlink's ``mavutil``) against the SITL's MAVLink vehicle.

What a PX4 ground station relies on, seen from plain pymavlink and nothing of this project's
flight side: the geodetic telemetry (HOME_POSITION, GLOBAL_POSITION_INT, GPS_RAW_INT,
ALTITUDE, VFR_HUD, BATTERY_STATUS) consistent with LOCAL_POSITION_NED and the swarm file's
``mavlink.home``; SYS_STATUS health; AUTOPILOT_VERSION on request; a COMMAND_ACK for every
COMMAND_LONG and COMMAND_INT, NaN in unused parameters (the disarm MAVSDK sends), a reason in a
STATUSTEXT for each refusal; PX4's answer to a parameter the vehicle lacks;
SET_MESSAGE_INTERVAL. One SITL (real time: MAVLink vehicles live in wall-clock time) and one
bridge serve every test of the module, on free loopback ports.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import poll_until, zenoh_sitl

from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports
from sim_backend.mavlink.bridge import run_mavlink_bridge
from sim_backend.observe import Observer
from transformars.swarmfile import load_swarm
from transformars.vehicle_links.geodetic import geodetic_to_enu

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

R = mavutil.mavlink
SOLO = str(Path(__file__).parent / "data" / "mav_solo.yaml")
HOME = (52.0, 4.37, 10.0)  # the file's mavlink.home
NAN = math.nan

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("mavlink_gcs")]


class Gcs:
    """A pymavlink ground station on one vehicle: remembers the latest message of each type,
    every STATUSTEXT and the ordered arrivals."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                               source_component=190, dialect="common")
        self.last: dict[str, object] = {}
        self.texts: list[str] = []
        self.arrivals: list[str] = []

    def pump(self, timeout_s: float = 0.05) -> None:
        self.conn.mav.heartbeat_send(R.MAV_TYPE_GCS, R.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        m = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while m is not None:
            ty = m.get_type()
            self.last[ty] = m
            self.arrivals.append(ty)
            if ty == "STATUSTEXT":
                self.texts.append(m.text)
            m = self.conn.recv_match(blocking=False)

    def wait(self, *types: str, timeout_s: float = 10.0) -> None:
        def got() -> bool:
            self.pump()
            return all(t in self.last for t in types)

        poll_until(got, timeout_s, f"messages {types}", interval_s=0.0)

    def command(self, cmd: int, *params: float, use_int: bool = False,
                frame: int = R.MAV_FRAME_GLOBAL_INT, x: int = 0, y: int = 0) -> int:
        """Send a command until its COMMAND_ACK comes (hang guard 5 tries of 1 s)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(5):
            self.last.pop("COMMAND_ACK", None)
            if use_int:
                self.conn.mav.command_int_send(1, 1, frame, cmd, 0, 0, *p[:4], x, y, p[6])
            else:
                self.conn.mav.command_long_send(1, 1, cmd, attempt, *p)

            def acked() -> bool:
                self.pump()
                a = self.last.get("COMMAND_ACK")
                return a is not None and a.command == cmd

            try:
                poll_until(acked, 1.0, f"COMMAND_ACK of {cmd}", interval_s=0.0)
            except AssertionError:
                continue
            return int(self.last["COMMAND_ACK"].result)
        raise AssertionError(f"no COMMAND_ACK for command {cmd}")

    def text_with(self, part: str) -> str:
        def found() -> str | None:
            self.pump()
            return next((t for t in self.texts if part in t), None)

        return poll_until(found, 5.0, f"a STATUSTEXT with {part!r}", interval_s=0.0)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture(scope="module")
def vehicle() -> Iterator[tuple]:
    """(swarm, bridge, gcs, the SITL's Zenoh endpoint): one real-time SITL of mav_solo.yaml."""
    with zenoh_sitl(SOLO, exit_on_idle_s=None) as sim:
        swarm = load_swarm(SOLO)
        base = free_udp_ports(1)
        bridge = run_mavlink_bridge(swarm, sim.endpoint, base_port=base)
        gcs = Gcs(base)
        try:
            gcs.wait("HEARTBEAT", "LOCAL_POSITION_NED", "HOME_POSITION")
            yield swarm, bridge, gcs, sim.endpoint
        finally:
            gcs.close()
            bridge.stop()


def test_geodetic_telemetry_matches_the_local_position_and_the_swarm_files_home(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    assert swarm.mavlink.home == HOME
    gcs.wait("GLOBAL_POSITION_INT", "GPS_RAW_INT", "ALTITUDE", "VFR_HUD", "BATTERY_STATUS",
             "SYS_STATUS")
    lp, gp = gcs.last["LOCAL_POSITION_NED"], gcs.last["GLOBAL_POSITION_INT"]
    # the unit rests on its cell (2, 1) x 0.53 m: NED (north 0.53, east 1.06, down 0)
    assert (lp.x, lp.y) == pytest.approx((0.53, 1.06), abs=1e-3)
    east, north, up = geodetic_to_enu((gp.lat * 1e-7, gp.lon * 1e-7, gp.alt * 1e-3), HOME)
    # 1e-7 deg is 1.1 cm of latitude and 0.7 cm of longitude at 52 N; altitude in mm
    assert (north, east) == pytest.approx((lp.x, lp.y), abs=0.012)
    assert up == pytest.approx(-lp.z, abs=1e-3)
    assert gp.relative_alt == pytest.approx(0, abs=2)  # on the ground at home, mm
    home = gcs.last["HOME_POSITION"]
    assert (home.x, home.y, home.z) == pytest.approx((lp.x, lp.y, lp.z), abs=1e-3)
    assert (home.latitude, home.longitude) == (gp.lat, gp.lon)
    gps = gcs.last["GPS_RAW_INT"]
    assert gps.fix_type >= 3 and gps.satellites_visible >= 8  # what MAVSDK calls a good fix
    assert (gps.lat, gps.lon) == (gp.lat, gp.lon)
    alt = gcs.last["ALTITUDE"]
    assert alt.altitude_amsl == pytest.approx(HOME[2] - lp.z, abs=1e-3)
    assert alt.altitude_relative == pytest.approx(0.0, abs=1e-3)
    assert gcs.last["VFR_HUD"].alt == pytest.approx(alt.altitude_amsl, abs=1e-3)
    bat = gcs.last["BATTERY_STATUS"]
    assert bat.battery_remaining == 100 and bat.voltages[0] > 3000
    ss = gcs.last["SYS_STATUS"]
    for bit in (R.MAV_SYS_STATUS_SENSOR_3D_GYRO, R.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                R.MAV_SYS_STATUS_SENSOR_3D_MAG, R.MAV_SYS_STATUS_SENSOR_GPS,
                R.MAV_SYS_STATUS_PREARM_CHECK):
        assert ss.onboard_control_sensors_present & bit
        assert ss.onboard_control_sensors_health & bit
    # AUTOPILOT_VERSION is not streamed: asked for, it comes after an ACCEPTED ack
    assert gcs.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                       NAN, NAN, NAN, NAN, NAN, NAN) == R.MAV_RESULT_ACCEPTED
    gcs.wait("AUTOPILOT_VERSION")
    av = gcs.last["AUTOPILOT_VERSION"]
    for cap in (R.MAV_PROTOCOL_CAPABILITY_MAVLINK2, R.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                R.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                R.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert av.capabilities & cap
    assert av.flight_sw_version >> 24 == 1 and av.uid == 1


def test_every_command_is_acknowledged_nan_parameters_included(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    # MAVSDK's arm and disarm: every unused parameter NaN
    def armed_in_heartbeat() -> bool:  # asked for at once (REQUEST_MESSAGE) not in 1 s
        gcs.last.pop("HEARTBEAT", None)
        gcs.command(R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_HEARTBEAT)
        gcs.wait("HEARTBEAT")
        return bool(gcs.last["HEARTBEAT"].base_mode & R.MAV_MODE_FLAG_SAFETY_ARMED)

    assert gcs.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1, NAN, NAN, NAN, NAN, NAN,
                       NAN) == R.MAV_RESULT_ACCEPTED
    poll_until(armed_in_heartbeat, 5.0, "armed in the heartbeat", interval_s=0.0)
    assert gcs.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 0, NAN, NAN, NAN, NAN, NAN,
                       NAN) == R.MAV_RESULT_ACCEPTED
    poll_until(lambda: not armed_in_heartbeat(), 5.0, "disarmed in the heartbeat",
               interval_s=0.0)
    # a required parameter missing: DENIED, and the reason said
    assert gcs.command(R.MAV_CMD_COMPONENT_ARM_DISARM, NAN) == R.MAV_RESULT_DENIED
    assert "param1" in gcs.text_with("arm/disarm")
    assert gcs.command(R.MAV_CMD_DO_SET_MODE, NAN, NAN) == R.MAV_RESULT_DENIED
    # an unknown command, over COMMAND_LONG and COMMAND_INT: UNSUPPORTED with a reason
    assert gcs.command(R.MAV_CMD_DO_FENCE_ENABLE, 1) == R.MAV_RESULT_UNSUPPORTED
    assert gcs.text_with(f"command {R.MAV_CMD_DO_FENCE_ENABLE} unsupported")
    assert gcs.command(R.MAV_CMD_DO_FENCE_ENABLE, 1, use_int=True) == R.MAV_RESULT_UNSUPPORTED
    # a message that cannot be requested
    assert gcs.command(R.MAV_CMD_REQUEST_MESSAGE, 9999) == R.MAV_RESULT_UNSUPPORTED
    assert bridge.stats["s"].failed == 0  # no handler raised


def test_home_moves_with_do_set_home_over_command_int(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    lat, lon = 52.0 + 2e-5, 4.37 - 3e-5  # about 2.2 m north, 2.1 m west of the origin
    assert gcs.command(R.MAV_CMD_DO_SET_HOME, 0, use_int=True, frame=R.MAV_FRAME_GLOBAL_INT,
                       x=int(round(lat * 1e7)), y=int(round(lon * 1e7))) == R.MAV_RESULT_ACCEPTED
    assert gcs.command(R.MAV_CMD_GET_HOME_POSITION) == R.MAV_RESULT_ACCEPTED

    def moved() -> bool:
        gcs.pump()
        return gcs.last["HOME_POSITION"].latitude == int(round(lat * 1e7))

    poll_until(moved, 5.0, "the new home", interval_s=0.0)
    home = gcs.last["HOME_POSITION"]
    east, north, _ = geodetic_to_enu((lat, lon, 0.0), HOME)
    assert (home.x, home.y) == pytest.approx((north, east), abs=1e-3)
    assert home.altitude == 0  # param7 (z) 0 m AMSL in MAV_FRAME_GLOBAL_INT
    assert gcs.command(R.MAV_CMD_DO_SET_HOME, 1, NAN, NAN, NAN, NAN, NAN,
                       NAN) == R.MAV_RESULT_ACCEPTED  # back to where the vehicle is
    poll_until(lambda: gcs.pump() or abs(gcs.last["HOME_POSITION"].x - 0.53) < 1e-3, 5.0,
               "home back at the vehicle", interval_s=0.0)


def test_a_missing_parameter_is_answered_as_px4_does(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    gcs.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    assert gcs.text_with("[pm] unknown param: NO_SUCH_PARAM")
    gcs.conn.mav.param_request_read_send(1, 1, b"", 999)
    assert gcs.text_with("[pm] unknown param ID: 999")
    gcs.conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    gcs.wait("PARAM_VALUE")
    assert gcs.last["PARAM_VALUE"].param_id == "MIS_TAKEOFF_ALT"


def test_set_message_interval_stops_and_restores_a_stream(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    gid = R.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert gcs.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, gid, -1) == R.MAV_RESULT_ACCEPTED

    def positions_after(n: int) -> list[str]:
        """The arrivals from now on until ``n`` more LOCAL_POSITION_NED came."""
        start = len(gcs.arrivals)
        poll_until(lambda: gcs.pump() or gcs.arrivals[start:].count("LOCAL_POSITION_NED") >= n,
                   20.0, f"{n} local positions", interval_s=0.0)
        return gcs.arrivals[start:]

    # 50 local positions at 50 Hz span 1 s: the default 5 Hz stream would send 5 in them
    assert "GLOBAL_POSITION_INT" not in positions_after(50)
    assert gcs.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, gid, 0) == R.MAV_RESULT_ACCEPTED
    assert positions_after(50).count("GLOBAL_POSITION_INT") >= 3
    assert gcs.command(R.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e5) == R.MAV_RESULT_DENIED


def test_a_generic_ground_station_flies_takeoff_offboard_hold_return_disarm(vehicle):
    swarm, bridge, gcs, endpoint = vehicle
    obs = Observer(swarm.name, connect=[endpoint])

    def state() -> P.State:
        return obs.snapshot().states["s"]

    def pumped(cond) -> object:
        return lambda: gcs.pump() or cond()

    try:
        poll_until(lambda: "s" in obs.snapshot().states, 10.0, "a SITL state")
        z0 = state().pos[2]
        assert gcs.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1, NAN, NAN, NAN, NAN, NAN,
                           NAN) == R.MAV_RESULT_ACCEPTED
        # param7 an AMSL altitude, as PX4 reads it: the home's 10 m + the ground + 0.8 m
        assert gcs.command(R.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN,
                           HOME[2] + z0 + 0.8) == R.MAV_RESULT_ACCEPTED
        poll_until(pumped(lambda: state().mode == P.Mode.HOVER
                          and abs(state().pos[2] - z0 - 0.8) < 0.05), 20.0, "hover at 0.8 m",
                   interval_s=0.0)
        x0, y0, z1 = state().pos
        mask = 0b0000_1111_1111_1000  # position only (velocity, acceleration, yaw ignored)

        def setpoint() -> None:  # north 0.4 m, east 0.2 m, same height (NED)
            gcs.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, R.MAV_FRAME_LOCAL_NED, mask, y0 + 0.4, x0 + 0.2, -z1,
                0, 0, 0, 0, 0, 0, 0, 0)

        setpoint()
        assert gcs.command(R.MAV_CMD_DO_SET_MODE, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, NAN,
                           NAN, NAN, NAN, NAN) == R.MAV_RESULT_ACCEPTED  # PX4 offboard

        def arrived() -> bool:
            setpoint()  # PX4 wants the stream kept up
            gcs.pump()
            x, y, _ = state().pos
            return abs(y - y0 - 0.4) < 0.03 and abs(x - x0 - 0.2) < 0.03

        poll_until(arrived, 20.0, "the offboard goal", interval_s=0.02)
        assert gcs.command(R.MAV_CMD_DO_SET_MODE, R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3,
                           NAN, NAN, NAN, NAN) == R.MAV_RESULT_ACCEPTED  # PX4 hold
        # return to launch: climb to RTL_RETURN_ALT (1 m) above home, fly back, land there
        assert gcs.command(R.MAV_CMD_NAV_RETURN_TO_LAUNCH) == R.MAV_RESULT_ACCEPTED
        poll_until(pumped(lambda: gcs.last["EXTENDED_SYS_STATE"].landed_state
                          == R.MAV_LANDED_STATE_ON_GROUND and state().mode == P.Mode.LANDED),
                   30.0, "on the ground", interval_s=0.0)
        assert state().pos == pytest.approx((x0, y0, z0), abs=0.03)  # home: where it armed
        assert gcs.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 0, NAN, NAN, NAN, NAN, NAN,
                           NAN) == R.MAV_RESULT_ACCEPTED
        poll_until(lambda: not state().flags & P.StateFlags.ARMED, 10.0, "disarmed")
    finally:
        obs.close()


def test_mission_upload_download_and_clear_over_plain_pymavlink(vehicle):
    swarm, bridge, gcs, _ = vehicle
    m = gcs.conn.mav
    items = [(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 1.0), (R.MAV_CMD_NAV_WAYPOINT, 520001000, 43700000,
                                                  1.0),
             (R.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0.0)]

    def expect(ty: str, cond=lambda msg: True) -> object:
        def got() -> object:
            gcs.pump()
            msg = gcs.last.get(ty)
            return msg if msg is not None and cond(msg) else None

        return poll_until(got, 5.0, ty, interval_s=0.0)

    gcs.last.pop("MISSION_ACK", None)
    m.mission_count_send(1, 1, len(items), R.MAV_MISSION_TYPE_MISSION)
    for seq, (cmd, x, y, z) in enumerate(items):  # the vehicle asks for each item in turn
        expect("MISSION_REQUEST_INT", lambda msg, seq=seq: msg.seq == seq)
        m.mission_item_int_send(1, 1, seq, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1,
                                0, 0, 0, NAN, x, y, z, R.MAV_MISSION_TYPE_MISSION)
    assert expect("MISSION_ACK").type == R.MAV_MISSION_ACCEPTED
    gcs.last.pop("MISSION_COUNT", None)
    m.mission_request_list_send(1, 1, R.MAV_MISSION_TYPE_MISSION)
    assert expect("MISSION_COUNT").count == 3
    for seq, (cmd, x, y, z) in enumerate(items):
        gcs.last.pop("MISSION_ITEM_INT", None)
        m.mission_request_int_send(1, 1, seq, R.MAV_MISSION_TYPE_MISSION)
        it = expect("MISSION_ITEM_INT", lambda msg, seq=seq: msg.seq == seq)
        assert (it.command, it.x, it.y, it.z) == (cmd, x, y, pytest.approx(z))
    assert expect("MISSION_CURRENT", lambda msg: msg.total == 3).mission_state == \
        R.MISSION_STATE_NOT_STARTED
    gcs.last.pop("MISSION_ACK", None)
    m.mission_clear_all_send(1, 1, R.MAV_MISSION_TYPE_MISSION)
    assert expect("MISSION_ACK").type == R.MAV_MISSION_ACCEPTED
    gcs.last.pop("MISSION_COUNT", None)
    m.mission_request_list_send(1, 1, R.MAV_MISSION_TYPE_MISSION)
    assert expect("MISSION_COUNT").count == 0
    gcs.last.pop("MISSION_ACK", None)
    m.mission_count_send(1, 1, 2, R.MAV_MISSION_TYPE_FENCE)  # no geofence plans
    assert expect("MISSION_ACK").type == R.MAV_MISSION_UNSUPPORTED
