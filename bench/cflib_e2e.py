"""Fly one scenario through Zenoh and through cflib over udp:// and compare where they land.

Plans SWARM once (``flight.pipeline.prepare``), then flies the same trajectory set

1. on the SITL over Zenoh (``flight.pipeline.fly_prepared(backend="sim")``), and
2. through cflib's own Crazyflie objects (:class:`flight.backends.cflib_backend.CflibTransport`)
   against a SITL serving the Crazyflie view of the swarm (faults emulated, not simulated) and
   its CRTP bridge (``python -m sim_backend.crtp``), both child processes on free ports,

and prints each report and the largest distance between the two runs' final positions.
Exits 0 when both runs reached their target with no event that ends a flight and the final
positions agree within ``--tolerance`` (2 cm), else 1: usable in CI until
``transformars sim --crtp`` and ``transformars fly --backend cflib`` are wired.

CLI: ``python bench/cflib_e2e.py [SWARM] [--speed X] [--latency S] [--tolerance M]``
(default SWARM: tests/data/cf_lab_udp.yaml, the paper's nine-Crazyflie lab scenario).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def main() -> int:
    """Fly both runs; the exit status says whether they agree."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?",
                    default=os.path.join(ROOT, "tests", "data", "cf_lab_udp.yaml"))
    ap.add_argument("--speed", type=float, default=1.0, help="SITL seconds per wall second")
    ap.add_argument("--latency", type=float, default=0.0, help="one-way CRTP latency, s")
    ap.add_argument("--tolerance", type=float, default=0.02, help="m")
    args = ap.parse_args()

    import logging

    import numpy as np

    logging.basicConfig(level=logging.ERROR)
    from flight.backends.cflib_backend import CflibTransport
    from flight.executor import execute
    from flight.pipeline import fly_prepared, prepare
    from sim_backend.crtp.launch import start_crtp_sitl

    prep = prepare(args.swarm)
    faulty = [u.id for u in prep.swarm.units if u.faulty]
    reports = {}
    walls = {}
    t0 = time.perf_counter()
    reports["zenoh"] = fly_prepared(prep, backend="sim", speed=args.speed)
    walls["zenoh"] = time.perf_counter() - t0

    sim = start_crtp_sitl(prep.swarm, speed=args.speed, play_faults=False,
                          bridge_args=["--latency", repr(float(args.latency))])
    try:
        tr = CflibTransport(sim.swarm)
        t0 = time.perf_counter()
        tr.connect(timeout_s=60)
        try:
            reports["cflib"] = execute(tr, prep.tset, faulty=faulty)
        finally:
            tr.close()
        walls["cflib"] = time.perf_counter() - t0
    finally:
        sim.stop()

    for name, rep in reports.items():
        te = "-" if rep.target_error is None else f"{rep.target_error:.4f} m"
        print(f"{name:6s} ok={rep.ok} target error {te}, largest tracking error "
              f"{rep.max_tracking_error:.3f} m, {rep.duration:.1f} s flown in "
              f"{walls[name]:.1f} s wall: {rep.reason}")
        bad = [e for e in rep.events if e.kind.value not in ("dock", "undock", "landed")]
        for e in bad[:5]:
            print(f"       {e.kind.value}: {e.detail}")
    a, b = reports["zenoh"], reports["cflib"]
    common = sorted(set(a.final) & set(b.final))
    diff = max((float(np.linalg.norm(np.subtract(a.final[u], b.final[u]))) for u in common),
               default=float("inf"))
    print(f"largest distance between the two runs' final positions: {diff:.6f} m "
          f"(tolerance {args.tolerance:g} m)")
    agree = a.ok and b.ok and len(common) == len(prep.swarm.units) and diff <= args.tolerance
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
