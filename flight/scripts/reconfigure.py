"""Reconfigure: the whole mission of a swarm file, as ``transformars fly`` flies it::

    python flight/scripts/reconfigure.py swarm_configs/heart_11.yaml --speed 10

Plans, generates and validates (refusing to fly a failed validation), connects, then hands the
trajectory set to the flight driver (``swarm.execute``), which takes off, undocks, flies,
docks and lands on one clock, failing safe on trouble.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

DEFAULT_SWARM = os.path.join(os.path.dirname(__file__), "..", "..", "swarm_configs",
                             "3x2_fault_pos3.yaml")


def main(argv: list[str] | None = None) -> int:
    """Fly the reconfiguration; 0 when the target was reached with no event."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?", default=DEFAULT_SWARM, help="swarm file")
    ap.add_argument("--backend", default="sim")
    ap.add_argument("--speed", type=float, default=1.0, help="SITL speed (SITL s / wall s)")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--report", default=None, help="write REPORT.json here")
    args = ap.parse_args(argv)

    from flight.api import Swarm
    from flight.pipeline import prepare

    prep = prepare(args.swarm)
    print(f"{prep.swarm.name}: {len(prep.tset.manifest['steps'])} steps, "
          f"{prep.tset.manifest['duration']:.1f} s of flight")
    with Swarm.from_file(args.swarm, backend=args.backend, speed=args.speed,
                         lockstep=args.lockstep) as swarm:
        report = swarm.execute(prep.tset)
    if args.report:
        with open(args.report, "w") as fh:
            json.dump(report.to_dict(), fh, indent=2)
    print(f"{'OK' if report.ok else 'FAILED'}: {report.reason}")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
