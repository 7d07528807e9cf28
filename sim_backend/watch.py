"""Watching a flight on the SITL: the ``--view`` and ``--record`` options of ``sim`` and ``fly``.

Both watch the SITL's Zenoh traffic through one :class:`sim_backend.observe.Observer`: the
live view (:mod:`sim_backend.view`) and the MCAP recorder (:mod:`sim_backend.record`). They run
in a child process of their own (``python -m sim_backend.watch``, started by
:func:`sim_backend.launch.start_watcher`), so that drawing and serving pages never take the
flight side's or the SITL's interpreter from them (their heartbeats and watchdogs run on the
wall clock). Its session listens on a free loopback port and the SITL connects to it
(``--connect``), so it hears the SITL's states and events and, through the SITL's Zenoh gossip,
the flight side's commands. It stops on SIGTERM or SIGINT (finishing the recording), or when
its parent process is gone.

This module imports only the standard library at module level (the CLI's rule); viser and
mcap (the ``view`` extra) are imported when asked for.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Callable, Sequence

__all__ = ["add_options", "require", "start_watchers", "main"]


def add_options(parser: argparse.ArgumentParser, *, hold: bool = False) -> None:
    """Add ``--view``, ``--view-port``, ``--record`` (and ``--view-hold`` with ``hold``)."""
    parser.add_argument("--view", action="store_true",
                        help='serve a live 3D view of the flight on a local port (printed as '
                             '"VIEW http://127.0.0.1:PORT"); needs pip install ".[view]"')
    parser.add_argument("--view-port", type=int, default=None, metavar="PORT",
                        help="HTTP port of the live view (default: a free one)")
    if hold:
        parser.add_argument("--view-hold", type=float, default=0.0, metavar="S",
                            help="keep the live view open S wall seconds after the flight "
                                 "(default 0; Ctrl-C ends it sooner)")
    parser.add_argument("--record", metavar="FILE.mcap", default=None,
                        help="record the SITL's states, the setpoints, events and CMs to an "
                             'MCAP file (Foxglove; docs/view.md); needs pip install ".[view]"')


def require(view: bool, record: str | None) -> None:
    """Raise UnsupportedError (with the install line) when viser or mcap is missing."""
    if view:
        from sim_backend.view import require_viser

        require_viser()
    if record:
        from sim_backend.record import require_mcap

        require_mcap()


def start_watchers(swarm: object, observer: object, *, view: bool = False,
                   view_port: int | None = None, record: str | None = None
                   ) -> Callable[[], None]:
    """Start the live view and/or the MCAP recorder on ``observer`` in this process; returns
    ``stop()``, which closes the observer, stops the view and finishes the recording."""
    parts: list[Callable[[], None]] = []
    try:
        if record:
            from sim_backend.record import McapRecorder

            rec = McapRecorder(record, swarm, observer)
            observer.add_listener(rec)
            parts.append(rec.close)
        if view:
            from sim_backend.view import serve_view

            parts.append(serve_view(swarm, observer, port=view_port).stop)
    except BaseException:
        observer.close()
        for stop in parts:
            stop()
        raise

    def stop() -> None:
        observer.close()
        for s in parts:
            s()

    return stop


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim_backend.watch SWARM --listen EP [options]``: watch until SIGINT or
    SIGTERM (or the parent process is gone); returns the exit status."""
    import signal

    from sim_backend.observe import Observer
    from sim_backend.ready import SitlKind
    from transformars.errors import TransforMARSError
    from transformars.swarmfile import load_swarm

    ap = argparse.ArgumentParser(prog="python -m sim_backend.watch",
                                 description="Watch a SITL's Zenoh traffic: live view, MCAP.")
    ap.add_argument("swarm", metavar="SWARM")
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--zenoh-config", metavar="FILE", default=None)
    add_options(ap)
    args = ap.parse_args(argv)
    try:
        require(args.view, args.record)
        swarm = load_swarm(args.swarm)
        observer = Observer(swarm.name, listen=args.listen or None, connect=args.connect,
                            zenoh_config=args.zenoh_config)
        stop = start_watchers(swarm, observer, view=args.view, view_port=args.view_port,
                              record=args.record)
    except TransforMARSError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 1
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    parent = os.getppid()
    print(f"{SitlKind.WATCH.prefix} swarm={observer.name} listen={','.join(observer.endpoints)}",
          flush=True)
    try:
        while not done.wait(0.5):
            if os.getppid() != parent:  # the parent died without stopping us
                break
    finally:
        stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
