"""The independent plan verification catches every kind of bad move."""

from __future__ import annotations

import copy
import os

import pytest

from transformars.model import MARS_QUAD
from transformars.plan_io import plan_document
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm
from transformars.verify import verify_moves, verify_plan

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
H = [1.0, 1.0, 1.0, 1.0]
D = [0.0, 0.0, 0.0, 0.0]

# a line of four: dead unit at 1, healthy elsewhere;  0 F 2 3  along i
CELLS = [(0, 0), (1, 0), (2, 0), (3, 0)]
FAULTY = [False, True, False, False]
EFF = [H, D, H, H]


def check(steps, final, requested=None, **kw):
    return verify_moves(CELLS, FAULTY, EFF, MARS_QUAD, steps, final,
                        requested if requested is not None else final, **kw)


def test_a_valid_move_passes():
    # unit 3 flies around to the other end: (3,0) -> (3,1) ... -> (-1,0)
    path = [(3, 0), (3, 1), (2, 1), (1, 1), (0, 1), (-1, 1), (-1, 0)]
    final = [(0, 0), (1, 0), (2, 0), (-1, 0)]
    rep = check([([3], path)], final)
    assert rep.ok, rep.violations
    assert rep.path_length == 6
    # in transit the piece left behind is the line 0 F 2: CM 1.3736
    assert rep.transit_cms[0] == pytest.approx(1.3736, abs=1e-4)


def test_non_adjacent_path_cells_are_caught():
    rep = check([([3], [(3, 0), (3, 2), (3, 1)])], [(0, 0), (1, 0), (2, 0), (3, 1)])
    assert not rep.ok
    assert any("not 4-adjacent" in v for v in rep.violations)


def test_collision_is_caught():
    # unit 3 slides left through unit 2
    rep = check([([3], [(3, 0), (2, 0), (2, 1)])], [(0, 0), (1, 0), (2, 0), (2, 1)])
    assert any("collides" in v for v in rep.violations)


def test_faulty_unit_alone_is_caught():
    rep = check([([1], [(1, 0), (1, 1)])], [(0, 0), (1, 1), (2, 0), (3, 0)])
    assert any("without a normal unit" in v for v in rep.violations)
    assert any("CM" in v for v in rep.violations)


def test_unsafe_piece_left_behind_is_caught():
    # moving unit 0 and unit 2 away in turn leaves the dead unit with one neighbour: CM < 0
    steps = [([0], [(0, 0), (0, 1), (0, 2)]), ([2], [(2, 0), (2, 1), (2, 2)])]
    final = [(0, 2), (1, 0), (2, 2), (3, 0)]
    rep = check(steps, final)
    assert not rep.ok
    assert any("step 2: in transit" in v for v in rep.violations)


def test_disconnected_group_is_caught():
    rep = check([([0, 3], [(0, 0), (0, 1)])], [(0, 1), (1, 0), (2, 0), (3, 1)])
    assert any("not one connected piece" in v for v in rep.violations)


def test_wrong_final_state_is_caught():
    rep = check([], [(0, 0), (1, 0), (2, 0), (3, 0)], requested=[(0, 0), (2, 0), (1, 0), (3, 0)])
    assert any("faulty units" in v for v in rep.violations)


def test_tampered_document_fails_and_names_the_step():
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "3x2_two_faults.yaml"))
    doc = plan_document(swarm, plan_swarm(swarm))
    assert verify_plan(doc).ok
    bad = copy.deepcopy(doc)
    bad["steps"][0]["cm"] = 99.0
    assert any("reported cm" in v for v in verify_plan(bad).violations)
    bad = copy.deepcopy(doc)
    bad["steps"][-1]["path"] = bad["steps"][-1]["path"][:1]  # the last unit never arrives
    assert any("final state" in v for v in verify_plan(bad).violations)
    bad = copy.deepcopy(doc)
    del bad["steps"][0]
    assert not verify_plan(bad).ok


def test_min_cm_override_tightens_the_check():
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "3x2_two_faults.yaml"))
    p = plan_swarm(swarm)
    assert verify_plan(p).ok
    rep = verify_plan(p, min_cm=2.0)
    assert not rep.ok and rep.min_cm == pytest.approx(1.3736, abs=1e-4)
