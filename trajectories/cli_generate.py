"""Generate per-unit trajectories from a plan (PLAN.json) or a swarm file (planned on the fly).

Writes DIR/<unit id>.csv (33-column uav_trajectories format, t = 0 at take-off) and
DIR/manifest.json. The set is dry-run validated first; nothing is written when a check fails.
"""

from __future__ import annotations

import argparse

from transformars.cli_args import check_output_dir, number

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``transformars trajectories``."""
    parser.add_argument("input", metavar="PLAN.json|SWARM",
                        help="a plan written by 'transformars plan --json' or a swarm file")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--concurrent", action="store_true",
                        help="fly non-conflicting steps at the same time (CM re-verified)")
    parser.add_argument("--dwell", type=number(0.0, 60.0, unit="s"), default=0.5, metavar="S",
                        help="hover between moves, s (default 0.5)")
    parser.add_argument("--contact-factor", type=number(0.0, 1.0, lo_open=True), default=0.5,
                        metavar="F",
                        help="limits of detach/approach/gap legs relative to the plan's "
                        "(default 0.5)")
    parser.add_argument("--method", default="transformars",
                        help="planner method for a swarm file (default transformars)")


def run(args: argparse.Namespace) -> int:
    """Generate, validate, write; 0 on success, 1 when validation fails."""
    import sys

    from trajectories._inputs import load_plan_doc
    from trajectories.generate import generate
    from trajectories.trajectory_set import write_trajectory_dir
    from trajectories.validate import validate

    check_output_dir(args.out, "--out")
    doc = load_plan_doc(args.input, args.method)
    tset = generate(doc, concurrent=args.concurrent, dwell=args.dwell,
                    contact_factor=args.contact_factor, source=args.input)
    report = validate(tset, doc)
    if not report.ok:
        print(report.format())
        print(f"error: the trajectories fail validation; nothing written to {args.out}",
              file=sys.stderr)
        return 1
    write_trajectory_dir(tset, args.out)
    m = tset.manifest
    pieces = sum(len(t.pieces) for t in tset.trajectories.values())
    uploads = sum(len(v) for v in m["uploads"].values())
    print(f"{len(tset.trajectories)} units, {len(m['steps'])} steps, flight {m['duration']:.2f} s "
          f"({'concurrent' if args.concurrent else 'sequential'}), {pieces} pieces, "
          f"{uploads} uploads, {len(m['contact_windows'])} contact windows -> {args.out}")
    return 0
