"""Flying one trajectory set (a segment of a flight), from the ground or from the air.

:func:`fly_segment` sends one validated :class:`trajectories.trajectory_set.TrajectorySet` and
watches it on the session's clock: the pre-flight checks (from the ground: every unit heard, within
``start_tolerance_m`` of its start; else ``REFUSED``), the uploads cut to fit the trajectory memory
and double-buffered (:class:`UploadTable`), the take-off and the uploads' starts on one clock, the
docks and undocks of the manifest (:func:`contact_actions`), the tracking bound and signature, and a
stated :class:`FaultPolicy` (a fault ends the set at once, or once the moves in progress have
ended). It ends with a :class:`SegmentResult`. The manifest's landing is flown by the driver
(:func:`flight.failsafe.land_all`). docs/flight.md ("The flight driver") has the figures."""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flight.detection import TrackingWatch
from flight.errors import FlightError
from flight.report import Outcome
from flight.session import T_EPS, FlightAborted, Session
from flight.transport import EventKind, TransportEvent, UnitState

__all__ = ["ContactAction", "contact_actions", "concurrent_undocks", "UploadTable",
           "FaultPolicy", "SegmentResult", "SetInterrupted", "fly_segment"]


@dataclass(frozen=True)
class ContactAction:
    """A dock or an undock at a mission time.

    Attributes
    ----------
    t : float
        Set time, s.
    kind : str
        ``"dock"`` or ``"undock"``.
    units : tuple of str
        For an undock, the group that leaves its body; for a dock, one unit of the arriving
        body, then the grid-adjacent units whose bodies it docks with.
    """

    t: float
    kind: str
    units: tuple[str, ...]


def _dock_pairs(group: Sequence[str], joins: Sequence[str], cells: Mapping[str, tuple],
                end_cells: Mapping[str, tuple]) -> dict[str, list[str]]:
    """For each member of ``group``, the joined units it touches at the end of its move."""
    by_member: dict[str, list[str]] = {}
    for v in joins:
        cv = cells.get(v)
        mate = next((g for g in group if cv is not None and g in end_cells and
                     abs(end_cells[g][0] - cv[0]) + abs(end_cells[g][1] - cv[1]) == 1),
                    group[0])
        by_member.setdefault(mate, []).append(v)
    return by_member


def contact_actions(
    manifest: Mapping[str, Any], *, undock_lead_s: float = 0.2, dock_delay_s: float = 0.05
) -> list[ContactAction]:
    """The undocks and docks of a trajectory-set manifest, in time order.

    For every step of ``manifest["steps"]`` with an ``undock`` instant, the moving group
    (``units``) leaves its body ``undock_lead_s`` before that instant (never before the
    previous step ends); with a ``dock`` instant, the group docks with the units it ``joins``
    ``dock_delay_s`` after it: one dock for each member of the group that touches joined
    units, naming them (cells from ``initial`` and the steps' ``end_cells``).

    Parameters
    ----------
    manifest : mapping
        The manifest of :func:`trajectories.generate.generate`.
    undock_lead_s, dock_delay_s : float
        s.
    """
    out: list[ContactAction] = []
    prev_end = 0.0
    cells = {u: tuple(c) for u, c in (manifest.get("initial") or {}).items()}
    for st in manifest.get("steps", ()) or ():
        group = tuple(st.get("units", ()))
        if st.get("undock") is not None and group:
            t = max(float(st["undock"]) - undock_lead_s, prev_end)
            out.append(ContactAction(t, "undock", group))
        end_cells = {u: tuple(c) for u, c in (st.get("end_cells") or {}).items()}
        if st.get("dock") is not None and group and st.get("joins"):
            for g, vs in _dock_pairs(group, st["joins"], cells, end_cells).items():
                out.append(ContactAction(float(st["dock"]) + dock_delay_s, "dock", (g, *vs)))
        cells.update(end_cells)
        if st.get("t1") is not None:
            prev_end = max(prev_end, float(st["t1"]))
    out.sort(key=lambda a: (a.t, a.kind != "undock"))
    return out


def concurrent_undocks(contacts: Sequence[ContactAction], manifest: Mapping[str, Any],
                       dock_delay_s: float, lead_s: float = 0.2) -> list[ContactAction]:
    """Undock times for a concurrent set: ``lead_s`` before the group moves, after the docks
    of the earlier steps that touch the group or the units it leaves (not after every earlier
    step, as in a sequential set)."""
    steps = list(manifest.get("steps", ()))
    out = [c for c in contacts if c.kind != "undock"]
    for k, st in enumerate(steps):
        if st.get("undock") is None:
            continue
        near = set(st["units"]) | set(st.get("leaves", ()))
        after = [float(e["t1"]) + dock_delay_s + 0.05 for e in steps[:k]
                 if (set(e["units"]) | set(e.get("joins", ()))) & near
                 and float(e["t1"]) <= float(st["t0"])]
        t = max([float(st["undock"]) - lead_s] + after)
        out.append(ContactAction(min(t, float(st["t0"])), "undock", tuple(st["units"])))
    out.sort(key=lambda a: (a.t, a.kind != "undock"))
    return out


