"""Generation from hand-made plans: geometry, rigid groups, holds, manifest, errors."""

import copy

import numpy as np
import pytest

from trajectories.generate import generate
from trajectories.validate import validate
from transformars.errors import InfeasibleError, SwarmFileError

W = 0.53
ALT = 1.0


def plan_3x2():
    """A 3x2 assembly (u0 faulty at (0,0)); u5 detaches, flies around and re-docks at (3,0);
    then the two-unit group u3+u4 flies over the top and docks at (2,1)-(3,1)."""
    units, k = {}, 0
    for j in range(2):
        for i in range(3):
            units[f"u{k}"] = {"cell": [i, j], "fault": "unit" if k == 0 else "none"}
            k += 1
    steps = [
        {"kind": "clearance", "units": ["u5"], "path": [[2, 1], [3, 1], [3, 0]],
         "transit_cm": None, "cm": None},
        {"kind": "transfer", "units": ["u3", "u4"],
         "path": [[0, 1], [0, 2], [1, 2], [2, 2], [2, 1]], "transit_cm": None, "cm": None},
    ]
    target = {u: v["cell"] for u, v in units.items()}
    target.update({"u5": [3, 0], "u3": [2, 1], "u4": [3, 1]})
    return {"method": "transformars", "verified": True, "unit_type": "mars_quad",
            "spacing": W, "origin": [0.0, 0.0, 0.0],
            "flight": {"altitude": ALT, "max_velocity": 0.5, "max_acceleration": 1.0,
                       "max_jerk": 2.0, "clearance": 0.05,
                       "geofence": [[-2, -2, 0], [4, 4, 3]]},
            "planner": {"min_cm": 0.0}, "units": units, "target": target, "steps": steps,
            "initial_cm": None, "target_cm": None,
            "metrics": {"steps": len(steps), "min_cm": None, "mean_cm": None,
                        "path_length": sum(len(s["path"]) - 1 for s in steps)}}


def plan_two_far_groups():
    """Two separate pairs far apart, each moving one cell: the concurrent mode overlaps them."""
    units = {"a1": {"cell": [0, 0], "fault": "none"}, "a2": {"cell": [1, 0], "fault": "none"},
             "b1": {"cell": [6, 0], "fault": "none"}, "b2": {"cell": [7, 0], "fault": "none"}}
    steps = [
        {"kind": "transfer", "units": ["a2"], "path": [[1, 0], [1, 1], [0, 1]],
         "transit_cm": None, "cm": None},
        {"kind": "transfer", "units": ["b2"], "path": [[7, 0], [7, 1], [6, 1]],
         "transit_cm": None, "cm": None},
    ]
    target = {"a1": [0, 0], "a2": [0, 1], "b1": [6, 0], "b2": [6, 1]}
    doc = plan_3x2()
    doc.update(units=units, steps=steps, target=target)
    doc["flight"]["geofence"] = None
    return doc


def test_every_unit_starts_on_the_ground_and_ends_landed_on_its_target():
    doc = plan_3x2()
    ts = generate(doc)
    m = ts.manifest
    for u, tr in ts.trajectories.items():
        i, j = doc["units"][u]["cell"]
        np.testing.assert_allclose(tr.evaluate(0.0)[:3], [i * W, j * W, 0.0], atol=1e-12)
        ti, tj = doc["target"][u]
        np.testing.assert_allclose(tr.evaluate(m["land"]["t0"])[:3], [ti * W, tj * W, ALT],
                                   atol=1e-9)
        np.testing.assert_allclose(tr.evaluate(tr.duration)[:3], [ti * W, tj * W, 0.0],
                                   atol=1e-9)
        assert tr.duration == pytest.approx(m["land"]["t1"])
    # the whole assembly takes off together: identical z profiles
    ts_ = np.linspace(0, m["takeoff"]["t1"], 40)
    z = [tr.evaluate(ts_)[:, 2] for tr in ts.trajectories.values()]
    for zz in z[1:]:
        np.testing.assert_allclose(zz, z[0], atol=1e-12)


