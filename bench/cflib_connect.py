"""Time to connect to nine Crazyflies through cflib over UDP and upload a whole reconfiguration.

Plans the Crazyflie lab scenario (tests/data/cf_lab_udp.yaml: the nine units of
swarm_configs/cf21_lab.yaml on udp:// endpoints), starts a SITL process and a CRTP bridge
process (``python -m sim_backend.crtp``) on free ports, then, through
:class:`flight.backends.cflib_backend.CflibTransport` (real cflib):

1. connects cold (an empty TOC cache directory) and warm (the cache the cold run filled):
   links, TOCs, parameter values and log blocks; then once more with the pre-flight checks
   (estimator reset and settle, battery, supervisor, position);
2. uploads every unit's trajectory of the reconfiguration, as the executor cuts it into
   uploads of one memory half (2048 bytes), each written through cflib's TrajectoryMemory
   (24-byte chunks, one answer awaited per chunk) and defined; units in parallel.

CLI: ``python bench/cflib_connect.py [--latency S] [--swarm FILE]``. ``--latency`` adds a
one-way CRTP latency at the bridge (a Crazyradio round trip is of the order of 1-2 ms, more
with many units on one radio).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def br_toc_sizes() -> str:
    """``log + param`` entries of the emulated firmware's tables of contents."""
    from sim_backend.crtp.firmware import LOG_TOC, PARAM_TOC

    return f"{len(LOG_TOC)} log + {len(PARAM_TOC)} param"


def main() -> int:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--swarm", default=os.path.join(ROOT, "tests", "data", "cf_lab_udp.yaml"))
    ap.add_argument("--latency", type=float, default=0.0, help="one-way CRTP latency, s")
    args = ap.parse_args()

    import logging

    logging.basicConfig(level=logging.ERROR)
    from flight.pipeline import prepare
    from sim_backend.crtp.launch import start_crtp_sitl
    from trajectories.uploads import split_uploads

    t = time.perf_counter()
    prep = prepare(args.swarm)
    print(f"planned {args.swarm}: {len(prep.swarm.units)} units in "
          f"{time.perf_counter() - t:.2f} s")
    uploads = {u: split_uploads(tr, 0.0, tr.duration) for u, tr in prep.tset.trajectories.items()}
    n_up = sum(len(v) for v in uploads.values())
    n_bytes = sum(up.n_bytes for v in uploads.values() for up in v)
    print(f"reconfiguration: {n_up} uploads, {n_bytes} bytes of Poly4D pieces in all")

    sim = start_crtp_sitl(prep.swarm, play_faults=False,
                          bridge_args=["--latency", repr(float(args.latency))])
    try:
        run(sim.swarm, uploads, n_up, n_bytes, args.latency)
    finally:
        sim.stop()
    return 0


def run(swarm: object, uploads: dict, n_up: int, n_bytes: int, latency: float) -> None:
    """Connect cold and warm, run the pre-flight, upload everything; print the figures."""
    from flight.backends.cflib_backend import CflibTransport

    with tempfile.TemporaryDirectory() as scratch, tempfile.TemporaryDirectory() as cache:
        n = len(swarm.units)
        print(f"SITL and CRTP bridge processes up, CRTP latency {latency * 1000:g} ms one way; "
              f"emulated TOCs: {br_toc_sizes()} entries")
        # a first connection (discarded) pays the one-off costs (threads, imports)
        tr = CflibTransport(swarm, cache_dir=scratch, preflight=False)
        tr.connect(timeout_s=300)
        tr.close()
        times = {}
        for label in ("cold", "warm"):
            files0 = len(os.listdir(cache))
            tr = CflibTransport(swarm, cache_dir=cache, preflight=False)
            t0 = time.perf_counter()
            tr.connect(timeout_s=300)
            times[label] = t_link = time.perf_counter() - t0
            new_files = len(os.listdir(cache)) - files0
            tr.close()
            print(f"{label} TOC cache: links + TOCs + parameters + logs for {n} units in "
                  f"{t_link:6.3f} s, concurrently ({t_link / n:.3f} s a unit); "
                  f"{new_files} TOC files written to the cache")
        tr = CflibTransport(swarm, cache_dir=cache)
        t0 = time.perf_counter()
        tr.connect(timeout_s=300)
        t_full = time.perf_counter() - t0
        print(f"warm TOC cache with the pre-flight checks (estimator reset and settle, "
              f"battery, supervisor, position): {t_full:6.3f} s")
        t0 = time.perf_counter()
        for u, ups in uploads.items():
            for k, up in enumerate(ups):
                tr.upload_trajectory(u, k % 2, up.pieces, up.byte_offset)
        tr.wait_uploads(timeout_s=600)
        t_up = time.perf_counter() - t0
        print(f"upload of the whole reconfiguration: {t_up:6.3f} s "
              f"({n_bytes / t_up / 1000:.1f} kB/s over {len(uploads)} links, "
              f"{n_bytes / max(1, n_up):.0f} bytes an upload, {-(-n_bytes // 24)} memory-write "
              "round trips)")
        print(f"connect + upload, warm cache, with pre-flight: {t_full + t_up:6.3f} s; cold "
              f"without pre-flight: {times['cold'] + t_up:6.3f} s")
        tr.close()


if __name__ == "__main__":
    sys.exit(main())
