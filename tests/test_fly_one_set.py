"""One input, one set, one flight (issue 11), on the real SITL in lock-step.

* Shape targets flown end to end and judged from LOG.csv (not from the report): a shape
  change with a dead unit, a healthy one, and one after a fault in flight; each lands on the
  requested cells within 2 cm, the faulty units where the requested shape's CM is best
  (units of the same fault pattern are interchangeable: the judge compares CMs, not ids).
* ``trajectories -> validate -> fly DIR``: the ground set flown is DIR (its hash, computed
  here from the bytes as the issue defines it); a CSV edited after generation is refused
  before anything starts.
* Every set sent in the air is dry-run first: a mission leg that would leave the geofence
  is not sent, and a recovery set that fails its dry run is not flown.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flight.log import read_log
from swarm_configs import scenario_path
from transformars.cli import main
from transformars.swarmfile import load_swarm

pytestmark = pytest.mark.integration  # every test here starts processes

FLY = [sys.executable, "-m", "transformars.cli", "fly"]
HEALTHY = "shape_healthy"
# the flight of shape_healthy is flown once (module fixture ``flown``) for the two tests that
# read it; with pytest-xdist they run on one worker
ONE_HEALTHY_FLIGHT = pytest.mark.xdist_group("fly_one_set_healthy")


def _fly(source: str, tmp_path: Path, *extra: str) -> tuple[subprocess.CompletedProcess, dict]:
    report, log = tmp_path / "REPORT.json", tmp_path / "LOG.csv"
    proc = subprocess.run([*FLY, source, "--lockstep", "--seed", "3", "--report", str(report),
                           "--log", str(log), *extra], capture_output=True, text=True,
                          timeout=600)
    rep = json.loads(report.read_text()) if report.exists() else {}
    return proc, rep


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> object:
    """``fly(name)``: ``transformars fly`` on the shipped scenario ``name`` (``_fly``), each
    flown once per module; (the process, REPORT.json, its folder with LOG.csv)."""
    done: dict[str, tuple[subprocess.CompletedProcess, dict, Path]] = {}

    def fly(name: str) -> tuple[subprocess.CompletedProcess, dict, Path]:
        if name not in done:
            d = tmp_path_factory.mktemp(name)
            done[name] = (*_fly(str(scenario_path(name)), d), d)
        return done[name]

    return fly


def _cli(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    """``transformars ARGV`` in this process: (exit status, stdout, stderr)."""
    capsys.readouterr()
    status = main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def _final_from_log(path: Path) -> dict[str, np.ndarray]:
    """The last measured position of every unit in LOG.csv, m."""
    last: dict[str, np.ndarray] = {}
    for row in read_log(path):
        last[row["unit"]] = np.array([row["x"], row["y"], row["z"]])
    return last


def _judge_shape(swarm_path: Path, log: Path, faults: dict[str, object]) -> None:
    """From LOG.csv: every unit down, the set of landed cells the requested cells (each within
    2 cm of its cell centre), and the faulty units where the requested shape's CM is best (the
    CM of the landed placement equals that of the optimal target for the final faults)."""
    from flight.recovery import unit_efficiency
    from transformars.cm import controllability_margin
    from transformars.target import optimal_target

    sw = load_swarm(str(swarm_path))
    w, o = sw.unit_type.spacing, np.array(sw.origin)
    final = _final_from_log(log)
    assert set(final) == set(sw.ids)
    cells = {}
    for u, p in final.items():
        assert abs(p[2] - o[2]) < 0.05, (u, p)  # landed
        c = np.rint((p[:2] - o[:2]) / w).astype(int)
        assert np.linalg.norm(p[:2] - (o[:2] + c * w)) <= 0.02, (u, p)
        cells[u] = (int(c[0]), int(c[1]))
    requested = sorted(tuple(c) for c in sw.target)
    assert sorted(cells.values()) == requested
    ids = list(sw.ids)
    eff = np.array([unit_efficiency(faults[u], dict(zip(ids, (x.efficiency for x in sw.units)))
                                    [u], sw.unit_type.n_rotors) for u in ids])
    faulty = [faults[u] != "none" for u in ids]
    landed_cm = controllability_margin([cells[u] for u in ids], eff, sw.unit_type)
    best = optimal_target([cells[u] for u in ids], eff, faulty, sw.unit_type, requested).cm
    # the CM is a minimum over finitely many facet distances (transformars.cm): two placements
    # of equal CM agree to rounding; 1e-9 N m is many orders above the double-precision error
    assert landed_cm >= best - 1e-9, (landed_cm, best)


@pytest.mark.parametrize("name", ["shape_dead_unit",
                                  pytest.param(HEALTHY, marks=ONE_HEALTHY_FLIGHT)])
def test_a_shape_target_is_flown_from_the_ground_to_the_requested_cells(name, flown):
    path = scenario_path(name)
    proc, rep, folder = flown(name)
    assert proc.returncode == 0, proc.stderr[-2000:]
    sw = load_swarm(str(path))
    (ground,) = rep["flown"]
    assert ground["phase"] == "ground" and ground["validated"] and ground["steps"] >= 2
    assert rep["steps_done"] == rep["steps_total"] == ground["steps"]
    # the report's target is the requested one: the requested cells at the ground
    w = sw.unit_type.spacing
    assert sorted((round(p[0] / w), round(p[1] / w)) for p in rep["target"].values()) == \
        sorted(tuple(c) for c in sw.target)
    _judge_shape(path, folder / "LOG.csv", {u.id: u.fault for u in sw.units})
    # one progress line per step of the ground set
    for k in range(1, ground["steps"] + 1):
        assert f"ground    step {k} of {ground['steps']}" in proc.stdout


def test_a_shape_change_interrupted_by_a_fault_is_replanned_toward_the_requested_shape(
        tmp_path):
    path = scenario_path("shape_fault_in_flight")
    proc, rep = _fly(str(path), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (f,) = rep["faults"]
    assert (f["unit"], f["fault"], f["phase"]) == ("u2", [0], "ground")
    assert f["decision"] == "recover" and f["resumed"]
    phases = [s["phase"] for s in rep["flown"]]
    assert phases == ["ground", "recovery", "mission"]
    assert all(s["validated"] and len(s["sha256"]) == 64 for s in rep["flown"])
    faults = {u.id: u.fault for u in load_swarm(str(path)).units}
    faults["u2"] = (0,)
    _judge_shape(path, tmp_path / "LOG.csv", faults)


def _dir_sha256(d: Path) -> str:
    """The hash of a trajectory directory as issue 11 defines it: manifest.json's bytes,
    then the bytes of the files its ``units[*].file`` name, in sorted() order of the names."""
    h = hashlib.sha256((d / "manifest.json").read_bytes())
    names = sorted(e["file"] for e in json.loads((d / "manifest.json").read_text())
                   ["units"].values())
    for n in names:
        h.update((d / n).read_bytes())
    return h.hexdigest()


@ONE_HEALTHY_FLIGHT
def test_trajectories_validate_fly_flies_the_directory_and_refuses_an_edited_one(
        tmp_path, flown, capsys):
    swarm = str(scenario_path(HEALTHY))
    d = tmp_path / "D"
    # trajectories and validate run in this process (transformars.cli.main, as the command
    # does); the flights are processes of their own
    assert _cli(capsys, "trajectories", swarm, "--out", str(d))[0] == 0
    manifest = json.loads((d / "manifest.json").read_text())
    for uid, e in manifest["units"].items():
        assert e["sha256"] == hashlib.sha256((d / e["file"]).read_bytes()).hexdigest(), uid
    assert _cli(capsys, "validate", str(d))[0] == 0
    proc, rep = _fly(str(d), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert rep["flown"][0]["phase"] == "ground"
    assert rep["flown"][0]["sha256"] == _dir_sha256(d)
    # the same set as `fly SWARM` flies (plan, generate and validate once, as trajectories):
    # the flight of the swarm file the test above judges
    assert f"set sha256 {_dir_sha256(d)}" in flown(HEALTHY)[0].stdout

    # one coefficient of one CSV changed after generation: refused before take-off
    csv = d / "u1.csv"
    rows = csv.read_text().splitlines()
    cols = rows[1].split(",")
    cols[1] = repr(float(cols[1]) + 1e-4)  # x^0 of the first piece, +0.1 mm
    csv.write_text("\n".join([rows[0], ",".join(cols), *rows[2:]]) + "\n")
    status, out, _ = _cli(capsys, "validate", str(d))
    assert status == 1 and "files" in out.splitlines()[-1]
    (tmp_path / "REPORT.json").unlink()
    proc, rep = _fly(str(d), tmp_path)
    assert proc.returncode == 1 and rep == {}  # nothing flew, nothing written
    (line,) = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert line.startswith("error: refusing to fly") and "files: u1.csv changed" in line
    assert "Traceback" not in proc.stderr

    # even an edit that changes no number (a trailing blank line) is refused
    csv.write_text("\n".join(rows) + "\n\n")
    proc, _ = _fly(str(d), tmp_path)
    assert proc.returncode == 1 and "files: u1.csv changed" in proc.stderr


def test_a_plan_file_is_generated_once_and_flown_as_trajectories_would_write_it(tmp_path,
                                                                              capsys):
    plan, d = tmp_path / "PLAN.json", tmp_path / "D"
    assert _cli(capsys, "plan", str(scenario_path(HEALTHY)), "--json", str(plan))[0] == 0
    assert _cli(capsys, "trajectories", str(plan), "--out", str(d))[0] == 0
    proc, rep = _fly(str(plan), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [s["phase"] for s in rep["flown"]] == ["ground"]
    assert rep["flown"][0]["sha256"] == _dir_sha256(d)


def test_a_mission_leg_leaving_the_geofence_is_caught_before_it_is_sent(tmp_path):
    # the square's centre may go to x = 3.8 (inside the fence, as the swarm file checks),
    # but its units would reach x = 4.07 > 4: the dry run of the leg catches it in the air
    text = scenario_path("shape_healthy").read_text()
    path = tmp_path / "fence.yaml"
    path.write_text(text + "mission: {waypoints: [[3.8, 0.3, 1.0]], speed: 0.3, hover: 1}\n")
    proc, rep = _fly(str(path), tmp_path)
    assert proc.returncode == 1 and rep["outcome"] == "failsafe"
    assert "mission leg failed the dry run, not flown" in rep["reason"]
    assert "geofence" in rep["reason"]
    assert [s["phase"] for s in rep["flown"]] == ["ground"]  # the leg was never sent
    kinds = [e["kind"] for e in rep["events"]]
    assert "geofence" not in kinds and "crash" not in kinds and "failsafe" in kinds
    final = _final_from_log(tmp_path / "LOG.csv")
    assert all(p[0] < 2.0 and p[2] < 0.05 for p in final.values())  # landed where it was


def test_a_recovery_set_failing_its_dry_run_is_not_flown(monkeypatch):
    # the dry run of every set generated in the air is the driver's call of
    # trajectories.validate.validate; here it fails for the recovery set (the one set
    # generated in the air with reconfiguration steps), as a set breaking a limit would
    import trajectories.validate as tv
    from flight.pipeline import fly_file

    real = tv.validate

    def strict(tset, plan_doc=None, **kw):
        rep = real(tset, plan_doc, **kw)
        m = tset.manifest
        if m.get("takeoff") is None and m.get("steps"):
            bad = tv.Check("limits", False, 9.9, "u1", 0.0, "velocity 9.9 m/s over the limit")
            return tv.ValidationReport(False, (*rep.checks, bad))
        return rep

    monkeypatch.setattr(tv, "validate", strict)
    _, rep = fly_file(str(scenario_path("shape_fault_in_flight")), lockstep=True, seed=3)
    d = rep.to_dict()
    assert not d["ok"] and d["outcome"] == "failsafe"
    assert "the recovery set failed the dry run, not flown" in d["reason"]
    assert [s["phase"] for s in d["flown"]] == ["ground"]
    (f,) = d["faults"]
    assert f["decision"] == "failsafe" and "dry run" in f["reason"]
    assert all(p[2] < 0.05 for p in d["final"].values())
