"""The dry run catches what it must: crossing groups, limits, continuity gaps, memory."""

import json
import os

import numpy as np
import pytest
from test_traj_generate import plan_3x2

import trajectories.generate as gen
from trajectories.generate import generate
from trajectories.pieces import Piece, PiecewisePolynomial
from trajectories.trajectory_set import TrajectorySet, read_trajectory_dir, write_trajectory_dir
from trajectories.validate import validate
from transformars.cli import main
from transformars.errors import SwarmFileError


def crossing_plan():
    """Two single units whose paths cross at cell (3, 0): a flies along x, b along y."""
    units = {"a": {"cell": [0, 0], "fault": "none"}, "b": {"cell": [3, -3], "fault": "none"}}
    steps = [
        {"kind": "transfer", "units": ["a"], "path": [[i, 0] for i in range(7)],
         "transit_cm": None, "cm": None},
        {"kind": "transfer", "units": ["b"], "path": [[3, j] for j in range(-3, 4)],
         "transit_cm": None, "cm": None},
    ]
    doc = plan_3x2()
    doc.update(units=units, steps=steps, target={"a": [6, 0], "b": [3, 3]})
    doc["flight"]["geofence"] = None
    return doc


def test_sequential_crossing_paths_are_fine():
    doc = crossing_plan()
    assert validate(generate(doc), doc).ok


def test_two_groups_crossing_at_the_same_time_are_caught(monkeypatch):
    doc = crossing_plan()

    def together(spec, motions, base, dwell, concurrent):  # a broken scheduler
        return [base for _ in motions]

    monkeypatch.setattr(gen, "_schedule", together)
    rep = validate(generate(doc), doc)
    assert not rep.ok
    sep = rep.check("separation")
    assert not sep.ok and sep.worst < 0.1
    assert sep.where_unit in ("a/b", "b/a")
    assert "separation" in rep.failed


def test_concurrent_mode_does_not_fly_crossing_groups_together():
    doc = crossing_plan()
    ts = generate(doc, concurrent=True)
    a, b = ts.manifest["steps"]
    assert b["t0"] >= a["t1"]
    assert validate(ts, doc).ok


def test_a_limit_below_what_the_trajectory_needs_is_caught():
    doc = plan_3x2()
    ts = generate(doc)
    low = json.loads(json.dumps(doc))
    low["flight"]["max_velocity"] = 0.3
    rep = validate(ts, low)
    assert rep.failed == ("velocity",)
    assert rep.check("velocity").worst > 0.3
    low["flight"]["max_velocity"] = 0.5
    low["flight"]["max_jerk"] = 1.5
    assert validate(ts, low).failed == ("jerk",)


def test_a_gap_in_continuity_is_caught():
    doc = plan_3x2()
    ts = generate(doc)
    tr = ts.trajectories["u5"]
    k = len(tr.pieces) // 2
    c = tr.pieces[k].coeffs.copy()
    c[0, 0] += 0.01  # a 1 cm jump
    pieces = list(tr.pieces)
    pieces[k] = Piece(tr.pieces[k].duration, c)
    bad = TrajectorySet({**ts.trajectories, "u5": PiecewisePolynomial(tuple(pieces))},
                        ts.manifest)
    rep = validate(bad, doc)
    chk = rep.check("continuity")
    assert not chk.ok and chk.where_unit == "u5"
    assert abs(chk.worst - 0.01) < 1e-9
    assert abs(chk.where_time - tr.start_times[k]) < 1e-9 or \
        abs(chk.where_time - tr.start_times[k + 1]) < 1e-9


def test_an_upload_too_long_for_its_half_is_caught():
    doc = plan_3x2()
    ts = generate(doc)
    m = json.loads(json.dumps(ts.manifest))
    # a naive executor: the whole flight of u5 as one upload
    tr = ts.trajectories["u5"]
    n = len(tr.pieces)
    assert n > 15
    m["uploads"]["u5"] = [{"move": "all", "start_time": 0.0, "end_time": tr.duration,
                           "n_pieces": n, "n_bytes": 132 * n, "byte_offset": 0}]
    rep = validate(TrajectorySet(ts.trajectories, m), doc)
    assert rep.failed == ("memory",)
    chk = rep.check("memory")
    assert chk.where_unit == "u5" and chk.worst == 132 * n
    # and the generated table against a smaller memory than it was made for
    rep2 = validate(ts, doc, memory_bytes=1024)
    assert "memory" in rep2.failed


def test_a_target_the_trajectories_do_not_reach_is_caught():
    doc = plan_3x2()
    ts = generate(doc)
    other = json.loads(json.dumps(doc))
    other["target"]["u5"] = [3, 1]
    rep = validate(ts, other)
    assert "final_positions" in rep.failed
    assert rep.check("final_positions").where_unit == "u5"


