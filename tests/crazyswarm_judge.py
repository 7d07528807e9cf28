"""What each Crazyswarm2 example commands, as checks on a LOG.csv (shared by the Crazyswarm
tests and bench/crazyswarm_examples.py).

Times are relative to the script's first command, taken as the first sample of the log
(``Crazyswarm()`` starts the log once connected, arms, and the script commands at once).
A check is a plateau (the unit holds a commanded point), a path (it flies a commanded
trajectory: the best start within ``START_SLACK_S`` of the commanded one), the end (where
the last command leaves it) or the ground (it never takes off).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence

import numpy as np

from flight.crazyswarm.uav_trajectory import Trajectory
from flight.log import read_log

__all__ = ["EXAMPLES", "DATA", "Check", "judge", "checks_for", "unit_tracks"]

DATA = os.path.join(os.path.dirname(__file__), "data", "crazyswarm2_examples")
START_SLACK_S = 0.3
"""How far from its commanded time a path may start, s (the command's way to the vehicle
and the log's start; on the SITL in lock-step, one state period)."""

INITIAL = {"cf231": np.array([0.0, 0.0, 0.0]), "cf5": np.array([0.0, -0.5, 0.0])}
"""The robots of tests/data/crazyflies_pair.yaml and their initial positions, m."""


@dataclasses.dataclass(frozen=True)
class Check:
    """One expectation: ``kind`` is plateau, path, end or ground."""

    kind: str
    unit: str
    t0: float = 0.0
    t1: float = 0.0
    point: np.ndarray | None = None
    path: Callable[[np.ndarray], np.ndarray] | None = None
    what: str = ""


def unit_tracks(log_path: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per unit: times (s from the first sample of the log) and positions (n, 3)."""
    rows = read_log(log_path)
    t0 = min(r["t"] for r in rows)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for u in sorted({r["unit"] for r in rows}):
        rs = sorted((r for r in rows if r["unit"] == u), key=lambda r: r["t"])
        out[u] = (np.array([r["t"] - t0 for r in rs]),
                  np.array([[r["x"], r["y"], r["z"]] for r in rs]))
    return out


def _figure8() -> Trajectory:
    t = Trajectory()
    t.loadcsv(os.path.join(DATA, "data", "figure8.csv"))
    return t


def _positions(traj: Trajectory, tau: np.ndarray) -> np.ndarray:
    """Positions (m) of ``traj`` at the times ``tau`` (s), shape (n, 3) (vectorized)."""
    return traj.polynomials.evaluate(np.asarray(tau, dtype=float))[:, :3]


def checks_for(example: str) -> list[Check]:
    """The checks of one example (the robots of crazyflies_pair.yaml)."""
    both = ("cf231", "cf5")
    up = np.array([0.0, 0.0, 1.0])
    if example == "hello_world":  # crazyflies[0] only
        return [Check("plateau", "cf231", 3.0, 7.5, INITIAL["cf231"] + up, what="hover"),
                Check("end", "cf231", point=INITIAL["cf231"] + [0, 0, 0.04], what="landed"),
                Check("ground", "cf5", what="not commanded")]
    if example == "nice_hover":
        return [c for u in both for c in (
            Check("plateau", u, 2.3, 2.5, INITIAL[u] + up, what="hover"),
            Check("end", u, point=INITIAL[u] + [0, 0, 0.02], what="landed"))]
    if example == "goto_unicast":
        rel = [[0, 0, 0.5], [0.5, 0, 0.5], [0.5, 0.5, 0.5], [0.0, 0.5, 0.5], [0.0, 0.0, 0.5]]
        out = []
        for u in both:
            out.append(Check("plateau", u, 1.6, 2.0, INITIAL[u] + [0, 0, 0.5], what="hover"))
            for k, r in enumerate(rel):
                start = 2.0 + 3.5 * k
                out.append(Check("plateau", u, start + 3.1, start + 3.5, INITIAL[u] + r,
                                 what=f"go-to {k + 1}"))
            out.append(Check("end", u, point=INITIAL[u] + [0, 0, 0.02], what="landed"))
        return out
    if example == "figure8":
        f8 = _figure8()
        dur = float(f8.duration)
        p0 = f8.eval(0.0).pos
        out = []
        for u in both:
            base = INITIAL[u] + up
            out += [Check("plateau", u, 2.1, 2.5, base, what="take-off"),
                    Check("plateau", u, 4.6, 5.0, base, what="go-to"),
                    Check("path", u, 5.0, 5.0 + dur, path=lambda tau, b=base: _positions(
                        f8, tau) - p0 + b, what="figure 8 (relative)"),
                    Check("plateau", u, 5.0 + dur + 0.3, 7.0 + dur,
                          base + f8.eval(dur).pos - p0, what="after the figure 8"),
                    Check("end", u, point=base + f8.eval(dur).pos - p0 - [0, 0, 0.94],
                          what="landed")]
        return out
    if example == "cmd_full_state":  # crazyflies[0], streamed at 30 Hz
        f8 = _figure8()
        dur = float(f8.duration)
        base = INITIAL["cf231"] + [0, 0, 0.5]
        return [Check("plateau", "cf231", 1.6, 2.5, base, what="take-off"),
                Check("path", "cf231", 2.5, 2.5 + dur, path=lambda tau: _positions(f8, tau)
                      + base, what="streamed figure 8"),
                Check("end", "cf231", point=base + f8.eval(dur).pos - [0, 0, 0.47],
                      what="landed"),
                Check("ground", "cf5", what="not commanded")]
    if example == "arming":
        return [Check("ground", u, what="arming flies nothing") for u in both]
    raise KeyError(example)


EXAMPLES = ("hello_world", "nice_hover", "goto_unicast", "figure8", "cmd_full_state", "arming")


def _at(t: np.ndarray, p: np.ndarray, when: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(when, t, p[:, k]) for k in range(3)], axis=1)


def _path_error(t: np.ndarray, p: np.ndarray, c: Check, jitter_s: float) -> float:
    """Largest distance (m) of the flown path from the commanded one, for the best start
    within :data:`START_SLACK_S`; each sample may match the commanded path up to
    ``jitter_s`` earlier or later (a script on the wall clock streams its setpoints with the
    jitter of its process and of the link)."""
    span = c.t1 - c.t0
    sel = (t >= c.t0 - START_SLACK_S) & (t <= c.t1 + START_SLACK_S)
    ts, got = t[sel], p[sel]  # the samples themselves: no interpolation across a log gap
    warp = np.arange(-jitter_s, jitter_s + 1e-9, 0.01) if jitter_s > 0 else np.zeros(1)
    best = np.inf
    for s in np.arange(-START_SLACK_S, START_SLACK_S + 1e-9, 0.01):
        tau = ts - c.t0 - s
        inside = (tau >= 0.0) & (tau <= span)
        if not inside.any():
            continue
        err = np.min([np.linalg.norm(got[inside] - c.path(np.clip(tau[inside] + w, 0.0, span)),
                                     axis=1) for w in warp], axis=0)
        best = min(best, float(np.max(err)))
    return best


def judge(log_path: str, checks: Sequence[Check], tol_m: float = 0.05,
          jitter_s: float = 0.0) -> list[str]:
    """The failed checks of a log (empty: all hold), each a sentence with the error, m.

    ``jitter_s``: the timing slack of each sample of a path (see :func:`_path_error`; 0 in
    lock-step, where the script and the SITL share one clock exactly).
    """
    tracks = unit_tracks(log_path)
    bad = []
    for c in checks:
        if c.unit not in tracks:
            bad.append(f"{c.unit}: not in the log")
            continue
        t, p = tracks[c.unit]
        if c.kind == "ground":
            err = float(np.max(p[:, 2] - p[0, 2]))
            ok = err <= 0.01
        elif c.kind == "end":  # landed below the commanded height (motors off after it)
            err = max(float(np.linalg.norm(p[-1, :2] - c.point[:2])),
                      float(p[-1, 2] - c.point[2]))
            ok = err <= tol_m
        elif c.kind == "plateau":
            sel = (t >= c.t0) & (t <= c.t1)
            if not sel.any():
                bad.append(f"{c.unit} {c.what}: no sample in [{c.t0}, {c.t1}] s")
                continue
            err = float(np.max(np.linalg.norm(p[sel] - c.point, axis=1)))
            ok = err <= tol_m
        else:  # path
            err = _path_error(t, p, c, jitter_s)
            ok = err <= tol_m
        if not ok:
            bad.append(f"{c.unit} {c.what} ({c.kind}): {err:.3f} m off")
    return bad
