"""Crazyswarm2 scripts without ROS: the configuration (crazyflies.yaml v3 and v1, swarm files
with independent vehicles), ``uav_trajectory`` on the project's pieces, and Crazyswarm2's own
examples (tests/data/crazyswarm2_examples, only their imports changed) run by
``transformars run`` on the SITL (lock-step) and through cflib against the emulated
Crazyflies, judged from LOG.csv against what each script commands (tests/crazyswarm_judge)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from crazyswarm_judge import EXAMPLES, checks_for, judge, unit_tracks

from flight.crazyswarm.config import load_config, robot_number
from flight.crazyswarm.swarm import settings_from_env
from flight.crazyswarm.uav_trajectory import Trajectory, body_rates
from trajectories.csv_format import read_csv
from transformars.errors import SwarmFileError, UnsupportedError
from transformars.swarmfile import load_swarm, swarm_to_dict
from transformars.vehicle_links.crtp import PmState, SupervisorInfo

HERE = os.path.dirname(__file__)
DATA = os.path.join(HERE, "data")
EXDIR = os.path.join(DATA, "crazyswarm2_examples")
PAIR = os.path.join(DATA, "crazyflies_pair.yaml")
PAIR_UDP = os.path.join(DATA, "crazyflies_pair_udp.yaml")
FIG8 = os.path.join(EXDIR, "data", "figure8.csv")


def write(tmp_path: object, name: str, text: str) -> str:
    path = os.path.join(str(tmp_path), name)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(textwrap.dedent(text))
    return path


# ------------------------------------------------------------------ configuration


def test_crazyflies_yaml_v3_keeps_the_enabled_robots_in_file_order() -> None:
    cfg = load_config(PAIR)
    assert [r.name for r in cfg.robots] == ["cf231", "cf5"]  # cf6 is not enabled
    assert cfg.robots[1].initial_position.tolist() == [0.0, -0.5, 0.0]
    assert cfg.robots[0].uri == "radio://0/80/2M/E7E7E7E7E7"
    sw = cfg.swarm
    assert sw.independent and sw.ids == ("cf231", "cf5") and sw.unit_type.name == "cf21"
    assert sw.start_positions().tolist() == [[0.0, 0.0, 0.0], [0.0, -0.5, 0.0]]
    assert robot_number("cf231") == 231 and robot_number("robot") is None


def test_crazyswarm_v1_file_and_a_swarm_file(tmp_path: object) -> None:
    v1 = write(tmp_path, "v1.yaml", """\
        crazyflies:
          - {id: 1, channel: 100, initialPosition: [1.5, 1.5, 0.0], type: default}
          - {id: 12, channel: 90, initialPosition: [-1.0, 0.5, 0.0], type: default}
        """)
    cfg = load_config(v1)
    assert [(r.name, r.uri) for r in cfg.robots] == [
        ("cf1", "radio://0/100/2M/E7E7E7E701"), ("cf12", "radio://0/90/2M/E7E7E7E70C")]
    mars = load_config(os.path.join(DATA, "cf_trio_udp.yaml"))
    assert not mars.swarm.independent
    spacing = mars.swarm.unit_type.spacing
    assert [r.initial_position[0] for r in mars.robots] == pytest.approx(
        [0.0, spacing, 2 * spacing])


@pytest.mark.parametrize("text, says", [
    ("fileversion: 3\nrobots: {cf1: {enabled: true, uri: radio://0/80/2M/E7E7E7E701}}\n",
     "robots.cf1.initial_position"),
    ("fileversion: 2\nrobots: {}\n", "fileversion"),
    ("fileversion: 3\nrobots: {cf1: {enabled: false, initial_position: [0, 0, 0]}}\n",
     "no enabled robot"),
    ("crazyflies: [{id: 300, initialPosition: [0, 0, 0]}]\n", "crazyflies[0].id"),
    ("hello: 1\n", "robots (Crazyswarm2) or crazyflies"),
])
def test_a_bad_configuration_names_the_file_and_field(tmp_path: object, text: str,
                                                       says: str) -> None:
    path = write(tmp_path, "bad.yaml", text)
    with pytest.raises(SwarmFileError) as err:
        load_config(path)
    assert path in str(err.value) and says in str(err.value)


def test_a_swarm_file_of_independent_vehicles(tmp_path: object) -> None:
    path = write(tmp_path, "lab.yaml", """\
        unit_type: cf21
        units:
          - {id: a, position: [0.0, 0.0, 0.0]}
          - {id: b, position: [0.12, 0.05, 0.0]}
        """)
    sw = load_swarm(path)
    assert sw.independent
    assert sw.start_positions()[1].tolist() == [0.12, 0.05, 0.0]
    # placeholder cells adjacent to no other unit's: the SITL makes each its own body
    assert abs(sw.units[0].cell[0] - sw.units[1].cell[0]) > 1
    # round trip through a swarm file (what the SITL is served)
    back = write(tmp_path, "back.yaml", __import__("yaml").safe_dump(swarm_to_dict(sw)))
    assert load_swarm(back).start_positions().tolist() == sw.start_positions().tolist()
    from transformars.planner import plan_swarm

    with pytest.raises(UnsupportedError, match="independent vehicles"):
        plan_swarm(sw)
    mixed = write(tmp_path, "mixed.yaml", """\
        unit_type: cf21
        units:
          - {id: a, position: [0.0, 0.0, 0.0]}
          - {id: b, cell: [1, 0]}
        """)
    with pytest.raises(SwarmFileError, match="units\\[1\\]"):
        load_swarm(mixed)


def test_settings_come_from_the_environment() -> None:
    s = settings_from_env({"TRANSFORMARS_CRAZYFLIES": PAIR})
    assert (s.backend, s.speed, s.lockstep, s.log) == ("sim", 1.0, False, None)
    s = settings_from_env({"TRANSFORMARS_CRAZYFLIES": PAIR, "TRANSFORMARS_BACKEND": "cflib",
                           "TRANSFORMARS_SPEED": "2.5", "TRANSFORMARS_LOCKSTEP": "1",
                           "TRANSFORMARS_LOG": "/tmp/x.csv"})
    assert (s.backend, s.speed, s.lockstep, s.log) == ("cflib", 2.5, True, "/tmp/x.csv")
    for bad in ({}, {"TRANSFORMARS_CRAZYFLIES": PAIR, "TRANSFORMARS_SPEED": "fast"},
                {"TRANSFORMARS_CRAZYFLIES": PAIR, "TRANSFORMARS_SPEED": "-1"}):
        with pytest.raises(SwarmFileError):
            settings_from_env(bad)


def test_firmware_params_merge_all_then_the_type_then_the_robot(tmp_path: object) -> None:
    path = write(tmp_path, "params.yaml", """\
        fileversion: 3
        robots:
          cf1: {enabled: true, initial_position: [0, 0, 0], type: cf21,
                firmware_params: {ring: {effect: 16}}}
          cf2: {enabled: true, initial_position: [0.5, 0, 0], type: other}
        robot_types:
          cf21: {firmware_params: {ring: {effect: 7, solidRed: 255}}}
          other: {big_quad: false}
        all:
          firmware_params:
            ring: {effect: 6}
            stabilizer: {estimator: 2}
            locSrv: {extPosStdDev: 1e-3}
        """)
    cf1, cf2 = load_config(path).robots
    # 1e-3 is a string to YAML 1.1 and a number to Crazyswarm2's reader (yaml-cpp)
    assert cf1.firmware_params == {"ring.effect": 16.0, "ring.solidRed": 255.0,
                                   "stabilizer.estimator": 2.0, "locSrv.extPosStdDev": 1e-3}
    assert cf2.firmware_params == {"ring.effect": 6.0, "stabilizer.estimator": 2.0,
                                   "locSrv.extPosStdDev": 1e-3}
    bad = write(tmp_path, "bad.yaml", """\
        fileversion: 3
        robots: {cf1: {initial_position: [0, 0, 0], firmware_params: {ring: {effect: red}}}}
        """)
    with pytest.raises(SwarmFileError, match="robots.cf1.firmware_params.ring.effect"):
        load_config(bad)


# ------------------------------------------------------------------ uav_trajectory


def test_trajectory_evaluates_the_projects_pieces() -> None:
    traj = Trajectory()
    traj.loadcsv(FIG8)  # Crazyswarm's CSV: rows end with a comma
    pp = read_csv(FIG8)
    assert traj.n_pieces() == len(pp.pieces) == 10
    assert traj.duration == pytest.approx(pp.duration)
    for t in (0.0, 1.3, 4.0, traj.duration):
        e = traj.eval(t)
        assert e.pos == pytest.approx(pp.evaluate(t)[:3], abs=1e-12)
        assert e.vel == pytest.approx(pp.evaluate(t, 1)[:3], abs=1e-12)
        assert e.acc == pytest.approx(pp.evaluate(t, 2)[:3], abs=1e-12)


def test_body_rates_turn_the_thrust_axis_as_the_trajectory_does() -> None:
    assert body_rates(np.zeros(3), np.zeros(3), 0.3, 0.0) == pytest.approx(np.zeros(3))
    traj = Trajectory()
    traj.loadcsv(FIG8)

    def axes(t: float) -> np.ndarray:  # rotation (x_b, y_b, z_b as columns), yaw = 0 here
        e = traj.eval(t)
        zb = e.acc + [0, 0, 9.81]
        zb = zb / np.linalg.norm(zb)
        yb = np.cross(zb, [math.cos(e.yaw), math.sin(e.yaw), 0.0])
        yb /= np.linalg.norm(yb)
        return np.stack([np.cross(yb, zb), yb, zb], axis=1)

    h = 1e-5
    for t in (0.7, 2.2, 5.1):
        r = axes(t)
        dz = (axes(t + h)[:, 2] - axes(t - h)[:, 2]) / (2 * h)
        w_world = r @ traj.eval(t).omega
        # dz_b/dt = omega x z_b (central differences: O(h^2), well inside 1e-6)
        assert dz == pytest.approx(np.cross(w_world, r[:, 2]), abs=1e-6)


def test_the_dry_run_of_a_start_finds_the_closest_approach() -> None:
    from flight.crazyswarm.separation import closest_approach
    from trajectories.pieces import Piece, PiecewisePolynomial

    def line(x0: float, vx: float) -> PiecewisePolynomial:  # x = x0 + vx t for 2 s
        c = np.zeros((4, 8))
        c[0, :2] = (x0, vx)
        return PiecewisePolynomial((Piece(2.0, c),))

    trajs = {"a": line(0.0, 0.5), "b": line(1.0, -0.5)}
    offsets = {"a": np.zeros(3), "b": np.array([0.0, 0.1, 0.0])}
    near = closest_approach(trajs, offsets, time_scale=2.0)
    # they meet at t = 1 s of trajectory time, 0.1 m apart (y offset); 2 s at time scale 2
    assert near.units == ("a", "b") and near.distance == pytest.approx(0.1, abs=1e-9)
    assert near.t == pytest.approx(2.0, abs=0.05)
    assert closest_approach({"a": trajs["a"]}, offsets) is None


# ------------------------------------------------------------------ the examples


def run_example(example: str, config: str, log: str, *args: str,
                timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "transformars.cli", "run", os.path.join(EXDIR, f"{example}.py"),
           "--crazyflies", config, "--log", log, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)


def check_log_rate(log: str, per_s: float = 50.0) -> None:
    for unit, (t, _) in unit_tracks(log).items():
        assert len(t) >= per_s * (t[-1] - t[0]), f"{unit}: {len(t)} samples in {t[-1]:.2f} s"


@pytest.mark.integration
@pytest.mark.lockstep
@pytest.mark.parametrize("example", EXAMPLES)
def test_example_flies_on_the_sitl(example: str, tmp_path: object) -> None:
    log = os.path.join(str(tmp_path), "LOG.csv")
    proc = run_example(example, PAIR, log, "--lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert judge(log, checks_for(example)) == []
    check_log_rate(log)


@pytest.mark.integration
@pytest.mark.parametrize("example", EXAMPLES)
def test_example_flies_through_cflib_on_emulated_crazyflies(example: str,
                                                           tmp_path: object) -> None:
    log = os.path.join(str(tmp_path), "LOG.csv")
    # the emulated Crazyflies run 2x faster than real time (cflib's clock follows them); the
    # streamed figure 8 in real time: its 30 Hz setpoints keep pace with the wall clock
    speed = "1" if example == "cmd_full_state" else "2"
    proc = run_example(example, PAIR_UDP, log, "--backend", "cflib", "--speed", speed)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # a streamed path: each sample within 5 cm of the commanded path at most 0.1 s from its
    # time (the script's clock follows the vehicles' over the link, with its jitter)
    assert judge(log, checks_for(example), jitter_s=0.1) == []
    # 100 Hz log blocks on the emulated link, which runs on the wall clock: at least 50 per
    # second of it unless the machine is slowed down; 25 holds at a 4x slow-down
    check_log_rate(log, per_s=25.0)


@pytest.mark.integration
@pytest.mark.lockstep
def test_the_other_examples_on_the_sitl(tmp_path: object) -> None:
    log = os.path.join(str(tmp_path), "LOG.csv")
    # group masks: a take-off with mask 2 moves nobody, mask 1 (both in groups 1 and 4) both
    proc = run_example("group_mask", PAIR, log, "--lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    tracks = unit_tracks(log)
    for unit, (t, p) in tracks.items():
        assert np.max(p[t <= 2.9, 2]) < 0.01, unit
        assert np.max(p[(t > 5.6) & (t < 6.0), 2]) == pytest.approx(0.5, abs=0.05), unit
    # parameters: set and read back, nothing flies
    proc = run_example("set_param", PAIR, log, "--lockstep")
    assert proc.returncode == 0 and "LED is not disabled" not in proc.stdout
    assert judge(log, [c for c in checks_for("arming")]) == []
    # swap: the two robots trade places, crossing each other (a near miss is an event only)
    proc = run_example("swap", PAIR, log, "--lockstep")
    assert proc.returncode == 0, proc.stderr[-2000:]
    tracks = unit_tracks(log)
    t1, p1 = tracks["cf5"]
    t2, p2 = tracks["cf231"]
    when = 3.5 + 3.5 + 4.4  # after swap 1 (the goTo ends 3 s after it starts)
    assert np.interp(when, t1, p1[:, 1]) == pytest.approx(0.2, abs=0.05)
    assert np.interp(when, t2, p2[:, 1]) == pytest.approx(-0.2, abs=0.05)
    # multi_trajectory uploads 32 pieces: more than a Crazyflie 2.1's 4096-byte memory holds
    proc = run_example("multi_trajectory", PAIR, log, "--lockstep")
    assert proc.returncode != 0 and "at most 31, got 32" in proc.stderr


@pytest.mark.integration
def test_transformars_run_refuses_a_bad_configuration(tmp_path: object) -> None:
    bad = write(tmp_path, "bad.yaml", "hello: 1\n")
    proc = run_example("hello_world", bad, os.path.join(str(tmp_path), "LOG.csv"))
    assert proc.returncode == 2 and "bad.yaml" in proc.stderr
    assert "Traceback" not in proc.stderr


# ------------------------------------------------------------------ status, emergency, params

LAB = """\
    fileversion: 3
    robots:
      cf1: {enabled: true, uri: URI1, initial_position: [0.0, 0.0, 0.0], type: cf21,
            firmware_params: {ring: {effect: 16}}}
      cf2: {enabled: true, uri: URI2, initial_position: [0.0, -0.5, 0.0], type: cf21}
    robot_types:
      cf21: {firmware_params: {ring: {solidRed: 100}}}
    all:
      firmware_params:
        ring: {effect: 7}
        nosuch: {param: 1}
    """
S = SupervisorInfo
READY = S.CAN_BE_ARMED | S.IS_ARMED | S.IS_AUTO_ARMED | S.CAN_FLY  # a 2.1 armed by itself


def fly_then_stop_one(swarm: object) -> None:
    """Both robots take off; cf1's emergency() stops cf1 only (Crazyswarm2: per robot)."""
    cf1, cf2 = swarm.allcfs.crazyflies
    th = swarm.timeHelper
    th.sleep(0.1)  # the arming at connection takes effect (lock-step: on the next steps)
    for cf in (cf1, cf2):
        st = cf.get_status()
        assert st["id"] == cf.name and st["supervisor"] & READY == READY, st
        assert not st["supervisor"] & (S.IS_FLYING | S.IS_LOCKED), st
        assert st["battery"] == pytest.approx(4.1, abs=1e-5)  # float32 on the link
        assert st["pm_state"] == PmState.BATTERY
    swarm.allcfs.takeoff(targetHeight=0.5, duration=1.5)
    th.sleep(3.0)
    assert cf1.get_status()["supervisor"] & S.IS_FLYING
    cf1.emergency()
    th.sleep(2.0)
    st1, st2 = cf1.get_status(), cf2.get_status()
    assert st1["supervisor"] & S.IS_LOCKED and not st1["supervisor"] & S.CAN_BE_ARMED, st1
    assert cf1.position()[2] < 0.05  # fell
    # cf2 flies on, where it was told (5 cm: hover tracking of the SITL's controller)
    assert st2["supervisor"] & S.IS_FLYING and not st2["supervisor"] & S.IS_LOCKED, st2
    assert cf2.position()[2] == pytest.approx(0.5, abs=0.05)
    cf2.land(targetHeight=0.02, duration=1.5)
    th.sleep(2.5)
    # and it lands (a hang guard of 10 s past the landing's end: a machine under load once
    # saw it still coming down here)
    for _ in range(40):
        if cf2.position()[2] < 0.05:
            break
        th.sleep(0.25)
    events = [e.to_dict() for e in swarm.transport.poll_events()]
    assert cf2.position()[2] < 0.05, (cf2.get_status(), events)