@dataclass
class UploadTable:
    """The uploads of every unit of a set and which were sent and started.

    Attributes
    ----------
    uploads : dict of str to list of trajectories.uploads.Upload
    uploaded, started : dict of str to set of int
    held_back : set of (str, int)
        Uploads never to be started (a fault waits for the moves in progress).
    """

    uploads: dict[str, list[Any]]
    halves: int
    uploaded: dict[str, set[int]] = field(default_factory=dict)
    started: dict[str, set[int]] = field(default_factory=dict)
    held_back: set[tuple[str, int]] = field(default_factory=set)

    @classmethod
    def for_set(cls, tset: Any, window: tuple[float, float], memory_bytes: int,
                halves: int) -> UploadTable:
        """Split every unit's trajectory over ``window`` (set time, s)."""
        from trajectories.uploads import split_uploads

        ups = {u: split_uploads(tr, window[0], window[1], memory_bytes=memory_bytes,
                                halves=halves) for u, tr in tset.trajectories.items()}
        return cls(ups, halves, {u: set() for u in ups}, {u: set() for u in ups})

    def send(self, transport: Any, u: str, k: int) -> None:
        """Upload ``k`` of ``u`` into part ``k % halves`` (once)."""
        if k >= len(self.uploads[u]) or k in self.uploaded[u]:
            return
        up = self.uploads[u][k]
        transport.upload_trajectory(u, k % self.halves, up.pieces, up.byte_offset)
        self.uploaded[u].add(k)

    def send_first(self, transport: Any) -> None:
        """The uploads that fit before the first start (one per part)."""
        for u in self.uploads:
            for k in range(self.halves):
                self.send(transport, u, k)

    def start_due(self, transport: Any, t0: float, m: float, lead: float,
                  first: bool = False) -> None:
        """Upload and start what is due at set time ``m`` (``t0``: its transport time).

        Upload ``k`` is sent once upload ``k - 1`` has begun (``k - halves`` is over); its
        start goes ``lead`` ahead of its time, never before upload ``k - 1`` has begun;
        ``first`` starts upload 0 at once.
        """
        groups: dict[tuple[int, float], list[str]] = {}
        for u, ups in self.uploads.items():
            for k, up in enumerate(ups):
                if k not in self.uploaded[u]:
                    if not (k >= self.halves and (k - 1) in self.started[u]
                            and m >= ups[k - 1].start_time):
                        break
                    self.send(transport, u, k)
                if k in self.started[u]:
                    continue
                due = up.start_time - lead <= m and (k == 0 or m >= ups[k - 1].start_time)
                if due or (first and k == 0):
                    groups.setdefault((k % self.halves, round(up.start_time, 9)), []).append(u)
                    self.started[u].add(k)
                break
        for (tid, st), us in sorted(groups.items(), key=lambda kv: kv[0][1]):
            transport.start_trajectory(us, tid, start_time=t0 + st)

    def hold_back(self, spans: Mapping[str, Sequence[tuple[float, float]]]) -> None:
        """Start no upload that is not inside one of a unit's ``spans`` (set time, s)."""
        for u, ups in self.uploads.items():
            for k, up in enumerate(ups):
                if k in self.started[u]:
                    continue
                if not any(a - 1e-6 <= up.start_time < b for a, b in spans.get(u, ())):
                    self.started[u].add(k)
                    self.held_back.add((u, k))

    def latest_pending_start(self, t0: float, now: float) -> float | None:
        """The latest transport time of a start already sent but not due yet (the vehicles
        would fly it after a hold), or None."""
        later = [t0 + ups[k].start_time for u, ups in self.uploads.items()
                 for k in self.started[u] if k < len(ups) and (u, k) not in self.held_back
                 and t0 + ups[k].start_time > now]
        return max(later) if later else None


class FaultPolicy(enum.Enum):
    """When a fault read during a set ends it."""

    AT_ONCE = "at_once"
    """At the tick it is read (mission legs; any set without recovery)."""
    END_OF_MOVE = "end_of_move"
    """Once the moves in progress (the take-off too) have ended and docked
    (reconfigurations), unless a faulty body can no longer fly; no new move starts
    meanwhile."""


