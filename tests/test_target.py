"""The optimal target configuration: exact against brute force, deterministic, free shapes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import HEART, brute, rect

from transformars.cm import controllability_margin
from transformars.model import MARS_QUAD
from transformars.target import best_placement, fixed_polyominoes, free_shape, optimal_target

CASES = [
    (rect(3, 2), [[0, 0, 0, 0], [0, 0, 0, 0]]),
    (rect(3, 3), [[0, 0, 0, 0]]),
    (rect(3, 3), [[1, 0, 1, 1]]),
    (HEART, [[0, 0, 0, 0], [1, 0.5, 0, 1]]),
    ([(0, 0), (1, 0), (2, 0), (0, 1), (2, 1), (0, 2), (1, 2), (2, 2)], [[0, 0, 0, 0]]),
]


@pytest.mark.parametrize("shape,patterns", CASES)
def test_best_placement_matches_brute_force(shape, patterns):
    p = best_placement(shape, np.array(patterns, dtype=float), MARS_QUAD)
    assert p.cm == pytest.approx(brute(shape, patterns), abs=1e-9)
    eff = np.ones((len(shape), 4))
    for f, c in enumerate(p.fault_cells):
        eff[shape.index(c)] = patterns[f]
    assert controllability_margin(shape, eff, MARS_QUAD) == pytest.approx(p.cm, abs=1e-9)


def test_three_by_three_dead_unit_goes_to_the_centre():
    p = best_placement(rect(3, 3), np.zeros((1, 4)), MARS_QUAD)
    assert p.fault_cells == ((1, 1),)
    assert p.cm == pytest.approx(8.1047, abs=1e-4)


def test_target_keeps_already_optimal_faulty_units_in_place():
    cells = rect(3, 3)
    eff = np.ones((9, 4))
    eff[4] = 0.0
    faulty = [k == 4 for k in range(9)]
    t = optimal_target(cells, eff, faulty, MARS_QUAD, "same_shape")
    assert t.cells == tuple(cells)


def test_target_is_deterministic_and_a_permutation_of_the_shape():
    eff = np.ones((11, 4))
    eff[0] = 0.0
    eff[6, 1] = 0.0
    faulty = [k in (0, 6) for k in range(11)]
    first = optimal_target(HEART, eff, faulty, MARS_QUAD, "same_shape")
    for _ in range(3):
        assert optimal_target(HEART, eff, faulty, MARS_QUAD, "same_shape") == first
    assert sorted(first.cells) == sorted(HEART)
    placed = np.ones((11, 4))
    placed[HEART.index(first.cells[0])] = 0.0
    placed[HEART.index(first.cells[6]), 1] = 0.0
    assert controllability_margin(HEART, placed, MARS_QUAD) == pytest.approx(first.cm, abs=1e-9)


def test_given_cells_target():
    cells = rect(3, 2)
    eff = np.ones((6, 4))
    eff[0] = 0.0
    spec = [(i, 0) for i in range(6)]
    t = optimal_target(cells, eff, [k == 0 for k in range(6)], MARS_QUAD, spec)
    assert sorted(t.cells) == sorted(spec)
    assert t.cm == pytest.approx(brute(spec, [[0, 0, 0, 0]]), abs=1e-9)


def test_polyomino_counts():
    assert [len(fixed_polyominoes(n)) for n in range(1, 8)] == [1, 2, 6, 19, 63, 216, 760]


def test_free_shape_is_exact_for_small_n():
    patterns = np.array([[0, 0, 0, 0.0]])
    placement, exact = free_shape(4, patterns, MARS_QUAD)
    assert exact
    best = max(brute(list(s), patterns) for s in fixed_polyominoes(4))
    assert placement.cm == pytest.approx(best, abs=1e-9)
