"""The baselines of refs [9] and [10] behave as the paper describes them."""

from __future__ import annotations

import os

import pytest

from transformars.errors import UnsupportedError
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm
from transformars.verify import verify_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def swarm(name):
    return load_swarm(os.path.join(ROOT, "swarm_configs", name))


def test_gandhi2020_flies_a_dead_unit_with_one_helper_and_goes_negative():
    p = plan_swarm(swarm("3x3_fault_pos8_unit.yaml"), method="gandhi2020")
    assert not p.verified
    assert p.min_cm < 0
    assert any("in transit" in v for v in p.violations)
    # the faulty unit travels with exactly one functional unit
    moves = [s for s in p.steps if "u8" in s.units]
    assert moves and all(len(s.units) == 2 for s in moves)
    # the verdict is the independent verifier's
    assert not verify_plan(p).ok


def test_gandhi2020_is_fine_with_a_single_failed_rotor():
    p = plan_swarm(swarm("3x3_fault_pos8_rotor.yaml"), method="gandhi2020")
    assert p.verified and p.min_cm > 0


@pytest.mark.parametrize("name", ["3x2_fault_pos3.yaml", "3x3_fault_pos8_unit.yaml",
                                  "3x3_fault_pos8_rotor.yaml"])
def test_huang2025_plans_rectangular_single_fault_files_safely(name):
    p = plan_swarm(swarm(name), method="huang2025")
    assert p.verified and p.min_cm > 0


def test_huang2025_matches_transformars_steps_on_3x2_within_one():
    s = swarm("3x2_fault_pos3.yaml")
    ours = plan_swarm(s)
    theirs = plan_swarm(s, method="huang2025")
    assert abs(len(ours.steps) - len(theirs.steps)) <= 1


def test_huang2025_mcs_uses_attached_units_only():
    p = plan_swarm(swarm("3x2_fault_pos3.yaml"), method="huang2025")
    assert all(s.kind != "vmcs" for s in p.steps)


def test_huang2025_refuses_several_faults_and_other_shapes_naming_the_limit():
    with pytest.raises(UnsupportedError, match="single faulty unit"):
        plan_swarm(swarm("3x2_two_faults.yaml"), method="huang2025")
    with pytest.raises(UnsupportedError, match="rectangular"):
        plan_swarm(swarm("hollow_3x3.yaml"), method="huang2025")


@pytest.mark.parametrize("name", ["3x2_fault_pos3.yaml", "3x3_fault_pos8_unit.yaml",
                                  "3x3_fault_pos8_rotor.yaml"])
def test_huang2025_is_ref_10s_sequence(name):
    # ref [10]'s public code: the target is translated so the faulty unit never flies, the
    # other units move one at a time, each detached only with fewer than three docked
    # neighbours, and the part of the overlap that holds the faulty unit stays
    s = swarm(name)
    p = plan_swarm(s, method="huang2025")
    assert p.verified
    f = next(u for u in s.units if u.faulty)
    assert p.requested_target[s.ids.index(f.id)] == tuple(f.cell)
    assert all(f.id not in st.units for st in p.steps)
    assert all(len(st.units) == 1 for st in p.steps)
    cells = {u.id: tuple(u.cell) for u in s.units}
    for st in p.steps:
        occ = set(cells.values())
        c = cells[st.units[0]]
        docked = sum((c[0] + d[0], c[1] + d[1]) in occ for d in ((1, 0), (-1, 0), (0, 1),
                                                                 (0, -1)))
        assert docked < 3
        assert c == st.path[0]
        cells[st.units[0]] = st.path[-1]
    # every unit moved once at most, and to a cell of the translated target
    moved = [st.units[0] for st in p.steps]
    assert len(moved) == len(set(moved))
    assert set(cells.values()) == set(p.requested_target)


def test_huang2025_on_the_3x2_keeps_the_steps_of_ours():
    # Fig. 6: "the same number of disassembly and assembly steps"
    s = swarm("3x2_fault_pos3.yaml")
    ours, ref10 = plan_swarm(s), plan_swarm(s, method="huang2025")
    assert len(ours.steps) == len(ref10.steps) == 2
    assert ours.operations == ref10.operations == 4
