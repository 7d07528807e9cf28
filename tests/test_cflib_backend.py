"""The cflib transport flown against the SITL's Crazyflie endpoints (real cflib, real UDP, a
real SITL process over Zenoh): flights through the flight driver, refusals before take-off and a
link lost in flight."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from conftest import crtp_sitl, poll_until

from flight.backends.cflib_backend import CflibTransport, PreflightError
from flight.driver import execute
from flight.errors import CommandRejectedError, LinkLostError
from flight.report import Outcome
from flight.transport import EventKind, LinkStatus
from sim_backend import protocol as P
from sim_backend.crtp.launch import CrtpSitl
from trajectories.pieces import Piece, PiecewisePolynomial, hold_piece
from trajectories.poly4d import pack_poly4d
from trajectories.trajectory_set import TrajectorySet
from trajectories.uploads import split_uploads
from transformars.swarmfile import load_swarm

pytestmark = pytest.mark.integration  # every test here starts processes

DATA = os.path.join(os.path.dirname(__file__), "data")
TRIO = os.path.join(DATA, "cf_trio_udp.yaml")


def smooth(p0: np.ndarray, p1: np.ndarray, duration: float) -> Piece:
    """Rest-to-rest 7th-order piece from pose p0 to p1 (x, y, z, yaw)."""
    a = np.array([0, 0, 0, 0, 35, -84, 70, -20], dtype=float)
    c = np.zeros((4, 8))
    c[:, 0] = p0
    for k in range(4, 8):
        c[:, k] = (np.asarray(p1) - np.asarray(p0)) * a[k] / duration**k
    return Piece(duration, c)


def hand_made_set(swarm: object, height: float = 0.4, shift: float = 0.3,
                  n_holds: int = 0) -> TrajectorySet:
    """Every unit rises to ``height``, slides ``shift`` m along y, holds; ``n_holds`` short
    hold pieces make the trajectory longer than one half of the trajectory memory."""
    trajs = {}
    sp = swarm.unit_type.spacing
    for u in swarm.units:
        home = np.array([swarm.origin[0] + u.cell[0] * sp, swarm.origin[1] + u.cell[1] * sp,
                         height, 0.0])
        goal = home + np.array([0.0, shift, 0.0, 0.0])
        ps = [hold_piece(home, 0.5), smooth(home, goal, 2.5)]
        ps += [hold_piece(goal, 0.1) for _ in range(n_holds)]
        ps.append(hold_piece(goal, 0.5))
        trajs[u.id] = PiecewisePolynomial(tuple(ps))
    t1 = 3.0
    return TrajectorySet(trajs, {"steps": [{"t0": 0.5, "t1": t1, "units": list(trajs)}]})


@pytest.fixture(scope="module")
def toc_cache(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One cflib TOC cache for the module (the first connection fills it)."""
    return str(tmp_path_factory.mktemp("cflib-toc"))


def airborne(env: CrtpSitl) -> list[str]:
    return [u for u, fw in env.bridge.firmware.items() if fw.is_flying]


def test_flight_through_cflib_reaches_the_target_with_double_buffered_uploads(
        toc_cache: str) -> None:
    swarm = load_swarm(TRIO)
    with crtp_sitl(swarm, speed=2.0) as env:
        tr = CflibTransport(env.swarm, cache_dir=toc_cache,
                            broadcast_uri=f"udp://127.0.0.1:{env.bridge.broadcast_port}")
        tr.connect(timeout_s=20)
        try:
            assert tr.clock == "vehicle"  # udp:// endpoints: the SITL's clock
            for u, fw in env.bridge.firmware.items():  # the estimator was reset at pre-flight
                assert fw.params["kalman.resetEstimation"] == 0 and fw._reset_at > 0, u
            # a subset of the units gets its own group bit for broadcasts (set and answered)
            fw = env.bridge.firmware
            bit = tr._group_mask(["c1", "c2"])
            assert bit and fw["c1"].group_mask & bit and fw["c2"].group_mask & bit
            assert not fw["c3"].group_mask & bit
            assert tr._group_mask(["c2", "c1"]) == bit and tr._group_mask(env.swarm.ids) == 0
            tset = hand_made_set(env.swarm, n_holds=16)  # 19 pieces: two uploads
            report = execute(tr, tset)
        finally:
            tr.close()
        assert report.ok, report.reason
        assert report.outcome is Outcome.COMPLETED
        assert report.target_error is not None and report.target_error <= 0.02
        for u in env.swarm.ids:
            fw = env.bridge.firmware[u]
            traj = tset.trajectories[u]
            ups = split_uploads(traj, 0.0, traj.duration)
            assert [(up.byte_offset, len(up.pieces)) for up in ups] == [(0, 15), (2048, 4)]
            starts = [(s.trajectory_id, s.offset, s.n_pieces) for s in fw.started]
            assert starts == [(0, 0, 15), (1, 2048, 4)], (u, starts)
            # what was flown is byte for byte what was uploaded, in each half of the memory
            for up, st in zip(ups, fw.started, strict=True):
                raw = pack_poly4d(up.pieces)
                assert bytes(fw.memory[up.byte_offset : up.byte_offset + len(raw)]) == raw
                assert st.pieces.astype("<f4").tobytes() == raw
        assert not airborne(env)
        kinds = {e.kind for e in report.events}
        assert EventKind.REJECTED not in kinds and EventKind.LINK_LOST not in kinds


