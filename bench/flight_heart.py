"""A whole heart flight (swarm_configs/heart_11.yaml): wall time against flight time.

Plans, generates and validates once, then flies the mission on an embedded SITL (its own
process, Zenoh on loopback) in lock-step and free-running at the given speeds, and prints for
each run the flight time (SITL clock, from the take-off command to the last unit landed), the
wall time of the same span, their ratio (how much faster than real time), the worst tracking
error and the verdict::

    python bench/flight_heart.py [--speeds 5 10 20] [--no-lockstep]
"""

from __future__ import annotations

import argparse
import os
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEART = os.path.join(ROOT, "swarm_configs", "heart_11.yaml")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="*", default=[10.0, 20.0])
    ap.add_argument("--no-lockstep", action="store_true")
    ap.add_argument("--swarm", default=HEART)
    args = ap.parse_args()

    from flight.pipeline import fly_prepared, prepare

    w = time.perf_counter()
    prep = prepare(args.swarm)
    t = prep.timings
    n_steps = len(prep.tset.manifest["steps"])
    print(f"{prep.swarm.name}: {len(prep.swarm.units)} units, {n_steps} steps, "
          f"{prep.tset.manifest['duration']:.1f} s planned flight; plan {t['plan_s']:.2f} s, "
          f"generate {t['generate_s']:.2f} s, validate {t['validate_s']:.2f} s "
          f"(total {time.perf_counter() - w:.2f} s wall)")
    runs = ([] if args.no_lockstep else [("lock-step", dict(lockstep=True))]) + [
        (f"speed {s:g}", dict(speed=s)) for s in args.speeds]
    print(f"{'mode':<12} {'flight s':>9} {'wall s':>8} {'x real time':>12} "
          f"{'track err m':>12} {'target err m':>13}  verdict")
    for name, kw in runs:
        w = time.perf_counter()
        rep = fly_prepared(prep, seed=1, **kw)
        total = time.perf_counter() - w
        ratio = rep.duration / rep.wall_time if rep.wall_time > 0 else float("nan")
        terr = "n/a" if rep.target_error is None else f"{rep.target_error:.4f}"
        print(f"{name:<12} {rep.duration:9.1f} {rep.wall_time:8.1f} {ratio:12.1f} "
              f"{rep.max_tracking_error:12.4f} {terr:>13}  {'ok' if rep.ok else rep.reason}"
              f"  (with SITL start-up {total:.1f} s)")


if __name__ == "__main__":
    main()
