"""Edited plans and trajectory folders are refused before anything flies (issue 18).

Unit ids are names, never paths; a truncated or edited PLAN.json, a CSV with NaN or a missing
column, a missing unit file, a manifest whose times disagree with its files: exit 2 naming
the file. ``validate`` recomputes what it can (every piece's CM, the swarm file's limits and
geofence) and refuses the five edited plans and folders the issue lists.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from trajectories.pieces import Piece, PiecewisePolynomial
from trajectories.trajectory_set import TrajectorySet, read_trajectory_dir, write_trajectory_dir
from transformars.cli import main
from transformars.errors import SwarmFileError
from transformars.swarmfile import loads_swarm

SCENARIO = Path(__file__).parent.parent / "swarm_configs" / "3x2_fault_pos3.yaml"


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A swarm file, its PLAN.json and its trajectory folder, made once."""
    d = tmp_path_factory.mktemp("made")
    swarm = d / "swarm.yaml"
    shutil.copy(SCENARIO, swarm)
    assert main(["plan", str(swarm), "--json", str(d / "PLAN.json")]) == 0
    assert main(["trajectories", str(d / "PLAN.json"), "--out", str(d / "traj")]) == 0
    return d


def _plan(made, tmp_path, edit) -> Path:
    doc = json.loads((made / "PLAN.json").read_text())
    edit(doc)
    p = tmp_path / "PLAN.json"
    p.write_text(json.dumps(doc))
    return p


def _folder(made, tmp_path, edit_manifest=None, edit_traj=None) -> Path:
    out = tmp_path / "traj"
    shutil.copytree(made / "traj", out)
    ts = read_trajectory_dir(out)
    m = json.loads(json.dumps(ts.manifest))
    trajs = dict(ts.trajectories)
    if edit_manifest:
        edit_manifest(m)
    if edit_traj:
        trajs = {u: edit_traj(t) for u, t in trajs.items()}
    write_trajectory_dir(TrajectorySet(trajs, m), out)
    return out


def test_the_made_plan_and_folder_pass_and_name_their_swarm_file(made):
    doc = json.loads((made / "PLAN.json").read_text())
    assert doc["swarm_file"]["path"] == str((made / "swarm.yaml").resolve())
    assert len(doc["swarm_file"]["sha256"]) == 64
    manifest = json.loads((made / "traj" / "manifest.json").read_text())
    assert manifest["swarm_file"] == doc["swarm_file"]
    assert main(["validate", str(made / "PLAN.json")]) == 0
    assert main(["validate", str(made / "traj")]) == 0


# --- unit ids are names -------------------------------------------------------------------

@pytest.mark.parametrize("uid", ["/abs/x", "../../x", "..", "a/b", "-rf", ".hidden", "a b"])
def test_a_path_like_id_is_refused_in_a_swarm_file(uid):
    with pytest.raises(SwarmFileError, match="not a plain name"):
        loads_swarm(f"unit_type: mars_quad\nunits:\n  - {{id: '{uid}', cell: [0, 0]}}\n")


@pytest.mark.parametrize("uid", ["/abs/x", "../../x"])
def test_a_path_like_id_is_refused_in_a_plan_and_nothing_is_written(made, tmp_path, uid,
                                                                     capsys):
    def edit(doc):
        doc["units"] = {(uid if k == "u1" else k): v for k, v in doc["units"].items()}

    p = _plan(made, tmp_path, edit)
    assert main(["trajectories", str(p), "--out", str(tmp_path / "out")]) == 2
    assert "not a plain name" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not Path("/abs/x.csv").exists()
    assert not (tmp_path.parent / "x.csv").exists()


def test_writing_a_set_with_a_path_like_id_is_refused(made, tmp_path):
    ts = read_trajectory_dir(made / "traj")
    bad = TrajectorySet({"../x": next(iter(ts.trajectories.values()))}, ts.manifest)
    with pytest.raises(SwarmFileError, match="not a plain name"):
        write_trajectory_dir(bad, tmp_path / "out")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("name", ["/dev/zero", "../u1.csv", "u2.csv"])
