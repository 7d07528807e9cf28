"""CM benchmark: the grid-structured exact CM against the per-triple baseline, same process.

Usage: python bench/cm_bench.py [--skip-10x10-baseline]
Prints, for 3x3, 5x5 and 10x10 assemblies (one dead unit and one failed rotor), the time of one
CM evaluation (median of repeats), the per-triple baseline's time and the speed-up.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from transformars.cm import controllability_margin
from transformars.cm_reference import reference_margin
from transformars.model import MARS_QUAD


def timed(fn, repeats: int) -> tuple[float, float]:
    ts, val = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        val = fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts), val


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--skip-10x10-baseline", action="store_true")
    args = ap.parse_args()
    print(f"{'assembly':>9} {'rotors':>6} {'CM':>10} {'fast (s)':>10} {'per-triple (s)':>15} "
          f"{'speed-up':>9}")
    for n in (3, 5, 10):
        cells = [(i, j) for j in range(n) for i in range(n)]
        eff = np.ones((n * n, 4))
        eff[(n // 2) * n + n // 2] = 0.0
        eff[0, 1] = 0.0
        fast_t, fast_v = timed(lambda c=cells, e=eff: controllability_margin(c, e, MARS_QUAD),
                               {3: 200, 5: 50, 10: 5}[n])
        if n == 10 and args.skip_10x10_baseline:
            ref_t, ref_v = float("nan"), fast_v
        else:
            ref_t, ref_v = timed(lambda c=cells, e=eff: reference_margin(c, e, MARS_QUAD),
                                 1 if n > 3 else 5)
        assert abs(ref_v - fast_v) < 1e-7, (ref_v, fast_v)
        print(f"{n}x{n:<7} {4 * n * n:>6} {fast_v:>10.4f} {fast_t:>10.5f} {ref_t:>15.3f} "
              f"{ref_t / fast_t:>8.0f}x")


if __name__ == "__main__":
    main()
