"""Drawing a :class:`flight.replay.Track` as an animation: GIF, MP4 or a self-contained HTML page.

Every unit is a square of the grid spacing with its rotors as circles (failed rotors red with
a cross), a dead unit grey with a cross; every piece (docked units, or a unit alone) is
outlined and labelled with its CM; the title line holds the time, the phase or step and the
latest event. Top view (x right, y up) by default, a perspective view with ``view_3d``.
Matplotlib draws (the Agg canvas, no display needed); Pillow writes GIF (matplotlib's
PillowWriter), ffmpeg MP4 (FFMpegWriter), and :func:`html_page` one HTML page with every frame
embedded as a 128-colour PNG (a third of matplotlib's HTMLWriter's full-colour frames, whose
default 20 MB limit also drops the frames of a long flight) and a small player.
"""

from __future__ import annotations

import base64
import html
import io
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flight.replay import Frame, Track, frame_at, frame_times
from transformars.errors import UnsupportedError

__all__ = ["render", "html_page", "FORMATS", "DEFAULT_FPS", "DEFAULT_SIZE"]

FORMATS = (".gif", ".mp4", ".html")
"""File name endings :func:`render` writes."""

DEFAULT_FPS = 10.0
"""Video frames per second (at ``speed`` 1: 10 frames per second of flight time)."""

DEFAULT_SIZE = (640, 480)
"""Frame size, px."""

_DPI = 100
_HEALTHY, _FAULTY, _DEAD = "#9ecae1", "#fdae6b", "#bdbdbd"
_ROTOR, _ROTOR_FAILED = "#3182bd", "#de2d26"


def _edges(cells: Sequence[tuple[int, int]]) -> list[tuple[tuple[float, float], ...]]:
    """Boundary edges of a set of unit cells, in cell units around cell (0, 0)'s centre."""
    occupied = set(cells)
    out = []
    for i, j in cells:
        for di, dj, a, b in ((1, 0, (0.5, -0.5), (0.5, 0.5)), (-1, 0, (-0.5, -0.5), (-0.5, 0.5)),
                             (0, 1, (-0.5, 0.5), (0.5, 0.5)), (0, -1, (-0.5, -0.5), (0.5, -0.5))):
            if (i + di, j + dj) not in occupied:
                out.append(((i + a[0], j + a[1]), (i + b[0], j + b[1])))
    return out


