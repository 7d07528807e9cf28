"""One mission with a fault in flight, flown through each backend from the command line.

``swarm_configs/mission_3x2_rotor_fault.yaml`` (six MARS quads, a dead unit the swarm first
reconfigures for in the air, then rotor 0 of u1 failing while it hovers: a 4-step recovery)
is flown three times with ``transformars fly SWARM --backend X --report R.json`` as a
subprocess, one run after the other. The file fails the rotor at mission t = 24 s, 0.8 s of
SITL time after the first reconfiguration ends in lock-step; on the free-running endpoints the
flight side's planning and uploads in the air add to that (about 1.7 s of SITL time at speed 3
on a loaded 2-core machine), so the fault would fall in the reconfiguration or the hover
depending on the machine. The runs fly a copy that fails it at 28 s and hovers 8 s: in the
hover for any such delay up to 4.8 s, which holds at a 4x slow-down. The three runs:

1. ``--backend sim --lockstep``: the embedded SITL over Zenoh; the fault is the SITL's event;
2. ``--backend cflib --no-sim`` against ``transformars sim SWARM_UDP --crtp --speed 2``:
   cflib's own ``Crazyflie`` objects over its ``udp://`` driver to the SITL's CRTP endpoints
   (SWARM_UDP is the scenario with the units' ``uri`` set to those endpoints). The emulated
   Crazyflie plays the fault in its motor log only: the flight side must detect it from the
   motor pinned at full command;
3. ``--backend mavlink --no-sim`` against ``transformars sim SWARM_MAV --mavlink
   --mavlink-fault-telemetry esc`` at real time: pymavlink over UDP to the SITL's MAVLink
   endpoints, which report the fault only as a real PX4 does (ESC_INFO failure flags).

The three runs must recover and resume (ok, exit 0, no event but contacts, landings and the
fault), detect the fault by the signature their protocol offers, land every unit within 2 cm
of the recovered formation, and agree pairwise within 2 cm. The ports are free ones, not the
defaults, so that other runs on the machine cannot collide.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from sim_backend.launch import ChildProcess, free_tcp_port, free_udp_ports, start_child
from sim_backend.ready import SitlKind
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm

# every test here starts processes; with pytest-xdist, one worker runs them all (they share
# module fixtures that start processes)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("e2e")]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = os.path.join(ROOT, "swarm_configs", "mission_3x2_rotor_fault.yaml")
TRANSFORMARS = [sys.executable, "-m", "transformars.cli"]
FLY_TIMEOUT_S = 150.0
HARMLESS = {"dock", "undock", "landed", "takeoff", "armed", "disarmed", "fault"}
SIGNATURE = {"sim": "simulator", "cflib": "motor_saturation", "mavlink": "esc_failure"}
FAULT_T, HOVER_S = 28.0, 8.0  # the copy's fault time and hover (the file's: 24 s, 4 s)


def _cmd() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "transformars")
    return [exe] if os.path.exists(exe) else TRANSFORMARS


def _with_uris(tmp_path, fmt: str | None, base: int, name: str) -> str:
    """The scenario file with the fault at FAULT_T, HOVER_S of hover and unit k addressed as
    ``fmt.format(base + k)`` (None: no addresses)."""
    with open(SCENARIO) as fh:
        doc = yaml.safe_load(fh)
    (fault,) = doc["mission"]["faults"]
    fault["t"], doc["mission"]["hover"] = FAULT_T, HOVER_S
    for k, u in enumerate(doc["units"]):
        if fmt is not None:
            u["uri"] = fmt.format(base + k)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return str(path)


def _server(args: list[str], ready: tuple[SitlKind, ...]) -> ChildProcess:
    """``transformars sim ARGS`` as a child process, once it printed the ``ready`` lines."""
    return start_child([*_cmd(), "sim", *args], ready, timeout_s=90.0)


def _fly(swarm: str, backend: str, report: str, *extra: str) -> dict:
    t = time.monotonic()
    r = subprocess.run([*_cmd(), "fly", swarm, "--backend", backend, "--report", report,
                        "--quiet", *extra], capture_output=True, text=True,
                       timeout=FLY_TIMEOUT_S)
    try:
        with open(report) as fh:
            rep = json.load(fh)
    except OSError:  # refused before flying: no report, the reason is on stderr
        rep = {"ok": False, "outcome": "not flown", "reason": r.stderr.strip()[-500:],
               "events": [], "final": {}, "steps_done": 0, "steps_total": 0}
    rep["_exit"], rep["_wall"] = r.returncode, time.monotonic() - t
    rep["_out"] = r.stdout + r.stderr
    return rep


def _fly_against_sitl(tmp, backend: str, uri: str, protocol: str, *sim_args: str) -> dict:
    """``transformars sim SWARM_X --<protocol> ...`` on free ports, then ``fly SWARM_X
    --backend <backend> --no-sim`` against it; the report, with the server's exit status."""
    base = free_udp_ports(6, broadcast=True)
    swarm = _with_uris(tmp, uri, base, f"3x2_{backend}.yaml")
    srv = _server([swarm, "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", f"--{protocol}",
                   f"--{protocol}-base-port", str(base), *sim_args],
                  (SitlKind.SERVER, SitlKind[protocol.upper()]))
    try:
        # the subject is the fault, not the link: a link timeout of 10x the transports'
        # 0.5-0.9 s, so that a machine holding the flight side back loses no link
        rep = _fly(swarm, backend, str(tmp / f"{backend}.json"), "--no-sim",
                   "--link-timeout", "5")
    finally:
        rep["_sim_exit"] = srv.stop(timeout_s=20.0)
    return rep


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("e2e")
    return {
        "sim": _fly(_with_uris(tmp, None, 0, "3x2_sim.yaml"), "sim", str(tmp / "sim.json"),
                    "--lockstep"),
        # speed 2, not more: a Crazyflie starts a trajectory when the command arrives, so a
        # flight side the machine holds back 0.1 s starts it 0.1 s of wall clock late, which
        # is speed x 0.1 s of SITL time behind its plan (the tracking signature's business)
        "cflib": _fly_against_sitl(tmp, "cflib", "udp://127.0.0.1:{}", "crtp", "--speed", "2"),
        # the vehicles' own link fail-safes at 5x PX4's (offboard setpoint loss 1 s, ground
        # station loss 3 s), as the flight side's --link-timeout above: the subject is the
        # fault, and a loaded machine can hold the setpoint stream back past 1 s
        "mavlink": _fly_against_sitl(tmp, "mavlink", "udpout:127.0.0.1:{}", "mavlink",
                                     "--mavlink-fault-telemetry", "esc",
                                     "--mavlink-param", "COM_OF_LOSS_T=5",
                                     "--mavlink-param", "COM_DL_LOSS_T=15"),
    }


