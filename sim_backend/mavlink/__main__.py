"""``python -m sim_backend.mavlink SWARM --connect ENDPOINT [options]``: the MAVLink endpoints
of a running SITL (see :mod:`sim_backend.mavlink.cli`). Prints one readiness line starting
with ``READY transformars-mavlink``; errors print one line and exit 2 (bad input) or 1."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and serve; returns the exit status."""
    from sim_backend.mavlink import cli
    from transformars.errors import SwarmFileError, TransforMARSError

    parser = argparse.ArgumentParser(prog="python -m sim_backend.mavlink",
                                     description=(__doc__ or "").strip())
    cli.configure(parser)
    args = parser.parse_args(argv)
    try:
        return cli.run(args)
    except SwarmFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TransforMARSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