@pytest.mark.integration
@pytest.mark.lockstep
def test_status_emergency_of_one_and_firmware_params_on_the_sitl(
        tmp_path: object, caplog: pytest.LogCaptureFixture) -> None:
    from flight.crazyswarm import Crazyswarm

    path = write(tmp_path, "lab.yaml", LAB.replace("URI1", "radio://0/80/2M/E7E7E7E701")
                 .replace("URI2", "radio://0/80/2M/E7E7E7E702"))
    swarm = Crazyswarm(path, backend="sim", lockstep=True)
    try:
        cf1, cf2 = swarm.allcfs.crazyflies
        # all, then the type, then the robot (no vehicle parameters on the SITL: read back)
        assert cf1.getParam("ring.effect") == 16 and cf2.getParam("ring.effect") == 7
        assert cf1.getParam("ring.solidRed") == 100 == cf2.getParam("ring.solidRed")
        fly_then_stop_one(swarm)
    finally:
        swarm.close()


@pytest.mark.integration
def test_status_emergency_of_one_and_firmware_params_through_cflib(
        tmp_path: object, caplog: pytest.LogCaptureFixture) -> None:
    import logging

    from flight.crazyswarm import Crazyswarm

    caplog.set_level(logging.WARNING, logger="flight.cflib")
    path = write(tmp_path, "lab.yaml", LAB.replace("URI1", "udp://127.0.0.1:19850")
                 .replace("URI2", "udp://127.0.0.1:19851"))
    # 2x real time: the emulated Crazyflies' clock, which cflib's follows
    swarm = Crazyswarm(path, backend="cflib", speed=2.0)
    try:
        cf1, cf2 = swarm.allcfs.crazyflies
        # set in the emulated firmware at connection, read back through its parameter TOC
        assert cf1.getParam("ring.effect") == 16 and cf2.getParam("ring.effect") == 7
        assert cf1.getParam("ring.solidRed") == 100 == cf2.getParam("ring.solidRed")
        unknown = [r for r in caplog.records
                   if r.name == "flight.cflib" and "nosuch.param" in r.getMessage()]
        assert len(unknown) == 2  # once per robot that lacks it
        fly_then_stop_one(swarm)
    finally:
        swarm.close()