@pytest.mark.parametrize("backend", ["sim", "cflib", "mavlink"])
def test_each_backend_recovers_from_the_fault_and_lands_the_recovered_formation(runs, backend):
    rep = runs[backend]
    assert rep["_exit"] == 0, rep["_out"]
    assert rep["ok"] and rep["outcome"] == "completed", rep["reason"]
    bad = [e for e in rep["events"] if e["kind"] not in HARMLESS]
    assert not bad, bad
    (f,) = rep["faults"]
    assert (f["unit"], f["fault"], f["phase"]) == ("u1", [0], "mission")
    # Algorithm 1 as written (the fewest normal units, then the highest CM) recovers the
    # 3x2 from rotor 0 of u1 in 2 steps
    assert f["decision"] == "recover" and f["resumed"] and f["steps"] == 2
    assert f["measured_min_cm"] > 0 and rep["min_faulty_cm"] > 0
    # every unit landed on its cell of the recovered formation (the report's landing_target,
    # the grid cells the second plan ends on), within 2 cm; the requested target is the
    # swarm file's
    assert set(rep["final"]) == set(rep["landing_target"]) == set(rep["target"])
    assert rep["target_error"] <= 0.02
    assert rep.get("_sim_exit", 0) == 0


@pytest.mark.parametrize("backend", ["sim", "cflib", "mavlink"])
def test_each_backend_detects_the_fault_by_its_own_signature(runs, backend):
    (f,) = runs[backend]["faults"]
    assert f["signature"] == SIGNATURE[backend]
    # the copy fails the rotor at mission t = 28 s. Lock-step: the SITL's event, at
    # that time exactly. The CRTP endpoints play it from their first take-off command (mission
    # time 0 on the SITL clock a link's latency after ours) and the flight side stamps the
    # onset with the first motor log sample at or after it; the MAVLink endpoints report it
    # in their next ESC_INFO. Those reports come every 0.05-0.5 s of wall clock (0.1 s of
    # SITL time at speed 2): 1 s after the fault holds at a 4x slow-down. The MAVLink
    # transport keeps the wall clock (as with a real PX4) while the endpoints' SITL keeps its
    # own, which falls behind the wall clock when the machine cannot keep it in real time:
    # there the fault comes that much later on the flight side's clock (still in the hover,
    # phase mission: checked above)
    if backend == "sim":
        assert f["mission_t"] == pytest.approx(FAULT_T, abs=1e-6), f
    elif backend == "cflib":
        assert FAULT_T - 0.1 <= f["mission_t"] <= FAULT_T + 1.0, f
    else:
        assert FAULT_T - 0.1 <= f["mission_t"], f
    # a motor-saturation fault is confirmed only after the motor stayed at full command for
    # the signature's hold (0.25 s); the others are reported as they happen. How long
    # detection and the first recovery move took is a figure: bench/backends_e2e.py
    hold = 0.25 - 1e-6 if backend == "cflib" else 0.0
    assert f["detection_latency_s"] >= hold, f
    assert f["first_move_latency_s"] is not None, f  # the recovery moved
    assert f["first_move_latency_s"] > f["detection_latency_s"], f


def test_the_three_backends_land_the_units_at_the_same_places(runs):
    for a, b in itertools.combinations(("sim", "cflib", "mavlink"), 2):
        # the same recovered formation (each report's target sits on the grid origin it
        # measured in the air, so the targets agree within the landing tolerance too)
        ta, tb = runs[a]["landing_target"], runs[b]["landing_target"]
        assert set(ta) == set(tb) and all(np.allclose(ta[u], tb[u], atol=0.02) for u in ta)
        fa, fb = runs[a]["final"], runs[b]["final"]
        assert set(fa) == set(fb)
        worst = max(float(np.linalg.norm(np.subtract(fa[u], fb[u]))) for u in fa)
        assert worst <= 0.02, (a, b, worst)


def test_the_cflib_run_went_through_cflib_and_the_mavlink_run_through_its_endpoints(runs):
    # Crazyflies have no docking hardware: the cflib transport reports its contacts as
    # emulated, which the Zenoh run (real docks in the SITL) never does
    cf = [e for e in runs["cflib"]["events"] if e["kind"] in ("dock", "undock")]
    assert cf and all("emulated" in e["detail"] for e in cf)
    assert not any("emulated" in e["detail"] for e in runs["sim"]["events"])
    # every step of both plans (the initial reconfiguration and the recovery) flown on each
    # backend
    initial = len(plan_swarm(load_swarm(SCENARIO)).steps)
    for rep in runs.values():
        (f,) = rep["faults"]
        assert rep["steps_done"] == rep["steps_total"] == initial + f["steps"]
