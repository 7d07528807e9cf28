"""The SITL regression: every swarm_configs file flown end to end, faster than real time.

The SITL runs as its own process (``python -m sim_backend``) and the flight side talks to it
only over Zenoh on a loopback port. The missions with faults in flight run ``transformars fly
FILE --lockstep`` through the command's entry point (:func:`transformars.cli.main`, its exit
status, ``--plot``, ``--no-recover``) in this process (``fly`` as a process of its own is
tests/test_backends_e2e.py's, tests/test_replay.py's and others'); the plain files fly
through the function that command runs (:func:`flight.pipeline.fly_prepared`, with the same
SITL options and LOG.csv writer), in this process, each file planned once for both of its
flights (point-mass and rigid-body physics); every file, the missions with faults
in flight too, flies with rigid-body physics that way. Lock-step (the
flight side's clock drives the SITL) keeps each run repeatable and independent of the load on
the machine; the SITL adds measurement noise and link latency so that the checks are not
trivially exact. Each run must land every unit within 2 cm of its target, with no crash,
collision, geofence or fail-safe event, and never hold a faulty unit in a body whose CM is not
positive.

``fly`` recovers from faults in flight by default (plain flights too: take off, reconfigure,
land, as a mission with ``hover: 0``). A swarm file whose mission injects faults in flight
(issue 7's scenarios) is flown twice: by default every fault must be recovered and the
mission resumed (exit 0, no crash or collision, no faulty unit ever in a body with CM <= 0);
with ``--no-recover`` the flight must stop safely (the fault reported, hold, every unit
landed, no crash or collision) and exit non-zero. The recovered runs also hold what each
mission file is for (``SCENARIO_CHECKS``: which faults, in which order, where the mission
ends) and draw the CM plot (``--plot``).
"""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import subprocess
from collections import defaultdict

import numpy as np
import pytest

from sim_backend.sim import SimOptions

pytestmark = pytest.mark.lockstep  # lock-step flights only

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARMS = sorted(glob.glob(os.path.join(ROOT, "swarm_configs", "*.yaml")))
BAD_KINDS = {"crash", "collision", "geofence", "failsafe", "uncontrollable", "fault",
             "link_lost", "heartbeat_lost", "rejected", "tracking_error", "dock_failed"}


def _mission_faults(path: str) -> list:
    from transformars.swarmfile import load_swarm

    mission = load_swarm(path).mission or {}
    return list(mission.get("faults") or [])


NOMINAL = [p for p in SWARMS if not _mission_faults(p)]
FAULTED = [p for p in SWARMS if _mission_faults(p)]


def _heart_on_waypoints(rep: dict, declare_delay: float) -> None:
    # a whole unit, then a rotor: the rotor fails once the first recovery is over, and both
    # resume the mission
    first, second = rep["faults"]
    assert (first["unit"], first["fault"]) == ("u4", "unit")
    assert (second["unit"], second["fault"]) == ("u9", [1])
    a, b = rep["recoveries"]
    assert a[1] < second["mission_t"] and b[0] >= a[1]
    # the heart ended where the mission took it: centre on the last waypoint, landed
    xs = [p[0] for p in rep["final"].values()]
    ys = [p[1] for p in rep["final"].values()]
    assert sum(xs) / len(xs) == pytest.approx(1.06, abs=0.03)
    assert sum(ys) / len(ys) == pytest.approx(1.6, abs=0.03)


def _hover_3x3(rep: dict, declare_delay: float) -> None:
    (f,) = rep["faults"]
    assert (f["unit"], f["fault"], f["phase"]) == ("u8", "unit", "mission")
    # the swarm file's t = 6 s from the take-off, on the SITL clock (which hears the take-off
    # command the SITL's 0.01 s of link latency after the flight side sent it), seen when the
    # SITL declares it
    assert f["mission_t"] == pytest.approx(6.01 + declare_delay, abs=0.02)
    # the hover resumed after the recovery: the mission lasted the hover plus the recovery
    assert rep["duration"] > 8.0 + f["flight_time_s"]
    assert rep["steps_total"] == rep["steps_done"] == f["steps"]


def _rotor_3x2(rep: dict, declare_delay: float) -> None:
    (f,) = rep["faults"]
    # Algorithm 1 as written recovers the 3x2 from rotor 0 of u1 in 2 steps
    assert (f["unit"], f["fault"]) == ("u1", [0]) and f["steps"] == 2


def _shape_after_fault(rep: dict, declare_delay: float) -> None:
    # the shape change goes on toward the requested square after rotor 0 of u2 fails (the
    # landed cells are judged from LOG.csv in tests/test_fly_one_set.py)
    (f,) = rep["faults"]
    assert (f["unit"], f["fault"], f["decision"]) == ("u2", [0], "recover")


SCENARIO_CHECKS = {"mission_heart_waypoints": _heart_on_waypoints,
                   "mission_3x3_hover": _hover_3x3, "mission_3x2_rotor_fault": _rotor_3x2,
                   "shape_fault_in_flight": _shape_after_fault}


