"""`transformars plan` / `compare`, PLAN.json reading and writing, and plots."""

from __future__ import annotations

import json
import os

import pytest

from transformars.cli import main
from transformars.plan_io import REQUIRED_KEYS, PlanFileError, read_plan
from transformars.verify import verify_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cfg(name):
    return os.path.join(ROOT, "swarm_configs", name)


def test_plan_writes_a_verified_plan_json(tmp_path, capsys):
    out = tmp_path / "PLAN.json"
    assert main(["plan", cfg("3x2_two_faults.yaml"), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "transfer" in text and "total: " in text and "verified: yes" in text
    doc = read_plan(out)
    for key in REQUIRED_KEYS:
        assert key in doc
    assert doc["method"] == "transformars" and doc["verified"] is True
    assert doc["unit_type"] == "mars_quad" and doc["spacing"] == pytest.approx(0.53)
    assert round(doc["metrics"]["min_cm"], 4) == 1.3736
    assert doc["metrics"]["steps"] == len(doc["steps"])
    for st in doc["steps"]:
        for a, b in zip(st["path"], st["path"][1:]):
            assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
    assert verify_plan(doc).ok


def test_same_file_same_bytes(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    main(["plan", cfg("heart_11.yaml"), "--json", str(a)])
    main(["plan", cfg("heart_11.yaml"), "--json", str(b)])
    assert a.read_bytes() == b.read_bytes()


def test_failing_baseline_is_written_unverified_with_exit_1(tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["plan", cfg("3x3_fault_pos8_unit.yaml"), "--method", "gandhi2020",
                 "--json", str(out)]) == 1
    doc = json.loads(out.read_text())
    assert doc["verified"] is False and doc["violations"]
    assert "violation:" in capsys.readouterr().err


def test_unsupported_baseline_exits_1_naming_the_limit(capsys):
    assert main(["plan", cfg("hollow_3x3.yaml"), "--method", "huang2025"]) == 1
    assert "rectangular" in capsys.readouterr().err


def test_assembly_that_cannot_hover_exits_1_and_writes_nothing(tmp_path, capsys):
    swarm = tmp_path / "bad.yaml"
    swarm.write_text("unit_type: mars_quad\nunits:\n"
                     "  - {id: a, cell: [0, 0], fault: unit}\n"
                     "  - {id: b, cell: [1, 0]}\n")
    out = tmp_path / "PLAN.json"
    assert main(["plan", str(swarm), "--json", str(out)]) == 1
    assert "cannot hover" in capsys.readouterr().err
    assert not out.exists()


def test_options_override_the_swarm_file(tmp_path):
    out = tmp_path / "p.json"
    assert main(["plan", cfg("hollow_3x3.yaml"), "--c1", "4", "--min-cm", "0.5",
                 "--clearance-rule", "same-row", "--json", str(out)]) == 0
    doc = read_plan(out)
    # the scenario's geofence: cells keep half a spacing plus the clearance inside it
    assert doc["planner"] == {"c1": 4.0, "c2": -0.1, "min_cm": 0.5, "clearance_rule": "same-row",
                              "vmcs_choice": "algorithm1",
                              "geofence_margin": pytest.approx(0.53 / 2 + 0.05)}
    assert doc["metrics"]["min_cm"] > 0.5


def test_read_plan_names_the_file_and_the_key(tmp_path):
    out = tmp_path / "p.json"
    main(["plan", cfg("3x2_fault_pos3.yaml"), "--json", str(out)])
    doc = json.loads(out.read_text())
    del doc["metrics"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(PlanFileError, match="bad.json.*metrics"):
        read_plan(bad)
    doc = json.loads(out.read_text())
    doc["steps"][0]["path"] = [[0, "x"]]
    bad.write_text(json.dumps(doc))
    with pytest.raises(PlanFileError, match=r"steps\[0\]\.path"):
        read_plan(bad)
    bad.write_text("{not json")
    with pytest.raises(PlanFileError, match="not JSON"):
        read_plan(bad)


def test_compare_prints_table_one(capsys):
    assert main(["compare", cfg("3x3_fault_pos8_unit.yaml"), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by = {r["method"]: r for r in rows}
    assert by["transformars"]["safe"] is True
    assert by["gandhi2020"]["safe"] is False and by["gandhi2020"]["min_cm"] < 0
    assert by["huang2025"]["supported"] is True
    assert main(["compare", cfg("heart_11.yaml")]) == 0
    text = capsys.readouterr().out
    assert "huang2025" in text and "single faulty unit" in text


def test_plot_draws_one_or_several_methods(tmp_path):
    pytest.importorskip("matplotlib")
    one = tmp_path / "one.png"
    assert main(["plan", cfg("3x2_two_faults.yaml"), "--plot", str(one)]) == 0
    assert one.stat().st_size > 10_000
    many = tmp_path / "many.png"
    assert main(["compare", cfg("3x2_fault_pos3.yaml"), "--plot", str(many)]) == 0
    assert many.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_bytes_do_not_depend_on_the_hash_seed(tmp_path):
    import subprocess
    import sys

    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"p{seed}.json"
        env = dict(os.environ, PYTHONHASHSEED=seed)
        subprocess.run([sys.executable, "-m", "transformars.cli", "plan", cfg("triangle_9.yaml"),
                        "--json", str(out)], check=True, env=env, capture_output=True)
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
