"""In-flight recovery, the parts without a SITL: fault reading, assessment, re-planning from
where the swarm is, in-air trajectories, mission legs, snapping to the grid."""

from __future__ import annotations

import numpy as np
import pytest

from flight.mission import FaultSpec
from flight.recovery import (
    FleetState,
    assess_pieces,
    fault_from_event,
    merge_fault,
    plan_recovery,
    snap_to_grid,
)
from flight.transport import EventKind, TransportEvent
from swarm_configs import scenario_path
from trajectories.generate import generate_mission_legs
from trajectories.profiles import Limits
from trajectories.validate import validate
from transformars.errors import InfeasibleError
from transformars.model import MARS_QUAD
from transformars.swarmfile import load_swarm, loads_swarm
from transformars.verify import verify_plan

SQUARE = """
unit_type: mars_quad
units:
  - {id: u1, cell: [0, 0], fault: [1]}
  - {id: u2, cell: [1, 0]}
  - {id: u3, cell: [0, 1]}
  - {id: u4, cell: [1, 1]}
flight: {geofence: [[-3, -3, 0], [4, 4, 3]]}
"""


def _ev(text: str, unit: str = "u4", **data: object) -> TransportEvent:
    return TransportEvent(EventKind.FAULT, 6.0, (unit,), text, data)


def test_fault_events_are_read_from_the_sitl_text_or_data():
    assert fault_from_event(_ev("u4: whole unit failed; body CM 8.1 -> 6.9")) == ("u4", "unit")
    assert fault_from_event(_ev("u4: rotors 0, 3 failed; body CM 8 -> 5")) == ("u4", (0, 3))
    assert fault_from_event(_ev("u4: rotor 2 failed; body CM 8 -> 7")) == ("u4", (2,))
    assert fault_from_event(_ev("odd text", fault=[1])) == ("u4", (1,))
    # unreadable: the injected fault of that unit, else the whole unit (conservative)
    known = [FaultSpec(5.9, "u4", (1, 2))]
    assert fault_from_event(_ev("link cut"), known) == ("u4", (1, 2))
    assert fault_from_event(_ev("link cut")) == ("u4", "unit")


def test_faults_add_up_and_a_dead_unit_stays_dead():
    assert merge_fault("none", (2,)) == (2,)
    assert merge_fault((0,), (2,)) == (0, 2)
    assert merge_fault((0,), "unit") == "unit" and merge_fault("unit", (1,)) == "unit"


def test_a_piece_left_uncontrollable_is_found_and_a_healthy_one_is_not_evaluated():
    cells = {"u1": (0, 0), "u2": (1, 0), "u3": (5, 5)}
    out = assess_pieces(cells, {"u1": (0,), "u2": "unit", "u3": "none"}, MARS_QUAD)
    bad = next(p for p in out if "u1" in p.units)
    assert set(bad.units) == {"u1", "u2"} and bad.cm < 0 and not bad.controllable
    ok = next(p for p in out if p.units == ("u3",))
    assert ok.cm is None and ok.controllable
    # the 2x2 with a failed rotor and a dead unit on the diagonal still hovers
    sq = {"u1": (0, 0), "u2": (1, 0), "u3": (0, 1), "u4": (1, 1)}
    (p,) = assess_pieces(sq, {"u1": (0,), "u4": "unit"}, MARS_QUAD)
    assert p.controllable and p.cm == pytest.approx(0.3061, abs=1e-4)


def test_too_few_normal_units_is_a_clear_infeasibility():
    sw = loads_swarm(SQUARE)
    faults = {u.id: u.fault for u in sw.units}
    faults["u2"] = "unit"  # next to u1, whose rotor 1 failed: hovers (CM 0.19), no VMCS
    st = FleetState({u.id: u.cell for u in sw.units}, faults, (0.0, 0.0, 0.0), 1.0)
    assert assess_pieces(st.cells, faults, MARS_QUAD)[0].cm == pytest.approx(0.1934, abs=1e-4)
    with pytest.raises(InfeasibleError, match="too few normal units"):
        plan_recovery(sw, st)


