"""A minimal Zenoh client of the SITL, for tests, benches and debugging.

The flight package has the real transport; this probe only sends raw protocol messages to a
server (started with :func:`sim_backend.launch.start_server`) and keeps the latest outputs it
heard.
"""

from __future__ import annotations

import threading
import time

from sim_backend import protocol as p
from sim_backend.server import zenoh_config

__all__ = ["Probe"]


class Probe:
    """Subscribes to the SITL's outputs and keeps the latest of each."""

    def __init__(self, endpoint: str, swarm: str) -> None:
        """Connect to a SITL listening on ``endpoint`` (``tcp/127.0.0.1:PORT``) serving swarm
        ``swarm``."""
        import zenoh

        self.swarm = swarm
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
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
