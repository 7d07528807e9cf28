"""What a flight says about itself: REPORT.json, the verdict, and the flown sets.

One :class:`FlightReport` for every flight (a plain set, a mission, recoveries, ``--no-recover``):
built by :func:`build_report` from what the driver kept, written by
:func:`flight.log.write_outputs`.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flight.transport import EventKind, TransportEvent

__all__ = ["Outcome", "FlownSet", "FlightReport", "BAD_EVENTS", "build_report", "PHASES",
           "plot_cm"]

PHASES = ("ground", "initial", "mission", "recovery")
"""The phases of a flown set: ``ground`` (the set flown from the ground: the one ``fly`` was
given or generated, with its take-off, reconfiguration and landing), ``initial`` (a
reconfiguration generated in the air before the mission: a ground set without a
reconfiguration toward the requested target gets one), ``mission`` (mission legs), ``recovery``
(a re-plan after a fault)."""


class Outcome(str, enum.Enum):
    """How a flight ended (values are the names in REPORT.json; a member equals its value)."""

    COMPLETED = "completed"
    """Flown to the end and landed (``ok`` also needs the target reached and no bad event)."""
    LANDED = "landed"
    """A fault could not be recovered (no controllable plan or piece): landed, said why."""
    FAILSAFE = "failsafe"
    """Stopped safely: held, then landed."""
    LINK_LOST = "link_lost"
    """The link was lost; the vehicles land on their own."""
    REFUSED = "refused"
    """Not flown: the pre-flight checks failed."""


BAD_EVENTS = frozenset({
    EventKind.CRASH, EventKind.COLLISION, EventKind.GEOFENCE, EventKind.FAILSAFE,
    EventKind.UNCONTROLLABLE, EventKind.LINK_LOST, EventKind.HEARTBEAT_LOST,
    EventKind.REJECTED, EventKind.TRACKING_ERROR, EventKind.DOCK_FAILED})
"""Events after which a flight is not ``ok`` (a ``fault`` is not one when it was recovered)."""


@dataclass(frozen=True)
class FlownSet:
    """One trajectory set sent to the vehicles.

    Attributes
    ----------
    phase : str
        One of :data:`PHASES`.
    sha256 : str
        :func:`trajectories.trajectory_set.set_sha256` of the set (a directory's as on disk).
    validated : bool
        It passed the dry run before its first command (a set that fails is never sent;
        False only for a set handed to :func:`flight.driver.execute` as it is).
    t0, t1 : float
        Mission time (s from the first take-off command) of its start and of its end (or of
        the moment it was left: a fault, the fail-safe).
    steps : int
        Reconfiguration steps in it.
    """

    phase: str
    sha256: str
    validated: bool
    t0: float
    t1: float
    steps: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON."""
        return {"phase": self.phase, "sha256": self.sha256, "validated": self.validated,
                "t0": round(float(self.t0), 6), "t1": round(float(self.t1), 6),
                "steps": self.steps}


@dataclass(frozen=True)
class FlightReport:
    """The result of a flight (REPORT.json).

    Attributes
    ----------
    ok : bool
        Flown to the end (every fault recovered and the mission resumed), every unit landed
        within ``target_tolerance_m`` of where the last plan puts it, and no crash, collision,
        geofence breach, fail-safe, uncontrollable faulty piece, lost link or refused command.
    outcome : Outcome
    reason : str
        One sentence on why the flight ended as it did.
    events : tuple of TransportEvent
        Everything reported, in order (the transport's and the driver's own).
    final : dict
        Unit id -> measured world position at the end, m.
    target : dict
        Unit id -> world position of the requested target (the plan asked for: the swarm
        file's ``target``), at the ground, m.
    landing_target : dict
        Unit id -> where the last plan flown puts it (after a re-plan with a new fault, units
        of the same fault pattern may swap; after mission waypoints, the assembly has moved),
        m; units landed apart are left out.
    target_error : float or None
        Largest distance between ``final`` and ``landing_target``, m.
    max_tracking_error : float
        m.
    duration : float
        Transport-clock time from the first command to the end, s.
    wall_time : float
        s.
    steps_total, steps_done : int
        Reconfiguration steps sent (every set's) and flown to their end.
    min_faulty_cm : float or None
        Lowest CM of an airborne body holding a faulty unit.
    flown : tuple of FlownSet
        Every trajectory set sent, in order.
    faults : tuple of flight.recovery.FaultRecord
    cm_trace : tuple of (float, float)
        (mission time s, lowest CM of an airborne body holding a faulty unit).
    recoveries : tuple of (float, float)
        Mission-time intervals of the recoveries.
    mission : dict or None
    t_takeoff : float
        Transport time of mission time 0 (the first take-off command), s: LOG.csv's ``t``
        minus this is mission time.
    """

    ok: bool
    outcome: Outcome
    reason: str
    events: tuple[TransportEvent, ...]
    final: dict
    target: dict
    landing_target: dict
    target_error: float | None
    max_tracking_error: float
    duration: float
    wall_time: float
    steps_total: int = 0
    steps_done: int = 0
    min_faulty_cm: float | None = None
    flown: tuple[FlownSet, ...] = ()
    faults: tuple[Any, ...] = ()
    cm_trace: tuple[tuple[float, float], ...] = ()
    recoveries: tuple[tuple[float, float], ...] = ()
    mission: dict | None = None
    t_takeoff: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON (REPORT.json)."""
        r6 = lambda v: None if v is None else round(float(v), 6)  # noqa: E731
        pos = lambda d: {u: [r6(v) for v in p] for u, p in d.items()}  # noqa: E731
        return {
            "ok": self.ok, "outcome": self.outcome.value, "reason": self.reason,
            "events": [e.to_dict() for e in self.events],
            "final": pos(self.final), "target": pos(self.target),
            "landing_target": pos(self.landing_target),
            "target_error": r6(self.target_error),
            "max_tracking_error": r6(self.max_tracking_error),
            "duration": r6(self.duration), "wall_time": r6(self.wall_time),
            "steps_total": self.steps_total, "steps_done": self.steps_done,
            "min_faulty_cm": r6(self.min_faulty_cm),
            "flown": [f.to_dict() for f in self.flown],
            "faults": [f.to_dict() for f in self.faults],
            "cm_trace": [[r6(t), r6(c)] for t, c in self.cm_trace],
            "recoveries": [[r6(a), r6(b)] for a, b in self.recoveries],
            "mission": self.mission, "t_takeoff": r6(self.t_takeoff),
        }


def _verdict(outcome: Outcome, reason: str, events: Sequence[TransportEvent],
             target_error: float | None, tolerance: float, landed_apart: Sequence[str],
             unresolved: bool, why_apart: str) -> tuple[bool, str]:
    bad = [e for e in events if e.kind in BAD_EVENTS]
    ok = (outcome is Outcome.COMPLETED and not bad and not unresolved and not landed_apart
          and target_error is not None and target_error <= tolerance)
    if outcome is not Outcome.COMPLETED or ok:
        return ok, reason
    if landed_apart and not bad:
        return ok, (f"flown without {', '.join(sorted(landed_apart))}, landed during it: "
                    f"{why_apart}")
    if bad:
        return ok, f"landed, but {bad[0].kind.value}: {bad[0].detail}"
    if target_error is None:
        return ok, "landed, but not every unit reported its final position"
    return ok, (f"landed {target_error:.3f} m from the planned positions (tolerance "
                f"{tolerance:g} m)")


def build_report(*, outcome: Outcome, reason: str, events: Sequence[TransportEvent],
                 states: Mapping[str, Any], ids: Sequence[str], target: Mapping[str, Any],
                 landing_target: Mapping[str, Any], tolerance: float,
                 landed_apart: Sequence[str] = (), unresolved: bool = False,
                 why_apart: str = "", **rest: Any) -> FlightReport:
    """The report of a finished flight: final positions from ``states``, the target error
    against ``landing_target``, the verdict (``ok``, and the reason of a flight that ended
    but not well); ``rest`` are the other :class:`FlightReport` fields."""
    final = {u: tuple(float(v) for v in states[u].position) for u in ids if u in states}
    errs = [float(np.linalg.norm(np.subtract(final[u], landing_target[u])))
            for u in landing_target if u in final]
    complete = all(u in final for u in landing_target)
    target_error = max(errs) if errs and complete else None
    ok, reason = _verdict(outcome, reason, events, target_error, tolerance, landed_apart,
                          unresolved, why_apart)
    return FlightReport(ok=ok, outcome=outcome, reason=reason, events=tuple(events),
                        final=final, target=dict(target), landing_target=dict(landing_target),
                        target_error=target_error, **rest)


def plot_cm(report: FlightReport, path: str, *, title: str | None = None,
            rows: Sequence[Sequence[Any]] = ()) -> None:
    """Draw the flight over mission time and write ``path`` (PNG).

    The first panel is the lowest CM of an airborne body holding a faulty unit, with the
    faults (vertical lines) and the recoveries (shaded) marked. With ``rows`` (LOG.csv's
    ``t, unit, x, y, z, vx, vy, vz, roll, pitch, yaw``, transport time), the position and the
    attitude of every unit follow, one line per unit (the units of one docked piece move as
    one: the paper's Fig. 3(b)): x, y, z (m), roll and pitch (rad; dashed: pitch), yaw (rad).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by_unit: dict[str, list[Sequence[Any]]] = {}
    for r in rows:
        by_unit.setdefault(str(r[1]), []).append(r)
    panels = 1 + (5 if by_unit else 0)
    fig = Figure(figsize=(9, 4 if panels == 1 else 2.2 * panels))
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(panels, 1, 1)]
    axes += [fig.add_subplot(panels, 1, k + 1, sharex=axes[0]) for k in range(1, panels)]
    ax = axes[0]
    if report.cm_trace:
        t, c = zip(*report.cm_trace)
        ax.plot(t, c, lw=1.2, color="tab:blue", label="lowest CM of a faulty body")
    for a in axes:
        for k, (t0, t1) in enumerate(report.recoveries):
            a.axvspan(t0, t1, color="tab:green", alpha=0.2,
                      label="recovery" if k == 0 and a is ax else None)
        for k, f in enumerate(report.faults):
            a.axvline(f.mission_t, color="tab:red", ls="--",
                      label="fault" if k == 0 and a is ax else None)
    for f in report.faults:
        what = "unit" if f.fault == "unit" else "rotor " + "+".join(map(str, f.fault))
        ax.annotate(f"{f.unit}: {what}",
                    (f.mission_t, 0), rotation=90, fontsize=7, va="bottom")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("CM (N, N m)")
    ax.set_title(title or f"{report.outcome.value}: {report.reason}"[:90], fontsize=9)
    ax.legend(loc="best", fontsize=8)
    if by_unit:
        colours = [f"C{k % 10}" for k in range(len(by_unit))]
        for (unit, rs), col in zip(sorted(by_unit.items()), colours):
            a = np.array([[float(v) for v in (r[0], *r[2:11])] for r in rs])
            t = a[:, 0] - report.t_takeoff
            for k, axis in enumerate((1, 2, 3)):
                axes[1 + k].plot(t, a[:, axis], lw=0.8, color=col, label=unit)
            axes[4].plot(t, a[:, 7], lw=0.8, color=col)
            axes[4].plot(t, a[:, 8], lw=0.8, color=col, ls="--")
            axes[5].plot(t, a[:, 9], lw=0.8, color=col)
        for a, name in zip(axes[1:], ("x (m)", "y (m)", "z (m)", "roll, pitch (rad)",
                                      "yaw (rad)")):
            a.set_ylabel(name, fontsize=8)
        if len(by_unit) <= 20:
            axes[1].legend(loc="upper left", fontsize=6, ncol=min(len(by_unit), 10))
    for a in axes[:-1]:
        a.tick_params(labelbottom=False)
    axes[-1].set_xlabel("mission time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
