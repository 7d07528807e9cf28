"""Pictures of a trajectory set: paths, separation over time, speed profiles (matplotlib)."""

from __future__ import annotations

import os

import numpy as np

from trajectories.trajectory_set import TrajectorySet

__all__ = ["separation_series", "plot_trajectories"]


def separation_series(tset: TrajectorySet, rate_hz: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Closest horizontal distance (m) between units of different bodies over time.

    Returns
    -------
    times : ndarray, shape (m,), s
    distance : ndarray, shape (m,), m (inf where only one body is in the air)
    """
    m = tset.manifest
    ids = list(tset.trajectories)
    index = {u: k for k, u in enumerate(ids)}
    times = np.arange(0.0, float(m["land"]["t1"]), 1.0 / rate_hz)
    P = np.stack([tset.trajectories[u].evaluate(times)[:, :2] for u in ids], axis=1)
    out = np.full(len(times), np.inf)
    for iv in m["bodies"]:
        sel = (times >= iv["t0"]) & (times <= iv["t1"])
        label = np.full(len(ids), -1)
        for b, body in enumerate(iv["bodies"]):
            label[[index[u] for u in body if u in index]] = b
        ia, ja = np.triu_indices(len(ids), 1)
        keep = label[ia] != label[ja]
        if not keep.any() or not sel.any():
            continue
        d = np.linalg.norm(P[sel][:, ia[keep]] - P[sel][:, ja[keep]], axis=2)
        out[sel] = np.minimum(out[sel], d.min(axis=1))
    return times, out


def plot_trajectories(tset: TrajectorySet, path: str | os.PathLike, *, report: object = None
                      ) -> None:
    """Write a three-panel figure (paths; separation; speeds) to ``path`` (PNG, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = tset.manifest
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    ax = axes[0]
    w = float(m["spacing"])
    o = m["origin"]
    for u, tr in tset.trajectories.items():
        _, poses = tr.sample(20.0)
        line, = ax.plot(poses[:, 0], poses[:, 1], lw=1.2, label=u)
        ic, tc = m["initial"][u], m["target"][u]
        ax.plot(o[0] + ic[0] * w, o[1] + ic[1] * w, "o", color=line.get_color(), ms=5)
        ax.plot(o[0] + tc[0] * w, o[1] + tc[1] * w, "x", color=line.get_color(), ms=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("paths (o initial, x target)")
    if len(tset.trajectories) <= 16:
        ax.legend(fontsize=7, ncol=2)
    ax = axes[1]
    t, d = separation_series(tset)
    ax.plot(t, np.where(np.isfinite(d), d, np.nan), lw=1.0, label="closest pair of bodies")
    ax.axhline(w + float(m["clearance"]), color="r", ls="--", label="spacing + clearance")
    ax.axhline(w, color="k", ls=":", label="spacing")
    for k, win in enumerate(m["contact_windows"]):
        ax.axvspan(win["t0"], win["t1"], color="orange", alpha=0.3,
                   label="contact windows" if k == 0 else None)
    ax.set_ylim(0, 3 * w)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title("separation")
    ax.legend(fontsize=7)
    ax = axes[2]
    for tr in tset.trajectories.values():
        ts = np.arange(0.0, tr.duration, 0.05)
        v = np.linalg.norm(tr.evaluate(ts, 1)[:, :3], axis=1)
        ax.plot(ts, v, lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("speed profiles")
    if report is not None and not getattr(report, "ok", True):
        fig.suptitle("FAILED: " + ", ".join(report.failed), color="r")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