def test_rigid_group_moves_identically_and_the_rest_holds():
    ts = generate(plan_3x2())
    m = ts.manifest
    step = m["steps"][1]
    assert step["units"] == ["u3", "u4"]
    t = np.linspace(step["t0"], step["t1"], 200)
    a = ts.trajectories["u3"].evaluate(t)
    b = ts.trajectories["u4"].evaluate(t)
    np.testing.assert_allclose(b - a, np.tile([W, 0, 0, 0], (len(t), 1)), atol=1e-12)
    assert np.ptp(a[:, 0]) > W  # it did move
    for u in ("u0", "u1", "u2", "u5"):
        p = ts.trajectories[u].evaluate(t)
        assert np.ptp(p, axis=0).max() == 0.0


def test_manifest_has_what_an_executor_needs():
    m = generate(plan_3x2()).manifest
    for key in ("spacing", "origin", "clearance", "limits", "units", "steps",
                "contact_windows", "takeoff", "land", "initial", "target", "bodies",
                "uploads"):
        assert key in m
    assert set(m["limits"]) == {"max_velocity", "max_acceleration", "max_jerk"}
    s0, s1 = m["steps"]
    assert s0["undock"] == s0["t0"] and s0["dock"] == s0["t1"]
    assert s0["leaves"] == ["u2", "u4"] and s0["joins"] == ["u2"]
    assert s1["joins"] == ["u2", "u5"]
    assert m["takeoff"]["t1"] < s0["t0"] < s0["t1"] < s1["t0"] < s1["t1"] < m["land"]["t0"]
    # contact windows: the detach and the docking approach of each step, declared
    wins = [w for w in m["contact_windows"] if w["step"] == 0]
    assert wins[0]["t0"] == s0["t0"] and wins[-1]["t1"] == s0["t1"]
    assert {"u5", "u2"} <= set(wins[-1]["units"])
    assert s0["t0"] < s0["detached"] <= s0["approach"] < s0["t1"]


def test_hand_made_plan_validates():
    doc = plan_3x2()
    rep = validate(generate(doc), doc)
    assert rep.ok, rep.format()


def test_concurrent_mode_overlaps_independent_steps_and_still_validates():
    doc = plan_two_far_groups()
    seq = generate(doc)
    con = generate(doc, concurrent=True)
    a, b = con.manifest["steps"]
    assert b["t0"] < a["t1"]  # flying at the same time
    assert con.manifest["duration"] < seq.manifest["duration"]
    rep = validate(con, doc)
    assert rep.ok, rep.format()


def test_concurrent_mode_gates_overlaps_on_the_cm_rule():
    doc = plan_two_far_groups()
    doc["units"]["a1"]["fault"] = "unit"  # the a-pair can't hover: any overlap is refused
    con = generate(doc, concurrent=True)
    a, b = con.manifest["steps"]
    assert b["t0"] >= a["t1"]
    doc2 = plan_two_far_groups()
    doc2["units"]["b1"]["fault"] = [0]
    doc2["planner"]["min_cm"] = 1e6  # nothing passes: back to the sequential order
    a, b = generate(doc2, concurrent=True).manifest["steps"]
    assert b["t0"] >= a["t1"]


def test_concurrent_mode_keeps_conflicting_steps_in_order():
    ts = generate(plan_3x2(), concurrent=True)
    a, b = ts.manifest["steps"]
    assert b["t0"] >= a["t1"]


def test_a_plan_step_that_does_not_start_where_its_unit_is_is_refused():
    doc = plan_3x2()
    doc["steps"][0]["path"] = [[1, 1], [1, 2]]
    with pytest.raises(InfeasibleError, match="step 0"):
        generate(doc)


def test_a_path_through_an_occupied_cell_is_refused():
    doc = plan_3x2()
    doc["steps"][0] = {"kind": "clearance", "units": ["u5"], "path": [[2, 1], [1, 1], [1, 2]],
                       "transit_cm": None, "cm": None}
    with pytest.raises(InfeasibleError, match="occupied by u4"):
        generate(doc)


