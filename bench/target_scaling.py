"""Scaling of the anytime target search: units x faults -> time, memory, gap.

Run:  python bench/target_scaling.py [--time-limit 30] [--cases NAME ...]

Each case runs in its own Python process (so its peak resident memory, from
``resource.getrusage``, is the search's own plus the interpreter and numpy/scipy, about
100 MB), with the CLI's default budget (30 s, 2 GiB). Printed per case: units, faulty units,
placements in the search space, method (enumeration or MILP), status, exact CM evaluations,
wall time, peak memory, CM, proven bound and gap.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--cases", nargs="*", default=list(CASES))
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


if __name__ == "__main__":
    main()
