"""Hello: take off, hover, land (the Crazyswarm hello_world, on the SITL by default)::

    python flight/scripts/hello.py swarm_configs/heart_11.yaml --speed 5
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HEIGHT_M = 1.0
TAKEOFF_DURATION_S = 2.5
HOVER_DURATION_S = 5.0
DEFAULT_SWARM = os.path.join(os.path.dirname(__file__), "..", "..", "swarm_configs",
                             "3x2_fault_pos3.yaml")


def main(argv: list[str] | None = None) -> int:
    """Take off to HEIGHT_M, hover, land; 0 when every unit is back on its start spot."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?", default=DEFAULT_SWARM, help="swarm file")
    ap.add_argument("--backend", default="sim")
    ap.add_argument("--speed", type=float, default=1.0, help="SITL speed (SITL s / wall s)")
    ap.add_argument("--lockstep", action="store_true")
    args = ap.parse_args(argv)

    from flight.api import Swarm

    with Swarm.from_file(args.swarm, backend=args.backend, speed=args.speed,
                         lockstep=args.lockstep) as swarm:
        start = swarm.positions()
        swarm.all.takeoff(HEIGHT_M, TAKEOFF_DURATION_S)
        swarm.time.sleep(TAKEOFF_DURATION_S + HOVER_DURATION_S)
        heights = [float(p[2]) for p in swarm.positions().values()]
        swarm.all.land(0.0, TAKEOFF_DURATION_S)
        swarm.time.sleep(TAKEOFF_DURATION_S + 1.0)
        end = swarm.positions()
        swarm.all.arm(False)
        drift = max(float(np.linalg.norm(end[u][:2] - start[u][:2])) for u in start)
    print(f"hovered at {min(heights):.3f}..{max(heights):.3f} m; landed within {drift:.3f} m "
          "of the start")
    return 0 if abs(min(heights) - HEIGHT_M) < 0.05 and drift < 0.05 else 1


if __name__ == "__main__":
    sys.exit(main())