class _Scene:
    """The artists of one figure, updated frame by frame."""

    def __init__(self, track: Track, size: tuple[int, int], view_3d: bool) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.track = track
        self.ut = track.unit_type
        self.view_3d = view_3d
        self.fig = plt.figure(figsize=(size[0] / _DPI, size[1] / _DPI), dpi=_DPI)
        w = self.ut.spacing
        p = track.positions.reshape(-1, 3)
        lo, hi = p.min(axis=0) - w, p.max(axis=0) + w
        if view_3d:
            self.ax = self.fig.add_subplot(projection="3d")
            self.ax.set_zlim(min(lo[2], 0.0), max(hi[2], 1.0))
            self.ax.set_zlabel("z (m)")
            self.ax.view_init(elev=30, azim=-60)
            self.ax.computed_zorder = False  # rotors and outlines above the squares
        else:
            self.ax = self.fig.add_subplot()
            self.ax.set_aspect("equal")
            self.ax.grid(True, lw=0.3, alpha=0.5)
        span = max(hi[0] - lo[0], hi[1] - lo[1])
        mid = 0.5 * (lo + hi)
        self.ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        self.ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        self.ax.set_xlabel("x (m)")
        self.ax.set_ylabel("y (m)")
        self.fig.subplots_adjust(left=0.08, right=0.70, bottom=0.1, top=0.86)
        self.title = self.fig.text(0.01, 0.985, "", va="top", ha="left", fontsize=9,
                                   family="monospace")
        self.side = self.fig.text(0.72, 0.84, "", va="top", ha="left", fontsize=7.5,
                                  family="monospace")
        self.fig.text(0.72, 0.1, "blue: healthy\norange: failed rotors (red)\ngrey: dead unit"
                      "\nblack outline: one piece", va="bottom", ha="left", fontsize=7.5)
        self.rotor_offsets = self.ut.rotor_offsets()
        self.rotor_r = min(0.45 * w - float(np.max(np.linalg.norm(self.rotor_offsets, axis=1))),
                           0.22 * w)
        self.rotor_r = max(self.rotor_r, 0.08 * w)
        self.texts: list = []
        if view_3d:
            from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

            self.squares = Poly3DCollection([], edgecolor="#555555", linewidth=0.5, zorder=1)
            self.outline = Line3DCollection([], colors="k", linewidths=2.0, zorder=3)
            self.crosses = Line3DCollection([], colors="#636363", linewidths=1.5, zorder=4)
            self.ax.add_collection3d(self.squares, autolim=False)
            self.ax.add_collection3d(self.outline, autolim=False)
            self.ax.add_collection3d(self.crosses, autolim=False)
            n = len(track.ids) * len(self.rotor_offsets)
            self.rotors = self.ax.scatter(np.zeros(n), np.zeros(n), np.zeros(n), s=14,
                                          depthshade=False, zorder=2)
        else:
            from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection

            self.squares = PolyCollection([], edgecolor="#555555", linewidth=0.5, zorder=1)
            n = len(track.ids) * len(self.rotor_offsets)
            d = np.full(n, 2 * self.rotor_r)
            self.rotors = EllipseCollection(d, d, np.zeros(n), units="xy",
                                            offsets=np.zeros((n, 2)),
                                            offset_transform=self.ax.transData, zorder=2,
                                            edgecolor="k", linewidth=0.3)
            self.outline = LineCollection([], colors="k", linewidths=2.0, zorder=3)
            self.crosses = LineCollection([], colors="#636363", linewidths=1.5, zorder=4)
            for c in (self.squares, self.rotors, self.outline, self.crosses):
                self.ax.add_collection(c)

    def draw(self, f: Frame) -> None:
        """Update every artist to frame ``f``."""
        w = self.ut.spacing
        h = 0.47 * w
        pos = f.positions
        ids = self.track.ids
        square = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        colors, rotor_xy, rotor_c, crosses = [], [], [], []
        for k, u in enumerate(ids):
            fault = f.faults.get(u, "none")
            colors.append(_DEAD if fault == "unit" else _FAULTY if fault != "none" else _HEALTHY)
            for r, off in enumerate(self.rotor_offsets):
                c = pos[k, :2] + off
                rotor_xy.append(c)
                failed = fault == "unit" or (isinstance(fault, tuple) and r in fault)
                rotor_c.append(_ROTOR_FAILED if failed else _ROTOR)
                if failed and fault != "unit":
                    q = 0.8 * self.rotor_r
                    crosses += [(c + (-q, -q), c + (q, q), pos[k, 2]),
                                (c + (-q, q), c + (q, -q), pos[k, 2])]
            if fault == "unit":
                crosses += [(pos[k, :2] + (-h, -h), pos[k, :2] + (h, h), pos[k, 2]),
                            (pos[k, :2] + (-h, h), pos[k, :2] + (h, -h), pos[k, 2])]
        edges, labels = [], []
        index = {u: i for i, u in enumerate(ids)}
        for piece in f.pieces:
            ref = pos[index[piece.units[0]]]
            for a, b in _edges(piece.cells):
                edges.append((ref[:2] + np.multiply(a, w), ref[:2] + np.multiply(b, w), ref[2]))
            centre = np.mean([pos[index[u]] for u in piece.units], axis=0)
            labels.append((centre, f"CM {piece.cm:.2f}"))
        for t in self.texts:
            t.remove()
        self.texts = []
        if self.view_3d:
            z = pos[:, 2]
            self.squares.set_verts([np.column_stack([pos[k, :2] + square, np.full(4, z[k])])
                                    for k in range(len(ids))])
            self.squares.set_facecolor(colors)
            rz = np.repeat(z, len(self.rotor_offsets))
            rxy = np.asarray(rotor_xy)
            self.rotors._offsets3d = (rxy[:, 0], rxy[:, 1], rz + 0.01)
            self.rotors.set_facecolor(rotor_c)
            self.rotors.set_edgecolor(rotor_c)
            self.outline.set_segments([[(*a, zz), (*b, zz)] for a, b, zz in edges])
            self.crosses.set_segments([[(*a, zz + 0.01), (*b, zz + 0.01)]
                                       for a, b, zz in crosses])
            for centre, text in labels:
                self.texts.append(self.ax.text(centre[0], centre[1], centre[2] + 0.25 * w, text,
                                               fontsize=7, ha="center"))
        else:
            self.squares.set_verts([pos[k, :2] + square for k in range(len(ids))])
            self.squares.set_facecolor(colors)
            self.rotors.set_offsets(np.asarray(rotor_xy))
            self.rotors.set_facecolor(rotor_c)
            self.outline.set_segments([(a, b) for a, b, _ in edges])
            self.crosses.set_segments([(a, b) for a, b, _ in crosses])
            for centre, text in labels:
                self.texts.append(self.ax.text(centre[0], centre[1], text, fontsize=7,
                                               ha="center", va="center", zorder=5,
                                               bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                                     "ec": "none", "alpha": 0.8}))
        rows = ["pieces and CM:"]
        for piece in sorted(f.pieces, key=lambda q: (-len(q.units), q.units))[:14]:
            who = ",".join(piece.units) if len(piece.units) <= 3 else (
                f"{','.join(piece.units[:2])},+{len(piece.units) - 2}")
            rows.append(f"{who:<13} {piece.cm:5.2f}")
        self.side.set_text("\n".join(rows))
        zmean = float(np.mean(pos[:, 2]))
        lines = [f"{self.track.name}  t = {f.t:6.2f} s  mean z = {zmean:.2f} m", f.label]
        if f.event:
            lines.append(f"last event: {f.event}"[:90])
        self.title.set_text("\n".join(lines))