def test_no_recovery_is_planned_from_a_fleet_measured_on_the_ground():
    # what the driver would measure after its assembly came down: a clear infeasibility
    # (the driver lands and says why), not the generator's ValueError
    sw = load_swarm(scenario_path("mission_3x3_hover"))
    faults = {u.id: u.fault for u in sw.units}
    faults["u8"] = "unit"
    for z in (0.0, -0.00047):
        st = FleetState({u.id: u.cell for u in sw.units}, faults, (0.0, 0.0, 0.0), z)
        with pytest.raises(InfeasibleError, match="not above the ground"):
            plan_recovery(sw, st)


def test_recovery_plans_from_a_moved_split_assembly_and_flies_from_the_air():
    sw = load_swarm(scenario_path("mission_3x3_hover"))
    faults = {u.id: u.fault for u in sw.units}
    faults["u8"] = "unit"
    cells = {u.id: u.cell for u in sw.units}
    # u3 has drifted off as a piece of its own (a fault caught it mid-move)
    cells["u3"] = (3, 3)
    origin, altitude = (0.7, -0.4, 0.0), 1.3
    shape = tuple(u.cell for u in sw.units)  # the square it is meant to be
    with pytest.raises(InfeasibleError, match="several pieces"):
        plan_recovery(sw, FleetState(cells, faults, origin, altitude))
    rp = plan_recovery(sw, FleetState(cells, faults, origin, altitude, shape))
    assert rp.plan.verified and verify_plan(rp.plan).ok
    assert rp.plan.initial_cells[2] == (3, 3)
    m = rp.tset.manifest
    assert m["takeoff"] is None and m["land"] is None and m["origin"] == list(origin)
    rep = validate(rp.tset, rp.plan_doc)  # what the driver runs before the set is sent
    assert rep.ok, rep.format()
    w = sw.unit_type.spacing
    for u, c in cells.items():  # hovering at rest where the units are, at t = 0
        p = rp.tset.trajectories[u].evaluate(0.0)
        np.testing.assert_allclose(p[:3], [origin[0] + c[0] * w, origin[1] + c[1] * w,
                                           altitude], atol=1e-9)
        np.testing.assert_allclose(rp.tset.trajectories[u].evaluate(0.0, 1)[:3], 0, atol=1e-9)
    for u, c in rp.plan_doc["target"].items():  # and end hovering over the target cells
        end = rp.tset.trajectories[u].evaluate(m["duration"])
        np.testing.assert_allclose(end[:3], [origin[0] + c[0] * w, origin[1] + c[1] * w,
                                             altitude], atol=1e-6)
    # the dead unit ends where the optimal target puts it, inside a controllable assembly
    assert rp.plan.target_cm > 0 and rp.plan.min_cm > 0
    assert rp.plan_s > 0 and rp.generate_s > 0


def test_nothing_to_fly_when_the_fault_is_already_where_it_should_be():
    sw = load_swarm(scenario_path("mission_3x3_hover"))  # rotor fault on the centre: optimal
    st = FleetState({u.id: u.cell for u in sw.units}, {u.id: u.fault for u in sw.units},
                    (0.0, 0.0, 0.0), 1.0)
    rp = plan_recovery(sw, st)
    assert rp.plan.steps == () and rp.tset is None