def test_a_manifest_file_field_cannot_point_elsewhere(made, tmp_path, name, capsys):
    out = tmp_path / "traj"
    shutil.copytree(made / "traj", out)
    m = json.loads((out / "manifest.json").read_text())
    m["units"]["u1"]["file"] = name
    (out / "manifest.json").write_text(json.dumps(m))
    assert main(["validate", str(out)]) == 2
    assert "must be 'u1.csv'" in capsys.readouterr().err


# --- plans and folders read with discipline ------------------------------------------------

def test_a_truncated_plan_is_refused(made, tmp_path, capsys):
    text = (made / "PLAN.json").read_text()
    (tmp_path / "PLAN.json").write_text(text[: len(text) // 2])
    assert main(["validate", str(tmp_path / "PLAN.json")]) == 2
    assert "PLAN.json: <json>: not JSON" in capsys.readouterr().err


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["unit_type_params"].update(mass=float("nan")), "<json>"),  # NaN: not JSON
    (lambda d: d["unit_type_params"].update(mass=-1.0), "unit_type_params.mass"),
    (lambda d: d["unit_type_params"].update(rotor_angles_deg=[], rotor_spins=[]),
     "unit_type_params.rotor_angles_deg"),
    (lambda d: d["unit_type_params"].update(spacing=-0.53), "unit_type_params.spacing"),
    (lambda d: d.update(unit_type="nope", unit_type_params=None), "unit_type"),
    (lambda d: d["units"]["u1"].update(efficiency=[1.5] * 4), "units.u1.efficiency"),
    (lambda d: d["units"]["u1"].update(fault="exploded"), "units.u1.fault"),
    (lambda d: d["steps"][0].update(cm="high"), "steps[0].cm"),
    (lambda d: d["flight"].update(max_velocity=1e9), "flight.max_velocity"),
])
def test_an_edited_plan_with_bad_values_is_refused(made, tmp_path, edit, field, capsys):
    p = _plan(made, tmp_path, edit)
    assert main(["validate", str(p)]) == 2
    assert f": {field}: " in capsys.readouterr().err


def test_a_csv_with_nan_or_a_missing_column_or_a_missing_file_is_refused(made, tmp_path,
                                                                         capsys):
    out = tmp_path / "traj"
    shutil.copytree(made / "traj", out)
    lines = (out / "u2.csv").read_text().splitlines()
    row = lines[2].split(",")
    (out / "u2.csv").write_text("\n".join(lines[:2] + [",".join(row[:-1])] + lines[3:]) + "\n")
    assert main(["validate", str(out)]) == 2
    assert "u2.csv:3: expected 33 columns, got 32" in capsys.readouterr().err
    row[5] = "nan"
    (out / "u2.csv").write_text("\n".join(lines[:2] + [",".join(row)] + lines[3:]) + "\n")
    assert main(["validate", str(out)]) == 2
    assert "u2.csv:3: every value must be finite" in capsys.readouterr().err
    (out / "u2.csv").unlink()
    assert main(["validate", str(out)]) == 2
    assert "its file is missing" in capsys.readouterr().err


def test_manifest_times_that_disagree_with_the_files_are_refused(made, tmp_path, capsys):
    out = _folder(made, tmp_path, edit_manifest=lambda m: m.update(duration=m["duration"] + 3))
    assert main(["validate", str(out)]) == 2
    assert "but the manifest says the flight ends at" in capsys.readouterr().err


def test_a_swarm_file_changed_since_the_plan_is_refused(made, tmp_path, capsys):
    d = tmp_path / "m"
    shutil.copytree(made, d)
    doc = json.loads((d / "PLAN.json").read_text())
    doc["swarm_file"]["path"] = str(d / "swarm.yaml")
    (d / "PLAN.json").write_text(json.dumps(doc))
    (d / "swarm.yaml").write_text((d / "swarm.yaml").read_text() + "# edited\n")
    assert main(["validate", str(d / "PLAN.json")]) == 2
    assert "changed since the plan was made" in capsys.readouterr().err


