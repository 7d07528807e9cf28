"""Checked numeric option types and output-path checks for the command line (issue 18).

``argparse`` calls a type with the option's text; these refuse what is not finite or lies
outside the option's range, so ``--rate 0``, ``--rate nan`` or ``--min-cm -1`` end with
argparse's one-line usage error (exit 2) before any work starts.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable

__all__ = ["number", "integer", "check_output_file", "check_output_dir", "check_input_file",
           "check_endpoints"]


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float in ``lo..hi`` (``lo`` excluded when ``lo_open``)."""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(
                f"must be {'greater than' if lo_open else 'at least'} {lo:g}{suffix}, got {text}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi:g}{suffix}, got {text}")
        return v

    return parse


def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in ``lo..hi``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if lo is not None and v < lo or hi is not None and v > hi:
            rng = f"{lo if lo is not None else ''}..{hi if hi is not None else ''}"
            raise argparse.ArgumentTypeError(f"must be in {rng}, got {text}")
        return v

    return parse


def check_output_file(path: str | None, option: str) -> None:
    """Refuse an output file that is a directory or whose folder does not exist.

    Raises
    ------
    transformars.errors.SwarmFileError
        Naming the option and the path (exit status 2), before any work starts.
    """
    from transformars.errors import SwarmFileError

    if path is None:
        return
    if os.path.isdir(path):
        raise SwarmFileError(path, None, option, "is a directory; give a file name")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise SwarmFileError(path, None, option, f"its folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise SwarmFileError(path, None, option, f"its folder {parent} is not writable")


_ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")


def check_endpoints(endpoints: list[str] | tuple[str, ...], option: str) -> None:
    """Refuse a network endpoint that is not ``PROTOCOL/ADDRESS`` (``tcp/127.0.0.1:7447``).

    Raises
    ------
    transformars.errors.SwarmFileError
        Naming the option and the endpoint (exit status 2).
    """
    from transformars.errors import SwarmFileError

    for ep in endpoints:
        proto, sep, addr = str(ep).partition("/")
        if not sep or proto not in _ENDPOINT_PROTOCOLS or not addr.strip() or len(ep) > 256:
            raise SwarmFileError(str(ep)[:80], None, option,
                                 "is not an endpoint PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447; "
                                 f"protocols {', '.join(_ENDPOINT_PROTOCOLS)})")


def check_input_file(path: str | None, option: str) -> None:
    """Refuse an input file that does not exist or is not a regular file."""
    from transformars.errors import SwarmFileError

    if path is None:
        return
    if not os.path.isfile(path):
        raise SwarmFileError(path, None, option, "no such regular file")


def check_output_dir(path: str | None, option: str) -> None:
    """Refuse an output folder that exists as something other than a folder."""
    from transformars.errors import SwarmFileError

    if path is None:
        return
    if os.path.exists(path) and not os.path.isdir(path):
        raise SwarmFileError(path, None, option, "exists and is not a folder")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise SwarmFileError(path, None, option, f"its folder {parent} does not exist")
