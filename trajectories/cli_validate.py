"""Dry-run validation of trajectories: limits, continuity, rigidity, separation, geofence,
memory fit and final positions (and, for a directory, every unit file as generated: the
manifest's sha256). Input: a trajectory directory, a PLAN.json (generated on the
fly) or a swarm file (planned and generated on the fly). Exits 1 on any violation.
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``transformars validate``."""
    parser.add_argument("input", metavar="PLAN.json|SWARM|DIR",
                        help="a trajectory directory, a plan or a swarm file")
    parser.add_argument("--plot", metavar="FIG.png",
                        help="draw the paths, the separation over time and the speeds")
    parser.add_argument("--concurrent", action="store_true",
                        help="for a plan or swarm file: generate in the concurrent mode")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                        help="sampling rate of the position checks (default 50)")
    parser.add_argument("--memory-bytes", type=int, default=None, metavar="N",
                        help="trajectory memory to check uploads against (default the "
                        "manifest's, 4096)")
    parser.add_argument("--method", default="transformars",
                        help="planner method for a swarm file (default transformars)")


def run(args: argparse.Namespace) -> int:
    """Validate and print every check; 0 when all hold, 1 otherwise."""
    from pathlib import Path

    from trajectories.validate import validate

    doc = None
    if Path(args.input).is_dir():
        from trajectories.validate import validate_directory

        tset, report = validate_directory(args.input, rate_hz=args.rate,
                                          memory_bytes=args.memory_bytes)
    else:
        from trajectories._inputs import load_plan_doc
        from trajectories.generate import generate

        doc = load_plan_doc(args.input, args.method)
        tset = generate(doc, concurrent=args.concurrent, source=args.input)
        report = validate(tset, doc, rate_hz=args.rate, memory_bytes=args.memory_bytes)
    print(report.format())
    if args.plot:
        from trajectories.plot import plot_trajectories

        plot_trajectories(tset, args.plot, report=report)
        print(f"plot written to {args.plot}")
    return 0 if report.ok else 1
