"""Planner (Algorithm 2) behaviour on the paper's scenarios and on hand-built swarms."""

from __future__ import annotations

import glob
import os

import pytest

from transformars.errors import InfeasibleError
from transformars.model import MARS_QUAD, PlannerParams
from transformars.plan_io import dumps_plan, plan_document
from transformars.planner import plan, plan_swarm
from transformars.swarmfile import load_swarm
from transformars.verify import verify_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "swarm_configs", "*.yaml")))
HEALTHY = [1.0, 1.0, 1.0, 1.0]
DEAD = [0.0, 0.0, 0.0, 0.0]


def _grid(w, h):
    return [(i, j) for j in range(h) for i in range(w)]


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.basename(p) for p in CONFIGS])
def test_every_scenario_plan_verifies(path):
    swarm = load_swarm(path)
    p = plan_swarm(swarm)
    assert p.verified and p.violations == ()
    rep = verify_plan(plan_document(swarm, p))
    assert rep.ok, rep.violations
    assert rep.steps == len(p.steps)
    assert rep.min_cm == pytest.approx(p.min_cm)


def test_3x2_two_whole_unit_faults_min_cm_is_the_line_of_three():
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "3x2_two_faults.yaml"))
    p = plan_swarm(swarm)
    assert round(p.min_cm, 4) == 1.3736
    assert len(p.steps) <= 5
    kinds = [s.kind for s in p.steps]
    assert "transfer" in kinds
    # every transfer carries a faulty unit with two normal units (the line of three)
    for s in p.steps:
        if s.kind == "transfer":
            assert len(s.units) == 3


def test_plan_is_deterministic_byte_for_byte():
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "heart_11.yaml"))
    a = dumps_plan(plan_document(swarm, plan_swarm(swarm)))
    b = dumps_plan(plan_document(swarm, plan_swarm(swarm)))
    assert a == b


def test_already_at_target_gives_an_empty_verified_plan():
    cells = _grid(3, 3)
    eff = [HEALTHY] * 9
    eff[4] = DEAD
    faulty = [k == 4 for k in range(9)]
    p = plan(cells, faulty, eff, MARS_QUAD, cells, PlannerParams(), ids=[f"u{k}" for k in range(9)])
    assert p.steps == () and p.verified
    assert p.min_cm == pytest.approx(8.1047, abs=1e-4)


def test_split_start_state_is_planned():
    # two pieces already apart: a 2x2 block with a dead unit next to nothing, and a loose line
    cells = [(0, 0), (1, 0), (0, 1), (1, 1), (4, 0), (5, 0)]
    faulty = [True, False, False, False, False, False]
    eff = [DEAD] + [HEALTHY] * 5
    target = [(1, 0), (0, 0), (2, 0), (0, 1), (1, 1), (2, 1)]
    p = plan(cells, faulty, eff, MARS_QUAD, target, PlannerParams(), ids=list("abcdef"))
    assert p.verified
    assert p.target[0] == (1, 0)
    assert set(p.target) == set(target)


def test_assembly_that_cannot_hover_is_refused_with_the_reason():
    cells = [(0, 0), (1, 0)]
    with pytest.raises(InfeasibleError, match="cannot hover as given"):
        plan(cells, [True, False], [DEAD, HEALTHY], MARS_QUAD, cells, PlannerParams(),
             ids=["a", "b"])


def test_too_few_normal_units_for_a_vmcs():
    # a line of five with dead units at both ends hovers, but each dead unit needs two
    # normal units of its own to be carried and there are only three
    cells = [(i, 0) for i in range(5)]
    eff = [DEAD, HEALTHY, HEALTHY, HEALTHY, DEAD]
    faulty = [True, False, False, False, True]
    target = [(1, 0), (0, 0), (2, 0), (4, 0), (3, 0)]
    with pytest.raises(InfeasibleError, match="too few normal units for a VMCS"):
        plan(cells, faulty, eff, MARS_QUAD, target, PlannerParams(), ids=list("abcde"))


def test_min_cm_option_is_honoured():
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "3x3_fault_pos8_unit.yaml"))
    p = plan_swarm(swarm, min_cm=1.0)
    assert p.verified and p.min_cm > 1.0


