"""Ctrl-C and SIGTERM during a flight: a clean exception instead of a dead process (issue 18).

:func:`interrupt_handlers` installs SIGINT and SIGTERM handlers for the duration of a flight.
The first signal raises :class:`FlightInterrupted` in the main thread (where the driver
runs its own code or a transport waits, never while a transport is mid-action), a
:class:`~flight.errors.FlightError`, so the flight driver treats it as any flight problem:
it holds and lands the units (its fail-safe) and returns its report, which ``fly`` writes
(REPORT.json, LOG.csv) before exiting with status 130. Further signals while the units land
are noted and ignored, so that a second Ctrl-C cannot leave them in the air.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from flight.errors import FlightError

__all__ = ["FlightInterrupted", "interrupt_handlers", "EXIT_INTERRUPTED"]

EXIT_INTERRUPTED = 130
"""Exit status of a flight ended by SIGINT or SIGTERM (128 + SIGINT, as shells report)."""


TRANSPORT_MODULES: tuple[str, ...] = ("flight.backends", "sim_backend", "zenoh", "cflib",
                                      "pymavlink")
"""While a frame of these is running (not blocked in a wait), the exception is deferred by
:data:`RETRY_S`: it is raised in the flight driver's own code or where a transport waits."""

_WAITS = ("threading", "queue", "selectors", "time")


def _safe_point(frame: object) -> bool:
    """Whether raising in ``frame`` (the main thread's innermost) leaves no transport half-done:
    a blocked wait (threading, queue, selectors) or code outside every transport."""
    first = getattr(frame, "f_globals", {}).get("__name__", "")
    if first.startswith(_WAITS):
        return True
    f = frame
    while f is not None:
        if f.f_globals.get("__name__", "").startswith(TRANSPORT_MODULES):
            return False
        f = f.f_back
    return True

RETRY_S = 0.01
"""Delay before a deferred signal comes again, s."""


class FlightInterrupted(FlightError):
    """The operator (SIGINT) or the system (SIGTERM) asked the flight to end."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}: holding and landing")


class _State:
    def __init__(self) -> None:
        self.signum: int | None = None


@contextmanager
def interrupt_handlers() -> Iterator[_State]:
    """SIGINT/SIGTERM raise :class:`FlightInterrupted` once, inside the ``with`` block.

    Yields an object whose ``signum`` is the first signal received (None: none). The previous
    handlers come back on exit.
    """
    state = _State()

    def handler(signum: int, frame: object) -> None:
        if state.signum is not None:
            print(f"{signal.Signals(signum).name} again: still landing the units",
                  file=sys.stderr, flush=True)
            return
        if not _safe_point(frame):
            # a transport is in the middle of something (a message half-sent, its state half
            # updated): the signal comes again in a moment
            threading.Timer(RETRY_S, os.kill, (os.getpid(), signum)).start()
            return
        state.signum = signum
        raise FlightInterrupted(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def write_interrupted(exc: FlightInterrupted, report_path: str | None, recorder: object | None,
                      log_path: str | None) -> int:
    """The outputs of a flight whose driver let :class:`FlightInterrupted` through (no report
    of its own): a REPORT.json saying so and LOG.csv so far; returns :data:`EXIT_INTERRUPTED`."""
    import json

    if report_path:
        with open(report_path, "w") as fh:
            json.dump({"ok": False, "outcome": "interrupted", "reason": str(exc),
                       "signal": signal.Signals(exc.signum).name}, fh, indent=2)
            fh.write("\n")
    if recorder is not None and log_path:
        recorder.write_csv(log_path)
    print(f"FAILED: {exc}", file=sys.stderr)
    return EXIT_INTERRUPTED
