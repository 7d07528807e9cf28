"""Recording a SITL flight to MCAP (``sim --record FILE.mcap``, ``fly --record FILE.mcap``).

An :class:`McapRecorder` is an observer's listener (:mod:`sim_backend.observe`) that writes
what the SITL and the flight side say on Zenoh to an MCAP file (the ``mcap`` package of the
``view`` extra), every message JSON-encoded with a JSON schema, stamped with the SITL clock
(``log_time`` = SITL seconds in ns, so a player follows the simulated time):

``/states``
    every state batch: ``t`` (s), per unit ``pos`` (m), ``vel`` (m/s), ``yaw`` (rad),
    ``body``, ``cm``, ``flags``, ``mode``;
``/setpoints``
    at every batch, the mirrored setpoint position (m) of every unit that has one;
``/events``
    every SITL event: ``t``, ``kind``, ``units``, ``text``, ``failed_rotors``;
``/cm``
    at every batch, the CM of every body and the lowest CM of a body holding a faulty unit;
``/scene``
    10 times per SITL second a ``foxglove.SceneUpdate``: one cube per unit (coloured as in the
    live view) and one sphere per setpoint, for Foxglove's 3D panel (frame ``world``).

Open the file in Foxglove (File > Open local file): the 3D panel shows ``/scene``, the Plot
panel any field, e.g. ``/cm.min_faulty_cm`` or ``/states.units[:]{unit=="u1"}.pos[2]``.
"""

from __future__ import annotations

import json
import os
import threading

from sim_backend import protocol as p
from sim_backend.observe import Observer
from sim_backend.view import SETPOINT_RGB, unit_rgb
from transformars.errors import UnsupportedError
from transformars.model import combine_faults

__all__ = ["McapRecorder", "require_mcap", "TOPICS", "SCENE_RATE_HZ"]

TOPICS = ("/states", "/setpoints", "/events", "/cm", "/scene")
"""Channels of a recording."""

SCENE_RATE_HZ = 10.0
"""``/scene`` updates per SITL second."""

_OBJECT = {"type": "object"}


def require_mcap() -> object:
    """The ``mcap.writer`` module, or an UnsupportedError saying how to install it."""
    try:
        import mcap.writer
    except ModuleNotFoundError:
        raise UnsupportedError('recording needs the mcap package: pip install '
                               '"transformars[view]" (or pip install -e ".[view]")') from None
    return mcap.writer


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _stamp(t: float) -> dict:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


class McapRecorder:
    """Writes an observer's messages to an MCAP file (thread-safe; call :meth:`close`).

    Parameters
    ----------
    path : path
        The ``.mcap`` file to write.
    swarm : transformars.model.Swarm
        Unit type (the cubes' size) and declared faults.
    observer : Observer
        Whose setpoints are recorded with every batch.
    """

    def __init__(self, path: str | os.PathLike, swarm: object, observer: Observer) -> None:
        writer = require_mcap()
        self.path = os.fspath(path)
        self.swarm = swarm
        self.observer = observer
        self.w = swarm.unit_type.spacing
        self._faults = {u.id: u.fault for u in swarm.units}
        self._lock = threading.Lock()
        self._fh = open(self.path, "wb")
        self._mcap = writer.Writer(self._fh)
        self._mcap.start(profile="", library="transformars")
        self._channels = {}
        for topic in TOPICS:
            name = "foxglove.SceneUpdate" if topic == "/scene" else f"transformars{topic}"
            sid = self._mcap.register_schema(name=name, encoding="jsonschema",
                                             data=json.dumps(_OBJECT).encode())
            self._channels[topic] = self._mcap.register_channel(
                topic=topic, message_encoding="json", schema_id=sid)
        self._next_scene = 0.0
        self.counts = dict.fromkeys(TOPICS, 0)
        self._closed = False

    def _write(self, topic: str, t: float, doc: dict) -> None:
        self._mcap.add_message(channel_id=self._channels[topic], log_time=_ns(t),
                               publish_time=_ns(t), data=json.dumps(doc).encode())
        self.counts[topic] += 1

    def __call__(self, key: str, msg: object) -> None:
        """Record one decoded message (an observer listener)."""
        if isinstance(msg, p.StateBatch):
            self._batch(msg)
        elif isinstance(msg, p.Event):
            failed = msg.failed_rotors()
            with self._lock:
                if self._closed:
                    return
                for u in msg.units if failed is not None else ():
                    self._faults[u] = combine_faults(self._faults.get(u, "none"), failed)
                self._write("/events", msg.t, {
                    "t": msg.t, "kind": msg.kind.name.lower(), "units": list(msg.units),
                    "text": msg.text,
                    "failed_rotors": failed if failed in (None, "unit") else list(failed)})

    def _batch(self, b: p.StateBatch) -> None:
        units = [{"unit": s.unit, "pos": list(s.pos), "vel": list(s.vel), "yaw": s.yaw,
                  "body": s.body, "cm": s.cm, "flags": int(s.flags), "mode": s.mode.name.lower()}
                 for s in b.states]
        bodies = {str(s.body): s.cm for s in b.states}
        faulty = [s.cm for s in b.states if s.flags & p.StateFlags.FAULTY]
        sps = {u: [float(v) for v in x] for u, x in self.observer.setpoints(b.t).items()}
        with self._lock:
            if self._closed:
                return
            self._write("/states", b.t, {"t": b.t, "units": units})
            self._write("/setpoints", b.t, {"t": b.t, "setpoints": sps})
            self._write("/cm", b.t, {"t": b.t, "bodies": bodies,
                                     "min_faulty_cm": min(faulty) if faulty else None})
            if b.t + 1e-9 >= self._next_scene:
                self._next_scene = b.t + 1.0 / SCENE_RATE_HZ
                self._write("/scene", b.t, self._scene(b, sps))

    def _scene(self, b: p.StateBatch, sps: dict) -> dict:
        cubes = []
        for s in b.states:
            f = self._faults.get(s.unit, "none")
            rgb = [c / 255 for c in unit_rgb(f, bool(s.flags & p.StateFlags.CRASHED))]
            cubes.append({"pose": {"position": dict(zip("xyz", s.pos)),
                                   "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                          "size": {"x": 0.94 * self.w, "y": 0.94 * self.w, "z": 0.04},
                          "color": {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": 1.0}})
        spheres = [{"pose": {"position": dict(zip("xyz", x)),
                             "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                    "size": {"x": 0.06, "y": 0.06, "z": 0.06},
                    "color": {**dict(zip("rgb", (c / 255 for c in SETPOINT_RGB))), "a": 1.0}}
                   for x in sps.values()]
        return {"deletions": [], "entities": [{
            "timestamp": _stamp(b.t), "frame_id": "world", "id": "mars",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
            "arrows": [], "cubes": cubes, "spheres": spheres, "cylinders": [], "lines": [],
            "triangles": [], "texts": [], "models": []}]}

    def close(self) -> None:
        """Finish the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._mcap.finish()
            self._fh.close()