@pytest.mark.integration
@pytest.mark.lockstep
def test_streamed_setpoints_on_the_sitl_have_the_commander_watchdog() -> None:
    from flight.crazyswarm import Crazyswarm

    swarm = Crazyswarm(PAIR, backend="sim", lockstep=True)
    try:
        cf1, cf2 = swarm.allcfs.crazyflies
        th = swarm.timeHelper
        swarm.allcfs.takeoff(targetHeight=0.5, duration=1.5)
        th.sleep(2.5)
        goal = cf1.initialPosition + np.array([0.2, 0.0, 0.6])
        for _ in range(60):  # 2 s at 30 Hz
            cf1.cmdPosition(goal)
            th.sleepForRate(30.0)
        th.sleep(0.3)  # streamed setpoints stop: the last holds for now
        there = cf1.position()
        # 5 cm: the SITL's position tracking, settled (2 s at the goal)
        assert there == pytest.approx(goal, abs=0.05)
        th.sleep(1.0)  # 1.3 s without one: held where it was (a Crazyflie levels out)
        assert cf1.get_status()["mode"] == "hover"
        assert cf1.position() == pytest.approx(there, abs=0.05)
        th.sleep(1.5)  # 2.8 s: motors off at 2 s, locked, fallen (1.1 m take 0.5 s)
        st = cf1.get_status()
        assert st["supervisor"] & S.IS_LOCKED and cf1.position()[2] < 0.05, st
        events = [e for e in swarm.transport.poll_events() if "streamed setpoint" in e.detail]
        assert [e.units for e in events] == [("cf231",), ("cf231",)]
        # the other robot flies on
        assert cf2.position()[2] == pytest.approx(0.5, abs=0.05)
    finally:
        swarm.close()


