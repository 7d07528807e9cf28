"""cflib's own streaming commander flies an emulated Crazyflie where commanded: real cflib
(``MotionCommander``, ``Commander.send_position_setpoint``), real UDP on loopback, a SITL
process behind the CRTP bridge. Judged from the measured states the SITL sends back.

The SITL runs in real time here: cflib's ``MotionCommander`` streams a hover setpoint every
0.2 s of wall time, and the firmware's commander watchdog levels a vehicle out after 0.5 s
without one; a faster SITL clock would trip it."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import crtp_sitl, poll_until

from sim_backend.crtp.launch import CrtpSitl
from transformars.swarmfile import load_swarm

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("crtp_streaming")]

DATA = os.path.join(os.path.dirname(__file__), "data")


@pytest.fixture(scope="module")
def env() -> Iterator[CrtpSitl]:
    import cflib.crtp

    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    with crtp_sitl(load_swarm(os.path.join(DATA, "cf_trio_udp.yaml")), speed=1.0) as e:
        yield e


def sync_cf(uri: str) -> object:
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    return SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None))


def test_motion_commander_flies_where_it_is_told(env: CrtpSitl) -> None:
    from cflib.positioning.motion_commander import MotionCommander

    fw = env.bridge.firmware["c1"]
    start = np.array(fw.position)
    with sync_cf(env.swarm.units[0].uri) as scf:
        # no arming request: a Crazyflie 2.1 with default settings arms by itself
        with MotionCommander(scf, default_height=0.4) as mc:  # take-off at 0.2 m/s
            time.sleep(1.0)  # settle: hover setpoints carry the height alone (no velocity)
            hover = np.array(fw.position)
            mc.forward(0.3, velocity=0.3)
            mc.left(0.2, velocity=0.3)
            time.sleep(1.0)  # settle (MotionCommander's moves end with a velocity step)
            moved = np.array(fw.position)
        poll_until(lambda: not fw.is_flying, 10.0, "c1 landed")
    # 5 cm: the SITL's tracking lag behind a velocity step of 0.3 m/s, settled
    assert hover[2] == pytest.approx(0.4, abs=0.05)
    assert moved - start == pytest.approx([0.3, 0.2, 0.4], abs=0.05)
    assert not fw.locked and fw.emergency_stops == 0


def test_send_position_setpoint_then_notify_stop_and_land(env: CrtpSitl) -> None:
    fw = env.bridge.firmware["c2"]
    start = np.array(fw.position)
    goal = start + np.array([0.0, 0.3, 0.5])
    with sync_cf(env.swarm.units[1].uri) as scf:
        cf = scf.cf
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:  # 20 Hz, as a position stream would be sent
            cf.commander.send_position_setpoint(*goal, 0.0)
            time.sleep(0.05)
        reached = np.array(fw.position)
        # a high-level command during the stream has no effect (the stream has priority)
        cf.high_level_commander.go_to(0.0, 0.0, 1.5, 0.0, 1.0)
        time.sleep(0.3)
        assert np.array(fw.position)[2] < 0.6
        cf.commander.send_notify_setpoint_stop()
        cf.high_level_commander.land(0.0, 1.5)
        poll_until(lambda: not fw.is_flying, 10.0, "c2 landed")
    assert reached == pytest.approx(goal, abs=0.05)
    landed = np.array(fw.position)
    assert landed[:2] == pytest.approx(goal[:2], abs=0.05) and landed[2] < 0.05
    assert not fw.locked
