"""Target-search benchmark: the active-set placement search against brute force, same process.

Usage: python bench/target_bench.py
Same-shape targets for the 11-unit heart with 2 faults (goal < 0.1 s) and a 6x5 rectangle of
30 units with 3 faults (goal < 30 s). The brute-force baseline evaluates the CM of every
placement; for 30 units it is timed on a random sample of placements and extrapolated (said so
in the output).
"""

from __future__ import annotations

import time
from itertools import permutations

import numpy as np

from transformars.cm import controllability_margin
from transformars.model import MARS_QUAD
from transformars.target import best_placement, free_shape

HEART = [(1, 3), (3, 3)] + [(i, 2) for i in range(5)] + [(1, 1), (2, 1), (3, 1), (2, 0)]


def brute_time(shape, patterns, sample: int | None) -> tuple[float, int, float | None]:
    perms = list(permutations(range(len(shape)), len(patterns)))
    todo = perms
    if sample is not None and sample < len(perms):
        rng = np.random.default_rng(0)
        todo = [perms[k] for k in rng.choice(len(perms), sample, replace=False)]
    best = -np.inf
    t = time.perf_counter()
    for cells in todo:
        eff = np.ones((len(shape), 4))
        for f, c in enumerate(cells):
            eff[c] = patterns[f]
        best = max(best, controllability_margin(shape, eff, MARS_QUAD))
    dt = (time.perf_counter() - t) * len(perms) / len(todo)
    return dt, len(perms), (best if len(todo) == len(perms) else None)


def main() -> None:
    cases = [
        ("heart, 11 units, 2 faults", HEART, np.array([[0, 0, 0, 0], [1, 0, 1, 1.0]]), None),
        ("6x5, 30 units, 3 faults", [(i, j) for j in range(5) for i in range(6)],
         np.array([[0, 0, 0, 0], [1, 0, 1, 1], [0.5, 1, 1, 1.0]]), 300),
    ]
    print(f"{'case':<28} {'placements':>10} {'search (s)':>11} {'rounds':>6} "
          f"{'brute force (s)':>16} {'speed-up':>9}  CM")
    for name, shape, pat, sample in cases:
        t = time.perf_counter()
        p = best_placement(shape, pat, MARS_QUAD)
        dt = time.perf_counter() - t
        bt, count, bbest = brute_time(shape, pat, sample)
        if bbest is not None:
            assert abs(bbest - p.cm) < 1e-9
        note = "" if bbest is not None else f"  (brute force extrapolated from {sample})"
        print(f"{name:<28} {count:>10} {dt:>11.4f} {p.rounds:>6} {bt:>16.2f} "
              f"{bt / dt:>8.0f}x  {p.cm:.4f}{note}")
    for n in (6, 8):
        t = time.perf_counter()
        p, exact = free_shape(n, np.zeros((1, 4)), MARS_QUAD)
        print(f"free shape, {n} units, 1 dead unit: {time.perf_counter() - t:.2f} s, "
              f"CM {p.cm:.4f}, exact={exact}, shape {p.shape}")


if __name__ == "__main__":
    main()
