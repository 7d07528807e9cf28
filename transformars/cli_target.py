"""Print the optimal target configuration of a swarm file (paper III-A).

The target maximises the CM of the assembly among the configurations allowed by the file's
``target`` (same_shape, free or a list of cells). With --json nothing but
{"cm": float, "cells": {id: [i, j]}, "exact": bool, "method": str} goes to stdout.
"""

from __future__ import annotations

import argparse
import json


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``target`` options."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--json", action="store_true", help="print JSON only")
    parser.add_argument("--spec", choices=["same_shape", "free"],
                        help="override the file's target specification")


def run(args: argparse.Namespace) -> int:
    """Search and print the target; returns the exit status (0)."""
    from transformars.errors import SwarmFileError
    from transformars.swarmfile import load_swarm, target_size_problem
    from transformars.target import optimal_target

    swarm = load_swarm(args.swarm)
    spec = args.spec or swarm.target
    size = target_size_problem(swarm.units, spec)
    if size:
        raise SwarmFileError(args.swarm, None, "--spec", size)
    tgt = optimal_target(swarm.cells(), swarm.efficiencies(), list(swarm.faulty_mask()),
                         swarm.unit_type, spec)
    cells = {u.id: list(c) for u, c in zip(swarm.units, tgt.cells)}
    if args.json:
        print(json.dumps({"cm": tgt.cm, "cells": cells, "exact": tgt.exact,
                          "method": tgt.method}))
        return 0
    print(f"target ({spec if isinstance(spec, str) else 'cells'}): CM {tgt.cm:.4f} "
          f"({'proved optimal' if tgt.exact else 'heuristic'}, {tgt.method})")
    for u, c in zip(swarm.units, tgt.cells):
        mark = " faulty" if u.faulty else ""
        moved = "" if tuple(u.cell) == tuple(c) else f"  (from {list(u.cell)})"
        print(f"  {u.id}: {list(c)}{mark}{moved}")
    return 0
