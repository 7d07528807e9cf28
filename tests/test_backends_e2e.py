"""One mission with a fault in flight, flown through each backend from the command line.

``swarm_configs/mission_3x2_rotor_fault.yaml`` (six MARS quads, a dead unit the swarm first
reconfigures for in the air, then rotor 0 of u1 failing while it hovers: a 4-step recovery)
is flown three times with ``transformars fly SWARM --backend X --report R.json`` as a
subprocess, one run after the other:

1. ``--backend sim --lockstep``: the embedded SITL over Zenoh; the fault is the SITL's event;
2. ``--backend cflib --no-sim`` against ``transformars sim SWARM_UDP --crtp --speed 3``:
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

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = os.path.join(ROOT, "swarm_configs", "mission_3x2_rotor_fault.yaml")
TRANSFORMARS = [sys.executable, "-m", "transformars.cli"]
FLY_TIMEOUT_S = 150.0
HARMLESS = {"dock", "undock", "landed", "takeoff", "armed", "disarmed", "fault"}
SIGNATURE = {"sim": "simulator", "cflib": "motor_saturation", "mavlink": "esc_failure"}


def _cmd() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "transformars")
    return [exe] if os.path.exists(exe) else TRANSFORMARS


def _with_uris(tmp_path, fmt: str, base: int, name: str) -> str:
    """The scenario file with unit k addressed as ``fmt.format(base + k)``."""
    with open(SCENARIO) as fh:
        doc = yaml.safe_load(fh)
    for k, u in enumerate(doc["units"]):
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
        rep = _fly(swarm, backend, str(tmp / f"{backend}.json"), "--no-sim")
    finally:
        rep["_sim_exit"] = srv.stop(timeout_s=20.0)
    return rep


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("e2e")
    return {
        "sim": _fly(SCENARIO, "sim", str(tmp / "sim.json"), "--lockstep"),
        "cflib": _fly_against_sitl(tmp, "cflib", "udp://127.0.0.1:{}", "crtp", "--speed", "3"),
        "mavlink": _fly_against_sitl(tmp, "mavlink", "udpout:127.0.0.1:{}", "mavlink",
                                     "--mavlink-fault-telemetry", "esc"),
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
    # every unit landed on its cell of the recovered formation (the report's target, the
    # grid cells the second plan ends on), within 2 cm
    assert set(rep["final"]) == set(rep["target"])
    assert rep["target_error"] <= 0.02
    assert rep.get("_sim_exit", 0) == 0


@pytest.mark.parametrize("backend", ["sim", "cflib", "mavlink"])
def test_each_backend_detects_the_fault_by_its_own_signature(runs, backend):
    (f,) = runs[backend]["faults"]
    assert f["signature"] == SIGNATURE[backend]
    # the swarm file fails the rotor at mission t = 24 s; the CRTP endpoints play it from
    # their first take-off command, the MAVLink ones report it in their next ESC_INFO
    assert 23.9 <= f["mission_t"] <= 24.6, f
    assert 0.0 <= f["detection_latency_s"] < 1.0
    assert 0.0 < f["first_move_latency_s"] < 2.0


def test_the_three_backends_land_the_units_at_the_same_places(runs):
    for a, b in itertools.combinations(("sim", "cflib", "mavlink"), 2):
        # the same recovered formation (each report's target sits on the grid origin it
        # measured in the air, so the targets agree within the landing tolerance too)
        ta, tb = runs[a]["target"], runs[b]["target"]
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