@dataclass(frozen=True)
class SegmentResult:
    """How a set ended.

    Attributes
    ----------
    completed : bool
        Flown to the end of its flight window.
    faults : tuple of TransportEvent
        The fault events that ended it (empty when completed).
    t_detected : float or None
        Transport time the first of them was read, s.
    t0 : float
        Transport time of set time 0, s.
    steps_done : int
        Steps whose move (and dock) was over.
    uploads : UploadTable
    """

    completed: bool
    faults: tuple[TransportEvent, ...]
    t_detected: float | None
    t0: float
    steps_done: int
    uploads: UploadTable

    def cells_after(self, tset: Any, cells: Mapping[str, tuple[int, int]], now: float,
                    dock_delay_s: float) -> dict[str, tuple[int, int]]:
        """``cells`` after the steps of the set flown (and docked) by transport time ``now``."""
        m = now - self.t0
        out = dict(cells)
        for st in tset.manifest.get("steps", ()):
            if float(st["t1"]) + dock_delay_s <= m:
                out.update({u: tuple(c) for u, c in st["end_cells"].items() if u in out})
        return out


class SetInterrupted(Exception):
    """Raised inside a set's watch when its fault policy ends it (caught by
    :func:`fly_segment`)."""


class _Flight:
    """The state of one set being flown (used by :func:`fly_segment` only)."""

    def __init__(self, session: Session, tset: Any, *, from_ground: bool,
                 policy: FaultPolicy, tracking: TrackingWatch | None) -> None:
        p = session.params
        self.s, self.tset, self.p = session, tset, p
        self.from_ground, self.policy, self.tracking = from_ground, policy, tracking
        m = dict(tset.manifest)
        self.steps = [(float(st["t0"]), float(st["t1"])) for st in m.get("steps", ())]
        # progress marks: the steps' starts, or the mission legs' (a leg per waypoint, the hover)
        legs = [0.0] + [float(t) for t in m.get("waypoint_times") or ()]
        self.marks = [a for a, _ in self.steps] or (legs if "waypoint_times" in m else [])
        self.duration = max(float(t.duration) for t in tset.trajectories.values())
        to, ld = m.get("takeoff"), m.get("land")
        self.takeoff_window = (float(to["t0"]), float(to["t1"])) if to else None
        self.window = (self.takeoff_window[1] if to else 0.0,
                       float(ld["t0"]) if ld else self.duration)
        if not self.window[1] > self.window[0]:
            raise FlightError(f"the trajectories have no flight between take-off "
                              f"({self.window[0]:.2f} s) and landing ({self.window[1]:.2f} s)")
        if from_ground:
            self.contacts = contact_actions(m)
        else:
            self.contacts = contact_actions(m, dock_delay_s=p.dock_delay_s)
            if m.get("concurrent"):
                self.contacts = concurrent_undocks(self.contacts, m, p.dock_delay_s)
        self.table = UploadTable.for_set(tset, self.window,
                                         session.transport.trajectory_memory_bytes, p.halves)
        self.t0 = 0.0
        self.faults: list[TransportEvent] = []
        self.t_detected: float | None = None
        self.defer_until: float | None = None

    # ------------------------------------------------------------------ before the clock
    def preflight(self) -> None:
        """From the ground: the units are there, heard, at their starts (else REFUSED)."""
        tr, ids = self.s.transport, list(self.tset.trajectories)
        missing = [u for u in ids if u not in set(tr.unit_ids)]
        if missing:
            raise FlightAborted(f"units {', '.join(missing)} are not on the transport",
                                Outcome.REFUSED)
        st = tr.states()
        unheard = [u for u in ids if u not in st]
        if unheard:
            raise FlightAborted(f"units {', '.join(unheard)} were never heard", Outcome.REFUSED)
        far = []
        gz = self.tset.manifest.get("ground_z")
        for u in ids:
            start = self.tset.trajectories[u].evaluate(0.0)[:3]
            d = float(np.linalg.norm(st[u].position[:2] - start[:2]))
            if d > self.p.start_tolerance_m:
                far.append(f"{u} ({d:.2f} m)")
            self.s.ground[u] = float(gz) if gz is not None else float(st[u].position[2])
        if far:
            raise FlightAborted(f"units away from their start positions: {', '.join(far)}",
                                Outcome.REFUSED)

    def preload(self) -> None:
        """On a transport with slow uploads, write the first ones and wait for them."""
        tr = self.s.transport
        if not tr.slow_uploads:
            return
        self.table.send_first(tr)
        timeout = self.p.preload_timeout_s if self.from_ground else self.p.upload_timeout_s
        try:
            tr.wait_uploads(timeout_s=timeout)
        except FlightError as exc:
            when = "before take-off" if self.from_ground else "in the air"
            raise FlightAborted(f"trajectory uploads did not finish {when}: {exc}",
                                Outcome.REFUSED if self.from_ground else Outcome.FAILSAFE
                                ) from None

    def start_clock(self) -> None:
        """Set ``t0``: take off (from the ground) or start shortly (from the air)."""
        tr, s = self.s.transport, self.s
        if not self.from_ground:
            self.t0 = tr.time() + self.p.air_start_lead_s
            return
        ids = list(self.tset.trajectories)
        tr.arm(ids)
        heights: dict[float, list[str]] = {}
        for u in ids:
            z = float(self.tset.trajectories[u].evaluate(self.window[0])[2])
            if z - s.ground[u] > self.p.ground_tolerance_m:
                heights.setdefault(round(z, 6), []).append(u)
        s.set_progress("takeoff", 0, len(self.steps))
        if self.takeoff_window is not None:
            self.t0 = s.t_takeoff = tr.time()
            for z, us in heights.items():
                tr.takeoff(us, z, self.takeoff_window[1] - self.takeoff_window[0])
            return
        s.t_takeoff = tr.time()
        if heights:
            rise = max(z - min(s.ground[u] for u in us) for z, us in heights.items())
            dur = max(1.0, rise / self.p.takeoff_speed_mps)
            for z, us in heights.items():
                tr.takeoff(us, z, dur)
            s.wait(s.t_takeoff + dur + 0.5)
        self.t0 = tr.time() + self.p.start_lead_s

    # ------------------------------------------------------------------ the watch
    def steps_done(self, m: float) -> int:
        return sum(1 for _, t1 in self.steps if t1 <= m)

    def tracking_errors(self, states: Mapping[str, UnitState]) -> dict[str, float]:
        """Distance of every flying unit from its plan now, m (in the flight window; not
        the units given up or reported by the tracking signature)."""
        skip = set(self.s.given_up) | (self.tracking.reported if self.tracking else set())
        out = {}
        for u, traj in self.tset.trajectories.items():
            st = states.get(u)
            if st is None or u in skip or not st.flying:
                continue
            m = st.t - self.t0
            if self.window[0] <= m <= self.window[1]:
                out[u] = float(np.linalg.norm(st.position - traj.evaluate(m)[:3]))
        return out

    def check_bound(self, errs: Mapping[str, float]) -> None:
        """Keep the worst error; over the bound, the fail-safe."""
        suspected = self.tracking.suspected if self.tracking else set()
        errs = {u: e for u, e in errs.items() if u not in suspected}
        who = max(errs, key=errs.__getitem__, default="")
        worst = errs.get(who, 0.0)
        self.s.max_tracking_error = max(self.s.max_tracking_error, worst)
        bound = self.p.tracking_bound_m
        if worst > bound:
            self.s.record(EventKind.TRACKING_ERROR, f"{who} is {worst:.3f} m from its planned "
                          f"position (bound {bound:g} m)", [who], error_m=round(worst, 6))
            raise FlightAborted(f"tracking error of {who} {worst:.3f} m over the {bound:g} m "
                                f"bound")

    def defer(self, m: float) -> None:
        """A fault during a reconfiguration: finish the moves in progress, start no other."""
        slack = self.p.dock_delay_s + 0.1
        inflight = [st for st in self.tset.manifest.get("steps", ())
                    if float(st["t0"]) <= m < float(st["t1"]) + slack]
        ends = [float(st["t1"]) + slack for st in inflight]
        if m < self.window[0]:  # the take-off is a move too: the units reach their height
            ends.append(self.window[0])
        self.defer_until = max(ends) if ends else m
        spans: dict[str, list[tuple[float, float]]] = {}
        for st in inflight:
            for u in st["units"]:
                spans.setdefault(u, []).append((float(st["t0"]), float(st["t1"])))
        self.table.hold_back(spans)

    def on_tick(self, states: dict[str, UnitState]) -> None:
        """Faults (by the policy) and the tracking bound, every tick."""
        now = self.s.now()
        m = now - self.t0
        errs = self.tracking_errors(states) if m >= self.window[0] else {}
        new = self.s.take_faults()
        if self.tracking is not None and errs:
            for d in self.tracking.update(now, errs):
                ev = d.event()
                self.s.events.append(ev)
                new.append(ev)
        if new:
            self.t_detected = now if self.t_detected is None else self.t_detected
            self.faults.extend(new)
            if self.policy is FaultPolicy.END_OF_MOVE and self.defer_until is None:
                self.defer(m)
        if self.faults:
            falling = any(s.faulty and s.flying and s.cm is not None and s.cm <= 0
                          for s in states.values())
            if self.policy is FaultPolicy.AT_ONCE or falling or m >= (self.defer_until or 0.0):
                raise SetInterrupted()
        if errs:
            self.check_bound(errs)

    # ------------------------------------------------------------------ contacts and loop
    def contact_done(self, deadline: float, act: ContactAction, before: Mapping[str, int],
                     m: float) -> bool:
        """True once the dock (undock) shows: its event since it was commanded, or the bodies
        in the states; past ``deadline`` (set time) the flight fails safe."""
        kind = EventKind.DOCK if act.kind == "dock" else EventKind.UNDOCK
        since = self.t0 + act.t - 0.5
        if any(ev.kind is kind and set(act.units) <= set(ev.units) and ev.t >= since
               for ev in self.s.events):
            return True
        bodies = {u: st.body for u, st in self.s.transport.states().items()}
        group = [u for u in act.units if u in bodies]
        if act.kind == "dock":
            done = len({bodies[u] for u in group}) == 1
        else:
            old = {before.get(u) for u in group}
            mates = [u for u in bodies if before.get(u) in old and u not in act.units]
            done = not any(bodies[v] == bodies[u] for u in group for v in mates)
        if done:
            return True
        if m >= deadline:
            self.s.record(EventKind.DOCK_FAILED,
                          f"{act.kind} of {', '.join(act.units)} at t = {act.t:.2f} s did not "
                          f"happen within {self.p.contact_timeout_s:g} s", act.units)
            raise FlightAborted(f"{act.kind} of {', '.join(act.units)} did not happen")
        return False

    def run(self, phase: str) -> None:
        """Fly the flight window on one clock, with the contacts; blocks to its end."""
        tr, s = self.s.transport, self.s
        self.table.send_first(tr)
        self.table.start_due(tr, self.t0, tr.time() - self.t0, self.p.start_lead_s,
                             first=self.takeoff_window is None)
        a, b = self.window
        pending = [c for c in self.contacts if c.t < b]
        checks: list[tuple[float, ContactAction, dict[str, int]]] = []
        while True:
            m = tr.time() - self.t0
            if m >= a:
                s.set_progress(phase, sum(1 for t in self.marks if m >= t), len(self.marks))
            while pending and pending[0].t <= m:
                act = pending.pop(0)
                before = {u: st.body for u, st in tr.states().items()}
                (tr.undock if act.kind == "undock" else tr.dock)(list(act.units))
                checks.append((act.t + self.p.contact_timeout_s, act, before))
            checks = [c for c in checks if not self.contact_done(*c, m)]
            self.table.start_due(tr, self.t0, m, self.p.start_lead_s)
            if m >= b - T_EPS:
                break
            nxt = [b, m + self.p.tick_s] + ([pending[0].t] if pending else [])
            s.wait(self.t0 + max(min(nxt), m + 1e-3), on_tick=self.on_tick)
        for c in checks:
            self.contact_done(*c, float("inf"))


