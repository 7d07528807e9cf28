"""The anytime target search: proven bounds against brute force, budgets, 10x10 in memory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import HEART, brute, rect

from transformars.cm import controllability_margin
from transformars.model import MARS_QUAD
from transformars.placement_search import (
    MILP_OPTIMALITY_RTOL,
    SearchLimits,
    best_placement,
    placement_count,
    yaw_bound,
)
from transformars.target import optimal_target

RING = [(0, 0), (1, 0), (2, 0), (0, 1), (2, 1), (0, 2), (1, 2), (2, 2)]




CASES = [
    (rect(3, 2), [[0, 0, 0, 0], [0, 0, 0, 0]]),
    (rect(3, 3), [[0, 0, 0, 0]]),
    (rect(3, 3), [[1, 0, 1, 1]]),
    (HEART, [[0, 0, 0, 0], [1, 0.5, 0, 1]]),
    (RING, [[0, 0, 0, 0]]),
    (rect(4, 2), [[0, 0, 0, 0], [1, 1, 0, 1], [0, 1, 1, 1]]),
]


def cm_of(shape, patterns, fault_cells) -> float:
    eff = np.ones((len(shape), 4))
    for f, c in enumerate(fault_cells):
        eff[shape.index(c)] = patterns[f]
    return controllability_margin(shape, eff, MARS_QUAD)


@pytest.mark.parametrize("method", ["enumeration", "milp"])
@pytest.mark.parametrize("shape,patterns", CASES)
def test_both_searches_prove_the_brute_force_optimum(shape, patterns, method):
    pat = np.array(patterns, dtype=float)
    p = best_placement(shape, pat, MARS_QUAD, method=method,
                       limits=SearchLimits(time_limit_s=None))
    best = brute(shape, patterns)
    assert p.status == "optimal" and p.gap == 0.0
    # the MILP proves optimality to HiGHS's tolerance, the enumeration to 1e-9
    tol = 1e-9 if method == "enumeration" else MILP_OPTIMALITY_RTOL * max(1.0, abs(best))
    assert p.cm == pytest.approx(best, abs=tol)
    assert cm_of(shape, patterns, p.fault_cells) == pytest.approx(p.cm, abs=1e-9)


@pytest.mark.parametrize("method", ["enumeration", "milp"])
@pytest.mark.parametrize("shape,patterns", CASES)
def test_a_search_cut_short_returns_a_true_bound_and_gap(shape, patterns, method):
    # one exact evaluation only: a deterministic budget, independent of the machine
    pat = np.array(patterns, dtype=float)
    p = best_placement(shape, pat, MARS_QUAD, method=method,
                       limits=SearchLimits(time_limit_s=None, max_rounds=1))
    best = brute(shape, patterns)
    assert p.rounds == 1
    assert p.status in ("optimal", "round-limit")
    assert p.cm <= best + 1e-9
    # the bound is proven: never below the true optimum (MILP: to its tolerance)
    assert p.bound >= best - MILP_OPTIMALITY_RTOL * max(1.0, abs(best))
    assert p.gap == pytest.approx(max(0.0, p.bound - p.cm), abs=1e-12)
    assert cm_of(shape, patterns, p.fault_cells) == pytest.approx(p.cm, abs=1e-9)
    if p.status == "optimal":
        assert p.gap == 0.0


def test_the_heart_cut_short_has_a_positive_gap():
    pat = np.array([[0, 0, 0, 0], [1, 0.5, 0, 1]], dtype=float)
    p = best_placement(HEART, pat, MARS_QUAD, limits=SearchLimits(max_rounds=1))
    assert p.status == "round-limit" and p.gap > 0.0
    assert p.bound >= brute(HEART, pat.tolist()) - 1e-9


def test_yaw_bound_bounds_every_shape():
    eff = np.ones((9, 4))
    eff[4] = 0.0
    for shape in (rect(3, 3), RING + [(3, 0)], [(i, 0) for i in range(9)]):
        assert controllability_margin(shape, eff, MARS_QUAD) <= yaw_bound(eff, MARS_QUAD) + 1e-9


def test_placement_count():
    assert placement_count(100, np.zeros((9, 4))) == 1_902_231_808_400
    assert placement_count(11, np.array([[0, 0, 0, 0], [1, 0, 1, 1.0]])) == 110


def test_target_reports_bound_gap_and_status():
    cells = rect(3, 3)
    eff = np.ones((9, 4))
    eff[8] = 0.0
    t = optimal_target(cells, eff, [k == 8 for k in range(9)], MARS_QUAD)
    assert t.status == "optimal" and t.bound == t.cm and t.gap == 0.0


@pytest.mark.integration
def test_cli_target_json_has_bound_and_gap():
    out = subprocess.run([sys.executable, "-m", "transformars.cli", "target",
                          "swarm_configs/heart_11.yaml", "--json", "--time-limit", "20"],
                         capture_output=True, text=True, timeout=300, check=True)
    doc = json.loads(out.stdout)
    assert isinstance(doc["bound"], float) and isinstance(doc["gap"], float)
    assert doc["gap"] == 0.0 and doc["bound"] == doc["cm"] and doc["status"] == "optimal"


_BIG = textwrap.dedent("""
    import json, resource, sys
    import numpy as np
    from transformars.model import MARS_QUAD
    from transformars.target import SearchLimits, optimal_target
    n, limit = int(sys.argv[1]), float(sys.argv[2])
    cells = [(i, j) for i in range(n) for j in range(n)]
    faulty = [i < 3 and j < 3 for i, j in cells]
    eff = np.ones((n * n, 4))
    eff[np.array(faulty)] = 0.0
    t = optimal_target(cells, eff, faulty, MARS_QUAD,
                       limits=SearchLimits(time_limit_s=limit, memory_limit_bytes=2 * 1024**3))
    print(json.dumps({"cm": t.cm, "bound": t.bound, "gap": t.gap, "status": t.status,
                      "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                      "faults": sorted(c for c, f in zip(t.cells, faulty) if f)}))
""")


@pytest.mark.integration
def test_ten_by_ten_with_nine_dead_units_returns_within_its_budget_and_memory():
    # C(100, 9) = 1.9e12 placements: the old enumeration grew past 24 GB. The memory check
    # runs in its own process, so its peak is this search's; 600 s is a hang guard (>= 10x
    # the budget plus start-up), not a timing assertion. A budget of 5 s, not the CLI's 30 s:
    # the search proves the optimum in about 2 s of it here (the rest of a longer budget goes
    # to the tie-break towards the current cells), and a search cut short by a slower machine
    # must still return a true bound, a gap and an answer at least as good as the corner block
    out = subprocess.run([sys.executable, "-c", _BIG, "10", "5"], capture_output=True,
                         text=True, timeout=600, check=True)
    doc = json.loads(out.stdout)
    assert doc["status"] in ("optimal", "time-limit")
    assert doc["maxrss"] < 2 * 1024**3
    assert doc["gap"] >= 0.0 and doc["bound"] >= doc["cm"]
    assert len(doc["faults"]) == 9
    # nine dead units in the corner block have CM 83.89; any answer must be at least that
    # good, and no placement beats the yaw bound
    eff = np.ones((100, 4))
    eff[:9] = 0.0
    assert doc["cm"] >= 83.89 and doc["bound"] <= yaw_bound(eff, MARS_QUAD) + 1e-6


def test_a_search_over_its_memory_bound_stops_with_its_status():
    # a bound below what any process holds: the search stops after its one evaluation and
    # says why, with a bound that is still proven
    pat = np.array([[0, 0, 0, 0], [1, 0.5, 0, 1]], dtype=float)
    for method in ("enumeration", "milp"):
        p = best_placement(HEART, pat, MARS_QUAD, method=method,
                           limits=SearchLimits(time_limit_s=None, memory_limit_bytes=1))
        assert p.status == "memory-limit" and p.rounds == 1
        assert p.bound >= brute(HEART, pat.tolist()) - 1e-6 * 10


def test_a_plan_past_its_time_limit_says_so_and_returns_no_plan():
    # the reconfiguration search after the target search is bounded too; past the limit it
    # refuses (exit 1 from the CLI) instead of returning a plan that depends on the clock.
    # A limit of 0 s has passed before the first CM of the search is computed.
    from transformars.errors import PlanTimeLimitError
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(os.path.join(os.path.dirname(__file__), "..", "swarm_configs",
                                    "3x3_fault_pos8_unit.yaml"))
    with pytest.raises(PlanTimeLimitError, match="planning time limit"):
        plan_swarm(swarm, plan_time_limit_s=0.0)
    assert plan_swarm(swarm, plan_time_limit_s=None).verified
