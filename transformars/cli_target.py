"""Print the optimal target configuration of a swarm file (paper III-A).

The target maximises the CM of the assembly among the configurations allowed by the file's
``target`` (same_shape, free or a list of cells). The search is anytime: it stops at
``--time-limit`` (default 30 s) or ``--memory-limit`` (default 2 GB of resident memory) with
the best placement found, its proven upper bound and the gap. With --json nothing but
{"cm": float, "cells": {id: [i, j]}, "exact": bool, "method": str, "bound": float,
"gap": float, "status": str} goes to stdout.
"""

from __future__ import annotations

import argparse
import json

__all__ = ["add_search_options", "configure", "limits_from_args", "run"]


def add_search_options(parser: argparse.ArgumentParser) -> None:
    """``--time-limit`` and ``--memory-limit`` of the target search (``target``, ``plan``)."""
    from transformars.placement_search import DEFAULT_MEMORY_LIMIT_BYTES, OFFLINE_TIME_LIMIT_S

    parser.add_argument("--time-limit", type=float, default=OFFLINE_TIME_LIMIT_S,
                        dest="time_limit", metavar="S",
                        help="time budget of the optimal-target search, s (default "
                        f"{OFFLINE_TIME_LIMIT_S:g}); the best placement found is used, with its "
                        "bound and gap")
    parser.add_argument("--memory-limit", type=float,
                        default=DEFAULT_MEMORY_LIMIT_BYTES / 1024**3, dest="memory_limit",
                        metavar="GB", help="the search stops when the process holds more "
                        "resident memory than this, GiB (default 2)")


def limits_from_args(args: argparse.Namespace) -> object:
    """The :class:`SearchLimits` the options ask for."""
    from transformars.errors import InfeasibleError
    from transformars.placement_search import SearchLimits

    if args.time_limit <= 0 or args.memory_limit <= 0:
        raise InfeasibleError("--time-limit and --memory-limit must be positive")
    return SearchLimits(time_limit_s=float(args.time_limit),
                        memory_limit_bytes=int(args.memory_limit * 1024**3))


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``target`` options."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--json", action="store_true", help="print JSON only")
    parser.add_argument("--spec", choices=["same_shape", "free"],
                        help="override the file's target specification")
    add_search_options(parser)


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
                         swarm.unit_type, spec, limits=limits_from_args(args))
    cells = {u.id: list(c) for u, c in zip(swarm.units, tgt.cells)}
    if args.json:
        print(json.dumps({"cm": tgt.cm, "cells": cells, "exact": tgt.exact,
                          "method": tgt.method, "bound": tgt.bound, "gap": tgt.gap,
                          "status": tgt.status}))
        return 0
    proof = "proved optimal" if tgt.exact else f"{tgt.status}: bound {tgt.bound:.4f}, " \
        f"gap {tgt.gap:.4f}"
    print(f"target ({spec if isinstance(spec, str) else 'cells'}): CM {tgt.cm:.4f} "
          f"({proof}, {tgt.method})")
    for u, c in zip(swarm.units, tgt.cells):
        mark = " faulty" if u.faulty else ""
        moved = "" if tuple(u.cell) == tuple(c) else f"  (from {list(u.cell)})"
        print(f"  {u.id}: {list(c)}{mark}{moved}")
    return 0
