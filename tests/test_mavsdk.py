"""MAVSDK-Python (3.x, the gRPC API with its bundled mavsdk_server) flies the SITL's vehicle.

A third-party ground-station library that nobody here wrote, used as its documentation says:
connect, wait for ``health_all_ok``, parameters, arm, take off, offboard position setpoints,
hold, land, disarm. Every step is judged from the SITL's own state (a Zenoh observer,
:class:`sim_backend.observe.Observer`), not from what MAVSDK believes. The SITL runs in real
time (MAVLink vehicles live in wall-clock time); every wait is a hang guard of at least ten
times its nominal duration.
"""

from __future__ import annotations

import asyncio
import math
import warnings
from collections.abc import Callable, Coroutine, Iterator
from pathlib import Path

import pytest
from conftest import free_tcp_port, zenoh_sitl

from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports
from sim_backend.mavlink.bridge import run_mavlink_bridge
from sim_backend.observe import Observer
from transformars.swarmfile import load_swarm

with warnings.catch_warnings():  # 3.17.4 says the gRPC API moves to 'mavsdk-grpc'
    warnings.simplefilter("ignore", FutureWarning)
    from mavsdk import System
    from mavsdk.mission import MissionItem, MissionPlan
    from mavsdk.offboard import PositionNedYaw
    from mavsdk.param import ParamError

SOLO = str(Path(__file__).parent / "data" / "mav_solo.yaml")
NAN = math.nan

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("mavsdk")]


@pytest.fixture(scope="module")
def vehicle() -> Iterator[tuple]:
    """(bridge, observer, remote port) of one vehicle of mav_solo.yaml that sends to a
    ``udpin:`` ground station on the remote port before anybody talks to it, as PX4 SITL
    does."""
    with zenoh_sitl(SOLO, exit_on_idle_s=None) as sim:
        swarm = load_swarm(SOLO)
        base, remote = free_udp_ports(1), free_udp_ports(1)
        bridge = run_mavlink_bridge(swarm, sim.endpoint, base_port=base,
                                    remote_base_port=remote)
        obs = Observer(swarm.name, connect=[sim.endpoint])
        try:
            yield bridge, obs, remote
        finally:
            obs.close()
            bridge.stop()


