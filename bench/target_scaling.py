"""Scaling of the anytime target search: units x faults -> time, memory, gap.

Run:  python bench/target_scaling.py [--time-limit 30] [--cases NAME ...] [--plan]

Each case runs in its own Python process (so its peak resident memory, from
``resource.getrusage``, is the search's own plus the interpreter and numpy/scipy, about
100 MB), with the CLI's default budget (30 s, 2 GiB). Printed per case: units, faulty units,
placements in the search space, method (enumeration or MILP), status, exact CM evaluations,
wall time, peak memory, CM, proven bound and gap. With ``--plan`` the 10x10 with its dead
corner block is then planned as ``transformars plan`` does (target search, reconfiguration
search, independent verification; goal under 120 s), with the wall and CPU time of each
stage (the CPU time is the fairer figure on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CASES = {
    # name: (side a, side b, faults as (i, j, kind)); kind "unit" or a failed rotor index
    "5x5, 3 dead in a corner": (5, 5, [(0, 0, "unit"), (1, 0, "unit"), (0, 1, "unit")]),
    "6x5, 3 mixed": (6, 5, [(0, 0, "unit"), (5, 4, 1), (2, 3, 0)]),
    "8x8, 6 dead in a row": (8, 8, [(i, 0, "unit") for i in range(6)]),
    "10x10, 5 failed rotors": (10, 10, [(i, 0, i % 4) for i in range(5)]),
    "10x10, 9 dead in the corner block": (10, 10, [(i, j, "unit") for i in range(3)
                                                   for j in range(3)]),
    "15x15, 5 dead on an edge": (15, 15, [(0, j, "unit") for j in range(5)]),
}

CHILD = """
import json, resource, sys, time
import numpy as np
from transformars.model import MARS_QUAD
from transformars.placement_search import SearchLimits, best_placement, placement_count
a, b, faults, limit = json.loads(sys.argv[1])
cells = [(i, j) for i in range(a) for j in range(b)]
pat, prefer = [], []
for i, j, kind in faults:
    e = [0.0] * 4 if kind == "unit" else [1.0] * 4
    if kind != "unit":
        e[kind] = 0.0
    pat.append(e)
    prefer.append((i, j))
t = time.monotonic()
p = best_placement(cells, np.array(pat), MARS_QUAD, prefer=prefer,
                   limits=SearchLimits(time_limit_s=limit))
print(json.dumps({"n": len(cells), "nf": len(pat), "count": placement_count(len(cells),
                  np.array(pat)), "method": p.method, "status": p.status, "rounds": p.rounds,
                  "time": time.monotonic() - t, "cm": p.cm, "bound": p.bound, "gap": p.gap,
                  "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


PLAN_CHILD = """
import json, resource, sys, time
import numpy as np
from transformars.model import MARS_QUAD, PlannerParams
from transformars.placement_search import SearchLimits
from transformars.planner import plan
from transformars.target import optimal_target
limit = float(sys.argv[1])
cells = [(i, j) for i in range(10) for j in range(10)]
faulty = [i < 3 and j < 3 for i, j in cells]
eff = np.ones((100, 4))
eff[np.array(faulty)] = 0.0
w0, c0 = time.monotonic(), time.process_time()
t = optimal_target(cells, eff, faulty, MARS_QUAD, limits=SearchLimits(time_limit_s=limit))
w1, c1 = time.monotonic(), time.process_time()
p = plan(cells, faulty, eff, MARS_QUAD, t.cells, PlannerParams(), ids=[f"u{k}" for k in
         range(100)], shortest=False)
w2, c2 = time.monotonic(), time.process_time()
print(json.dumps({"status": t.status, "steps": len(p.steps), "verified": p.verified,
                  "target_wall": w1 - w0, "target_cpu": c1 - c0, "plan_wall": w2 - w1,
                  "plan_cpu": c2 - c1,
                  "maxrss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def plan_ten_by_ten(time_limit: float) -> None:
    """Plan the 10x10 with its 3x3 corner block dead and print the times."""
    out = subprocess.run([sys.executable, "-c", PLAN_CHILD, str(time_limit)],
                         capture_output=True, text=True, timeout=3600, check=True)
    r = json.loads(out.stdout)
    print(f"plan, 10x10 with 9 dead units: target {r['status']} in {r['target_wall']:.1f} s "
          f"({r['target_cpu']:.1f} s CPU); reconfiguration + verification "
          f"{r['plan_wall']:.1f} s ({r['plan_cpu']:.1f} s CPU), {r['steps']} steps, verified "
          f"{r['verified']}; total {r['target_wall'] + r['plan_wall']:.1f} s "
          f"({r['target_cpu'] + r['plan_cpu']:.1f} s CPU); peak {r['maxrss']:.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--plan", action="store_true", help="also plan the 10x10 with 9 dead units")
    args = ap.parse_args()
    print(f"{'case':<36} {'units':>5} {'faults':>6} {'placements':>10} {'method':<11} "
          f"{'status':<10} {'rounds':>6} {'time s':>7} {'peak MB':>8} {'CM':>9} {'bound':>9} "
          f"{'gap':>8}")
    for name in args.cases:
        a, b, faults = CASES[name]
        out = subprocess.run([sys.executable, "-c", CHILD,
                              json.dumps([a, b, faults, args.time_limit])],
                             capture_output=True, text=True, timeout=20 * args.time_limit + 300,
                             check=True)
        r = json.loads(out.stdout)
        print(f"{name:<36} {r['n']:>5} {r['nf']:>6} {r['count']:>10.3g} {r['method']:<11} "
              f"{r['status']:<10} {r['rounds']:>6} {r['time']:>7.1f} {r['maxrss']:>8.0f} "
              f"{r['cm']:>9.4f} {r['bound']:>9.4f} {r['gap']:>8.4f}", flush=True)
    if args.plan:
        plan_ten_by_ten(args.time_limit)


if __name__ == "__main__":
    main()
