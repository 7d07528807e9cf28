"""Replay rendering times: the heart's plan (11 units) animated to GIF and HTML.

Run: python bench/replay_times.py [--speed X] [--fps N]

Prints, per format, the frames, the wall time of the whole render (trajectory generation
included, as ``transformars replay PLAN.json`` does it) and per frame, and the file size.
"""

import argparse
import os
import tempfile
import time
from pathlib import Path

from flight.replay import load_track
from flight.replay_draw import render
from transformars.plan_io import plan_document, write_plan
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm

CONFIGS = Path(__file__).resolve().parents[1] / "swarm_configs"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--fps", type=float, default=10.0)
    args = ap.parse_args()
    swarm = load_swarm(CONFIGS / "heart_11.yaml")
    with tempfile.TemporaryDirectory() as d:
        plan_path = Path(d) / "plan.json"
        write_plan(plan_path, plan_document(swarm, plan_swarm(swarm)))
        for ext in (".gif", ".html"):
            out = Path(d) / f"replay{ext}"
            t0 = time.perf_counter()
            track = load_track(plan_path)
            n = render(track, out, fps=args.fps, speed=args.speed)
            dt = time.perf_counter() - t0
            print(f"heart plan, {track.t1 - track.t0:.1f} s of flight, {ext}: {n} frames "
                  f"640x480 in {dt:.1f} s ({1000 * dt / n:.0f} ms per frame), "
                  f"{os.path.getsize(out) / 2**20:.1f} MiB")


if __name__ == "__main__":
    main()
