"""Planning times: the 11-unit heart, a 50-unit shape with 4 faults, and the scenario files.

Run:  /work/venv/bin/python bench/planner_times.py

Times are wall-clock on this machine; "cold" is the first call in the process (empty CM and
VMCS caches), "warm" the median of the following calls. The target search
(transformars.target) is timed separately: the planner's figure is for plan() given the
target. Goals: heart under 0.25 s, 50 units with 4 faults under 30 s.
"""

from __future__ import annotations

import glob
import os
import statistics
import time

import numpy as np

from transformars import engine, vmcs
from transformars.model import MARS_QUAD, PlannerParams
from transformars.planner import plan
from transformars.swarmfile import load_swarm
from transformars.target import optimal_target, target_for_swarm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def clear_caches():
    vmcs._shapes_cached.cache_clear()
    engine._ALL_SHAPES.clear()


def time_plan(cells, faulty, eff, target, ids, repeats=5, unit_type=MARS_QUAD,
              params=None, shortest=True):
    params = params or PlannerParams()
    clear_caches()
    t0 = time.perf_counter()
    p = plan(cells, faulty, eff, unit_type, target, params, ids=ids, shortest=shortest)
    cold = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan(cells, faulty, eff, unit_type, target, params, ids=ids, shortest=shortest)
        warm.append(time.perf_counter() - t0)
    return p, cold, statistics.median(warm)


def fifty_units():
    """A 50-unit L-shaped assembly (a 7x6 block with an 8-unit arm), 4 faults."""
    cells = [(i, j) for j in range(6) for i in range(7)] + [(7 + i, j) for i in range(4)
                                                          for j in (0, 1)]
    n = len(cells)
    eff = np.ones((n, 4))
    faulty = [False] * n
    spec = {(0, 0): [0, 0, 0, 0], (6, 5): [0, 0, 0, 0], (10, 1): [1, 1, 1, 0],
            (3, 3): [0, 1, 1, 1]}
    for k, c in enumerate(cells):
        if c in spec:
            eff[k] = spec[c]
            faulty[k] = True
    return cells, faulty, eff


def inward_target(cells, faulty):
    """Same shape; the faulty units on four cells around the block's centre."""
    from scipy.optimize import linear_sum_assignment

    fcells = [(2, 2), (4, 2), (2, 4), (4, 4)]
    fidx = [k for k, f in enumerate(faulty) if f]
    out = [None] * len(cells)
    for k, c in zip(fidx, fcells):
        out[k] = c
    rest = sorted(set(cells) - set(fcells))
    normals = [k for k, f in enumerate(faulty) if not f]
    cost = np.array([[abs(cells[k][0] - c[0]) + abs(cells[k][1] - c[1]) for c in rest]
                     for k in normals])
    r, c = linear_sum_assignment(cost)
    for i, j in zip(r, c):
        out[normals[i]] = rest[j]
    return out


def main():
    print(f"{'case':<28} {'units':>5} {'faults':>6} {'target s':>9} {'plan cold s':>11} "
          f"{'plan warm s':>11} {'steps':>5} {'min CM':>7}  verified")
    rows = []
    for path in sorted(glob.glob(os.path.join(ROOT, "swarm_configs", "*.yaml"))):
        s = load_swarm(path)
        t0 = time.perf_counter()
        tg = target_for_swarm(s)
        t_target = time.perf_counter() - t0
        p, cold, warm = time_plan(s.cells(), s.faulty_mask(), s.efficiencies(), tg.cells,
                                  s.ids, unit_type=s.unit_type, params=s.planner)
        rows.append((s.name, len(s.units), int(sum(s.faulty_mask())), t_target, cold, warm, p))
    cells, faulty, eff = fifty_units()
    ids = [f"u{k}" for k in range(len(cells))]
    t0 = time.perf_counter()
    tg = optimal_target(cells, eff, faulty, MARS_QUAD, "same_shape")
    t_target = time.perf_counter() - t0
    p, cold, warm = time_plan(cells, faulty, eff, tg.cells, ids, repeats=2)
    rows.append(("L-shape 50, optimal target", 50, 4, t_target, cold, warm, p))
    # the optimal same-shape target leaves these faults where they are; a harder request:
    # bring the four faulty units to the middle of the block
    p, cold, warm = time_plan(cells, faulty, eff, inward_target(cells, faulty), ids, repeats=2)
    rows.append(("L-shape 50, faults inward", 50, 4, float("nan"), cold, warm, p))
    for name, n, nf, tt, cold, warm, p in rows:
        print(f"{name:<28} {n:>5} {nf:>6} {tt:>9.3f} {cold:>11.3f} {warm:>11.3f} "
              f"{len(p.steps):>5} {p.min_cm:>7.4f}  {p.verified}")
    # the CM cache against no cache, same process, the heart
    s = load_swarm(os.path.join(ROOT, "swarm_configs", "heart_11.yaml"))
    tg = target_for_swarm(s)
    args = (s.cells(), s.faulty_mask(), s.efficiencies(), tg.cells, s.ids)
    _, cached, _ = time_plan(*args, repeats=1, unit_type=s.unit_type, params=s.planner)
    original = engine.World.margin

    def uncached(self, idxs, cells=None):
        self.cache.clear()
        return original(self, idxs, cells)

    engine.World.margin = uncached
    try:
        _, plain, _ = time_plan(*args, repeats=1, unit_type=s.unit_type, params=s.planner)
    finally:
        engine.World.margin = original
    print(f"heart_11, cold: with the CM cache {cached:.3f} s, without {plain:.3f} s "
          f"(x{plain / cached:.1f})")
    # every attempt (the shortest verified plan) against the first verified attempt
    kw = {"repeats": 7, "unit_type": s.unit_type, "params": s.planner}
    pb, _, best = time_plan(*args, **kw)
    pf, _, first = time_plan(*args, shortest=False, **kw)
    print(f"heart_11, warm: shortest of all attempts {best:.3f} s ({len(pb.steps)} steps, path "
          f"{pb.path_length}), first verified attempt {first:.3f} s ({len(pf.steps)} steps, "
          f"path {pf.path_length}) (x{best / first:.1f})")


if __name__ == "__main__":
    main()
