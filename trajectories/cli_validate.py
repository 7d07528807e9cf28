"""Dry-run validation of trajectories: limits, continuity, rigidity, separation, geofence,
memory fit and final positions (and, for a directory, every unit file as generated: the
manifest's sha256). Input: a trajectory directory, a PLAN.json (generated on the
fly) or a swarm file (planned and generated on the fly). Exits 1 on any violation.

Nothing the dry run can recompute is trusted: the limits and the geofence are those of the
swarm file the plan came from (named and hashed in PLAN.json and the manifest, or given with
--swarm), the plan and the manifest must agree with it, and every piece's CM is recomputed
from the unit type and the faults. A plan or folder that names no swarm file, or whose swarm
file changed since, is refused (exit 2) unless --swarm gives it.
"""

from __future__ import annotations

import argparse

from transformars.cli_args import check_output_file, integer, number

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``transformars validate``."""
    parser.add_argument("input", metavar="PLAN.json|SWARM|DIR",
                        help="a trajectory directory, a plan or a swarm file")
    parser.add_argument("--plot", metavar="FIG.png",
                        help="draw the paths, the separation over time and the speeds")
    parser.add_argument("--concurrent", action="store_true",
                        help="for a plan or swarm file: generate in the concurrent mode")
    parser.add_argument("--rate", type=number(1.0, 1000.0, unit="Hz"), default=50.0, metavar="HZ",
                        help="sampling rate of the position checks (default 50)")
    parser.add_argument("--memory-bytes", type=integer(64, 1 << 24), default=None, metavar="N",
                        help="trajectory memory to check uploads against (default the "
                        "manifest's, 4096)")
    parser.add_argument("--method", default="transformars",
                        help="planner method for a swarm file (default transformars)")
    parser.add_argument("--swarm", metavar="SWARM", default=None,
                        help="the swarm file the plan or folder was made from (default: the "
                        "one it names, whose SHA-256 must match)")


def run(args: argparse.Namespace) -> int:
    """Validate and print every check; 0 when all hold, 1 otherwise."""
    from pathlib import Path

    from trajectories.validate import validate

    check_output_file(args.plot, "--plot")
    doc = None
    if Path(args.input).is_dir():
        from trajectories.validate import validate_directory

        tset, report = validate_directory(args.input, rate_hz=args.rate,
                                          memory_bytes=args.memory_bytes, swarm_file=args.swarm)
    else:
        from trajectories._inputs import load_plan_doc, source_swarm
        from trajectories.generate import generate

        doc = load_plan_doc(args.input, args.method)
        swarm = source_swarm(args.swarm, doc, args.input)
        tset = generate(doc, concurrent=args.concurrent, source=args.input)
        report = validate(tset, doc, rate_hz=args.rate, memory_bytes=args.memory_bytes,
                          swarm=swarm)
    print(report.format())
    if args.plot:
        from trajectories.plot import plot_trajectories

        plot_trajectories(tset, args.plot, report=report)
        print(f"plot written to {args.plot}")
    return 0 if report.ok else 1