@pytest.mark.integration
def test_emergency_of_one_robot_over_mavlink(tmp_path: object) -> None:
    from flight.crazyswarm import Crazyswarm

    # no uri: the SITL and its MAVLink endpoints start by themselves (PX4-like vehicles)
    path = write(tmp_path, "mav.yaml", """\
        fileversion: 3
        robots:
          cf1: {enabled: true, initial_position: [0.0, 0.0, 0.0], type: cf21}
          cf2: {enabled: true, initial_position: [0.0, -0.5, 0.0], type: cf21}
        """)
    swarm = Crazyswarm(path, backend="mavlink")
    try:
        cf1, cf2 = swarm.allcfs.crazyflies
        th = swarm.timeHelper
        swarm.allcfs.takeoff(targetHeight=0.5, duration=1.5)
        th.sleep(3.0)
        assert cf1.position()[2] == pytest.approx(0.5, abs=0.05)
        cf1.emergency()
        th.sleep(2.0)
        assert cf1.position()[2] < 0.05  # killed: it fell
        # cf2 flies on (5 cm: the SITL's hover tracking)
        assert cf2.position()[2] == pytest.approx(0.5, abs=0.05)
        st = cf2.get_status()
        # SYS_STATUS voltage_battery (the endpoints' nominal pack); no Crazyflie supervisor
        assert st["battery"] > 3.0 and st["supervisor"] is None and st["pm_state"] is None
        cf2.land(targetHeight=0.02, duration=1.5)
        th.sleep(2.5)
    finally:
        swarm.close()
