"""MAVLink: the SITL's endpoints (sim_backend.mavlink) and the pymavlink transport.

Every flight test runs the real SITL (``python -m sim_backend``) as its own process, the
MAVLink endpoints bridged onto it over Zenoh on loopback, and real pymavlink connections over
UDP on loopback. No test asserts a wall-clock duration.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import poll_until, zenoh_sitl

from flight.backends.mavlink_backend import (
    HOLD_ACCELERATION,
    HOLD_JERK,
    MavlinkTransport,
    Setpoint,
    brake_source,
    check_uri,
    create_transport,
    goto_source,
)
from flight.driver import execute
from flight.errors import CommandRejectedError, LinkLostError
from flight.params import DriverParams
from flight.report import Outcome
from flight.transport import EventKind
from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports
from sim_backend.mavlink.bridge import run_mavlink_bridge
from trajectories.pieces import Piece, PiecewisePolynomial, hold_piece
from trajectories.trajectory_set import TrajectorySet
from transformars.swarmfile import load_swarm
from transformars.vehicle_links import mavlink as C

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

PAIR = str(Path(__file__).parent / "data" / "mav_pair.yaml")


# ---------------------------------------------------------------------- helpers


class Observer:
    """A Zenoh peer on the SITL's key space recording its state batches and the commands the
    bridge publishes (to compare what went in on MAVLink with what the SITL got)."""

    def __init__(self, endpoint: str, swarm_name: str) -> None:
        import zenoh

        from sim_backend.server import zenoh_config

        self.session = zenoh.open(zenoh_config((), (endpoint,), None, default_listen=()))
        self.lock = threading.Lock()
        self.batches: list[P.StateBatch] = []
        self.commands: list[tuple[str, object]] = []
        self._subs = [
            self.session.declare_subscriber(P.states_key(swarm_name), self._on_state),
            self.session.declare_subscriber(P.unit_cmd_key(swarm_name, "*"), self._on_cmd),
        ]

    def _on_state(self, sample: object) -> None:
        msg = P.decode(sample.payload.to_bytes())
        with self.lock:
            self.batches.append(msg)

    def _on_cmd(self, sample: object) -> None:
        msg = P.decode(sample.payload.to_bytes())
        with self.lock:
            self.commands.append((P.unit_id_from_key(str(sample.key_expr)), msg))

    def latest(self) -> dict[str, P.State]:
        with self.lock:
            return {s.unit: s for s in self.batches[-1].states} if self.batches else {}

    def ever(self, unit: str, flag: P.StateFlags) -> bool:
        with self.lock:
            return any(s.unit == unit and s.flags & flag for b in self.batches
                       for s in b.states)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


@contextmanager
def sitl(swarm_path: str = PAIR, **bridge_options: object) -> Iterator[tuple]:
    """The SITL process, its MAVLink endpoints and an observer; yields (swarm, bridge,
    observer, base_port)."""
    with zenoh_sitl(swarm_path, exit_on_idle_s=None) as sim:
        ep = sim.endpoint
        swarm = load_swarm(swarm_path)
        base = free_udp_ports(len(swarm.units))
        bridge = run_mavlink_bridge(swarm, ep, base_port=base, **bridge_options)
        obs = Observer(ep, swarm.name)
        try:
            yield swarm, bridge, obs, base
        finally:
            obs.close()
            bridge.stop()


def _septic(p0: np.ndarray, p1: np.ndarray, yaw: float, T: float) -> Piece:
    c = np.zeros((4, 8))
    c[:3, 0] = p0
    c[3, 0] = yaw
    d = p1 - p0
    for k, w in ((4, 35.0), (5, -84.0), (6, 70.0), (7, -20.0)):
        c[:3, k] = w * d / T**k
    return Piece(T, c)


def hop_set(swarm: object, dx: float = 0.3, height: float = 0.5) -> TrajectorySet:
    """Every unit: start in the air above its cell, move ``dx`` along x in 2 s, hold."""
    pitch = swarm.unit_type.spacing
    trajs = {}
    for u in swarm.units:
        p0 = np.array([u.cell[0] * pitch, u.cell[1] * pitch, height]) + np.asarray(swarm.origin)
        p0[2] = height
        p1 = p0 + np.array([dx, 0.0, 0.0])
        trajs[u.id] = PiecewisePolynomial.from_pieces(
            [hold_piece([*p0, 0.0], 0.5), _septic(p0, p1, 0.0, 2.0),
             hold_piece([*p1, 0.0], 0.5)])
    return TrajectorySet(trajs, {})


TOLERANT_LINK = {"link_timeout_s": 5.0, "ack_timeout_s": 1.0}
"""For flights whose subject is not the link's loss: ten times the transport's 0.5 s lost-link
silence and four times its 0.25 s wait for an acknowledgement, hang guards, so that a test
process the loaded machine holds back for a moment does not end them (the tests of a lost or
silent unit keep the defaults)."""


def _connect(swarm: object, base: int, **kw: object) -> MavlinkTransport:
    tr = create_transport(swarm, base_port=base, **kw)
    tr.connect(timeout_s=10.0)
    return tr


# ---------------------------------------------------------------------- pure parts


def test_enu_ned_round_trip_and_known_values() -> None:
    rng = np.random.default_rng(1)
    v = rng.normal(size=(100, 3))
    assert np.allclose(C.ned_to_enu(C.enu_to_ned(v)), v)
    assert np.allclose(C.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])  # east, north, up
    assert C.yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)  # facing east
    assert C.yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)  # facing north
    for yaw in rng.uniform(-math.pi, math.pi, 50):
        back = C.yaw_ned_to_enu(C.yaw_enu_to_ned(yaw))
        assert math.isclose(math.cos(back - yaw), 1.0, abs_tol=1e-12)


def test_px4_modes_dock_masks_and_sim_texts() -> None:
    for name in C.PX4_MODES:
        assert C.px4_mode_name(C.px4_custom_mode(name)) == name
    assert C.px4_custom_mode("offboard") == 6 << 16
    idx = [0, 3, 23, 24, 100, 143]
    assert C.unit_mask_indices(C.unit_mask_params(idx)) == idx
    text = C.format_sim_event("collision", ("u1", "u2"), "footprints overlap")
    assert C.parse_sim_event(text) == ("collision", ("u1", "u2"), "footprints overlap")
    assert C.parse_sim_event("Failsafe: landing") is None


def test_uri_checks_and_defaults() -> None:
    swarm = load_swarm(PAIR)
    tr = create_transport(swarm, base_port=15000)
    assert tr.uris == {"a": "udpout:127.0.0.1:15000", "b": "udpout:127.0.0.1:15001"}
    for ok in ("udpin:0.0.0.0:14550", "tcp:127.0.0.1:5760", "serial:/dev/ttyUSB0:57600",
               "/dev/ttyACM0", "COM3"):
        assert check_uri(ok) == ok
    with pytest.raises(ValueError, match="not a MAVLink address"):
        check_uri("radio://0/80/2M/E7E7E7E701")
    from transformars.errors import SwarmFileError

    with pytest.raises(SwarmFileError, match="unit b"):
        create_transport(swarm, uris={"b": "udp://127.0.0.1:19850"})


def test_goto_source_is_rest_to_rest() -> None:
    src = goto_source([0, 0, 1], 0.0, [1, 2, 1], 1.0, 2.0, t0=10.0)
    a, m, b = src.sample(10.0), src.sample(11.0), src.sample(12.0)
    assert np.allclose(a.pos, [0, 0, 1]) and np.allclose(a.vel, 0) and np.allclose(a.acc, 0)
    assert np.allclose(b.pos, [1, 2, 1]) and np.allclose(b.vel, 0)
    assert np.allclose(m.pos, [0.5, 1.0, 1.0]) and b.yaw == pytest.approx(1.0)
    # velocity is the derivative of position
    h = 1e-5
    fd = (src.sample(10.7 + h).pos - src.sample(10.7 - h).pos) / (2 * h)
    assert np.allclose(src.sample(10.7).vel, fd, atol=1e-6)


def test_brake_source_stops_a_moving_setpoint_smoothly_within_its_limits() -> None:
    # a setpoint at 0.8 m/s, accelerating at 1 m/s^2 (the swarm limits) half along it
    sp = Setpoint(np.array([1.0, 2.0, 1.0]), np.array([0.8, 0.0, 0.0]),
                  np.array([0.5, 0.5, 0.0]), 0.3)
    src = brake_source(sp, t0=10.0)
    a = src.sample(10.0)  # continuous with the setpoint: no velocity step
    assert np.allclose(a.pos, sp.pos) and np.allclose(a.vel, sp.vel)
    assert np.allclose(a.acc, sp.acc)
    ts = np.linspace(10.0, src.end_time, 400)
    acc = np.array([src.sample(t).acc for t in ts])
    # sampled at 400 points the limits hold to ruckig's float rounding (1e-6 relative)
    assert np.max(np.linalg.norm(acc, axis=1)) <= HOLD_ACCELERATION * (1 + 1e-6)
    # the acceleration is piecewise linear: a difference quotient is a mean of the jerks
    jerk = np.diff(acc, axis=0) / np.diff(ts)[:, None]
    assert np.max(np.linalg.norm(jerk, axis=1)) <= HOLD_JERK * (1 + 1e-6)
    end = src.sample(src.end_time + 1.0)  # then it holds where it stopped, at rest
    assert np.allclose(end.vel, 0) and np.allclose(end.acc, 0)
    assert np.allclose(end.pos, src.sample(src.end_time).pos) and end.yaw == pytest.approx(0.3)
    assert 0.0 < end.pos[0] - 1.0 < 0.8  # it went on, and stopped within a metre
    rest = brake_source(Setpoint(np.zeros(3), np.zeros(3), np.zeros(3), 0.0), t0=3.0)
    assert np.allclose(rest.sample(3.5).pos, 0) and np.allclose(rest.sample(3.5).vel, 0)


# ---------------------------------------------------------------------- endpoints


@pytest.mark.integration
def test_endpoint_speaks_px4_mavlink_to_plain_pymavlink() -> None:
    with sitl() as (swarm, bridge, obs, base):
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base + 1}", source_system=255,
                                          source_component=190, dialect="common")
        try:
            got: dict[str, object] = {}

            def heard_all() -> bool:
                conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                m = conn.recv_match(blocking=True, timeout=0.2)
                while m is not None:
                    if m.get_type() in ("HEARTBEAT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE",
                                        "NAMED_VALUE_INT"):
                        got[m.get_type()] = m
                    m = conn.recv_match(blocking=False)
                return len(got) >= 4

            poll_until(heard_all, 10.0, "the four message types", interval_s=0.0)
            hb = got["HEARTBEAT"]
            assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
            assert hb.get_srcSystem() == 2  # unit k is system k + 1
            assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            lp = got["LOCAL_POSITION_NED"]
            assert poll_until(lambda: "b" in obs.latest())
            sitl_b = obs.latest()["b"]
            assert (lp.x, lp.y, lp.z) == pytest.approx(
                (sitl_b.pos[1], sitl_b.pos[0], -sitl_b.pos[2]), abs=1e-5)
            assert got["EXTENDED_SYS_STATE"].landed_state == \
                mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND

            def ack(cmd: int, *params: float) -> int:
                for attempt in range(5):
                    conn.mav.command_long_send(2, 1, cmd, attempt, *params)
                    m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                    if m is not None and m.command == cmd:
                        return int(m.result)
                raise AssertionError(f"no COMMAND_ACK for {cmd}")

            R = mavutil.mavlink
            # offboard needs a setpoint stream first, as on PX4
            assert ack(R.MAV_CMD_DO_SET_MODE, 1, 6, 0, 0, 0, 0, 0) == \
                R.MAV_RESULT_TEMPORARILY_REJECTED
            assert ack(R.MAV_CMD_DO_FENCE_ENABLE, 1, 0, 0, 0, 0, 0, 0) == R.MAV_RESULT_UNSUPPORTED
            # a reposition on the ground: refused, as PX4 refuses it when not flying
            assert ack(R.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 0, 0, 0) == R.MAV_RESULT_DENIED
            # take-off before arming: the SITL refuses, the vehicle says DENIED
            assert ack(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 1.0) == R.MAV_RESULT_DENIED
            assert ack(R.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0) == \
                R.MAV_RESULT_ACCEPTED
            conn.mav.param_set_send(2, 1, b"MPC_TKO_SPEED", 0.8, R.MAV_PARAM_TYPE_REAL32)
            pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
            assert pv is not None and pv.param_id == "MPC_TKO_SPEED"
            assert pv.param_value == pytest.approx(0.8)
            assert poll_until(lambda: any(u == "b" and isinstance(m, P.Arm) and m.armed
                                           for u, m in obs.commands))
            # a retransmission (confirmation 1) is answered again but not carried out twice
            conn.mav.command_long_send(2, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, 0, 0, 0, 0,
                                       0, 0)
            again = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            assert again is not None and again.result == R.MAV_RESULT_ACCEPTED
            assert bridge.stats["b"].duplicates == 1
            assert sum(1 for u, m in obs.commands if u == "b" and isinstance(m, P.Arm)) == 1
            assert not [m for u, m in obs.commands if u == "a"]  # nothing for the other unit
            # a temporary refusal is decided anew on retransmission: once a setpoint came,
            # the same offboard request (confirmation 1) is accepted
            assert ack(R.MAV_CMD_DO_SET_MODE, 1, 6, 0, 0, 0, 0, 0) == \
                R.MAV_RESULT_TEMPORARILY_REJECTED
            conn.mav.set_position_target_local_ned_send(0, 2, 1, 1, 2048, 0, 0, -0.5, 0, 0, 0,
                                                        0, 0, 0, 0, 0)
            assert poll_until(lambda: bridge.stats["b"].setpoints >= 1)
            conn.mav.command_long_send(2, 1, R.MAV_CMD_DO_SET_MODE, 1, 1, 6, 0, 0, 0, 0, 0)
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            assert m is not None and m.result == R.MAV_RESULT_ACCEPTED
        finally:
            conn.close()


@pytest.mark.integration
def test_arm_takeoff_setpoints_land_with_acks() -> None:
    remote = free_udp_ports(2)
    with sitl(tcp=True, remote_base_port=remote) as (swarm, bridge, obs, base):
        # unit a over TCP, unit b with this side listening (udpin:), as a PX4 SITL talks
        uris = {"a": f"tcp:127.0.0.1:{base}", "b": f"udpin:127.0.0.1:{remote + 1}"}
        tr = _connect(swarm, base, uris=uris, **TOLERANT_LINK)
        assert tr.uris == uris
        try:
            with pytest.raises(CommandRejectedError, match=r"a \(MAV_RESULT_DENIED\)"):
                tr.takeoff(["a"], 0.5, 1.0)  # not armed: refused, and said so
            tr.arm(["a", "b"])
            t0 = tr.time()
            tr.takeoff(["a", "b"], 0.6, 1.5)
            tr.wait_until(t0 + 2.5)
            st = tr.states()
            assert all(st[u].flying for u in "ab")
            assert [st[u].position[2] for u in "ab"] == pytest.approx([0.6, 0.6], abs=0.02)
            # a go-to streamed as SET_POSITION_TARGET_LOCAL_NED arrives in ENU at the SITL
            goal = st["a"].position + np.array([0.2, -0.1, 0.1])
            goal_b = st["b"].position + np.array([0.2, -0.1, 0.1])
            tr.go_to(["a"], goal, 0.3, 1.0)
            tr.go_to(["b"], goal_b, 0.3, 1.0)
            tr.wait_until(tr.time() + 2.0)
            sps = [m for u, m in obs.commands if u == "a" and isinstance(m, P.Setpoint)]
            assert len(sps) > 20
            last = sps[-1]
            assert last.pos == pytest.approx(tuple(goal), abs=1e-5)
            assert last.yaw == pytest.approx(0.3, abs=1e-5)
            assert last.vel == pytest.approx((0, 0, 0), abs=1e-5)
            moving = sps[len(sps) // 3]
            assert np.linalg.norm(moving.vel) > 0.01  # velocity feed-forward is streamed
            assert poll_until(lambda: tr.states()["a"].mode == "offboard")  # 1 Hz heartbeat
            # one docked body: its centre goes to the goals' centre, it turns to yaw 0.3 rad
            def arrived() -> bool:
                st = tr.states()
                centre = (st["a"].position + st["b"].position) / 2
                return bool(np.linalg.norm(centre - (goal + goal_b) / 2) < 0.03
                            and abs(st["a"].yaw - 0.3) < 0.03)

            assert poll_until(arrived)
            sent = tr.setpoints_sent()
            assert sent["a"] >= len(sps)
            tr.land(["a", "b"], 0.0, 1.5)
            tr.wait_until(tr.time() + 1.5)
            assert poll_until(lambda: not any(s.flying for s in tr.states().values()))
            tr.arm(["a", "b"], False)  # acknowledged: the SITL has applied it
            assert poll_until(lambda: not obs.latest()["a"].flags & P.StateFlags.ARMED)
            assert not [e for e in tr.poll_events() if e.kind in (
                EventKind.CRASH, EventKind.COLLISION, EventKind.LINK_LOST)]
        finally:
            tr.close()


@pytest.mark.integration
def test_a_stop_at_speed_brakes_the_streamed_setpoints_smoothly_to_rest() -> None:
    # the pair (one docked body, rigid physics) is stopped in the middle of a 1 m go-to
    # (about 1 m/s): the setpoints the SITL receives brake from that speed within the hold's
    # limits and end at rest, ahead of where the stop was called; the body stays level
    with zenoh_sitl(PAIR, exit_on_idle_s=None, extra_args=("--physics", "rigid")) as sim:
        swarm = load_swarm(PAIR)
        base = free_udp_ports(len(swarm.units))
        bridge = run_mavlink_bridge(swarm, sim.endpoint, base_port=base)
        obs = Observer(sim.endpoint, swarm.name)
        tr = _connect(swarm, base, **TOLERANT_LINK)
        try:
            tr.arm(["a", "b"])
            tr.takeoff(["a", "b"], 0.6, 1.5)
            tr.wait_until(tr.time() + 2.5)
            st = tr.states()
            for u in "ab":
                tr.go_to([u], st[u].position + np.array([1.0, 0.0, 0.0]), 0.0, 2.0)
            tr.wait_until(tr.time() + 1.0)  # mid-way: the go-to's top speed
            with obs.lock:
                n0 = len(obs.commands)
            x_stop = tr.states()["a"].position[0]
            tr.stop(["a", "b"])
            tr.wait_until(tr.time() + 2.5)
            assert poll_until(lambda: float(np.linalg.norm(tr.states()["a"].velocity)) < 0.05)
            st = tr.states()
            assert all(st[u].flying for u in "ab")
            assert max(abs(st[u].roll) + abs(st[u].pitch) for u in "ab") < 0.05
            with obs.lock:
                sps = [m for u, m in obs.commands[n0:] if u == "a" and isinstance(m, P.Setpoint)]
            assert not [e for e in tr.poll_events() if e.kind in (
                EventKind.CRASH, EventKind.COLLISION, EventKind.LINK_LOST)]
        finally:
            tr.close()
            obs.close()
            bridge.stop()
    assert len(sps) > 20
    speed = np.array([np.linalg.norm(m.vel) for m in sps])
    # no velocity step: the first setpoints after the stop still carry the go-to's speed
    assert speed[0] > 0.5
    # then they only slow down (float32 on the wire: 1e-5), within the hold's acceleration
    assert np.all(np.diff(speed) <= 1e-5)
    assert max(np.linalg.norm(m.acc) for m in sps) <= HOLD_ACCELERATION + 1e-5
    last = sps[-1]
    assert np.allclose(last.vel, 0, atol=1e-5) and np.allclose(last.acc, 0, atol=1e-5)
    assert last.pos[0] > x_stop + 0.05  # braked ahead of where the stop was called


@pytest.mark.integration
def test_unit_not_answering_at_start_is_named_and_nothing_takes_off() -> None:
    # through the command line: python -m sim_backend.mavlink ... --silence b@0
    from sim_backend.mavlink.launch import start_mavlink_sitl

    swarm = load_swarm(PAIR)
    with start_mavlink_sitl(PAIR, 2, bridge_args=["--silence", "b@0"]) as sim:
        obs = Observer(sim.endpoint, swarm.name)
        try:
            base = sim.base_port
            tr = create_transport(swarm, base_port=base)
            with pytest.raises(LinkLostError) as exc:
                tr.connect(timeout_s=2.0)
            msg = str(exc.value)
            assert f"b (udpout:127.0.0.1:{base + 1})" in msg and "a (" not in msg
            assert "nothing was armed" in msg
            with pytest.raises(LinkLostError):
                tr.arm(["a"])  # closed: no command can go out
            assert poll_until(lambda: len(obs.latest()) == 2)
            assert not obs.ever("a", P.StateFlags.ARMED)
            assert not obs.ever("b", P.StateFlags.ARMED)
            assert not obs.ever("a", P.StateFlags.AIRBORNE)
            assert not [m for _, m in obs.commands if not isinstance(m, P.Setpoint)]
        finally:
            obs.close()


@pytest.mark.integration
def test_unit_lost_before_take_off_is_named_and_nothing_takes_off() -> None:
    with sitl() as (swarm, bridge, obs, base):
        tr = _connect(swarm, base)
        try:
            bridge.silence("b")
            assert poll_until(lambda: tr.lost_units() == ("b",))
            report = execute(tr, hop_set(swarm), DriverParams(settle_timeout_s=2.0))
        finally:
            tr.close()
        why = f"{report.outcome}: {report.reason}"
        assert not report.ok and "b (udpout:" in report.reason, why
        assert not obs.ever("a", P.StateFlags.ARMED), why  # refused before anything was sent
        assert not obs.ever("a", P.StateFlags.AIRBORNE) and not obs.ever("b", P.StateFlags.AIRBORNE)
        assert not [m for _, m in obs.commands if isinstance(m, (P.Arm, P.Takeoff))]


@pytest.mark.integration
def test_vehicles_land_on_their_own_when_the_flight_side_goes_away() -> None:
    with sitl() as (swarm, bridge, obs, base):
        tr = _connect(swarm, base)
        tr.arm(["a", "b"])
        tr.takeoff(["a", "b"], 0.5, 0.6)
        tr.wait_until(tr.time() + 1.0)
        tr.stop(["a", "b"])  # offboard, holding: the setpoint stream is what keeps them up
        tr.wait_until(tr.time() + 0.3)
        assert all(s.flying for s in tr.states().values())
        tr.close()  # as if the flight process died: no setpoint, no heartbeat any more
        assert poll_until(lambda: all(
            not s.flags & P.StateFlags.AIRBORNE and not s.flags & P.StateFlags.ARMED
            for s in obs.latest().values()), 20.0)
        for u in "ab":  # PX4's offboard loss: hold, then land (then disarm), by the vehicle
            seq = [type(m).__name__ for v, m in obs.commands if v == u and
                   isinstance(m, (P.Stop, P.Land, P.Arm))]
            assert seq[-3:] == ["Stop", "Land", "Arm"], seq


@pytest.mark.integration
def test_endpoint_command_line_rejects_bad_options() -> None:
    for args, text in ((["--silence", "nobody@1"], "nobody"), (["--loss", "1.5"], "loss"),
                       (["--param", "NO_SUCH_PARAM=1"], "NO_SUCH_PARAM"),
                       (["--param", "COM_OF_LOSS_T"], "NAME=VALUE"),
                       (["--param", "COM_OF_LOSS_T=nan"], "finite")):
        res = subprocess.run([sys.executable, "-m", "sim_backend.mavlink", PAIR, "--connect",
                              "tcp/127.0.0.1:9", *args], capture_output=True, text=True,
                             timeout=60)
        assert res.returncode == 2, res.stderr
        assert text in res.stderr and "Traceback" not in res.stderr


def test_param_option_sets_vehicle_parameters_at_start() -> None:
    import argparse

    from sim_backend.mavlink.cli import add_options

    parser = argparse.ArgumentParser()
    add_options(parser, prefix="mavlink-")
    args = parser.parse_args(["--mavlink-param", "com_of_loss_t=5",
                              "--mavlink-param", "COM_DL_LOSS_T=15"])
    assert dict(args.mav_params) == {"COM_OF_LOSS_T": 5.0, "COM_DL_LOSS_T": 15.0}


@pytest.mark.integration
def test_a_parameter_set_at_start_is_what_the_vehicle_reports() -> None:
    with sitl(params={"COM_OF_LOSS_T": 5.0}) as (swarm, bridge, obs, base):
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{base}", source_system=255)
        try:
            conn.mav.heartbeat_send(6, 8, 0, 0, 4)
            conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
            pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5.0)
            assert pv is not None and pv.param_id == "COM_OF_LOSS_T"
            assert pv.param_value == pytest.approx(5.0)
        finally:
            conn.close()


def _fly_hop(swarm: object, base: int, **params: object) -> tuple:
    tr = _connect(swarm, base, **TOLERANT_LINK)
    try:
        report = execute(tr, hop_set(swarm), DriverParams(**params))
        return report, tr.round_trip_s(), tr
    finally:
        tr.close()


@pytest.mark.integration
def test_ten_percent_packet_loss_still_flies() -> None:
    with sitl(loss=0.10, seed=3) as (swarm, bridge, obs, base):
        report, _, _ = _fly_hop(swarm, base, target_tolerance_m=0.02)
        dropped = sum(s.rx_dropped + s.tx_dropped for s in bridge.stats.values())
        assert dropped > 50  # the loss really happened, both ways
        assert sum(s.rx_dropped for s in bridge.stats.values()) > 0
        assert sum(s.tx_dropped for s in bridge.stats.values()) > 0
        if report.ok:
            assert report.outcome is Outcome.COMPLETED
            assert report.target_error <= 0.02
        else:  # allowed: a safe stop with a clear reason, every unit down
            assert report.outcome is Outcome.FAILSAFE and report.reason, report.reason
            assert not any(s.flags & P.StateFlags.AIRBORNE for s in obs.latest().values())


@pytest.mark.integration
def test_hundred_ms_latency_still_flies() -> None:
    with sitl(latency_s=0.1) as (swarm, bridge, obs, base):
        report, rtt, _ = _fly_hop(swarm, base, target_tolerance_m=0.02)
        assert all(r >= 0.2 for r in rtt.values())  # TIMESYNC saw both 100 ms legs
        assert report.ok, f"{report.reason}; {[e.to_dict() for e in report.events]}"
        assert report.target_error <= 0.02
        assert report.max_tracking_error < 0.25


@pytest.mark.integration
def test_unit_going_silent_mid_flight_triggers_the_failsafe() -> None:
    # unit a's endpoint goes silent 4 s of SITL time after start: during the move
    with sitl(silent_units={"a": 1e9}) as (swarm, bridge, obs, base):
        tr = _connect(swarm, base)
        try:
            def silence_later() -> None:
                while tr.time() < 4.5 and tr.link_status().value == "up":
                    time.sleep(0.02)
                bridge.silence("a")

            threading.Thread(target=silence_later, daemon=True).start()
            report = execute(tr, hop_set(swarm), DriverParams(settle_timeout_s=2.0))
        finally:
            tr.close()
        why = f"{report.outcome}: {report.reason}; events {[e.to_dict() for e in report.events]}"
        assert not report.ok, why
        assert report.outcome is Outcome.FAILSAFE, why
        # the transport's own detection (it measured the silence) names the silent unit only
        lost = [e for e in report.events
                if e.kind is EventKind.HEARTBEAT_LOST and "silence_s" in e.data]
        assert lost and lost[0].units == ("a",), why
        assert lost[0].data["silence_s"] >= 0.5
        assert any(e.kind is EventKind.FAILSAFE for e in report.events), why
        # the silent vehicle fails safe on its own (offboard loss: hold, then land) and the
        # rest is landed by the flight driver: nobody stays in the air
        poll_until(lambda: not any(s.flags & P.StateFlags.AIRBORNE
                                   for s in obs.latest().values()), 15.0, "every unit down")
        stops = [m for u, m in obs.commands if u == "a" and isinstance(m, (P.Stop, P.Land))]
        assert stops  # the vehicle's own hold / land, sent by its endpoint


def test_each_statustext_is_sent_once_and_chunked_only_when_long() -> None:
    from pymavlink.dialects.v20 import common as mavlink2

    from sim_backend.mavlink.bridge import MavlinkBridge

    class Sink:
        def __init__(self) -> None:
            self.frames: list[bytes] = []

        def write(self, buf: bytes) -> None:
            self.frames.append(bytes(buf))

    sink = Sink()
    fake = MavlinkBridge.__new__(MavlinkBridge)  # only the text encoder is used
    fake._text_id = 0
    veh = type("V", (), {})()
    veh.mav = mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1)
    parser = mavlink2.MAVLink(None)

    def sent(text: str) -> list:
        sink.frames.clear()
        MavlinkBridge._text(fake, veh, 2, text)
        return [parser.parse_buffer(f)[0] for f in sink.frames]

    short = sent("Failsafe: offboard lost, hold")  # <= 50 bytes: one message, id 0
    assert [(m.text, m.id) for m in short] == [("Failsafe: offboard lost, hold", 0)]
    fifty = sent("x" * 50)
    assert len(fifty) == 1 and fifty[0].id == 0
    text = C.format_sim_event("collision", ("u1", "u2", "u3"),
                              "footprints of bodies 3 and 4 overlap by 0.12 m at z = 1.00 m, "
                              "relative speed 0.31 m/s")
    assert len(text) > 100
    msgs = sent(text)  # one copy, in 50-byte chunks under one non-zero id
    assert len(msgs) == math.ceil(len(text) / 50) and len({m.id for m in msgs}) == 1
    assert msgs[0].id != 0 and [m.chunk_seq for m in msgs] == list(range(len(msgs)))
    tr = MavlinkTransport(["u1"], ["udpout:127.0.0.1:9"])
    lk = tr._links["u1"]
    out = [t for t in (tr._join_chunks(lk, m) for m in msgs) if t is not None]
    assert out == [text]  # joined once by the flight side
    assert C.parse_sim_event(out[0]) == ("collision", ("u1", "u2", "u3"), text.split(": ", 1)[1])
    exact = sent("y" * 100)  # a multiple of 50: an empty chunk ends it
    assert [len(m.text) for m in exact] == [50, 50, 0]
    assert [t for t in (tr._join_chunks(lk, m) for m in exact) if t is not None] == ["y" * 100]


def _stray_mavlink_flood(ports: list, stop: threading.Event, counts: dict) -> None:
    """A stray sender to every vehicle: random bytes, oversized datagrams, well-formed frames
    with NaN setpoints and arm/land commands, at most about 10,000 datagrams a second."""
    import random

    rng = random.Random(9)
    from pymavlink.dialects.v20 import common as mav2

    enc = mav2.MAVLink(None, srcSystem=200, srcComponent=1)
    nan = float("nan")
    frames = [
        enc.set_position_target_local_ned_encode(0, 1, 1, 1, 0, nan, nan, nan, nan, nan, nan,
                                                 nan, nan, nan, nan, 0).pack(enc),
        enc.command_long_encode(1, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc),  # land
        enc.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(enc),  # kill
    ]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setblocking(False)
        while not stop.is_set():
            for k in range(100):
                if k % 3 == 0:
                    data = frames[k % len(frames)]
                elif k % 25 == 1:
                    data = rng.randbytes(60_000)
                else:
                    data = rng.randbytes(rng.randrange(0, 300))
                try:
                    s.sendto(data, ("127.0.0.1", ports[k % len(ports)]))
                    counts["sent"] += 1
                except OSError:
                    pass
            try:
                while True:
                    s.recv(4096)
                    counts["replies"] += 1
            except OSError:
                pass
            time.sleep(0.01)


@pytest.mark.integration
def test_a_stray_flood_leaves_the_flight_and_its_telemetry_alone() -> None:
    with sitl() as (swarm, bridge, obs, base):
        tr = _connect(swarm, base, **TOLERANT_LINK)  # the owner: it spoke first
        counts = {"sent": 0, "replies": 0}
        stop = threading.Event()
        ports = [base + k for k in range(len(swarm.units))]
        flood = threading.Thread(target=_stray_mavlink_flood, args=(ports, stop, counts),
                                 daemon=True)
        flood.start()
        try:
            report = execute(tr, hop_set(swarm), DriverParams(target_tolerance_m=0.02))
        finally:
            stop.set()
            flood.join()
            tr.close()
        assert counts["sent"] > 1000
        # margin-based: the flight reaches its target as a clean one does (tolerance 2 cm)
        assert report.ok and report.outcome is Outcome.COMPLETED, report.reason
        assert report.target_error <= 0.02
        assert counts["replies"] == 0  # no telemetry or ack went to the stray sender
        stats = bridge.stats.values()
        assert sum(s.foreign for s in stats) > 0.9 * counts["sent"] - 100
