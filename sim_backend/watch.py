"""Watching a flight on the SITL: the ``--view`` and ``--record`` options of ``sim`` and ``fly``.

Both watch the SITL's Zenoh traffic through one :class:`sim_backend.observe.Observer`: the
live view (:mod:`sim_backend.view`) and the MCAP recorder (:mod:`sim_backend.record`). They run
in a child process of their own (``python -m sim_backend.watch``, started by
:func:`start_watcher`), so that drawing and serving pages never take the flight side's or the
SITL's interpreter from them (their heartbeats and watchdogs run on the wall clock). Its
session listens on a free loopback port and the SITL connects to it (``--connect``), so it
hears the SITL's states and events and, through the SITL's Zenoh gossip, the flight side's
commands. The child stops when its standard input closes (its parent stopped it or died).

This module imports only the standard library at module level (the CLI's rule); viser and
mcap (the ``view`` extra) are imported when asked for.
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

__all__ = ["add_options", "require", "start_watchers", "start_watcher", "Watcher", "watching",
           "main", "READY_PREFIX"]

READY_PREFIX = "READY transformars-watch"
"""First words of the line the watcher process prints once it listens."""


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


@dataclass
class Watcher:
    """A running watcher process.

    Attributes
    ----------
    endpoint : str
        Its Zenoh listen endpoint (give it to the SITL as ``--connect``).
    view_url : str or None
        The live view's page.
    """

    endpoint: str
    view_url: str | None
    _proc: subprocess.Popen

    def stop(self, timeout_s: float = 30.0) -> None:
        """Close its input (it finishes the recording and exits); wait ``timeout_s`` wall s,
        then kill it (idempotent)."""
        proc = self._proc
        if proc.poll() is None:
            with contextlib.suppress(OSError):
                proc.stdin.close()
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def start_watcher(swarm_path: str, *, view: bool, view_port: int | None = None,
                  record: str | None = None, connect: Sequence[str] = (),
                  zenoh_config: str | None = None, timeout_s: float = 60.0) -> Watcher:
    """Start ``python -m sim_backend.watch`` and wait for it to listen; prints its ``VIEW``
    line.

    Raises
    ------
    UnsupportedError
        viser or mcap missing (checked here first), or the process did not start (its error
        line is given).
    """
    import os
    import queue

    from sim_backend.probe import free_port
    from transformars.errors import UnsupportedError

    require(view, record)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cmd = [sys.executable, "-m", "sim_backend.watch", os.fspath(swarm_path), "--listen",
           endpoint]
    for ep in connect:
        cmd += ["--connect", ep]
    if zenoh_config:
        cmd += ["--zenoh-config", zenoh_config]
    if view:
        cmd += ["--view"] + ([] if view_port is None else ["--view-port", str(view_port)])
    if record:
        cmd += ["--record", os.fspath(record)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue = queue.Queue()

    def read() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, name="watcher-output", daemon=True).start()
    url, said = None, []
    while True:
        try:
            line = lines.get(timeout=timeout_s)
        except queue.Empty:
            line = None
        if line is None:
            Watcher(endpoint, None, proc).stop(timeout_s=5.0)
            text = " ".join("".join(said).split()) or "no output"
            raise UnsupportedError(f"the watcher (--view/--record) did not start: {text}")
        said.append(line)
        if line.startswith("VIEW "):
            url = line.split()[1]
            print(line.strip(), flush=True)
        elif line.startswith(READY_PREFIX):
            return Watcher(endpoint, url, proc)


@contextlib.contextmanager
def watching(swarm_path: str, *, view: bool, view_port: int | None = None,
             view_hold_s: float = 0.0, record: str | None = None, connect: Sequence[str] = (),
             zenoh_config: str | None = None) -> Iterator[list[str]]:
    """Watch a flight (``fly --view/--record``): yields the options for the SITL to start
    (``--connect`` to the watcher), or none when the SITL runs already (``connect``: the
    watcher connects to it). On a normal exit the view stays ``view_hold_s`` wall s; then the
    watcher stops and the recording is finished.
    """
    import time

    w = start_watcher(swarm_path, view=view, view_port=view_port, record=record,
                      connect=connect, zenoh_config=zenoh_config)
    try:
        yield [] if connect else ["--connect", w.endpoint]
        if view and view_hold_s > 0:
            print(f"the view stays open {view_hold_s:g} s (Ctrl-C ends it)", flush=True)
            time.sleep(view_hold_s)
    finally:
        w.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim_backend.watch SWARM --listen EP [options]``: watch until stdin closes,
    SIGINT or SIGTERM; returns the exit status."""
    import signal

    from sim_backend.observe import Observer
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
        print(f"error: {exc}", flush=True)
        return 1
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())

    def until_eof() -> None:
        for _ in sys.stdin:
            pass
        done.set()

    threading.Thread(target=until_eof, name="stdin", daemon=True).start()
    print(f"{READY_PREFIX} listen={','.join(observer.endpoints)}", flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
