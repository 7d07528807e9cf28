"""``transformars run SCRIPT.py --crazyflies FILE``: run a Crazyswarm2 script without ROS.

Sets ``TRANSFORMARS_CRAZYFLIES``, ``TRANSFORMARS_BACKEND``, ``TRANSFORMARS_SPEED``,
``TRANSFORMARS_LOCKSTEP`` and ``TRANSFORMARS_LOG`` from the options and runs the script with
this Python (its ``Crazyswarm()`` reads them, :mod:`flight.crazyswarm`); the exit status is
the script's. On the sim backend the SITL starts by itself; with cflib and loopback
``udp://`` URIs, the emulated Crazyflies do.
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``transformars run``."""
    parser.add_argument("script", metavar="SCRIPT.py", help="the Crazyswarm2 script")
    parser.add_argument("--crazyflies", required=True, metavar="FILE",
                        help="crazyflies.yaml (Crazyswarm2 fileversion 3, or v1) or swarm file")
    parser.add_argument("--backend", default="sim", choices=("sim", "cflib", "mavlink"),
                        help="sim (default: the embedded SITL), cflib or mavlink")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="SITL seconds per wall second (embedded SITL; default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="the script's sleeps drive the SITL clock (sim backend)")
    parser.add_argument("--log", metavar="LOG.csv", default=None,
                        help="write the measured states (t, unit = robot name, x, y, z, ...)")


def run(args: argparse.Namespace) -> int:
    """Run the script in a child process with the settings in its environment."""
    import math
    import os
    import subprocess
    import sys

    from flight.crazyswarm.config import load_config
    from flight.crazyswarm.swarm import (
        ENV_BACKEND,
        ENV_CRAZYFLIES,
        ENV_LOCKSTEP,
        ENV_LOG,
        ENV_SPEED,
    )
    from transformars.errors import SwarmFileError

    if not os.path.isfile(args.script):
        raise SwarmFileError(args.script, None, "SCRIPT.py", "no such script")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise SwarmFileError("arguments", None, "--speed",
                             f"must be a positive finite number, got {args.speed}")
    load_config(args.crazyflies)  # a bad file is reported here, before the script starts
    env = dict(os.environ)
    env[ENV_CRAZYFLIES] = os.path.abspath(args.crazyflies)
    env[ENV_BACKEND] = args.backend
    env[ENV_SPEED] = repr(float(args.speed))
    env[ENV_LOCKSTEP] = "1" if args.lockstep else "0"
    env.pop(ENV_LOG, None)
    if args.log:
        env[ENV_LOG] = os.path.abspath(args.log)
    proc = subprocess.run([sys.executable, args.script], env=env,
                          check=False)
    return proc.returncode
