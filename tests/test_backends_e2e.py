"""One swarm_configs scenario flown through each backend from the command line (issue 6).

``swarm_configs/3x2_fault_pos3.yaml`` (six MARS quads, a faulty unit, two plan steps) is flown
three times with ``transformars fly SWARM --backend X --report R.json`` as a subprocess, one run
after the other, each at real time:

1. ``--backend sim``: the embedded SITL over Zenoh;
2. ``--backend cflib --no-sim`` against ``transformars sim SWARM_UDP --crtp``: cflib's own
   ``Crazyflie``/``SyncCrazyflie`` objects over its ``udp://`` driver to the SITL's CRTP
   endpoints (SWARM_UDP is the scenario with the units' ``uri`` set to those endpoints);
3. ``--backend mavlink --no-sim`` against ``transformars sim SWARM --mavlink``: pymavlink over
   UDP to the SITL's MAVLink endpoints (SWARM_MAV has ``udpout:`` URIs to them).

The three runs must be ok with no event other than the contacts and landings, land on the
planned target cells (computed here from the planner's plan, not from the reports) and agree
pairwise within 2 cm. The ports are free ones, not the defaults, so that other runs on the
machine cannot collide.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")
TRANSFORMARS = [sys.executable, "-m", "transformars.cli"]
FLY_TIMEOUT_S = 150.0
HARMLESS = {"dock", "undock", "landed", "takeoff", "armed", "disarmed"}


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


class _Server:
    """``transformars sim ...`` as a child process, with the READY lines it printed."""

    def __init__(self, args: list[str], ready: tuple[str, ...], timeout_s: float = 90.0):
        self.proc = subprocess.Popen([*_cmd(), "sim", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: list[str] = []
        self.stderr: list[str] = []
        got = threading.Event()

        def read() -> None:
            for line in self.proc.stdout:
                self.lines.append(line.strip())
                if all(any(x.startswith(r) for x in self.lines) for r in ready):
                    got.set()
            got.set()

        def drain() -> None:
            for line in self.proc.stderr:
                self.stderr.append(line)

        threading.Thread(target=read, daemon=True).start()
        threading.Thread(target=drain, daemon=True).start()
        got.wait(timeout_s)
        if not all(any(x.startswith(r) for x in self.lines) for r in ready):
            self.stop()
            raise AssertionError(f"sim did not print {ready}: {self.lines} "
                                 f"{''.join(self.stderr[-20:])}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        return self.proc.returncode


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


def _planned_targets() -> dict[str, np.ndarray]:
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(SCENARIO)
    plan = plan_swarm(swarm)
    s = swarm.unit_type.spacing
    o = np.asarray(swarm.origin, dtype=float)
    return {u.id: o + np.array([c[0] * s, c[1] * s, 0.0])
            for u, c in zip(swarm.units, plan.target)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    from sim_backend.crtp.launch import free_tcp_port, free_udp_ports

    tmp = tmp_path_factory.mktemp("e2e")
    out = {"sim": _fly(SCENARIO, "sim", str(tmp / "sim.json"))}

    base = free_udp_ports(6)
    udp = _with_uris(tmp, "udp://127.0.0.1:{}", base, "3x2_udp.yaml")
    srv = _Server([udp, "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--crtp",
                   "--crtp-base-port", str(base)],
                  ("READY transformars-sim", "READY transformars-crtp"))
    try:
        out["cflib"] = _fly(udp, "cflib", str(tmp / "cflib.json"), "--no-sim")
    finally:
        out["cflib"]["_sim_exit"] = srv.stop()

    base = free_udp_ports(6)
    mav = _with_uris(tmp, "udpout:127.0.0.1:{}", base, "3x2_mav.yaml")
    srv = _Server([SCENARIO, "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--mavlink",
                   "--mavlink-base-port", str(base)],
                  ("READY transformars-sim", "READY transformars-mavlink"))
    try:
        out["mavlink"] = _fly(mav, "mavlink", str(tmp / "mavlink.json"), "--no-sim")
    finally:
        out["mavlink"]["_sim_exit"] = srv.stop()
    return out


@pytest.mark.parametrize("backend", ["sim", "cflib", "mavlink"])
def test_each_backend_flies_the_scenario_to_the_planned_target_with_no_event(runs, backend):
    rep = runs[backend]
    assert rep["_exit"] == 0, rep["_out"]
    assert rep["ok"] and rep["outcome"] == "completed", rep["reason"]
    bad = [e for e in rep["events"] if e["kind"] not in HARMLESS]
    assert not bad, bad
    targets = _planned_targets()
    assert set(rep["final"]) == set(targets)
    for u, p in targets.items():
        # on the ground, within 2 cm of the planner's target cell
        assert np.linalg.norm(np.subtract(rep["final"][u], p)) <= 0.02, (u, rep["final"][u])
    assert rep.get("_sim_exit", 0) == 0


def test_the_three_backends_land_the_units_at_the_same_places(runs):
    for a, b in itertools.combinations(("sim", "cflib", "mavlink"), 2):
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
    # every step of the plan flown on each backend
    for rep in runs.values():
        assert rep["steps_done"] == rep["steps_total"] > 0
