"""Trajectory generation and validation times, and concurrent against sequential flight time.

Run: /work/venv/bin/python bench/trajectories_times.py

Goals (issue 4): generation + validation of the 11-unit heart under 0.25 s; of a 50-unit plan
under 10 s. The 50-unit plan: a 10 x 5 rectangle with four faults at its corners (two whole
units, two rotor faults) whose faulty units are sent to inner cells, planned by
transformars.planner.plan (planning time printed for reference, not part of the goal).
"""

import glob
import os
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from trajectories.generate import generate
from trajectories.validate import validate
from transformars.model import (
    MARS_QUAD,
    FlightParams,
    PlannerParams,
    Swarm,
    Unit,
    effective_efficiency,
)
from transformars.plan_io import plan_document
from transformars.planner import plan, plan_swarm
from transformars.swarmfile import load_swarm

ROOT = os.path.join(os.path.dirname(__file__), "..")
REPEATS = 5


def best_of(fn, repeats=REPEATS):
    best, out = np.inf, None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def plan_50():
    cells = [(i, j) for j in range(5) for i in range(10)]
    faults = {0: "unit", 9: (1,), 40: "unit", 49: (0, 2)}
    units = tuple(Unit(f"u{k}", c, faults.get(k, "none"),
                       effective_efficiency(faults.get(k, "none"), None, 4))
                  for k, c in enumerate(cells))
    sw = Swarm("rect50", MARS_QUAD, units, flight=FlightParams(geofence=None))
    fault_target = {0: (3, 2), 9: (6, 2), 40: (4, 1), 49: (5, 3)}
    free = [c for c in cells if c not in fault_target.values()]
    normals = [k for k in range(50) if k not in faults]
    cost = np.array([[abs(cells[k][0] - c[0]) + abs(cells[k][1] - c[1]) for c in free]
                     for k in normals])
    rows, cols = linear_sum_assignment(cost)
    target = [None] * 50
    for k, c in fault_target.items():
        target[k] = c
    for r, c in zip(rows, cols):
        target[normals[r]] = free[c]
    t = time.perf_counter()
    p = plan(sw.cells(), sw.faulty_mask(), sw.efficiencies(), MARS_QUAD, target,
             PlannerParams(), ids=sw.ids)
    return plan_document(sw, p), time.perf_counter() - t


def report(name, doc, repeats=REPEATS):
    tg, tset = best_of(lambda: generate(doc), repeats)
    tv, rep = best_of(lambda: validate(tset, doc), repeats)
    tgc, con = best_of(lambda: generate(doc, concurrent=True), repeats)
    okc = validate(con, doc).ok
    seq_t, con_t = tset.manifest["duration"], con.manifest["duration"]
    print(f"{name:<28} {len(doc['units']):>3} {len(doc['steps']):>5} {tg:8.3f} {tv:8.3f} "
          f"{tg + tv:8.3f} {tgc:8.3f} {seq_t:9.1f} {con_t:9.1f} {100 * (con_t / seq_t - 1):+7.1f}%"
          f"  {'ok' if rep.ok and okc else 'FAIL'}")
    return tg + tv


def main():
    print(f"{'plan':<28} {'n':>3} {'steps':>5} {'gen s':>8} {'val s':>8} {'sum s':>8} "
          f"{'gen-c s':>8} {'seq fl s':>9} {'conc fl s':>9} {'change':>8}")
    heart = None
    for path in sorted(glob.glob(os.path.join(ROOT, "swarm_configs", "*.yaml"))):
        sw = load_swarm(path)
        doc = plan_document(sw, plan_swarm(sw))
        s = report(os.path.basename(path), doc)
        if "heart" in path:
            heart = s
    doc50, tp = plan_50()
    s50 = report("rect50 (4 faults)", doc50, repeats=2)
    print()
    print(f"heart: generation + validation {heart:.3f} s (goal < 0.25 s)")
    print(f"50 units: generation + validation {s50:.3f} s (goal < 10 s); planning it took "
          f"{tp:.1f} s")


if __name__ == "__main__":
    main()
