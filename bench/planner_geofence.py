"""How often the planner can keep inside a geofence drawn tight around random shapes.

Run:  /work/venv/bin/python bench/planner_geofence.py [N]

For N random polyominoes (8 to 20 mars_quad units, 1 to 3 faults, whole-unit or one rotor)
and fences 1.5, 2.5 and 3.5 spacings beyond the outermost cell centres, prints how many plans
made without the fence visit a cell outside it (less its margin: half a spacing plus the
0.05 m clearance), and how many fenced requests plan inside it or are refused naming it.
"""

from __future__ import annotations

import random
import sys
import time
from dataclasses import replace

import numpy as np

from transformars.errors import TransforMARSError
from transformars.grid import neighbours
from transformars.model import MARS_QUAD, FlightParams, Swarm, Unit, effective_efficiency
from transformars.planner import GridFence, plan_swarm


def random_swarm(seed: int, n: int, n_faults: int, extra: float) -> Swarm:
    rnd = random.Random(seed)
    cells = {(0, 0)}
    while len(cells) < n:
        cells.add(rnd.choice(neighbours(rnd.choice(sorted(cells)))))
    cells = sorted(cells)
    faulty = set(rnd.sample(range(n), n_faults))
    units = []
    for k, c in enumerate(cells):
        f = rnd.choice(["unit", (rnd.randrange(4),)]) if k in faulty else "none"
        units.append(Unit(f"u{k}", c, f, effective_efficiency(f, None, 4)))
    w = MARS_QUAD.spacing
    xy = np.array(cells) * w
    lo, hi = xy.min(axis=0) - extra * w, xy.max(axis=0) + extra * w
    fence = ((float(lo[0]), float(lo[1]), 0.0), (float(hi[0]), float(hi[1]), 3.0))
    return Swarm("random", MARS_QUAD, tuple(units), flight=FlightParams(geofence=fence))


def leaves(p, fence: GridFence) -> bool:
    cells = dict(zip(p.ids, p.initial_cells))
    fixed = set(p.initial_cells) | set(p.requested_target)
    for s in p.steps:
        ref = s.path[0]
        for q in s.path:
            for u in s.units:
                c = (cells[u][0] + q[0] - ref[0], cells[u][1] + q[1] - ref[1])
                if not (fence.contains(c) or (c in fixed and fence.contains(c, 0.0))):
                    return True
        for u in s.units:
            cells[u] = (cells[u][0] + s.path[-1][0] - ref[0],
                        cells[u][1] + s.path[-1][1] - ref[1])
    return False


def main() -> None:
    n_shapes = int(sys.argv[1]) if len(sys.argv) > 1 else 35
    print(f"{'fence':>16} {'shapes':>6} {'unfenced plan leaves':>21} {'planned inside':>15} "
          f"{'refused (fence)':>16} {'other refusal':>14} {'s/plan':>7}")
    for extra in (1.5, 2.5, 3.5):
        leave = ok = refused = other = 0
        t0 = time.perf_counter()
        for seed in range(n_shapes):
            rnd = random.Random(seed + 1000)
            sw = random_swarm(seed, rnd.randint(8, 20), rnd.randint(1, 3), extra)
            fence = GridFence.for_swarm(sw)
            try:
                free = plan_swarm(replace(sw, flight=replace(sw.flight, geofence=None)))
                leave += leaves(free, fence)
            except TransforMARSError:
                pass
            try:
                p = plan_swarm(sw)
                ok += bool(p.verified) and not leaves(p, fence)
            except TransforMARSError as exc:
                if "geofence" in str(exc):
                    refused += 1
                else:
                    other += 1
        dt = (time.perf_counter() - t0) / (2 * n_shapes)
        print(f"{extra:>6.1f} spacings {n_shapes:>6} {leave:>21} {ok:>15} {refused:>16} "
              f"{other:>14} {dt:>7.3f}")


if __name__ == "__main__":
    main()