def test_fly_refuses_a_folder_whose_swarm_file_changed_as_validate_does(made, tmp_path, capsys):
    # issue 11: `fly DIR` runs the one check of `validate DIR` (the swarm file's SHA-256 too),
    # before anything starts: the same exit status and message, no report written
    swarm = tmp_path / "swarm.yaml"
    shutil.copy(made / "swarm.yaml", swarm)
    out = _folder(made, tmp_path, edit_manifest=lambda m: m["swarm_file"].update(
        path=str(swarm.resolve())))
    assert main(["validate", str(out)]) == 0
    swarm.write_text(swarm.read_text() + "# edited\n")
    assert main(["validate", str(out)]) == 2
    refused = capsys.readouterr().err
    assert "changed since the plan was made" in refused
    report = tmp_path / "REPORT.json"
    assert main(["fly", str(out), "--lockstep", "--report", str(report)]) == 2
    assert capsys.readouterr().err == refused
    assert not report.exists()


# --- the five edited plans and folders of the issue -----------------------------------------

def _fails(capsys, *checks):
    out = capsys.readouterr().out
    for c in checks:
        assert f"FAIL  {c}" in out, out


def test_a_plan_edited_to_fly_a_dead_unit_alone_is_refused(made, tmp_path, capsys):
    def edit(doc):
        dead = next(u for u, v in doc["units"].items() if v["fault"] == "unit")
        i, j = doc["units"][dead]["cell"]
        doc["steps"].insert(0, {"kind": "transfer", "units": [dead], "path": [[i, j], [i, j + 1]],
                                "path_length": 1, "transit_cm": -9.07, "cm": -9.07})
        doc["steps"].insert(1, {"kind": "transfer", "units": [dead], "path": [[i, j + 1], [i, j]],
                                "path_length": 1, "transit_cm": -9.07, "cm": 3.4264})
        doc["verified"] = True

    assert main(["validate", str(_plan(made, tmp_path, edit))]) == 1
    _fails(capsys, "recomputed")


def test_a_plan_with_its_limits_raised_is_refused(made, tmp_path, capsys):
    # within the swarm-file ranges (so not refused as malformed) but not the swarm's limits
    p = _plan(made, tmp_path, lambda d: d["flight"].update(max_velocity=15.0))
    assert main(["validate", str(p)]) == 1
    _fails(capsys, "swarm")


def test_a_plan_with_its_geofence_removed_is_refused(made, tmp_path, capsys):
    p = _plan(made, tmp_path, lambda d: d["flight"].update(geofence=None))
    assert main(["validate", str(p)]) == 1
    _fails(capsys, "swarm")


def test_a_folder_shifted_100_m_with_its_fence_deleted_is_refused(made, tmp_path, capsys):
    def shift(t: PiecewisePolynomial) -> PiecewisePolynomial:
        pieces = []
        for p in t.pieces:
            c = p.coeffs.copy()
            c[0, 0] += 100.0
            pieces.append(Piece(p.duration, c))
        return PiecewisePolynomial(tuple(pieces))

    def edit(m):
        m["origin"][0] += 100.0
        m["geofence"] = None

    out = _folder(made, tmp_path, edit_manifest=edit, edit_traj=shift)
    assert main(["validate", str(out)]) == 1
    _fails(capsys, "geofence", "swarm")


def _scale_times(obj, k):
    if isinstance(obj, dict):
        return {key: (v / k if key in ("t0", "t1", "duration", "start_time", "end_time")
                      and isinstance(v, float) else _scale_times(v, k)) for key, v in obj.items()}
    if isinstance(obj, list):
        return [_scale_times(v, k) for v in obj]
    return obj


def test_a_folder_sped_up_four_times_with_its_limits_raised_is_refused(made, tmp_path, capsys):
    import numpy as np

    k = 4.0

    def fast(t: PiecewisePolynomial) -> PiecewisePolynomial:
        # p(t) on [0, d] becomes p(k t) on [0, d / k]: coefficient n scales by k^n
        return PiecewisePolynomial(tuple(Piece(p.duration / k, p.coeffs * k ** np.arange(8))
                                         for p in t.pieces))

    def edit(m):
        m.update(_scale_times(m, k))
        for name, power in (("max_velocity", 1), ("max_acceleration", 2), ("max_jerk", 3)):
            m["limits"][name] *= k ** power
            m["contact_limits"][name] *= k ** power

    out = _folder(made, tmp_path, edit_manifest=edit, edit_traj=fast)
    assert main(["validate", str(out)]) == 1
    _fails(capsys, "velocity", "swarm")