SWARM_3X2 = """\
unit_type: mars_quad
units:
""" + "".join(f"  - {{id: u{k}, cell: [{k % 3}, {k // 3}]{', fault: unit' if k == 0 else ''}}}\n"
              for k in range(6)) + """\
flight: {altitude: 1.0, max_velocity: 0.5, max_acceleration: 1.0, max_jerk: 2.0,
         clearance: 0.05, geofence: [[-2, -2, 0], [4, 4, 3]]}
"""
"""The swarm file plan_3x2() was made from (the dry run checks against it)."""


def with_cms(doc: dict) -> dict:
    """plan_3x2() with the step CMs a planner reports (the dry run recomputes and compares)."""
    from transformars.verify import verify_plan

    for u in doc["units"].values():  # as plan_document writes them
        u["faulty"] = u["fault"] != "none"
        u["efficiency"] = [0.0 if u["faulty"] else 1.0] * 4
    rep = verify_plan(doc)
    for st, tc, c in zip(doc["steps"], rep.transit_cms, rep.cms):
        st["transit_cm"], st["cm"] = tc, c
    return doc


def test_cli_generates_validates_and_fails_on_a_tampered_directory(tmp_path, capsys):
    (tmp_path / "swarm.yaml").write_text(SWARM_3X2)
    swarm = ["--swarm", str(tmp_path / "swarm.yaml")]
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps(with_cms(plan_3x2())))
    out = tmp_path / "traj"
    assert main(["trajectories", str(plan), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"u{k}.csv" for k in range(6)] + ["manifest.json"])
    assert main(["validate", str(out), "--plot", str(tmp_path / "fig.png"), *swarm]) == 0
    assert (tmp_path / "fig.png").stat().st_size > 10000
    text = capsys.readouterr().out
    assert "separation" in text and "all checks pass" in text
    # tamper: a unit's CSV shifted by 5 cm in its middle rows
    ts = read_trajectory_dir(out)
    tr = ts.trajectories["u3"]
    pieces = [Piece(p.duration, p.coeffs + (np.eye(4, 8) * 0.05 if k > 3 else 0))
              for k, p in enumerate(tr.pieces)]
    write_trajectory_dir(TrajectorySet({**ts.trajectories, "u3": PiecewisePolynomial(
        tuple(pieces))}, ts.manifest), out)
    assert main(["validate", str(out), *swarm]) == 1
    text = capsys.readouterr().out
    assert "FAIL  continuity" in text and "at u3" in text


def test_cli_on_a_plan_and_on_bad_input(tmp_path, capsys):
    (tmp_path / "swarm.yaml").write_text(SWARM_3X2)
    plan = tmp_path / "PLAN.json"
    plan.write_text(json.dumps(with_cms(plan_3x2())))
    assert main(["validate", str(plan), "--concurrent"]) == 2  # names no swarm file
    assert "names no swarm file" in capsys.readouterr().err
    assert main(["validate", str(plan), "--concurrent", "--swarm",
                 str(tmp_path / "swarm.yaml")]) == 0
    assert main(["validate", str(tmp_path / "missing.json")]) == 2
    (tmp_path / "bad.json").write_text("{")
    assert main(["trajectories", str(tmp_path / "bad.json"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
    err = capsys.readouterr().err
    assert "bad.json" in err


def test_cli_plans_a_swarm_file_on_the_fly(tmp_path, capsys):
    swarm = os.path.join(os.path.dirname(__file__), "..", "swarm_configs",
                         "3x2_two_faults.yaml")
    out = tmp_path / "t"
    assert main(["trajectories", swarm, "--out", str(out), "--concurrent"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["concurrent"] is True and len(m["steps"]) >= 1
    assert main(["validate", swarm]) == 0
    assert "all checks pass" in capsys.readouterr().out


def test_a_manifest_without_bodies_is_refused_or_caught():
    doc = plan_3x2()
    ts = generate(doc)
    m = json.loads(json.dumps(ts.manifest))
    del m["bodies"]
    with pytest.raises(SwarmFileError, match="bodies"):
        validate(TrajectorySet(ts.trajectories, m))
    m = json.loads(json.dumps(ts.manifest))
    m["bodies"] = m["bodies"][:2]  # the rest of the flight unchecked: not a pass
    rep = validate(TrajectorySet(ts.trajectories, m))
    assert "separation" in rep.failed


def test_an_unverified_plan_does_not_pass_the_dry_run():
    doc = plan_3x2()
    doc["verified"] = False
    doc["violations"] = ["step 0: piece {u0} has CM -0.5"]
    rep = validate(generate(doc), doc)
    assert rep.failed == ("plan_verified",)
    assert "CM -0.5" in rep.check("plan_verified").detail
