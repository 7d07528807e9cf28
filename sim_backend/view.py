"""The live 3D view of a SITL flight in a browser (``sim --view``, ``fly --view``).

A :class:`LiveView` draws what an :class:`sim_backend.observe.Observer` hears with viser
(``pip install ".[view]"``): a web server on a local port whose page (three.js, served by
viser itself, nothing fetched from elsewhere) shows every unit as a box of the grid spacing
(blue healthy, orange with failed rotors, grey dead, red crashed), its rotors (red when
failed), its setpoint (a green dot, joined to the unit by a line), one label per docked body
with its CM, the SITL clock and the latest events. Any number of browsers may watch; the
view sends nothing to the SITL. It redraws at ``rate_hz`` (default 10 Hz) from the latest
states, whatever rate they come at.

Why viser: it is made for exactly this (live 3D scenes driven from Python, served to any
number of browsers on a local port), it is a small pure-Python wheel with its web client
built in (no browser build, no account, no internet), and its scene API (boxes, points, lines,
labels, GUI text) covers what a MARS needs. Rerun's viewer is a 185 MB wheel and Foxglove's
app is not served locally.
"""

from __future__ import annotations

import contextlib
import io
import threading
from collections.abc import Mapping

import numpy as np

from sim_backend import protocol as p
from sim_backend.observe import Observer
from transformars.errors import UnsupportedError
from transformars.model import combine_faults

__all__ = ["LiveView", "serve_view", "require_viser", "unit_rgb", "VIEW_PREFIX", "SETPOINT_RGB"]

VIEW_PREFIX = "VIEW"
"""First word of the line that prints the view's address."""

_HEALTHY, _FAULTY, _DEAD, _CRASHED = (158, 202, 225), (253, 174, 107), (150, 150, 150), (222,
                                                                                          45, 38)
_ROTOR, _ROTOR_FAILED = (49, 130, 189), (222, 45, 38)
SETPOINT_RGB = (49, 163, 84)
"""Colour of the setpoints (0-255)."""


def unit_rgb(fault: object, crashed: bool) -> tuple[int, int, int]:
    """Colour (0-255) of a unit: red crashed, grey dead, orange with failed rotors, else blue."""
    return (_CRASHED if crashed else _DEAD if fault == "unit" else
            _FAULTY if fault != "none" else _HEALTHY)


def require_viser() -> object:
    """The viser module, or an UnsupportedError saying how to install it."""
    try:
        import viser
    except ModuleNotFoundError:
        raise UnsupportedError('the live view needs viser: pip install "transformars[view]" '
                               '(or pip install -e ".[view]" in a clone)') from None
    return viser