SEED, NOISE, LATENCY = 7, 0.002, 0.01  # the SITL's seed, noise (m) and latency (s)


def _fly(path: str, tmp_path, monkeypatch, *extra: str) -> tuple[subprocess.CompletedProcess,
                                                                  dict]:
    """``transformars fly PATH --lockstep`` with the SITL's noise and latency, run by the
    command's entry point in this process (working folder ``tmp_path``): what its process
    would give (exit status, stdout, stderr) and REPORT.json."""
    from transformars.cli import main

    report, log = tmp_path / "REPORT.json", tmp_path / "LOG.csv"
    cmd = ["fly", path, "--lockstep", "--sim-noise", str(NOISE), "--sim-latency", str(LATENCY),
           "--seed", str(SEED), "--report", str(report), "--log", str(log), "--quiet", *extra]
    monkeypatch.chdir(tmp_path)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(cmd)
    proc = subprocess.CompletedProcess(["transformars", *cmd], status, out.getvalue(),
                                       err.getvalue())
    assert report.exists(), proc.stderr[-2000:]
    return proc, json.loads(report.read_text())


_PREPARED: dict[str, object] = {}


def _fly_here(path: str, tmp_path, physics: str = "point") -> dict:
    """What ``transformars fly PATH --lockstep --sim-noise .. --sim-latency .. --seed ..
    [--physics rigid] --report REPORT.json --log LOG.csv`` does (the swarm file's mission, the
    same SITL options, LOG.csv streamed and rewritten by the CLI's writer), in this process;
    PATH planned, generated and validated once per module. The REPORT.json document."""
    from flight.log import StateRecorder, write_outputs
    from flight.mission import mission_from_swarm
    from flight.pipeline import fly_prepared, prepare

    prep = _PREPARED.get(path)
    if prep is None:
        prep = _PREPARED[path] = prepare(path)
    log = tmp_path / "LOG.csv"
    recorder = StateRecorder(stream_to=log)
    sitl = ("--no-unit-states", "--noise", repr(NOISE), "--latency", repr(LATENCY),
            *(() if physics == "point" else ("--physics", physics)))
    report = fly_prepared(prep, mission=mission_from_swarm(prep.swarm), lockstep=True,
                          seed=SEED, sitl_args=sitl, recorder=recorder)
    write_outputs(report, report_path=str(tmp_path / "REPORT.json"), recorder=recorder,
                  log_path=str(log))
    return json.loads((tmp_path / "REPORT.json").read_text())


def test_there_are_scenarios_to_fly():
    assert len(NOMINAL) >= 5
    assert {os.path.basename(p)[:-5] for p in FAULTED} == set(SCENARIO_CHECKS)


@pytest.mark.integration
@pytest.mark.parametrize("path", NOMINAL, ids=[os.path.basename(p)[:-5] for p in NOMINAL])
def test_swarm_file_flies_to_its_target_in_the_sitl(path, tmp_path):
    rep = _fly_here(path, tmp_path)
    log = tmp_path / "LOG.csv"
    assert rep["ok"] is True and rep["outcome"] == "completed", rep["reason"]
    bad = [e for e in rep["events"] if e["kind"] in BAD_KINDS]
    assert bad == []
    # every unit landed within 2 cm of its target, measured
    assert set(rep["final"]) == set(rep["target"])
    for u, p in rep["final"].items():
        assert np.linalg.norm(np.subtract(p, rep["target"][u])) <= 0.02, u
    assert rep["target_error"] <= 0.02
    # faulty units were only ever carried by controllable bodies
    if rep["min_faulty_cm"] is not None:
        assert rep["min_faulty_cm"] > 0.0
    assert rep["duration"] > 0 and rep["max_tracking_error"] < 0.25
    # the swarm did reconfigure: the plan's steps were flown (docks and undocks happened)
    if rep["steps_total"]:
        kinds = {e["kind"] for e in rep["events"]}
        assert rep["steps_done"] == rep["steps_total"] and {"dock", "undock"} <= kinds
    # LOG.csv: the promised header and at least 10 Hz of measured states per unit
    lines = log.read_text().splitlines()
    assert lines[0] == "t,unit,x,y,z,vx,vy,vz,roll,pitch,yaw"
    times = defaultdict(list)
    for line in lines[1:]:
        t, unit, *_ = line.split(",")
        times[unit].append(float(t))
    assert set(times) == set(rep["final"])
    for unit, ts in times.items():
        ts = np.array(ts)
        assert len(ts) / (ts[-1] - ts[0]) >= 10.0, unit
        assert np.all(np.diff(ts) > 0), unit  # one row per measurement
        assert np.max(np.diff(ts)) <= 0.5, unit