async def until(cond: Callable[[], object], timeout_s: float, what: str) -> object:
    """Poll ``cond`` (a hang guard of ``timeout_s`` wall s, at least 10x nominal)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        if loop.time() > end:
            raise AssertionError(f"hang guard: {what} did not happen within {timeout_s:g} s")
        await asyncio.sleep(0.02)


async def first(stream: object, cond: Callable[[object], bool], timeout_s: float) -> object:
    """The first item of a MAVSDK telemetry stream that meets ``cond``."""
    async def run() -> object:
        async for item in stream:
            if cond(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(run(), timeout_s)


CONNECT_GUARD_S, SESSION_GUARD_S = 60.0, 300.0
"""Hang guards, wall s: mavsdk_server answering (nominal under 1 s) and one whole MAVSDK
session (nominal 10-15 s). MAVSDK waits for its server's gRPC channel without a time limit,
so a server that exited (its port taken) would otherwise hang the test."""


async def connect(drone: System, address: str) -> None:
    """``drone.connect(address)`` within ``CONNECT_GUARD_S``."""
    try:
        await asyncio.wait_for(drone.connect(system_address=address), CONNECT_GUARD_S)
    except asyncio.TimeoutError:
        raise AssertionError(f"hang guard: mavsdk_server did not answer within "
                             f"{CONNECT_GUARD_S:g} s") from None


def run_session(fly: Callable[[], Coroutine[object, object, None]]) -> None:
    """Run one MAVSDK session to its end within ``SESSION_GUARD_S``."""
    async def guarded() -> None:
        try:
            await asyncio.wait_for(fly(), SESSION_GUARD_S)
        except asyncio.TimeoutError:
            raise AssertionError(f"hang guard: the MAVSDK session did not end within "
                                 f"{SESSION_GUARD_S:g} s") from None

    asyncio.run(guarded())


def test_mavsdk_connects_checks_health_and_flies_offboard_hold_land_disarm(vehicle):
    bridge, obs, remote = vehicle

    def state() -> P.State:
        return obs.snapshot().states["s"]

    async def fly() -> None:
        drone = System(port=free_tcp_port())
        try:
            await connect(drone, f"udpin://127.0.0.1:{remote}")
            await first(drone.core.connection_state(), lambda s: s.is_connected, 30.0)
            await first(drone.telemetry.health_all_ok(), bool, 30.0)
            health = await first(drone.telemetry.health(), lambda h: True, 10.0)
            assert health.is_global_position_ok and health.is_home_position_ok
            # parameters: set, read back, and one the vehicle lacks is an error, not a hang
            await drone.param.set_param_float("MPC_TKO_SPEED", 2.0)
            assert await drone.param.get_param_float("MPC_TKO_SPEED") == pytest.approx(2.0)
            with pytest.raises(ParamError):  # answered as PX4 does; MAVSDK gives up (~3 s)
                await asyncio.wait_for(drone.param.get_param_float("NO_SUCH_PARAM"), 60.0)
            await drone.action.set_takeoff_altitude(1.0)  # MIS_TAKEOFF_ALT
            await until(lambda: "s" in obs.snapshot().states, 10.0, "a SITL state")
            z0 = state().pos[2]
            await drone.action.arm()
            await until(lambda: state().flags & P.StateFlags.ARMED, 10.0, "armed")
            await drone.action.takeoff()  # NaN altitude: MIS_TAKEOFF_ALT above home
            await until(lambda: state().mode == P.Mode.HOVER
                        and abs(state().pos[2] - z0 - 1.0) < 0.05, 20.0, "hovering at 1 m")
            # offboard: 0.5 m north (ENU y), 0.3 m east, at the same height
            x0, y0 = state().pos[0], state().pos[1]
            goal_ned = PositionNedYaw(y0 + 0.5, x0 + 0.3, -(z0 + 1.0), 0.0)
            await drone.offboard.set_position_ned(goal_ned)
            await drone.offboard.start()
            await until(lambda: abs(state().pos[1] - y0 - 0.5) < 0.03
                        and abs(state().pos[0] - x0 - 0.3) < 0.03, 20.0, "the offboard goal")
            await drone.action.hold()
            held = state().pos
            await first(drone.telemetry.flight_mode(), lambda m: m.name == "HOLD", 10.0)
            await asyncio.sleep(1.2)  # past COM_OF_LOSS_T: hold is not the offboard failsafe
            assert state().pos == pytest.approx(held, abs=0.05)
            assert state().flags & P.StateFlags.AIRBORNE
            # go to a point given in latitude, longitude and AMSL altitude (DO_REPOSITION)
            here = await first(drone.telemetry.position(), lambda p: True, 10.0)
            await drone.action.goto_location(here.latitude_deg - 0.3 / 111264.0,
                                             here.longitude_deg,
                                             here.absolute_altitude_m + 0.2, 0.0)
            await until(lambda: abs(state().pos[1] - held[1] + 0.3) < 0.03
                        and abs(state().pos[2] - held[2] - 0.2) < 0.03, 20.0,
                        "0.3 m south, 0.2 m up")
            await drone.action.land()
            await first(drone.telemetry.in_air(), lambda a: not a, 30.0)  # as MAVSDK users do
            assert state().mode == P.Mode.LANDED and not state().flags & P.StateFlags.AIRBORNE
            await drone.action.disarm()  # MAVSDK sends NaN in the unused parameters
            await until(lambda: not state().flags & P.StateFlags.ARMED, 10.0, "disarmed")
            assert bridge.stats["s"].failed == 0
        finally:
            drone._stop_mavsdk_server()

    run_session(fly)


def test_mavsdk_uploads_downloads_flies_a_mission_returns_home_and_clears_it(vehicle):
    bridge, obs, _ = vehicle
    base = bridge.ports[0]

    def state() -> P.State:
        return obs.snapshot().states["s"]

    async def fly() -> None:
        drone = System(port=free_tcp_port())
        try:
            # the other convention: the ground station speaks first, to the vehicle's port
            await connect(drone, f"udpout://127.0.0.1:{base}")
            await first(drone.core.connection_state(), lambda s: s.is_connected, 30.0)
            await first(drone.telemetry.health_all_ok(), bool, 30.0)
            here = await first(drone.telemetry.position(), lambda h: True, 10.0)
            start = state().pos  # home once armed (PX4 sets home at arming)
            # two waypoints 1 m above home: 0.6 m north, then 0.6 m east of that
            d_lat = 0.6 / 111264.0  # m per degree of latitude at 52 N (WGS-84 arc)
            d_lon = 0.6 / 68677.0  # and of longitude
            legs = [(here.latitude_deg + d_lat, here.longitude_deg),
                    (here.latitude_deg + d_lat, here.longitude_deg + d_lon)]
            items = [MissionItem(lat, lon, 1.0, 1.0, False, NAN, NAN,
                                 MissionItem.CameraAction.NONE, NAN, NAN, 0.05, NAN, NAN,
                                 MissionItem.VehicleAction.NONE) for lat, lon in legs]
            await drone.mission.set_return_to_launch_after_mission(False)
            await drone.mission.upload_mission(MissionPlan(items))
            raw = await drone.mission_raw.download_mission()
            waypoints = [it for it in raw if it.command == 16]  # MAV_CMD_NAV_WAYPOINT
            assert [(it.x, it.y) for it in waypoints] == [
                (round(lat * 1e7), round(lon * 1e7)) for lat, lon in legs]
            assert all(it.z == pytest.approx(1.0) for it in waypoints)
            await drone.action.arm()
            await drone.mission.start_mission()  # from the ground: PX4 takes off first
            await first(drone.mission.mission_progress(),
                        lambda p: p.total > 0 and p.current == p.total, 60.0)
            assert await drone.mission.is_mission_finished()
            x, y, z = state().pos
            # the last waypoint: +0.6 m east (x) and north (y) of home, 1 m above it; the
            # 1e-7 deg of the items is about 1 cm, the acceptance radius 5 cm
            assert (x - start[0], y - start[1], z - start[2]) == pytest.approx(
                (0.6, 0.6, 1.0), abs=0.06)
            await drone.action.return_to_launch()
            await first(drone.telemetry.flight_mode(), lambda m: m.name == "RETURN_TO_LAUNCH",
                        10.0)
            await first(drone.telemetry.in_air(), lambda a: not a, 60.0)
            assert state().pos == pytest.approx(start, abs=0.05)  # landed at home
            await drone.mission.clear_mission()
            assert await drone.mission_raw.download_mission() == []
            await drone.action.disarm()
            await until(lambda: not state().flags & P.StateFlags.ARMED, 10.0, "disarmed")
            assert bridge.stats["s"].failed == 0
        finally:
            drone._stop_mavsdk_server()

    run_session(fly)
