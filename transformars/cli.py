"""The ``transformars`` command line.

Each subcommand lives in a small module that imports only ``argparse`` at module level and
defines ``configure(parser)`` and ``run(args) -> int``; its heavy imports (zenoh, cflib,
matplotlib, ...) happen inside ``run``. Only the subcommand named on the command line is
imported and configured (the others are listed with their one-line help), so ``transformars
cm`` starts fast and a program calling :func:`main` many times pays for one parser. Errors of the
project (:class:`transformars.errors.TransforMARSError`) become one line on stderr and an exit
status: 2 for bad input (swarm file, arguments), 1 for anything else that failed. An unexpected
internal error prints one line naming the command and the input, writes the traceback to a
file the line names (in ``$TRANSFORMARS_CRASH_DIR``, else the temporary folder) and exits 3; a
closed stdout (``| head``) ends quietly with status 141.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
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
    ("run", "flight.crazyswarm.cli", "run a Crazyswarm2 script (crazyflies.yaml) without ROS"),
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


def _installed(module: str) -> bool:
    """Whether the package holding ``module`` is installed, found without importing it (the
    packages are installed whole, so the package stands for its modules)."""
    return importlib.util.find_spec(module.split(".")[0]) is not None


def _chosen(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names: its first argument that is not an option (the top level
    has no option but ``--help``)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = None) -> tuple[argparse.ArgumentParser,
                                                      dict[str, object]]:
    """The argument parser and the module of each configured subcommand.

    Parameters
    ----------
    command : str or None
        Configure (import and add the options of) only this subcommand; the others are listed
        with their one-line help. None configures every subcommand.
    """
    parser = argparse.ArgumentParser(
        prog="transformars",
        description="Fault-tolerant self-reconfiguration of modular aerial robot systems: "
        "plan, generate, validate and fly.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, object] = {}
    for name, module, helptext in COMMANDS:
        if command is not None and name != command:
            if _installed(module):
                sub.add_parser(name, help=helptext)
            continue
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

    given = sys.argv[1:] if argv is None else argv
    parser, modules = build_parser(_chosen(given))
    args = parser.parse_args(given)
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
    except BrokenPipeError:
        return _closed_pipe()
    except Exception as exc:  # noqa: BLE001 - the one place an unexpected error is reported
        return _internal_error(args.command, given, exc)


EXIT_INTERNAL = 3
"""Exit status of an unexpected internal error (a bug, not bad input)."""

EXIT_PIPE = 141
"""Exit status when stdout was closed by the reader (128 + SIGPIPE, as a shell reports it)."""


def _closed_pipe() -> int:
    """The reader of stdout went away (``| head``): end quietly, without a traceback."""
    import os

    try:  # so that the interpreter's final flush of stdout does not complain again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
    return EXIT_PIPE


def _internal_error(command: str, argv: Sequence[str], exc: BaseException) -> int:
    """One line naming the command and the input; the traceback goes to a file it names."""
    import os
    import tempfile
    import time
    import traceback

    folder = os.environ.get("TRANSFORMARS_CRASH_DIR") or tempfile.gettempdir()
    text = (f"transformars {' '.join(argv)}\n"
            + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    try:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        fd, path = tempfile.mkstemp(prefix=f"transformars-{command}-{stamp}-", suffix=".txt",
                                    dir=folder)
        with os.fdopen(fd, "w", encoding="utf-8", errors="replace") as fh:
            fh.write(text)
        where = f"traceback in {path}"
    except OSError:
        where = "the traceback could not be written"
    inputs = " ".join(a for a in argv[1:] if not a.startswith("-"))[:200]
    try:
        print(f"internal error in 'transformars {command}' on {inputs or 'no input'}: "
              f"{type(exc).__name__}: {str(exc)[:200]} ({where}; please report it)",
              file=sys.stderr)
    except (OSError, ValueError):
        pass
    return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