@pytest.mark.parametrize("name", ["heart_11.yaml", "3x2_two_faults.yaml", "triangle_9.yaml"])
def test_replanning_from_every_intermediate_state_verifies(name):
    # the in-flight recovery re-plans from wherever the swarm is, often split into pieces
    from transformars.plot import replay

    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", name))
    p = plan_swarm(swarm)
    for state in replay(p)[1:-1]:
        q = plan(state, swarm.faulty_mask(), swarm.efficiencies(), swarm.unit_type,
                 p.requested_target, swarm.planner, ids=swarm.ids)
        assert q.verified
        assert q.initial_cells == tuple(state)
        assert verify_plan(q).ok


def test_healthy_swarm_reassembles_without_cm_constraints():
    cells = [(i, 0) for i in range(4)]
    target = [(0, 0), (1, 0), (0, 1), (1, 1)]
    p = plan(cells, [False] * 4, [HEALTHY] * 4, MARS_QUAD, target, PlannerParams(),
             ids=list("abcd"))
    assert p.verified and set(p.target) == set(target)
    assert p.min_cm is None and all(s.cm is None for s in p.steps)


def test_duplicate_ids_are_refused():
    cells = [(0, 0), (1, 0)]
    with pytest.raises(InfeasibleError, match="unique"):
        plan(cells, [False, False], [HEALTHY] * 2, MARS_QUAD, cells, PlannerParams(),
             ids=["a", "a"])



def _attempts(swarm, vmcs_choice="fewest-moves", at_target=True):
    """(steps, path length) of every engine attempt on a swarm that passes verification."""
    from dataclasses import replace as _replace

    from transformars.baselines import strategy_for
    from transformars.cm import controllability_margin
    from transformars.engine import Stuck, run_engine
    from transformars.target import target_for_swarm
    from transformars.verify import verify_moves

    target = [tuple(c) for c in target_for_swarm(swarm).cells]
    cells = [tuple(c) for c in swarm.cells()]
    eff, faulty = swarm.efficiencies(), swarm.faulty_mask()
    tcm = float(controllability_margin(target, eff, swarm.unit_type))
    out = {}
    for variant in range(6):
        try:
            r = run_engine(cells, faulty, eff, swarm.unit_type, target, swarm.planner,
                           _replace(strategy_for("transformars", "relocation"),
                                    vmcs_choice=vmcs_choice, vmcs_at_target=at_target),
                           target_cm=tcm,
                           variant=variant)
        except Stuck:
            continue
        rep = verify_moves(cells, faulty, eff, swarm.unit_type,
                           [(s.units, s.path) for s in r.steps], r.cells, target)
        if rep.ok:
            out[variant] = (len(r.steps), rep.path_length)
    return out


def _unfenced(name):
    from dataclasses import replace

    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", name))
    return replace(swarm, flight=replace(swarm.flight, geofence=None))


def test_vmcs_placement_by_fewest_moves_takes_the_safe_shape_with_fewest_moves():
    # rotor fault at position 8: the best-CM pair (0.7875) would put two blockers in the way,
    # a pair with CM 0.7081 (still above min_cm) needs one: 3 steps instead of 5
    swarm = _unfenced("3x3_fault_pos8_rotor.yaml")
    p = plan_swarm(swarm, vmcs_choice="fewest-moves")
    assert p.verified and len(p.steps) == 3
    assert p.vmcs[0].cm == pytest.approx(0.7081, abs=1e-4)
    assert p.min_cm > swarm.planner.min_cm
    att = _attempts(swarm)
    assert att[0] == (3, p.path_length)  # fewest moves first: the option's first attempt
    assert att[1][0] == 5  # best CM first (Algorithm 1 to the letter): two steps more


def test_default_vmcs_is_algorithm_1s_best_cm():
    # Algorithm 1, lines 3-7: the fewest normal units (k = 1, a pair), then the highest CM
    swarm = _unfenced("3x3_fault_pos8_rotor.yaml")
    p = plan_swarm(swarm)
    assert p.verified and p.vmcs_choice == "algorithm1"
    assert len(p.vmcs) == 1 and len(p.vmcs[0].units) == 2
    assert p.vmcs[0].cm == pytest.approx(0.7875, abs=1e-4)


