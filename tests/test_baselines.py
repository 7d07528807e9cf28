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