def test_unreachable_or_failing_units_are_named_and_nothing_takes_off(toc_cache: str) -> None:
    swarm = load_swarm(TRIO)
    # a firmware that requires arming (CONFIG_MOTORS_REQUIRE_ARMING): nothing arms by itself
    with crtp_sitl(swarm, speed=1.0, silent_units={"c2": 0.0}, arming="required") as env:
        cache = toc_cache
        tr = CflibTransport(env.swarm, cache_dir=cache)
        t0 = time.monotonic()
        with pytest.raises(LinkLostError) as err:
            tr.connect(timeout_s=3.0)
        assert time.monotonic() - t0 < 30  # bounded, never a hang
        assert "c2" in str(err.value) and "c1" not in str(err.value)
        assert tr.link_status() is LinkStatus.DISCONNECTED
        with pytest.raises(LinkLostError):
            tr.takeoff(["c1"], 0.5, 1.0)
        # c2 answers again, but c3's battery is low: refused at pre-flight, c3 named
        del env.bridge.silent_units["c2"]
        env.bridge.firmware["c3"].vbat = 3.4
        tr2 = CflibTransport(env.swarm, cache_dir=cache)
        with pytest.raises(PreflightError) as err2:
            tr2.connect(timeout_s=10.0)
        assert "c3" in str(err2.value) and "battery" in str(err2.value)
        assert "c1" not in str(err2.value)
        # nothing was armed or took off
        time.sleep(0.3)
        assert not airborne(env)
        assert not any(fw.arming for fw in env.bridge.firmware.values())
        assert not any(fw.started for fw in env.bridge.firmware.values())
        # with a good battery the same swarm passes the checks
        env.bridge.firmware["c3"].vbat = 4.0
        tr3 = CflibTransport(env.swarm, cache_dir=cache)
        tr3.connect(timeout_s=10.0)
        try:
            assert set(tr3.states()) == set(env.swarm.ids)
            with pytest.raises(CommandRejectedError):
                tr3.upload_trajectory("c1", 0, hand_made_set(env.swarm).trajectories["c1"]
                                      .pieces * 11, 0)  # 33 pieces: past 4096 bytes
            # high-level commands before arming are refused by the supervisor (EBUSY)
            tr3.takeoff(["c1"], 0.5, 1.0)
            poll_until(lambda: any(e.kind is EventKind.REJECTED and "EBUSY" in e.detail
                                        for e in tr3.poll_events()), 5.0)
            assert not airborne(env)
            tr3.emergency_stop()  # supervisor emergency stop: every unit locked
            poll_until(lambda: all(fw.locked for fw in env.bridge.firmware.values()), 5.0)
            tr3.poll_events()
            # the endpoints go away (the bridge stops): every link is lost, reported once
            env.bridge.stop()
            poll_until(lambda: tr3.link_status() is LinkStatus.LOST, 10.0)
            lost = [e for e in tr3.poll_events() if e.kind is EventKind.LINK_LOST]
            assert lost and lost[-1].units == ()
            assert set(lost[-1].data["units"]) <= set(env.swarm.ids)
            with pytest.raises(LinkLostError):
                tr3.wait_until(tr3.time() + 10.0)
        finally:
            tr3.close()


def test_a_unit_going_silent_mid_flight_triggers_the_link_loss_report(toc_cache: str) -> None:
    swarm = load_swarm(TRIO)
    with crtp_sitl(swarm, speed=2.0) as env:
        tr = CflibTransport(env.swarm, cache_dir=toc_cache)
        tr.connect(timeout_s=20)
        silenced: list[float] = []

        def progress(line: str) -> None:  # the step's line: 0.5 s into the flight window
            if line.split()[:3] == ["ground", "step", "1"] and not silenced:
                silenced.append(env.bridge.sitl_time())
                env.bridge.silent_units["c3"] = silenced[0]

        try:
            tset = hand_made_set(env.swarm, shift=0.3)
            report = execute(tr, tset, on_progress=progress)
            assert silenced
            assert not report.ok and report.outcome in (Outcome.FAILSAFE, Outcome.LINK_LOST)
            lost = [e for e in report.events if e.kind is EventKind.LINK_LOST]
            assert lost and lost[0].units == ("c3",), report.events
            assert "c3" in report.reason
            assert tr.link_status() is LinkStatus.UP  # the other two are still heard
            with pytest.raises(LinkLostError):
                tr.stop(["c1", "c3"])  # c3 is named; c1 (still reached) gets its hold
            # the ground side lands the units it still reaches; c3 holds on its own plan,
            # as a Crazyflie that lost its radio does
            poll_until(lambda: not {"c1", "c2"} & set(airborne(env)), 20.0)
            assert env.bridge.firmware["c3"].is_flying
            assert env.bridge.firmware["c3"].mode in (P.Mode.TRAJECTORY, P.Mode.HOVER)
        finally:
            tr.close()
            env.bridge.silent_units.clear()


def test_with_link_latency_the_flight_succeeds_or_fails_safe_with_a_report(
        toc_cache: str) -> None:
    swarm = load_swarm(TRIO)
    with crtp_sitl(swarm, speed=1.0, latency_s=0.05) as env:
        tr = CflibTransport(env.swarm, cache_dir=toc_cache)
        tr.connect(timeout_s=60)
        try:
            rtt = [tr.crazyflie(u).link_statistics.latency.latency for u in env.swarm.ids]
            report = execute(tr, hand_made_set(env.swarm))
        finally:
            tr.close()
        assert max(rtt) >= 100.0  # cflib measured the two 50 ms ways (ms)
        if report.ok:
            assert report.target_error <= 0.02
        else:
            assert report.outcome is Outcome.FAILSAFE and report.reason
            assert any(e.kind is EventKind.FAILSAFE for e in report.events)
        assert not any(e.kind is EventKind.CRASH for e in report.events)
        assert not airborne(env)
