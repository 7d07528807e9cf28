"""Pictures of plans: the configuration at every step and the CM against the step.

What the paper's Figs. 3(a)-7 show, for one or several plans side by side (one row of
snapshots per plan, then one chart of the CM after every step, and in transit, for all of
them). Needs matplotlib (the ``plot`` extra); it is imported inside the functions and drawn
with the Agg backend on a bare Figure, so nothing opens a window or touches global state.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

__all__ = ["replay", "plot_plans"]

_MAX_COLS = 10


def replay(plan: Any) -> list[list[tuple[int, int]]]:
    """Cells of every unit before the first step and after each step (len = steps + 1)."""
    pos = {u: k for k, u in enumerate(plan.ids)}
    cur = [tuple(c) for c in plan.initial_cells]
    states = [list(cur)]
    for s in plan.steps:
        off = (s.path[-1][0] - s.path[0][0], s.path[-1][1] - s.path[0][1])
        for u in s.units:
            k = pos[u]
            cur[k] = (cur[k][0] + off[0], cur[k][1] + off[1])
        states.append(list(cur))
    return states


def _draw_state(ax: Any, plan: Any, cells: Sequence[tuple[int, int]], step: Any | None,
                before: Sequence[tuple[int, int]] | None, title: str,
                box: tuple[float, float, float, float]) -> None:
    from matplotlib.patches import Rectangle

    pos = {u: k for k, u in enumerate(plan.ids)}
    moving = {pos[u] for u in step.units} if step is not None else set()
    for c in set(plan.requested_target):
        ax.add_patch(Rectangle((c[0] - 0.5, c[1] - 0.5), 1, 1, fill=False, ls="--", lw=0.6,
                               ec="0.6"))
    for k, c in enumerate(cells):
        face = "#d62728" if plan.faulty[k] else "#bbbbbb"
        if k in moving:
            face = "#ff9896" if plan.faulty[k] else "#9ecae1"
        ax.add_patch(Rectangle((c[0] - 0.45, c[1] - 0.45), 0.9, 0.9, fc=face,
                               ec="#1f77b4" if k in moving else "k", lw=1.2 if k in moving
                               else 0.5))
        ax.text(c[0], c[1], plan.ids[k], ha="center", va="center", fontsize=5)
    if step is not None and before is not None:
        xs = [p[0] for p in step.path]
        ys = [p[1] for p in step.path]
        ax.plot(xs, ys, "-", color="#1f77b4", lw=1.0)
        ax.plot(xs[-1:], ys[-1:], "o", color="#1f77b4", ms=2)
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=6)


def plot_plans(plans: Sequence[Any], path: str | os.PathLike, *,
               labels: Sequence[str] | None = None, title: str | None = None) -> None:
    """Draw plans side by side and save the figure.

    Parameters
    ----------
    plans : sequence of Plan
        One or several plans of the same swarm (e.g. one per method).
    path : path-like
        Output image (the extension picks the format: png, pdf, svg).
    labels : sequence of str, optional
        Legend of each plan (default: its method).
    title : str, optional
        Figure title.

    Raises
    ------
    UnsupportedError
        When matplotlib is not installed.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        from transformars.errors import UnsupportedError

        raise UnsupportedError("plots need matplotlib: install the 'plot' extra "
                               "(pip install 'transformars[plot]')") from None

    labels = list(labels) if labels is not None else [p.method for p in plans]
    all_states = [replay(p) for p in plans]
    pts = [c for states in all_states for st in states for c in st]
    pts += [c for p in plans for s in p.steps for c in s.path]
    box = (min(c[0] for c in pts) - 0.8, max(c[0] for c in pts) + 0.8,
           min(c[1] for c in pts) - 0.8, max(c[1] for c in pts) + 0.8)
    rows_per = [math.ceil(len(st) / _MAX_COLS) for st in all_states]
    ncols = min(_MAX_COLS, max(len(st) for st in all_states))
    nrows = sum(rows_per) + 2
    fig = Figure(figsize=(1.6 * ncols + 1.0, 1.6 * sum(rows_per) + 3.0))
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(nrows, ncols)
    r0 = 0
    for p, states, label, nr in zip(plans, all_states, labels, rows_per):
        for s, cells in enumerate(states):
            ax = fig.add_subplot(gs[r0 + s // _MAX_COLS, s % _MAX_COLS])
            step = p.steps[s - 1] if s > 0 else None
            name = f"{label}: start" if s == 0 else f"{s}: {step.kind}"
            cm = p.initial_cm if s == 0 else step.cm
            if cm is not None:
                name += f"\nCM {cm:.3f}"
            _draw_state(ax, p, cells, step, states[s - 1] if s > 0 else None, name, box)
        r0 += nr
    ax = fig.add_subplot(gs[r0:, :])
    for n, (p, label) in enumerate(zip(plans, labels)):
        color = f"C{n}"
        xs = list(range(len(p.steps) + 1))
        ys = [p.initial_cm] + [s.cm for s in p.steps]
        ax.plot(xs, [math.nan if y is None else y for y in ys], "-o", ms=3, color=color,
                label=f"{label} (after step)")
        ts = [math.nan] + [math.nan if s.transit_cm is None else s.transit_cm
                           for s in p.steps]
        ax.plot(xs, ts, ":", marker="x", ms=3, color=color, label=f"{label} (in transit)")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("step")
    ax.set_ylabel("CM")
    ax.legend(fontsize=6)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=120)