def test_default_uses_an_attached_mcs_that_already_holds_the_faulty_unit():
    # Algorithm 2, line 6: the bottom row (u7, u8, u9) already is a line of three with the
    # dead unit in the middle, so no unit moves to build the VMCS: it is those three
    swarm = _unfenced("3x3_fault_pos8_unit.yaml")
    p = plan_swarm(swarm)
    assert p.verified
    assert sorted(p.vmcs[0].units) == ["u7", "u8", "u9"]
    assert not any(s.kind == "vmcs" for s in p.steps)
    assert p.vmcs[0].cm == pytest.approx(1.3736, abs=1e-4)


def test_no_vmcs_for_a_faulty_unit_already_on_its_target():
    # our reading (not the paper's text): the rotor-faulty unit sits on its target cell and
    # the dead one must move; only the dead one gets a VMCS when that plan verifies
    import numpy as np

    from transformars.model import MARS_QUAD, PlannerParams
    from transformars.planner import plan

    cells = [(i, j) for j in range(3) for i in range(4)]
    eff = np.ones((12, 4))
    eff[0] = 0.0  # dead, corner (0, 0)
    eff[5, 1] = 0.0  # one rotor, inner cell (1, 1)
    faulty = [k in (0, 5) for k in range(12)]
    target = list(cells)
    target[0], target[6] = cells[6], cells[0]  # the dead unit to (2, 1), u6 to the corner
    p = plan(cells, faulty, eff, MARS_QUAD, target, PlannerParams(), ids=[f"u{k}" for k in
                                                                          range(12)])
    assert p.verified
    assert [v.faulty for v in p.vmcs] == ["u0"]


@pytest.mark.parametrize("name", ["heart_11.yaml", "cf21_lab.yaml", "triangle_9.yaml"])
def test_plan_is_the_shortest_verified_attempt(name):
    swarm = _unfenced(name)
    p = plan_swarm(swarm, vmcs_choice="fewest-moves")
    att = _attempts(swarm)
    assert p.verified
    assert (len(p.steps), p.path_length) == min(att.values())
    # the default: the shortest attempt of the first stage that has a verified one
    p = plan_swarm(swarm)
    for choice, at_target in (("attached-first", False), ("attached-first", True),
                              ("best-cm", True)):
        att = _attempts(swarm, choice, at_target)
        if att:
            break
    assert p.verified
    assert (len(p.steps), p.path_length) == min(att.values())


def test_first_verified_attempt_on_request():
    from transformars.target import target_for_swarm

    swarm = _unfenced("cf21_lab.yaml")
    t = target_for_swarm(swarm)
    args = (swarm.cells(), swarm.faulty_mask(), swarm.efficiencies(), swarm.unit_type, t.cells,
            swarm.planner)
    first = plan(*args, ids=swarm.ids, shortest=False)
    best = plan(*args, ids=swarm.ids)
    assert first.verified and best.verified
    assert first.attempt == 0 and best.attempt > 0
    assert len(best.steps) < len(first.steps)


def test_ties_are_broken_by_plan_quality():
    # the 3x2 with two dead units has placements of equal CM (within 1e-9): every one is
    # planned and the shortest plan wins, not the lexicographically first placement
    from transformars.planner import TIE_PLAN_MAX, plan
    from transformars.target import target_candidates_for_swarm

    swarm = _unfenced("3x2_two_faults.yaml")
    targets, complete = target_candidates_for_swarm(swarm, max_ties=TIE_PLAN_MAX)
    assert complete and len(targets) > 1
    assert len({t.cm for t in targets}) >= 1
    assert max(t.cm for t in targets) - min(t.cm for t in targets) <= 1e-9
    lengths = []
    for t in targets:
        p = plan(swarm.cells(), swarm.faulty_mask(), swarm.efficiencies(), swarm.unit_type,
                 t.cells, swarm.planner, ids=swarm.ids)
        lengths.append((len(p.steps), p.path_length))
    chosen = plan_swarm(swarm)
    assert chosen.verified
    assert (len(chosen.steps), chosen.path_length) == min(lengths)
    assert min(lengths) < lengths[0]  # the first placement alone would plan longer