def test_mission_legs_carry_the_assembly_rigidly_to_each_waypoint():
    sw = load_swarm(scenario_path("mission_heart_waypoints"))
    cells = {u.id: u.cell for u in sw.units}
    wps = sw.mission["waypoints"]
    tset = generate_mission_legs(cells, spacing=0.53, origin=(0, 0, 0), altitude=1.0,
                                 waypoints=wps, speed=0.3, hover_s=2.0,
                                 limits=Limits(0.5, 1.0, 2.0),
                                 geofence=[list(p) for p in sw.flight.geofence])
    rep = validate(tset)
    assert rep.ok, rep.format()
    m = tset.manifest
    xy = np.array([c for c in cells.values()], dtype=float) * 0.53
    for t, wp in zip(m["waypoint_times"], wps):
        centre = np.mean([tr.evaluate(t)[:3] for tr in tset.trajectories.values()], axis=0)
        np.testing.assert_allclose(centre, [*wp], atol=1e-6)
    np.testing.assert_allclose(m["displacement"], np.subtract(wps[-1], [*xy.mean(axis=0), 1.0]),
                               atol=1e-9)
    speeds = np.abs(np.array([tset.trajectories["u1"].evaluate(t, 1)[:3]
                              for t in np.linspace(0, m["duration"], 400)]))
    assert speeds.max() <= 0.3 + 1e-6
    assert m["duration"] == pytest.approx(m["waypoint_times"][-1] + 2.0)
    # a waypoint that takes the heart out of its fence fails the dry run
    far = generate_mission_legs(cells, spacing=0.53, origin=(0, 0, 0), altitude=1.0,
                                waypoints=[[5.5, 1.0, 1.0]], speed=0.3, hover_s=0.0,
                                limits=Limits(0.5, 1.0, 2.0),
                                geofence=[list(p) for p in sw.flight.geofence])
    assert validate(far).failed == ("geofence",)


def test_bodies_are_snapped_to_free_cells_they_can_reach():
    cells = {"a": (0, 0), "b": (1, 0), "c": (3, 0)}
    bodies = {"a": 1, "b": 1, "c": 2}
    w = 0.5
    pos = {"a": (0.01, 0.01, 1.0), "b": (0.51, 0.01, 1.0), "c": (1.3, 0.2, 1.0)}
    out, moves, origin = snap_to_grid(pos, cells, bodies, (0.0, 0.0, 0.0), w)
    # the largest body, a-b, defines the grid (the origin follows it) and does not move;
    # c goes to the nearest of its four surrounding cells
    assert origin == pytest.approx((0.01, 0.01, 0.0))
    assert out == {"a": (0, 0), "b": (1, 0), "c": (3, 0)}
    assert [b for b, _ in moves] == [2] and moves[0][1] == pytest.approx(np.hypot(0.21, 0.19))
    # c stopped close to b: it is not brought closer (no docking by a blind go-to)
    out, _, _ = snap_to_grid({**pos, "c": (1.1, 0.01, 1.0)}, cells, bodies, (0, 0, 0), w)
    assert out["c"] == (3, 0)
    # c stopped far enough: the nearest cell next to b
    out, _, _ = snap_to_grid({**pos, "c": (1.0, 0.6, 1.0)}, cells, bodies, (0, 0, 0), w)
    assert out["c"] == (2, 1)
    # nowhere to go: the four cells around it are all taken
    sq = {"a": (0, 0), "b": (1, 0), "d": (0, 1), "e": (1, 1), "c": (5, 5)}
    sq_pos = {u: (c[0] * w, c[1] * w, 1.0) for u, c in sq.items()}
    sq_pos["c"] = (0.25, 0.25, 1.0)
    with pytest.raises(InfeasibleError, match="no free cells"):
        snap_to_grid(sq_pos, sq, {"a": 1, "b": 1, "d": 1, "e": 1, "c": 2}, (0, 0, 0), w)


# ------------------------------------------------------------------ model CM (real vehicles)


def _states_of(cells, *, w=MARS_QUAD.spacing, body=None, flying=None, cm=None, origin=(1.0, 2.0)):
    from flight.transport import UnitState

    out = {}
    for u, (i, j) in cells.items():
        pos = np.array([origin[0] + i * w + 0.004, origin[1] + j * w - 0.003, 1.0])
        out[u] = UnitState(u, 5.0, pos, np.zeros(3), flying=(flying or {}).get(u, True),
                           body=(body or {}).get(u, 7), cm=cm)
    return out