def test_a_plan_that_misses_its_target_is_refused():
    doc = plan_3x2()
    doc["target"]["u5"] = [4, 0]
    with pytest.raises(InfeasibleError, match="u5"):
        generate(doc)


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.pop("units"), "units"),
    (lambda d: d["target"].pop("u1"), "target.u1"),
    (lambda d: d["steps"][1]["path"].__setitem__(2, [3, 3]), "steps[1].path[2]"),
    (lambda d: d["flight"].__setitem__("max_jerk", -1), "flight.max_jerk"),
])
def test_malformed_plans_name_the_field(edit, field):
    doc = copy.deepcopy(plan_3x2())
    edit(doc)
    with pytest.raises(SwarmFileError) as exc:
        generate(doc)
    assert exc.value.field == field


def test_long_moves_are_refitted_or_split_to_fit_half_the_memory():
    ts = generate(plan_3x2())
    for ups in ts.manifest["uploads"].values():
        for up in ups:
            assert up["n_bytes"] <= 2048 and up["byte_offset"] in (0, 2048)
    # with a memory of 1024 bytes (3 pieces a half) the moves need several uploads
    small = generate(plan_3x2(), memory_bytes=1024)
    ups = [up for up in small.manifest["uploads"]["u3"] if up["move"] == "step 1"]
    assert len(ups) > 1 and all(up["n_pieces"] <= 3 for up in ups)
    assert validate(small, plan_3x2()).ok


def test_a_pass_through_a_one_cell_gap_is_a_slow_declared_contact_window():
    # u2 flies from below the line (0,1)..(2,1) through the gap left at (1,1) between u0 and u1
    units = {"u0": {"cell": [0, 1], "fault": "none"}, "u1": {"cell": [2, 1], "fault": "none"},
             "u2": {"cell": [1, -1], "fault": "none"}, "u3": {"cell": [1, -2], "fault": "none"}}
    doc = plan_3x2()
    doc.update(units=units, target={"u0": [0, 1], "u1": [2, 1], "u2": [1, 3], "u3": [1, -2]},
               steps=[{"kind": "transfer", "units": ["u2"], "path": [[1, j] for j in range(-1, 4)],
                       "transit_cm": None, "cm": None}])
    doc["flight"]["geofence"] = None
    ts = generate(doc)
    wins = ts.manifest["contact_windows"]
    gap = [w for w in wins if {"u0", "u1", "u2"} <= set(w["units"])]
    assert len(gap) == 1
    t = np.linspace(gap[0]["t0"], gap[0]["t1"], 100)
    p = ts.trajectories["u2"].evaluate(t)
    v = ts.trajectories["u2"].evaluate(t, 1)
    assert np.ptp(p[:, 0]) < 1e-12  # along one axis
    assert np.abs(v[:, :3]).max() <= 0.5 * 0.5 + 1e-9  # at the contact limits
    rep = validate(ts, doc)
    assert rep.ok, rep.format()
    assert rep.check("contact").worst >= W - 1e-9


def test_uploads_as_poly4d_float32_stay_within_a_millimetre():
    from trajectories.pieces import PiecewisePolynomial
    from trajectories.poly4d import pack_poly4d, unpack_poly4d
    from trajectories.uploads import split_uploads

    ts = generate(plan_3x2())
    for u, tr in ts.trajectories.items():
        for s in ts.manifest["steps"]:
            if u not in s["units"]:
                continue
            for up in split_uploads(tr, s["t0"], s["t1"]):
                back = PiecewisePolynomial(unpack_poly4d(pack_poly4d(up.pieces)))
                t = np.linspace(0, up.duration, 300)
                exact = tr.evaluate(up.start_time + t)[:, :3]
                assert np.abs(back.evaluate(t)[:, :3] - exact).max() < 1e-4