def fly_segment(session: Session, tset: Any, *, phase: str, from_ground: bool,
                policy: FaultPolicy, tracking: TrackingWatch | None = None,
                on_clock: Callable[[float], None] | None = None) -> SegmentResult:
    """Fly one validated set on the session (module docstring); blocks to the end of its
    flight window, or until its fault policy ends it.

    Parameters
    ----------
    session : Session
    tset : trajectories.trajectory_set.TrajectorySet
    phase : str
        For the progress lines.
    from_ground : bool
        The set starts on the ground (pre-flight checks, take-off) or hovering.
    policy : FaultPolicy
    tracking : TrackingWatch or None
        The tracking signature, if faults are read from it.
    on_clock : callable or None
        Called with the transport time of set time 0 once the clock has started (the
        take-off command was sent).

    Returns
    -------
    SegmentResult

    Raises
    ------
    FlightAborted
        Refused at pre-flight, or the fail-safe (an event, the tracking bound, a dock that
        did not happen, uploads that did not finish), or a lost link.
    """
    f = _Flight(session, tset, from_ground=from_ground, policy=policy, tracking=tracking)
    if from_ground:
        f.preflight()
    f.preload()
    f.start_clock()
    if on_clock is not None:
        on_clock(f.t0)
    try:
        f.run(phase)
    except SetInterrupted:
        return SegmentResult(False, tuple(f.faults), f.t_detected, f.t0,
                             f.steps_done(session.now() - f.t0), f.table)
    return SegmentResult(True, (), None, f.t0, len(f.steps), f.table)