def test_model_cm_is_the_cm_of_the_measured_body_shape_and_ignores_healthy_bodies():
    from flight.cm_watch import ModelCm
    from transformars.cm import controllability_margin
    from transformars.model import effective_efficiency

    cells = {"a": (0, 0), "b": (1, 0), "c": (2, 0), "d": (0, 1), "e": (1, 1), "f": (2, 1)}
    faults = {"c": "unit", "a": (0,)}
    m = ModelCm(MARS_QUAD, MARS_QUAD.spacing, {})
    cms = m.margins(_states_of(cells), faults, (1.0, 2.0, 0.0))
    eff = np.array([effective_efficiency(faults.get(u, "none"), None, 4) for u in cells])
    want = controllability_margin(list(cells.values()), eff, MARS_QUAD)
    assert set(cms) == set(cells) and all(v == pytest.approx(want) for v in cms.values())
    # the same shape anywhere on the grid: the same CM (from the cache)
    shifted = _states_of({u: (i + 3, j - 2) for u, (i, j) in cells.items()})
    assert m.margins(shifted, faults, (1.0, 2.0, 0.0))["a"] == pytest.approx(want)
    # no faulty unit in the body: nothing to watch
    assert m.margins(_states_of(cells), {}, (1.0, 2.0, 0.0)) == {}


def test_model_cm_keeps_a_landing_body_whole_and_leaves_out_units_landed_apart():
    from flight.cm_watch import ModelCm

    cells = {"a": (0, 0), "b": (1, 0), "c": (0, 1), "d": (1, 1)}
    faults = {"a": (1,)}
    m = ModelCm(MARS_QUAD, MARS_QUAD.spacing, {})
    whole = m.margins(_states_of(cells), faults, (1.0, 2.0, 0.0))["a"]
    assert whole > 0
    # b touched down first while the body lands: the body does not split
    landing = _states_of(cells, flying={"b": False})
    assert m.margins(landing, faults, (1.0, 2.0, 0.0))["a"] == pytest.approx(whole)
    assert "b" not in m.margins(landing, faults, (1.0, 2.0, 0.0))
    # b landed apart (given up): the rest is a three-unit L with the faulty unit
    alone = m.margins(landing, faults, (1.0, 2.0, 0.0), exclude={"b"})["a"]
    assert alone != pytest.approx(whole)


def test_model_cm_groups_units_without_body_ids_by_grid_adjacency_and_fills_states():
    from flight.cm_watch import ModelCm

    cells = {"a": (0, 0), "b": (1, 0), "c": (4, 0), "d": (5, 0)}
    faults = {"a": "unit"}
    st = _states_of(cells, body={u: -1 for u in cells})
    m = ModelCm(MARS_QUAD, MARS_QUAD.spacing, {})
    cms = m.margins(st, faults, (1.0, 2.0, 0.0))
    assert set(cms) == {"a", "b"} and cms["a"] <= 0  # a dead unit and one healthy: cannot fly
    # lifting off one by one: the pair still counts whole while b is not flying yet
    lifting = _states_of(cells, body={u: -1 for u in cells}, flying={"b": False})
    assert m.margins(lifting, faults, (1.0, 2.0, 0.0))["a"] == pytest.approx(cms["a"])
    filled, rec = m.fill(st, faults, (1.0, 2.0, 0.0))
    assert filled["a"].faulty and filled["a"].cm == pytest.approx(cms["a"])
    assert {s.unit for s in rec} == {"a", "b"}
    # vehicles that report their own CM (the SITL) are left as they are
    sitl = _states_of(cells, cm=3.0)
    assert m.fill(sitl, faults, (1.0, 2.0, 0.0)) == (sitl, [])
