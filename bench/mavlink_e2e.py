"""Fly one swarm_configs scenario through Zenoh and through MAVLink and compare (issue 6).

Plans, generates and validates the scenario once (:func:`flight.pipeline.prepare`), then flies
it (1) with the Zenoh SITL backend (:func:`flight.pipeline.fly_prepared`, backend ``sim``) and
(2) through MAVLink: the SITL and its MAVLink endpoints as child processes
(:func:`sim_backend.mavlink.launch.start_mavlink_sitl`), the pymavlink transport over UDP and the
same :func:`flight.driver.execute`. Prints each run's verdict, target error, tracking error,
events and wall time, and the largest distance between the two runs' final positions. Exits 0
only if both runs are ok and the final positions agree within ``--tolerance`` (2 cm).

    /work/venv/bin/python bench/mavlink_e2e.py [SCENARIO] [--loss P] [--latency S]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main() -> int:
    """Run both flights; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="swarm_configs/3x2_fault_pos3.yaml")
    ap.add_argument("--loss", type=float, default=0.0, help="MAVLink packet loss, each way")
    ap.add_argument("--latency", type=float, default=0.0, help="MAVLink one-way latency, s")
    ap.add_argument("--tolerance", type=float, default=0.02, help="m")
    ap.add_argument("--skip-zenoh", action="store_true")
    a = ap.parse_args()

    from flight.backends.mavlink_backend import create_transport
    from flight.driver import execute
    from flight.pipeline import fly_prepared, prepare
    from sim_backend.mavlink.launch import start_mavlink_sitl

    prep = prepare(a.scenario)
    faulty = [u.id for u in prep.swarm.units if u.faulty]
    runs = {}
    if not a.skip_zenoh:
        w = time.perf_counter()
        runs["zenoh"] = (fly_prepared(prep, backend="sim", speed=1.0), time.perf_counter() - w)
    extra = ["--loss", str(a.loss), "--latency", str(a.latency)]
    w = time.perf_counter()
    with start_mavlink_sitl(prep.swarm.path, len(prep.swarm.units), bridge_args=extra) as sim:
        tr = create_transport(prep.swarm, base_port=sim.base_port)
        tr.connect(timeout_s=30)
        try:
            rep = execute(tr, prep.tset, faulty=faulty)
        finally:
            tr.close()
    runs["mavlink"] = (rep, time.perf_counter() - w)
    for name, (r, wall) in runs.items():
        err = "n/a" if r.target_error is None else f"{r.target_error:.4f} m"
        kinds = sorted({e.kind.value for e in r.events})
        print(f"{name:8s} ok={r.ok} outcome={r.outcome.value} target error {err}, max tracking "
              f"error {r.max_tracking_error:.3f} m, events {kinds}, flight {r.duration:.1f} s, "
              f"wall {wall:.1f} s; {r.reason}")
        for e in r.events:
            if e.kind.value not in ("dock", "undock", "landed"):
                print(f"    {e.kind.value} t={e.t:.2f} {','.join(e.units)}: {e.detail}")
    ok = all(r.ok for r, _ in runs.values())
    if "zenoh" in runs:
        fz, fm = runs["zenoh"][0].final, runs["mavlink"][0].final
        common = sorted(set(fz) & set(fm))
        diff = max(float(np.linalg.norm(np.subtract(fz[u], fm[u]))) for u in common)
        print(f"largest distance between the final positions: {diff:.4f} m "
              f"(tolerance {a.tolerance:g} m)")
        ok = ok and len(common) == len(prep.swarm.units) and diff <= a.tolerance
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
