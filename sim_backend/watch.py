"""Watching a flight on the SITL: the ``--view`` and ``--record`` options of ``sim`` and ``fly``.

Both watch the SITL's Zenoh traffic through one :class:`sim_backend.observe.Observer`: the
live view (:mod:`sim_backend.view`) and the MCAP recorder (:mod:`sim_backend.record`). Its
session listens on a free loopback port and the SITL connects to it (``--connect``), so it
hears the SITL's states and events and, through the SITL's Zenoh gossip, the flight side's
commands. This module imports only the standard library at module level (the CLI's rule);
viser and mcap (the ``view`` extra) are imported when asked for.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator, Sequence

__all__ = ["add_options", "require", "start_watchers", "watching"]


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


def start_watchers(swarm: object, observer: object, *, view: bool = False,
                   view_port: int | None = None, record: str | None = None
                   ) -> Callable[[], None]:
    """Start the live view and/or the MCAP recorder on ``observer``; returns ``stop()``, which
    closes the observer, stops the view and finishes the recording."""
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


def require(view: bool, record: str | None) -> None:
    """Raise UnsupportedError (with the install line) when viser or mcap is missing."""
    if view:
        from sim_backend.view import require_viser

        require_viser()
    if record:
        from sim_backend.record import require_mcap

        require_mcap()


@contextlib.contextmanager
def watching(swarm_path: str, *, view: bool, view_port: int | None = None,
             view_hold_s: float = 0.0, record: str | None = None, connect: Sequence[str] = (),
             zenoh_config: str | None = None) -> Iterator[list[str]]:
    """Watch a flight (``fly --view/--record``): yields the options for the SITL to start
    (``--connect`` to the watchers), or none when the SITL runs already (``connect``: the
    watchers connect to it). On a normal exit the view stays ``view_hold_s`` wall s; then
    everything stops and the recording is finished.
    """
    import time

    from sim_backend.observe import Observer
    from transformars.swarmfile import load_swarm

    require(view, record)
    swarm = load_swarm(swarm_path)
    observer = Observer(swarm.name, connect=tuple(connect), zenoh_config=zenoh_config)
    stop = start_watchers(swarm, observer, view=view, view_port=view_port, record=record)
    try:
        yield [] if connect else ["--connect", observer.endpoints[0]]
        if view and view_hold_s > 0:
            print(f"the view stays open {view_hold_s:g} s (Ctrl-C ends it)", flush=True)
            time.sleep(view_hold_s)
    finally:
        stop()
