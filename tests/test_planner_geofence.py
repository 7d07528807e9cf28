"""Geofence: every cell a unit visits keeps the fence's margin inside it, or the request is
refused naming the fence; the verifier catches a plan that leaves the fence; the trajectories
of a fenced plan pass the dry run's geofence check."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from trajectories.generate import generate
from trajectories.validate import validate
from transformars.errors import InfeasibleError
from transformars.grid import neighbours
from transformars.model import (
    MARS_QUAD,
    FlightParams,
    PlannerParams,
    Swarm,
    Unit,
    effective_efficiency,
)
from transformars.plan_io import plan_document
from transformars.planner import GridFence, plan, plan_swarm
from transformars.target import optimal_target
from transformars.verify import verify_plan

W = MARS_QUAD.spacing


def fence_around(cells, extra, origin=(0.0, 0.0), clearance=0.05):
    """A fence ``extra`` spacings beyond the outermost cell centres."""
    xy = np.asarray(cells, dtype=float) * W + np.asarray(origin)
    lo, hi = xy.min(axis=0) - extra * W, xy.max(axis=0) + extra * W
    return GridFence((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])),
                     tuple(origin), W, 0.5 * W + clearance)


def visited(p):
    """(unit id, cell) of every cell a unit covers at any position of any path."""
    cells = dict(zip(p.ids, p.initial_cells))
    out = [(u, c) for u, c in cells.items()]
    for s in p.steps:
        ref = s.path[0]
        for q in s.path:
            out += [(u, (cells[u][0] + q[0] - ref[0], cells[u][1] + q[1] - ref[1]))
                    for u in s.units]
        off = (s.path[-1][0] - ref[0], s.path[-1][1] - ref[1])
        for u in s.units:
            cells[u] = (cells[u][0] + off[0], cells[u][1] + off[1])
    return out


def outside_cells(p, fence):
    """Visited cells whose centre is not ``fence.margin`` inside the fence (start and target
    cells: not inside it at all), computed here from the fence's numbers."""
    fixed = set(p.initial_cells) | set(p.requested_target)
    bad = []
    for u, c in visited(p):
        x = fence.origin[0] + c[0] * fence.spacing
        y = fence.origin[1] + c[1] * fence.spacing
        m = 0.0 if c in fixed else fence.margin
        if not (fence.lo[0] + m - 1e-9 <= x <= fence.hi[0] - m + 1e-9
                and fence.lo[1] + m - 1e-9 <= y <= fence.hi[1] - m + 1e-9):
            bad.append((u, c))
    return bad


@st.composite
def fenced_mars(draw):
    n = draw(st.integers(8, 18))
    cells = [(0, 0)]
    taken = {(0, 0)}
    while len(cells) < n:
        frontier = sorted({nb for c in cells for nb in neighbours(c)} - taken)
        c = frontier[draw(st.integers(0, len(frontier) - 1))]
        cells.append(c)
        taken.add(c)
    nf = draw(st.integers(1, 3))
    fidx = draw(st.lists(st.integers(0, n - 1), min_size=nf, max_size=nf, unique=True))
    eff = np.ones((n, 4))
    for f in fidx:
        if draw(st.booleans()):
            eff[f] = 0.0
        else:
            eff[f, draw(st.integers(0, 3))] = 0.0
    faulty = [k in fidx for k in range(n)]
    extra = draw(st.sampled_from([0.6, 1.0, 1.5, 2.0, 2.5]))
    origin = draw(st.sampled_from([(0.0, 0.0), (0.3, -1.1)]))
    return cells, faulty, eff, fence_around(cells, extra, origin)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fenced_mars())
def test_plans_stay_inside_the_fence_or_say_it_is_the_fence(mars):
    cells, faulty, eff, fence = mars
    ids = [f"u{k}" for k in range(len(cells))]
    try:
        target = optimal_target(cells, eff, faulty, MARS_QUAD, "same_shape")
    except InfeasibleError:
        return
    try:
        p = plan(cells, faulty, eff, MARS_QUAD, target.cells, PlannerParams(), ids=ids,
                 geofence=fence)
    except InfeasibleError as exc:
        if "geofence" in str(exc):
            event("infeasible inside the fence")
            return
        # any other reason holds without the fence too
        event("infeasible anyway")
        with pytest.raises(InfeasibleError):
            plan(cells, faulty, eff, MARS_QUAD, target.cells, PlannerParams(), ids=ids)
        return
    event("planned inside the fence")
    assert p.verified and p.geofence == fence
    assert outside_cells(p, fence) == []
    assert verify_plan(p).ok


