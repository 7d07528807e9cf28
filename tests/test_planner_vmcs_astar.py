"""Algorithm 1 (VMCS shapes) and the rigid-group A*."""

from __future__ import annotations

import pytest

from transformars.astar import group_astar, swept_cells
from transformars.cm import controllability_margin
from transformars.errors import InfeasibleError
from transformars.model import MARS_QUAD
from transformars.vmcs import polyominoes_containing_origin, vmcs_shapes


def test_fixed_polyomino_counts():
    # fixed polyominoes of n cells (1, 2, 6, 19, 63), each counted once per cell it has
    assert [len(polyominoes_containing_origin(n)) for n in range(1, 6)] == [
        1, 2 * 2, 6 * 3, 19 * 4, 63 * 5]


def test_dead_unit_vmcs_is_the_line_of_three():
    shapes = vmcs_shapes([0, 0, 0, 0], MARS_QUAD)
    assert {s.k for s in shapes} == {2}
    best = {s.cells for s in shapes if round(s.cm, 4) == 1.3736}
    assert best == {((-1, 0), (0, 0), (1, 0)), ((0, -1), (0, 0), (0, 1))}
    for s in shapes:
        eff = [[0.0] * 4 if c == (0, 0) else [1.0] * 4 for c in s.cells]
        assert controllability_margin(s.cells, eff, MARS_QUAD) == pytest.approx(s.cm)


def test_single_rotor_fault_needs_one_helper_and_orientation_matters():
    shapes = vmcs_shapes([1, 0, 1, 1], MARS_QUAD)
    assert all(s.k == 1 for s in shapes)
    assert shapes[0].cm == pytest.approx(0.7875, abs=1e-4)
    assert shapes == tuple(sorted(shapes, key=lambda s: (-round(s.cm, 9), s.cells)))


def test_min_cm_raises_the_bar():
    assert vmcs_shapes([0, 0, 0, 0], MARS_QUAD, min_cm=2.0)[0].k > 2
    with pytest.raises(InfeasibleError, match="cannot be carried"):
        vmcs_shapes([0, 0, 0, 0], MARS_QUAD, min_cm=1e3, max_normals=3)


def test_group_path_is_rigid_and_avoids_obstacles():
    group = [(0, 0), (1, 0), (2, 0)]
    wall = {(1, 1), (2, 1), (3, 1), (4, 1), (0, 1)}  # a wall above the line
    p = group_astar(group, wall, {(0, 2)})
    assert p is not None and p.goal == (0, 2)
    for a, b in zip(p.offsets, p.offsets[1:]):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
    assert not swept_cells(group, p) & wall


def test_path_keeps_clear_of_other_bodies_when_it_costs_nothing():
    # two equally short ways from (0, 0) to (2, 2): right then up passes next to a body,
    # up then right does not
    body = {(1, -1), (2, -1), (3, 0)}
    p = group_astar([(0, 0)], body, {(2, 2)})
    cells = [(o[0], o[1]) for o in p.offsets]
    assert p.length == 4
    assert (1, 0) not in cells and (2, 0) not in cells  # up first, away from the body


def test_unreachable_goal_gives_none_and_soft_cells_can_be_crossed():
    box = {(1, 0), (-1, 0), (0, 1), (0, -1)}
    assert group_astar([(0, 0)], box, {(3, 0)}) is None
    p = group_astar([(0, 0)], set(), {(3, 0)}, soft={c: 60 for c in box})
    assert p is not None and p.goal == (3, 0)
