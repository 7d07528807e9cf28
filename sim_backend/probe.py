"""A minimal Zenoh client of the SITL, for tests, benches and debugging.

The flight package has the real transport; this probe only starts a server process, sends
raw protocol messages and keeps the latest outputs it heard.
"""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import tempfile
import threading
import time

from sim_backend import protocol as p
from sim_backend.server import READY_PREFIX, zenoh_config

__all__ = ["free_port", "start_server", "stop_server", "Probe"]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(swarm_path: str, port: int, *extra: str, timeout: float = 60.0
                 ) -> subprocess.Popen:
    """``python -m sim_backend`` in a child process; returns once it printed its READY line."""
    err = tempfile.TemporaryFile(mode="w+")  # the event log; a pipe could fill up
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_backend", swarm_path, "--listen",
         f"tcp/127.0.0.1:{port}", *extra],
        stdout=subprocess.PIPE, stderr=err, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    proc.log_file = err
    lines: queue.SimpleQueue = queue.SimpleQueue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.5)
        except queue.Empty:
            if proc.poll() is not None:
                err.seek(0)
                raise RuntimeError(f"server exited: {err.read()}") from None
            continue
        if line.startswith(READY_PREFIX):
            return proc
    proc.kill()
    raise RuntimeError("server did not print its READY line")


def stop_server(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGTERM the server, wait for it, close its pipes; returns its exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    proc.stdout.close()
    proc.log_file.close()
    return proc.returncode


class Probe:
    """Subscribes to the SITL's outputs and keeps the latest of each."""

    def __init__(self, port: int, swarm: str) -> None:
        """Connect to a SITL listening on ``tcp/127.0.0.1:port`` serving swarm ``swarm``."""
        import zenoh

        self.swarm = swarm
        self.session = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
        self.lock = threading.RLock()
        self.states: dict[str, p.State] = {}
        self.batch: p.StateBatch | None = None
        self.events: list[p.Event] = []
        self.acks: list[p.Ack] = []
        self.heartbeat: p.SimHeartbeat | None = None
        self.clock: p.Clock | None = None
        self.n_batches = 0
        self._subs = [
            self.session.declare_subscriber(p.states_key(swarm), self._on_batch),
            self.session.declare_subscriber(p.events_key(swarm), self._on_event),
            self.session.declare_subscriber(p.sim_heartbeat_key(swarm), self._on_hb),
            self.session.declare_subscriber(p.unit_ack_key(swarm, "*"), self._on_ack),
            self.session.declare_subscriber(p.clock_key(swarm), self._on_clock),
        ]
        self.sent = 0

    def _on_batch(self, s: object) -> None:
        b = p.decode(s.payload.to_bytes())
        with self.lock:
            self.batch = b
            self.n_batches += 1
            for st in b.states:
                self.states[st.unit] = st

    def _on_event(self, s: object) -> None:
        with self.lock:
            self.events.append(p.decode(s.payload.to_bytes()))

    def _on_hb(self, s: object) -> None:
        with self.lock:
            self.heartbeat = p.decode(s.payload.to_bytes())

    def _on_ack(self, s: object) -> None:
        with self.lock:
            self.acks.append(p.decode(s.payload.to_bytes()))

    def _on_clock(self, s: object) -> None:
        with self.lock:
            self.clock = p.decode(s.payload.to_bytes())

    def put(self, key: str, data: bytes) -> None:
        """Publish raw bytes on ``key``."""
        self.session.put(key, data)

    def command(self, unit: str | None, msg: p.Message, seq: int = 0) -> None:
        """Send a command to one unit (``None``: broadcast), counting it for Tick.sent."""
        key = p.all_cmd_key(self.swarm) if unit is None else p.unit_cmd_key(self.swarm, unit)
        self.sent += 1
        self.put(key, p.encode(msg, seq))

    def wait(self, pred: object, timeout: float = 30.0, what: str = "condition") -> None:
        """Poll ``pred(self)`` (under the lock) until true; AssertionError after ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if pred(self):
                    return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def kinds(self) -> list[p.EventKind]:
        """Kinds of the events heard so far."""
        with self.lock:
            return [e.kind for e in self.events]

    def close(self) -> None:
        """Undeclare the subscribers and close the session."""
        for s in self._subs:
            s.undeclare()
        self.session.close()
