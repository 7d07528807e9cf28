"""Property tests: on random polyominoes with 1 to 4 faults of every kind, the planner returns
a plan that passes the independent verification or says why it cannot, and is deterministic."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from transformars.errors import InfeasibleError
from transformars.grid import neighbours
from transformars.model import MARS_QUAD, PlannerParams
from transformars.planner import plan
from transformars.target import optimal_target
from transformars.verify import verify_plan

FAULT_KINDS = ("unit", "rotor", "two_rotors", "weak_rotor")


@st.composite
def faulty_mars(draw, min_units=8, max_units=30):
    n = draw(st.integers(min_units, max_units))
    cells = [(0, 0)]
    taken = {(0, 0)}
    while len(cells) < n:
        frontier = sorted({nb for c in cells for nb in neighbours(c)} - taken)
        c = frontier[draw(st.integers(0, len(frontier) - 1))]
        cells.append(c)
        taken.add(c)
    nf = draw(st.integers(1, 4))
    fidx = draw(st.lists(st.integers(0, n - 1), min_size=nf, max_size=nf, unique=True))
    eff = np.ones((n, 4))
    for f in fidx:
        kind = draw(st.sampled_from(FAULT_KINDS))
        r = draw(st.integers(0, 3))
        if kind == "unit":
            eff[f] = 0.0
        elif kind == "rotor":
            eff[f, r] = 0.0
        elif kind == "two_rotors":
            eff[f, r] = eff[f, (r + 1) % 4] = 0.0
        else:
            eff[f, r] = 0.5
    faulty = [k in fidx for k in range(n)]
    return cells, faulty, eff


def _plan_or_reason(cells, faulty, eff):
    ids = [f"u{k}" for k in range(len(cells))]
    try:
        target = optimal_target(cells, eff, faulty, MARS_QUAD, "same_shape")
        return plan(cells, faulty, eff, MARS_QUAD, target.cells, PlannerParams(), ids=ids)
    except InfeasibleError as exc:
        return str(exc)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faulty_mars())
def test_plan_verifies_or_infeasible_with_a_reason(mars):
    cells, faulty, eff = mars
    out = _plan_or_reason(cells, faulty, eff)
    if isinstance(out, str):
        event(f"infeasible: {out.split(':')[0][:40]}")
        assert len(out) > 10  # a sentence, not an empty error
        return
    event("planned")
    assert out.verified, out.violations
    rep = verify_plan(out)  # independent re-simulation
    assert rep.ok, rep.violations
    # the faulty units end on their target cells, the shape is the target
    assert set(out.target) == set(out.requested_target)
    for k, f in enumerate(faulty):
        if f:
            assert out.target[k] == out.requested_target[k]
    # a faulty unit never flies without a normal unit
    fid = {f"u{k}" for k, f in enumerate(faulty) if f}
    for s in out.steps:
        assert not set(s.units) <= fid


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faulty_mars(8, 16))
def test_same_input_same_plan(mars):
    cells, faulty, eff = mars
    a = _plan_or_reason(cells, faulty, eff)
    b = _plan_or_reason(cells, faulty, eff)
    assert a == b


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(faulty_mars(8, 16), st.data())
def test_split_start_state_plans_or_says_why(mars, data):
    cells, faulty, eff = mars
    # detach one normal unit to a cell far from the assembly: the swarm is already split
    normals = [k for k, f in enumerate(faulty) if not f]
    k = normals[data.draw(st.integers(0, len(normals) - 1))]
    target = None
    try:
        target = optimal_target(cells, eff, faulty, MARS_QUAD, "same_shape")
    except InfeasibleError:
        return
    moved = list(cells)
    moved[k] = (max(c[0] for c in cells) + 3, 0)
    ids = [f"u{m}" for m in range(len(cells))]
    try:
        p = plan(moved, faulty, eff, MARS_QUAD, target.cells, PlannerParams(), ids=ids)
    except InfeasibleError as exc:
        assert str(exc)
        return
    assert p.verified and verify_plan(p).ok