@pytest.mark.integration
@pytest.mark.parametrize("path", SWARMS, ids=[os.path.basename(p)[:-5] for p in SWARMS])
def test_swarm_file_flies_its_reconfiguration_with_rigid_body_physics(path, tmp_path):
    # the same flight, every piece a 6-DoF rigid body under its SE(3) controller: the faulty
    # pieces hold because their CM is positive, not because a rule says so. The missions
    # with faults in flight fly too: the fault, the hold (a smooth stop from the moving
    # setpoint, sim_backend.brake), the recovery and the rest of the mission
    rep = _fly_here(path, tmp_path, "rigid")
    expected = _mission_faults(path)
    assert rep["ok"] is True and rep["outcome"] == "completed", rep["reason"]
    bad = BAD_KINDS - {"fault"} if expected else BAD_KINDS
    assert [e for e in rep["events"] if e["kind"] in bad] == []
    # every unit landed within 2 cm of where it was to land (the recovered missions: the
    # recovery's target, under the mission's last offset), measured
    assert set(rep["final"]) == set(rep["landing_target"])
    for u, p in rep["final"].items():
        assert np.linalg.norm(np.subtract(p, rep["landing_target"][u])) <= 0.02, u
    assert rep["target_error"] <= 0.02
    if rep["steps_total"] and not expected:  # (a recovery replaces the steps left)
        kinds = {e["kind"] for e in rep["events"]}
        assert rep["steps_done"] == rep["steps_total"] and {"dock", "undock"} <= kinds
    if expected:  # every fault recovered, the mission resumed, what the file is for
        assert [f["unit"] for f in rep["faults"]] == [f["unit"] for f in expected]
        for f in rep["faults"]:
            assert f["decision"] == "recover" and f["resumed"], f
            assert f["steps"] >= 1 and f["measured_min_cm"] > 0 and f["planned_min_cm"] > 0
        assert rep["min_faulty_cm"] > 0
        # the rigid SITL declares a fault (its FAULT event) SimOptions' 0.1 s after it
        SCENARIO_CHECKS[os.path.basename(path)[:-5]](rep, SimOptions().fault_declare_delay)
    # attitude from LOG.csv: never more than 0.6 rad of |roll| + |pitch|, and it did tilt
    # (the columns carry the rigid bodies' attitude, not the point model's zeros)
    rows = [line.split(",") for line in (tmp_path / "LOG.csv").read_text().splitlines()[1:]]
    tilt = np.array([abs(float(r[8])) + abs(float(r[9])) for r in rows])
    assert tilt.max() < 0.6 and tilt.max() > 1e-3


@pytest.mark.integration
@pytest.mark.parametrize("path", FAULTED, ids=[os.path.basename(p)[:-5] for p in FAULTED])
def test_fault_in_flight_is_recovered_and_the_mission_resumed(path, tmp_path, monkeypatch):
    plot = tmp_path / "cm.png"
    proc, rep = _fly(path, tmp_path, monkeypatch, "--plot", str(plot))
    assert proc.returncode == 0, (rep["reason"], proc.stderr[-2000:])
    assert rep["ok"] is True and rep["outcome"] == "completed"
    assert "Traceback" not in proc.stderr
    # a fault event is expected here; nothing else that is bad
    bad = [e for e in rep["events"] if e["kind"] in BAD_KINDS - {"fault"}]
    assert bad == []
    expected = _mission_faults(path)
    assert [f["unit"] for f in rep["faults"]] == [f["unit"] for f in expected]
    for f in rep["faults"]:
        assert f["decision"] == "recover" and f["resumed"], f
        assert f["detection_latency_s"] >= 0 and f["first_move_latency_s"] > 0
        assert f["steps"] >= 1 and f["flight_time_s"] > 0
        # no faulty unit was ever in an airborne body with CM <= 0, along the recovery too
        assert f["measured_min_cm"] > 0 and f["planned_min_cm"] > 0
    assert rep["min_faulty_cm"] > 0
    assert rep["target_error"] <= 0.02
    assert all(p[2] < 0.05 for p in rep["final"].values())
    SCENARIO_CHECKS[os.path.basename(path)[:-5]](rep, 0.0)  # point physics: declared at once
    assert plot.stat().st_size > 10_000  # the CM over mission time, faults marked


@pytest.mark.integration
@pytest.mark.parametrize("path", FAULTED, ids=[os.path.basename(p)[:-5] for p in FAULTED])
def test_fault_in_flight_without_recovery_stops_safely(path, tmp_path, monkeypatch):
    proc, rep = _fly(path, tmp_path, monkeypatch, "--no-recover")
    assert proc.returncode == 1 and rep["ok"] is False
    assert rep["outcome"] == "failsafe"
    kinds = [e["kind"] for e in rep["events"]]
    first = _mission_faults(path)[0]
    faults = [e for e in rep["events"] if e["kind"] == "fault"]
    assert faults and first["unit"] in faults[0]["units"]
    assert kinds.index("failsafe") > kinds.index("fault")
    assert not {"crash", "collision", "geofence"} & set(kinds)
    assert all(p[2] < 0.05 for p in rep["final"].values())