class LiveView:
    """Serves the live view of one swarm's flight.

    Parameters
    ----------
    swarm : transformars.model.Swarm
        Unit type (spacing, rotors) and declared faults.
    observer : Observer
        Where the states, events and setpoints come from.
    port : int, optional
        HTTP port on 127.0.0.1 (default: a free one).
    rate_hz : float
        Redraws per wall second.
    """

    def __init__(self, swarm: object, observer: Observer, *, port: int | None = None,
                 host: str = "127.0.0.1", rate_hz: float = 10.0) -> None:
        viser = require_viser()
        from sim_backend.launch import free_tcp_port

        self.swarm = swarm
        self.observer = observer
        self.rate_hz = float(rate_hz)
        port = free_tcp_port() if port is None else int(port)
        with contextlib.redirect_stdout(io.StringIO()):  # viser's banner: we print one line
            self.server = viser.ViserServer(host=host, port=port, label=f"TransforMARS: "
                                            f"{swarm.name}", verbose=False)
        self.url = f"http://{host}:{self.server.get_port()}"
        ut = swarm.unit_type
        self.w = ut.spacing
        self.offsets = ut.rotor_offsets()
        self.declared = {u.id: u.fault for u in swarm.units}
        sc = self.server.scene
        sc.set_up_direction("+z")
        cells = swarm.cells() * self.w + np.asarray(swarm.origin)[:2]
        centre = cells.mean(axis=0)
        span = float(np.ptp(cells, axis=0).max()) + 2 * self.w
        sc.add_grid("/ground", width=max(4.0, 3 * span), height=max(4.0, 3 * span),
                    cell_size=self.w, section_size=1.0, position=(*centre, 0.0))
        self.server.initial_camera.position = (centre[0] - 0.55 * span, centre[1] - 0.75 * span,
                                               0.8 * span + 1.0)
        self.server.initial_camera.look_at = (centre[0], centre[1], 0.5)
        self.boxes = {}
        for u, c in zip(swarm.ids, cells):
            self.boxes[u] = sc.add_box(f"/units/{u}", color=_HEALTHY,
                                       dimensions=(0.94 * self.w, 0.94 * self.w, 0.04),
                                       position=(c[0], c[1], 0.02), visible=False,
                                       opacity=0.8)  # a setpoint inside its box shows
        # nothing of a unit is drawn before its first state arrives
        self.rotors = sc.add_point_cloud("/rotors", points=np.zeros((0, 3)), colors=_ROTOR,
                                         point_size=0.12 * self.w, point_shape="circle")
        self.setpoints = sc.add_point_cloud("/setpoints", points=np.zeros((0, 3)),
                                            colors=SETPOINT_RGB, point_size=0.15 * self.w,
                                            point_shape="circle")
        self.links = sc.add_line_segments("/setpoint_lines", points=np.zeros((0, 2, 3)),
                                          colors=SETPOINT_RGB, thickness=0.01)
        self.labels: dict[int, object] = {}
        self.status = self.server.gui.add_markdown("**SITL clock**: waiting for the SITL")
        self.event_md = self.server.gui.add_markdown("")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="live-view", daemon=True)
        self.frames = 0

    def start(self) -> LiveView:
        """Start redrawing (returns self)."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop redrawing and the web server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def ready_line(self) -> str:
        """``VIEW http://127.0.0.1:PORT`` (the page to open)."""
        return f"{VIEW_PREFIX} {self.url}"

    # ------------------------------------------------------------------ drawing

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.wait(period):
            self.draw()

    def _faults(self, events: list[p.Event]) -> Mapping[str, object]:
        faults: dict[str, object] = dict(self.declared)
        for e in events:
            failed = e.failed_rotors()
            for u in e.units if failed is not None else ():
                faults[u] = combine_faults(faults.get(u, "none"), failed)
        return faults

    def draw(self) -> None:
        """Redraw from the observer's latest snapshot."""
        snap = self.observer.snapshot()
        if not snap.states:
            return
        faults = self._faults(snap.events)
        rotor_pts, rotor_col, sp, lines = [], [], [], []
        bodies: dict[int, list[p.State]] = {}
        with self.server.atomic():
            for u, box in self.boxes.items():
                st = snap.states.get(u)
                if st is None:
                    continue
                pos = np.asarray(st.pos, dtype=float)
                f = faults.get(u, "none")
                crashed = bool(st.flags & p.StateFlags.CRASHED)
                box.position = (pos[0], pos[1], pos[2] + 0.02)
                box.visible = True
                box.color = unit_rgb(f, crashed)
                for r, off in enumerate(self.offsets):
                    rotor_pts.append((pos[0] + off[0], pos[1] + off[1], pos[2] + 0.1))
                    failed = f == "unit" or (isinstance(f, tuple) and r in f)
                    rotor_col.append(_ROTOR_FAILED if failed else _ROTOR)
                if u in snap.setpoints:
                    s = snap.setpoints[u]
                    sp.append(s)
                    lines.append((pos, s))
                bodies.setdefault(int(st.body), []).append(st)
            if rotor_pts:
                self.rotors.points = np.asarray(rotor_pts, dtype=np.float32)
                self.rotors.colors = np.asarray(rotor_col, dtype=np.uint8)
            self.setpoints.points = np.asarray(sp, dtype=np.float32).reshape(-1, 3)
            self.links.points = np.asarray(lines, dtype=np.float32).reshape(-1, 2, 3)
            for b in [b for b in self.labels if b not in bodies]:
                self.labels.pop(b).remove()
            for b, members in bodies.items():
                centre = np.mean([m.pos for m in members], axis=0)
                text = f"body {b} ({len(members)}): CM {members[0].cm:.2f}"
                if b not in self.labels:
                    self.labels[b] = self.server.scene.add_label(
                        f"/bodies/{b}", text, position=tuple(centre + (0, 0, 0.3)),
                        anchor="bottom-center")
                else:
                    self.labels[b].text = text
                    self.labels[b].position = tuple(centre + (0, 0, 0.3))
            clock = snap.clock
            mode = ("lock-step" if clock is not None and clock.lockstep else
                    f"x{clock.speed:g} real time" if clock is not None else "")
            t = snap.t if snap.t is not None else 0.0
            self.status.content = (f"**{self.swarm.name}**, SITL clock **t = {t:.2f} s** "
                                   f"{mode}; {len(snap.states)} units, {len(bodies)} bodies")
            recent = snap.events[-8:]
            self.event_md.content = "\n".join(
                f"- t = {e.t:.2f} s {e.kind.name.lower()} {', '.join(e.units[:6])}"
                f"{': ' + e.text if e.text else ''}" for e in reversed(recent))
        self.frames += 1


def serve_view(swarm: object, observer: Observer, *, port: int | None = None) -> LiveView:
    """Start a :class:`LiveView` and print its ``VIEW`` line (returns it, running)."""
    view = LiveView(swarm, observer, port=port).start()
    print(view.ready_line(), flush=True)
    return view