def render(track: Track, out: str | os.PathLike, *, fps: float = DEFAULT_FPS,
           speed: float = 1.0, size: tuple[int, int] = DEFAULT_SIZE, view_3d: bool = False,
           times: np.ndarray | None = None) -> int:
    """Write the animation of ``track`` to ``out``; returns the number of frames.

    Parameters
    ----------
    track : Track
    out : path
        ``*.gif`` (Pillow), ``*.mp4`` (ffmpeg on the PATH) or ``*.html`` (one self-contained
        page, every frame embedded as PNG, with play, step and a slider: :func:`html_page`).
    fps : float
        Video frames per second.
    speed : float
        Flight seconds per video second: ``fps / speed`` frames per flight second (defaults:
        10).
    size : (int, int)
        Frame width and height, px.
    view_3d : bool
        Perspective view instead of the top view.
    times : ndarray, optional
        Frame times, s (default :func:`flight.replay.frame_times` over the whole track).

    Raises
    ------
    UnsupportedError
        Another file ending, MP4 without ffmpeg, a size below 64 px.
    """
    from matplotlib import animation

    path = Path(out)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise UnsupportedError(f"replay writes {', '.join(FORMATS)}, not {path.name!r}")
    if min(size) < 64:
        raise UnsupportedError(f"frame size {size[0]}x{size[1]} px: at least 64x64")
    if ext == ".mp4" and shutil.which("ffmpeg") is None:
        raise UnsupportedError("an .mp4 replay needs ffmpeg on the PATH (e.g. apt-get install "
                               "ffmpeg); .gif and .html need nothing more")
    times = frame_times(track, fps=fps, speed=speed) if times is None else np.asarray(times)
    scene = _Scene(track, size, view_3d)
    cache: dict = {}
    import matplotlib.pyplot as plt

    try:
        if ext == ".html":
            frames = []
            for t in times:
                scene.draw(frame_at(track, float(t), cache))
                frames.append(_png(scene.fig))
            path.write_text(html_page(frames, fps=fps, title=f"TransforMARS replay: "
                                      f"{track.name}"), encoding="utf-8")
            return len(times)
        writer = (animation.PillowWriter(fps=fps) if ext == ".gif" else
                  animation.FFMpegWriter(fps=fps))
        with writer.saving(scene.fig, os.fspath(path), dpi=_DPI):
            for t in times:
                scene.draw(frame_at(track, float(t), cache))
                writer.grab_frame()
    finally:
        plt.close(scene.fig)
    return len(times)


def _png(fig: object) -> bytes:
    """The figure as a PNG of at most 128 colours (a third of the full-colour size)."""
    from PIL import Image

    fig.canvas.draw()
    im = Image.frombuffer("RGBA", fig.canvas.get_width_height(), fig.canvas.buffer_rgba())
    buf = io.BytesIO()
    im.convert("RGB").quantize(colors=128).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:1em}} #bar{{display:flex;gap:.5em;align-items:center;
margin-top:.4em}} #pos{{flex:1}}</style></head>
<body><img id="frame" alt="replay frame" src="{first}"><div id="bar">
<button id="play">pause</button><button id="back">&lt;</button><button id="next">&gt;</button>
<input id="pos" type="range" min="0" max="{last}" value="0"><span id="num"></span></div>
<script>
const frames = [
{frames}
];
const fps = {fps};
let k = 0, playing = true;
const img = document.getElementById("frame"), pos = document.getElementById("pos"),
      num = document.getElementById("num"), play = document.getElementById("play");
function show(i) {{ k = Math.max(0, Math.min(frames.length - 1, i)); img.src = frames[k];
  pos.value = k; num.textContent = (k + 1) + " / " + frames.length; }}
play.onclick = () => {{ playing = !playing; play.textContent = playing ? "pause" : "play";
  if (playing && k === frames.length - 1) show(0); }};
document.getElementById("back").onclick = () => {{ playing = false; play.textContent = "play";
  show(k - 1); }};
document.getElementById("next").onclick = () => {{ playing = false; play.textContent = "play";
  show(k + 1); }};
pos.oninput = () => {{ playing = false; play.textContent = "play"; show(+pos.value); }};
setInterval(() => {{ if (playing) {{ if (k < frames.length - 1) show(k + 1); else {{
  playing = false; play.textContent = "play"; }} }} }}, 1000 / fps);
show(0);
</script></body></html>
"""


def html_page(frames: Sequence[bytes], *, fps: float, title: str = "replay") -> str:
    """A self-contained HTML page playing PNG ``frames`` at ``fps``: every frame embedded as a
    data URI, play/pause, step and a position slider; nothing is fetched from elsewhere."""
    uris = [f"data:image/png;base64,{base64.b64encode(f).decode()}" for f in frames]
    return _PAGE.format(title=html.escape(title), first=uris[0], last=len(uris) - 1,
                        frames=",\n".join(f'"{u}"' for u in uris), fps=float(fps))
