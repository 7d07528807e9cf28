"""The controllability margin: the reference values, symmetries, the negative side, the baseline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from transformars.cm import (
    allocation_matrix,
    controllability_margin,
    hover_point,
    margin_and_normal,
    system_margin,
)
from transformars.cm_reference import reference_margin
from transformars.grid import GRID_SYMMETRIES, transform_cell
from transformars.model import CF21, MARS_QUAD


def rect(a: int, b: int) -> list[tuple[int, int]]:
    return [(i, j) for j in range(b) for i in range(a)]


def dead(cells, *bad) -> np.ndarray:
    eff = np.ones((len(cells), 4))
    for c in bad:
        eff[cells.index(c)] = 0.0
    return eff


# unit-model.md, "Values that any correct implementation reproduces"
TABLE = [
    (rect(3, 2), (), 5.4120),
    (rect(3, 2), ((0, 0),), 3.4264),
    (rect(3, 3), ((1, 1),), 8.1047),
    (rect(3, 1), ((1, 0),), 1.3736),
    (rect(1, 1), (), 0.5854),
] + [(rect(2, 2), (c,), 0.3061) for c in rect(2, 2)]


@pytest.mark.parametrize("cells,bad,expected", TABLE)
def test_reference_table(cells, bad, expected):
    assert controllability_margin(cells, dead(cells, *bad), MARS_QUAD) == pytest.approx(
        expected, abs=1e-4)


def test_line_of_two_with_a_dead_unit_cannot_hover():
    cells = rect(2, 1)
    assert controllability_margin(cells, dead(cells, (0, 0)), MARS_QUAD) < 0


def independent_projection(cells, eff, unit_type) -> float:
    """Distance from G to Omega by a generic bounded quasi-Newton solve (not the BVLS path)."""
    B = allocation_matrix(cells, eff, unit_type)
    G = hover_point(len(cells), unit_type)
    fmax = unit_type.max_rotor_thrust
    res = minimize(lambda f: 0.5 * np.sum((B @ f - G) ** 2), np.full(B.shape[1], fmax / 2),
                   jac=lambda f: B.T @ (B @ f - G), method="L-BFGS-B",
                   bounds=[(0, fmax)] * B.shape[1], options={"ftol": 1e-15, "gtol": 1e-12,
                                                             "maxiter": 5000})
    return float(np.linalg.norm(B @ res.x - G))


@pytest.mark.parametrize("cells,bad,rotor_faults", [
    (rect(2, 1), ((0, 0),), {}),
    (rect(1, 1), (), {(0, 0): (0,)}),
    (rect(1, 1), (), {(0, 0): (0, 2)}),
    (rect(2, 2), ((0, 0), (1, 0)), {}),
    (rect(3, 1), ((0, 0), (2, 0)), {(1, 0): (1,)}),
    (rect(2, 2), ((0, 0), (0, 1), (1, 1)), {}),
])
def test_negative_margin_is_minus_the_distance_to_the_set(cells, bad, rotor_faults):
    eff = dead(cells, *bad)
    for c, rotors in rotor_faults.items():
        eff[cells.index(c), list(rotors)] = 0.0
    cm = controllability_margin(cells, eff, MARS_QUAD)
    assert cm < 0
    assert -cm == pytest.approx(independent_projection(cells, eff, MARS_QUAD), rel=1e-5, abs=1e-6)


def rotor_permutation(unit_type, quarter_turns: int, mirror: bool) -> list[int]:
    """pi with transform(offset_k) = offset_pi(k)."""
    off = unit_type.rotor_offsets()
    out = []
    for o in off:
        x, y = (-o[0], o[1]) if mirror else (o[0], o[1])
        for _ in range(quarter_turns):
            x, y = -y, x
        out.append(int(np.argmin(np.linalg.norm(off - [x, y], axis=1))))
    return out


@pytest.mark.parametrize("name,turns,mirror", GRID_SYMMETRIES)
def test_margin_invariant_under_grid_symmetries(name, turns, mirror):
    rng = np.random.default_rng(7)
    cells = [(0, 0), (1, 0), (2, 0), (1, 1), (1, 2), (2, 2), (0, 1)]
    for _ in range(4):
        eff = np.ones((len(cells), 4))
        eff[rng.integers(len(cells))] = 0.0  # a dead unit
        eff[rng.integers(len(cells)), rng.integers(4)] = 0.0  # a failed rotor
        eff[rng.integers(len(cells)), rng.integers(4)] *= 0.6  # a weak rotor
        pi = rotor_permutation(MARS_QUAD, turns, mirror)
        new_cells = [transform_cell(c, turns, mirror) for c in cells]
        new_eff = np.empty_like(eff)
        new_eff[:, pi] = eff
        a = controllability_margin(cells, eff, MARS_QUAD)
        b = controllability_margin(new_cells, new_eff, MARS_QUAD)
        assert b == pytest.approx(a, abs=1e-9), name


def random_polyomino(rng, n: int) -> list[tuple[int, int]]:
    cells = [(0, 0)]
    while len(cells) < n:
        i, j = cells[rng.integers(len(cells))]
        di, dj = [(1, 0), (-1, 0), (0, 1), (0, -1)][rng.integers(4)]
        if (i + di, j + dj) not in cells:
            cells.append((i + di, j + dj))
    return cells


@pytest.mark.parametrize("seed", range(12))
def test_fast_margin_equals_the_per_triple_reference(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    cells = random_polyomino(rng, n)
    eff = rng.uniform(0.4, 1.0, size=(n, 4))
    eff[rng.uniform(size=(n, 4)) < 0.15] = 0.0
    if seed % 3 == 0:
        eff[rng.integers(n)] = 0.0
    unit_type = CF21 if seed % 4 == 1 else MARS_QUAD
    fast = controllability_margin(cells, eff, unit_type)
    ref = reference_margin(cells, eff, unit_type)
    assert fast == pytest.approx(ref, abs=1e-9)


def test_binding_normal_attains_the_margin():
    cells = rect(3, 3)
    eff = dead(cells, (1, 1))
    cm, xi = margin_and_normal(cells, eff, MARS_QUAD)
    B = allocation_matrix(cells, eff, MARS_QUAD)
    G = hover_point(9, MARS_QUAD)
    h = MARS_QUAD.max_rotor_thrust / 2 * np.abs(xi @ B).sum() - abs(
        xi @ (B.sum(axis=1) * MARS_QUAD.max_rotor_thrust / 2 - G))
    assert np.linalg.norm(xi) == pytest.approx(1.0)
    assert h == pytest.approx(cm, abs=1e-9)


def test_weaker_rotors_never_raise_the_margin():
    # Omega only shrinks as a rotor weakens: the CM is non-increasing, and it falls once the
    # weak rotor's facet binds (a 3x2 keeps its margin down to about 60 % efficiency).
    cells = rect(3, 2)
    values = []
    for e in (1.0, 0.8, 0.6, 0.4, 0.2, 0.0):
        eff = np.ones((6, 4))
        eff[0, 3] = e
        values.append(controllability_margin(cells, eff, MARS_QUAD))
    assert all(a >= b - 1e-12 for a, b in zip(values, values[1:]))
    assert values[-1] < values[0] - 0.4


def test_system_margin_is_the_worst_faulty_piece():
    # two pieces: a line of three with its dead middle, and a healthy pair far away
    cells = [(0, 0), (1, 0), (2, 0), (5, 0), (6, 0)]
    eff = np.ones((5, 4))
    eff[1] = 0.0
    faulty = [False, True, False, False, False]
    assert system_margin(cells, eff, faulty, MARS_QUAD) == pytest.approx(1.3736, abs=1e-4)
    assert system_margin(cells, np.ones((5, 4)), [False] * 5, MARS_QUAD) is None
    eff[4] = 0.0
    faulty[4] = True
    assert system_margin(cells, eff, faulty, MARS_QUAD) < 0