def random_swarm(seed, n, nf, extra):
    rnd = random.Random(seed)
    cells = {(0, 0)}
    while len(cells) < n:
        cells.add(rnd.choice(neighbours(rnd.choice(sorted(cells)))))
    cells = sorted(cells)
    faulty = set(rnd.sample(range(n), nf))
    units = tuple(
        Unit(f"u{k}", c, f, effective_efficiency(f, None, 4))
        for k, c in enumerate(cells)
        for f in [rnd.choice(["unit", (rnd.randrange(4),)]) if k in faulty else "none"])
    xy = np.array(cells) * W
    lo, hi = xy.min(axis=0) - extra * W, xy.max(axis=0) + extra * W
    fence = ((float(lo[0]), float(lo[1]), 0.0), (float(hi[0]), float(hi[1]), 3.0))
    return Swarm("fenced", MARS_QUAD, units, flight=FlightParams(geofence=fence))


def _make(seed):
    rnd = random.Random(seed + 1000)
    return random_swarm(seed, rnd.randint(8, 20), rnd.randint(1, 3), 2.5)


@pytest.mark.parametrize("seed", [2, 13])
def test_a_plan_that_left_the_fence_now_keeps_inside_and_flies_inside(seed):
    sw = _make(seed)
    fence = GridFence.for_swarm(sw)
    assert fence is not None and fence.margin == pytest.approx(W / 2 + 0.05)
    unfenced = plan_swarm(replace(sw, flight=replace(sw.flight, geofence=None)))
    assert outside_cells(unfenced, fence), "this swarm's unfenced plan leaves the fence"
    # the verifier finds it out, on the plan and on its document
    rep = verify_plan(replace(unfenced, geofence=fence))
    assert not rep.ok and any("outside the geofence" in v for v in rep.violations)
    assert not verify_plan(plan_document(sw, unfenced)).ok
    p = plan_swarm(sw)  # keeps to the swarm's fence
    assert p.verified and p.geofence == fence and outside_cells(p, fence) == []
    doc = plan_document(sw, p)
    assert verify_plan(doc).ok
    tset = generate(doc, concurrent=True)
    check = {c.name: c for c in validate(tset, doc).checks}
    assert check["geofence"].ok, check["geofence"]


def test_start_or_target_outside_the_fence_is_refused_naming_it():
    cells = [(0, 0), (1, 0), (2, 0)]
    eff = np.ones((3, 4))
    fence = GridFence((-0.3, -0.3), (0.8, 0.8), (0.0, 0.0), W, 0.1)
    with pytest.raises(InfeasibleError, match=r"u3 starts at cell \[2, 0\].*geofence"):
        plan(cells, [False] * 3, eff, MARS_QUAD, cells, PlannerParams(), ids=["u1", "u2", "u3"],
             geofence=fence)
    with pytest.raises(InfeasibleError, match=r"target at cell \[2, 0\].*geofence"):
        plan([(0, 0), (1, 0), (0, 1)], [False] * 3, eff, MARS_QUAD, cells, PlannerParams(),
             ids=["u1", "u2", "u3"], geofence=fence)


def test_a_fence_with_no_room_to_manoeuvre_is_named_in_the_refusal():
    # 3x2 with a dead unit at a corner: its VMCS needs room that a fence hugging the shape
    # (no cell beyond it) cannot give
    cells = [(i, j) for j in range(2) for i in range(3)]
    eff = np.ones((6, 4))
    eff[0] = 0.0
    faulty = [True] + [False] * 5
    target = [(2, 1), (1, 0), (2, 0), (0, 1), (1, 1), (0, 0)]
    fence = fence_around(cells, 0.6)
    assert fence.box() == (0, 2, 0, 1)
    with pytest.raises(InfeasibleError, match="inside the geofence"):
        plan(cells, faulty, eff, MARS_QUAD, target, PlannerParams(),
             ids=[f"u{k}" for k in range(6)], geofence=fence)
    # with room around the shape it plans
    p = plan(cells, faulty, eff, MARS_QUAD, target, PlannerParams(),
             ids=[f"u{k}" for k in range(6)], geofence=fence_around(cells, 3.0))
    assert p.verified


def test_grid_fence_box_matches_contains():
    f = GridFence((-1.0, -0.4), (1.3, 2.0), (0.2, -0.1), 0.5, 0.3)
    i0, i1, j0, j1 = f.box()
    for i in range(-6, 7):
        for j in range(-6, 7):
            assert f.contains((i, j)) == (i0 <= i <= i1 and j0 <= j <= j1)
