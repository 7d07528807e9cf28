"""The ``transformars`` command line.

Each subcommand lives in a small module that imports only ``argparse`` at module level and
defines ``configure(parser)`` and ``run(args) -> int``; its heavy imports (zenoh, cflib,
matplotlib, ...) happen inside ``run``, so ``transformars cm`` starts fast. Errors of the
project (:class:`transformars.errors.TransforMARSError`) become one line on stderr and an exit
status: 2 for bad input (swarm file, arguments), 1 for anything else that failed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["main", "COMMANDS"]

COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("cm", "transformars.cli_cm", "controllability margin of a swarm file's assembly"),
    ("target", "transformars.cli_target", "optimal target configuration (paper III-A)"),
    ("plan", "transformars.cli_plan", "plan the self-reconfiguration (Algorithms 1 and 2)"),
    ("compare", "transformars.cli_compare", "the paper's Table I measured on a swarm file"),
    ("trajectories", "trajectories.cli_generate", "plan -> per-unit polynomial trajectories"),
    ("validate", "trajectories.cli_validate", "dry-run validation of trajectories"),
    ("sim", "sim_backend.cli", "run the SITL point-mass swarm server"),
    ("fly", "flight.cli", "plan, generate, validate and fly a swarm file"),
    ("replay", "flight.cli_replay", "animate a plan, trajectories or a flight log (GIF/MP4/HTML)"),
)
"""(name, module, one-line help) of every subcommand, in --help order."""


def _load(module: str) -> object | None:
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:  # a subcommand not installed in this build
        if exc.name == module:
            return None
        raise


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The argument parser and the module of each available subcommand."""
    parser = argparse.ArgumentParser(
        prog="transformars",
        description="Fault-tolerant self-reconfiguration of modular aerial robot systems: "
        "plan, generate, validate and fly.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, object] = {}
    for name, module, helptext in COMMANDS:
        mod = _load(module)
        if mod is None:
            continue
        p = sub.add_parser(name, help=helptext, description=(mod.__doc__ or helptext).strip())
        mod.configure(p)
        modules[name] = mod
    return parser, modules


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    from transformars.errors import SwarmFileError, TransforMARSError

    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(modules[args.command].run(args) or 0)
    except SwarmFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TransforMARSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
