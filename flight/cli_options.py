"""Range checks of the ``fly`` options (issue 18), separate from the flight driver.

:func:`check_fly_options` runs first in ``flight.cli.run``: every numeric option finite and
in range, and the output paths (``--report``, ``--log``, ``--plot``) writable files, so that
nothing flies when an option is wrong (``--tracking-bound nan`` no longer disables the
tracking fail-safe; ``--report DIR`` no longer loses REPORT.json after the flight).
"""

from __future__ import annotations

import argparse
import math

from transformars.cli_args import check_endpoints, check_input_file, check_output_file

__all__ = ["FLY_RANGES", "check_fly_options"]

FLY_RANGES: dict[str, tuple[float, float, bool]] = {
    "speed": (0.0, 1e6, True),
    "sim_noise": (0.0, 10.0, False),
    "sim_latency": (0.0, 10.0, False),
    "tracking_bound": (0.0, 100.0, True),
    "connect_timeout": (0.0, 3600.0, True),
    "upload_timeout": (0.0, 3600.0, True),
}
"""Option (argparse dest) -> (low, high, low excluded): m, s or a speed factor."""


def check_fly_options(args: argparse.Namespace) -> None:
    """Refuse a ``fly`` option out of range, or an output path that cannot be written.

    Raises
    ------
    transformars.errors.SwarmFileError
        Naming the option (exit status 2).
    """
    from transformars.errors import SwarmFileError

    for dest, (lo, hi, lo_open) in FLY_RANGES.items():
        v = getattr(args, dest, None)
        if v is None:
            continue
        opt = "--" + dest.replace("_", "-")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SwarmFileError(str(v), None, opt, "must be a finite number")
        if (v <= lo if lo_open else v < lo) or v > hi:
            rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]"
            raise SwarmFileError(str(v), None, opt, f"must lie in {rng}, got {v:g}")
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed < 2**32:
        raise SwarmFileError(str(seed), None, "--seed", "must be in 0..2^32-1")
    for dest in ("report", "log", "plot"):
        check_output_file(getattr(args, dest, None), "--" + dest)
    check_endpoints(list(getattr(args, "connect", None) or []), "--connect")
    check_input_file(getattr(args, "zenoh_config", None), "--zenoh-config")
    key = getattr(args, "mavlink_signing_key", None)
    check_input_file(key, "--mavlink-signing-key")
    if key is not None:  # a key file that cannot serve: refused before anything starts
        from transformars.vehicle_links.signing import read_signing_key

        read_signing_key(key)
