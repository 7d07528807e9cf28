"""What a replay shows: the units' positions, faults, docked pieces, CMs and step over time.

:func:`load_track` reads a PLAN.json (its trajectories generated on the fly), a trajectory folder or
a flight's LOG.csv (with the swarm file, and optionally the flight's REPORT.json for the faults and
events in flight) into a :class:`Track`, plain arrays; :func:`frame_at` turns a track and a time
into a :class:`Frame`, which :mod:`flight.replay_draw` draws. Both are pure. Pieces are the
manifest's bodies for a plan or a folder; for a LOG.csv, the units touching a neighbour (within
``DOCK_TOL_M``, the rule the SITL docks by). A piece's CM is
:func:`transformars.cm.controllability_margin` of its cells under the faults known then."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flight.recovery import as_fault
from transformars.errors import SwarmFileError
from transformars.model import UnitType, combine_faults, effective_efficiency

__all__ = ["Track", "Frame", "Piece", "load_track", "track_from_trajectories",
           "track_from_log", "frame_at", "frame_times", "touching_pieces", "DOCK_TOL_M",
           "SAMPLE_HZ"]

DOCK_TOL_M = 0.02
"""Largest deviation from the grid spacing (and in height) of two units counted as docked, m."""

SAMPLE_HZ = 50.0
"""Rate at which trajectories are sampled into a track, Hz (a LOG.csv keeps its own rate)."""


@dataclass(frozen=True)
class Track:
    """Everything a replay draws, over time.

    Attributes
    ----------
    name : str
        Swarm or flight name (the title).
    unit_type : UnitType
    ids : tuple of str
        Unit ids, the column order of ``positions``.
    times : ndarray, shape (K,)
        Sample times, s (flight time: 0 at take-off, or the log's clock), increasing.
    positions : ndarray, shape (K, N, 3)
        World positions of every unit at every sample time, m.
    base_efficiency : dict of str to tuple of float
        Declared per-rotor efficiencies (before any fault).
    faults : tuple of (float, str, object)
        ``(t, unit, fault)``: from time ``t`` (s) the unit's fault is ``fault`` (``"unit"``
        or a tuple of failed rotor indices); declared faults have ``t = -inf``.
    bodies : tuple of (float, float, tuple of tuple of str), or None
        Docked bodies per interval ``(t0, t1, bodies)`` (from a manifest); None when the
        pieces are found from the positions (:func:`touching_pieces`).
    phases : tuple of (float, float, str)
        ``(t0, t1, label)`` of the plan's phases: take-off, each step, landing, recoveries.
    events : tuple of (float, str)
        ``(t, text)`` of the flight's events (dock, undock, fault, ...), in time order.
    n_steps : int or None
        Steps of the plan (None for a log).
    """

    name: str
    unit_type: UnitType
    ids: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    base_efficiency: dict[str, tuple[float, ...]]
    faults: tuple[tuple[float, str, object], ...] = ()
    bodies: tuple[tuple[float, float, tuple[tuple[str, ...], ...]], ...] | None = None
    phases: tuple[tuple[float, float, str], ...] = ()
    events: tuple[tuple[float, str], ...] = ()
    n_steps: int | None = None

    @property
    def t0(self) -> float:
        """First sample time, s."""
        return float(self.times[0])

    @property
    def t1(self) -> float:
        """Last sample time, s."""
        return float(self.times[-1])


@dataclass(frozen=True)
class Piece:
    """One rigid piece at one instant: its units (in track order), grid cells and CM."""

    units: tuple[str, ...]
    cells: tuple[tuple[int, int], ...]
    cm: float


@dataclass(frozen=True)
class Frame:
    """The state of a track at one time.

    Attributes
    ----------
    t : float
        s.
    positions : ndarray, shape (N, 3)
        m, in track order.
    faults : dict of str to object
        Fault of every unit at ``t`` (``"none"``, ``"unit"`` or failed rotor indices).
    pieces : tuple of Piece
    label : str
        The phase (take-off, step k of n, landing, recovery) or, for a log, the step count.
    event : str
        The latest event at or before ``t`` (empty if none).
    """

    t: float
    positions: np.ndarray
    faults: dict[str, object]
    pieces: tuple[Piece, ...]
    label: str
    event: str = ""


def track_from_trajectories(tset: object, *, name: str, unit_type: UnitType,
                            efficiency: Mapping[str, Sequence[float] | None] | None = None,
                            rate_hz: float = SAMPLE_HZ) -> Track:
    """A track of a :class:`trajectories.trajectory_set.TrajectorySet`.

    Parameters
    ----------
    tset : TrajectorySet
        Per-unit trajectories and their manifest (units' faults, steps, bodies).
    name : str
    unit_type : UnitType
    efficiency : mapping, optional
        Declared per-rotor efficiencies per unit (None or missing: all 1).
    rate_hz : float
        Sampling rate, Hz.
    """
    man = tset.manifest
    ids = tuple(tset.trajectories)
    duration = max(float(tr.duration) for tr in tset.trajectories.values())
    times = np.linspace(0.0, duration, max(2, int(np.ceil(duration * rate_hz)) + 1))
    pos = np.stack([np.asarray(tset.trajectories[u].evaluate(times))[..., :3] for u in ids], 1)
    n = unit_type.n_rotors
    eff = dict(efficiency or {})
    base = {u: tuple(eff.get(u) or (1.0,) * n) for u in ids}
    units = man.get("units", {})
    faults = tuple((-np.inf, u, as_fault(units[u].get("fault")))
                   for u in ids if as_fault(units.get(u, {}).get("fault")) != "none")
    bodies = tuple((float(b["t0"]), float(b["t1"]), tuple(tuple(g) for g in b["bodies"]))
                   for b in man.get("bodies", []))
    steps = man.get("steps", [])
    phases = []
    if man.get("takeoff"):
        phases.append((man["takeoff"]["t0"], man["takeoff"]["t1"], "take-off"))
    for s in steps:
        who = ", ".join(s["units"])
        phases.append((s["t0"], s["t1"], f"step {s['index'] + 1} of {len(steps)}: "
                                         f"{s['kind']} ({who})"))
    if man.get("land"):
        phases.append((man["land"]["t0"], man["land"]["t1"], "landing"))
    return Track(name=name, unit_type=unit_type, ids=ids, times=times, positions=pos,
                 base_efficiency=base, faults=faults, bodies=bodies or None,
                 phases=tuple(phases), n_steps=len(steps))


def track_from_log(rows: Sequence[Mapping], swarm: object, report: Mapping | None = None,
                   *, name: str | None = None, log_name: str = "LOG.csv",
                   report_name: str = "REPORT.json") -> Track:
    """A track of a flight's LOG.csv rows (:func:`flight.log.read_log`).

    Parameters
    ----------
    rows : sequence of dict
        ``t, unit, x, y, z`` (s, m) per row; units missing from the swarm file are an error.
    swarm : transformars.model.Swarm
        Unit type, unit ids and declared faults and efficiencies.
    report : dict, optional
        The flight's REPORT.json: its ``faults`` (unit, fault, ``t_fault``) fail units in the
        replay from their time on, its ``events`` and ``recoveries`` are shown as they come.
    name : str, optional
        Title (default the swarm's name).
    log_name, report_name : str
        The files' names for error messages.

    Raises
    ------
    SwarmFileError
        A log with no rows, or with a unit the swarm file does not have.
    """
    ids = tuple(swarm.ids)
    per: dict[str, list] = {u: [] for u in ids}
    for r in rows:
        try:
            u = str(r["unit"])
            row = (float(r["t"]), float(r["x"]), float(r["y"]), float(r["z"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise SwarmFileError(log_name, None, "row", f"not a LOG.csv row ({exc!r}): "
                                 "expected the columns t,unit,x,y,z,...") from None
        if u not in per:
            raise SwarmFileError(log_name, None, "unit",
                                 f"unit {u!r} is not in the swarm file {swarm.path}")
        per[u].append(row)
    if not rows or any(not v for v in per.values()):
        missing = [u for u, v in per.items() if not v]
        raise SwarmFileError(log_name, None, "rows", "no states" if not rows else
                             f"no states of unit(s) {', '.join(missing)}")
    arrays = {u: np.asarray(sorted(v)) for u, v in per.items()}
    times = np.unique(np.concatenate([a[:, 0] for a in arrays.values()]))
    pos = np.stack([np.stack([np.interp(times, a[:, 0], a[:, k]) for k in (1, 2, 3)], -1)
                    for a in (arrays[u] for u in ids)], 1)
    base = {u.id: tuple(u.efficiency) for u in swarm.units}
    faults = [(-np.inf, u.id, u.fault) for u in swarm.units if u.fault != "none"]
    phases, events = [], []
    if report:
        try:
            faults, phases, events = _report_parts(report, faults)
        except (AttributeError, KeyError, TypeError, ValueError) as exc:
            raise SwarmFileError(report_name, None, "report",
                                 f"not a flight report of fly ({exc!r})") from None
    return Track(name=name or swarm.name, unit_type=swarm.unit_type, ids=ids, times=times,
                 positions=pos, base_efficiency=base, faults=tuple(faults), bodies=None,
                 phases=tuple(phases), events=tuple(events), n_steps=None)


def _report_parts(report: Mapping, faults: list) -> tuple[list, list, list]:
    """Faults (``faults`` and the report's), phases and events of a REPORT.json."""
    faults = list(faults)
    # a mission report lists its faults; every report has the fault events
    for f in report.get("faults", []):
        faults.append((float(f.get("t_fault", f.get("t", 0.0))), str(f["unit"]),
                       as_fault(f["fault"])))
    for e in report.get("events", []):
        fault = (e.get("data") or {}).get("fault")
        if e.get("kind") == "fault" and fault is not None:
            faults += [(float(e["t"]), str(u), as_fault(fault)) for u in e.get("units", [])]
    phases = [(float(a), float(b), f"recovery {k + 1}")
              for k, (a, b) in enumerate(report.get("recoveries", []) or [])]
    events = sorted(((float(e["t"]), f"{e.get('kind', '')}: {e.get('detail') or e.get('kind', '')}")
                     for e in report.get("events", [])), key=lambda e: e[0])
    return faults, phases, events


def load_track(path: str | os.PathLike, *, swarm: str | os.PathLike | None = None,
               report: str | os.PathLike | None = None) -> Track:
    """The track of a PLAN.json, a trajectory folder or a LOG.csv.

    Parameters
    ----------
    path : path
        ``*.json`` (a PLAN.json), a folder holding ``manifest.json``, or ``*.csv`` (LOG.csv).
    swarm : path, optional
        The swarm file (needed for a LOG.csv: unit type, ids, declared faults).
    report : path, optional
        The flight's REPORT.json (a LOG.csv's faults and events in flight).

    Raises
    ------
    SwarmFileError
        A missing or malformed input, or a LOG.csv without ``swarm``.
    """
    from transformars.model import BUILTIN_UNIT_TYPES

    p = Path(path)
    if not p.exists():
        raise SwarmFileError(os.fspath(p), None, "<file>", "no such file or directory")
    if p.is_dir():
        from trajectories.trajectory_set import read_trajectory_dir

        tset = read_trajectory_dir(p)
        name = str(tset.manifest.get("unit_type", "mars_quad"))
        ut = BUILTIN_UNIT_TYPES.get(name)
        if swarm is not None:
            from transformars.swarmfile import load_swarm

            sw = load_swarm(swarm)
            ut, eff = sw.unit_type, {u.id: u.efficiency for u in sw.units}
            return track_from_trajectories(tset, name=sw.name, unit_type=ut, efficiency=eff)
        if ut is None:
            raise SwarmFileError(os.fspath(p / "manifest.json"), None, "unit_type",
                                 f"custom unit type {name!r}: give the swarm file (--swarm)")
        return track_from_trajectories(tset, name=p.name, unit_type=ut)
    if p.suffix.lower() == ".csv":
        from flight.log import read_log
        from transformars.swarmfile import load_swarm

        if swarm is None:
            raise SwarmFileError(os.fspath(p), None, "--swarm",
                                 "a LOG.csv holds positions only: give the swarm file it "
                                 "flew (--swarm) for the unit type and the declared faults")
        rep = None
        if report is not None:
            try:
                with open(report, encoding="utf-8") as fh:
                    rep = json.load(fh)
            except (OSError, json.JSONDecodeError) as exc:
                raise SwarmFileError(os.fspath(report), None, "<file>", str(exc)) from None
        try:
            rows = read_log(p)
        except (OSError, ValueError, KeyError) as exc:
            raise SwarmFileError(os.fspath(p), None, "<file>", f"not a LOG.csv: {exc}"
                                 ) from None
        return track_from_log(rows, load_swarm(swarm), rep, log_name=os.fspath(p),
                              report_name=os.fspath(report or "REPORT.json"))
    from trajectories.generate import generate, parse_plan
    from transformars.plan_io import read_plan

    doc = read_plan(p)
    spec = parse_plan(doc, os.fspath(p))
    if spec.unit_type is None:
        raise SwarmFileError(os.fspath(p), None, "unit_type",
                             f"unknown unit type {spec.unit_type_name!r}")
    return track_from_trajectories(generate(doc, source=os.fspath(p)),
                                   name=str(doc.get("swarm", p.stem)), unit_type=spec.unit_type,
                                   efficiency=spec.efficiency)


def touching_pieces(positions: np.ndarray, spacing: float, tol: float = DOCK_TOL_M
                    ) -> list[list[int]]:
    """Indices of the units of each piece of touching units (sorted, first index first).

    Two units touch when their centres are ``spacing`` apart along x or y within ``tol``,
    within ``tol`` on the other axis and in height (m).
    """
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(p)
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    d = np.abs(p[:, None, :] - p[None, :, :])
    along_x = (np.abs(d[..., 0] - spacing) <= tol) & (d[..., 1] <= tol)
    along_y = (np.abs(d[..., 1] - spacing) <= tol) & (d[..., 0] <= tol)
    touch = (along_x | along_y) & (d[..., 2] <= tol)
    for i, j in zip(*np.nonzero(np.triu(touch, 1))):
        parent[root(int(i))] = root(int(j))
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def frame_times(track: Track, *, fps: float, speed: float) -> np.ndarray:
    """Frame times over the whole track, s: ``speed / fps`` apart, the end included.

    Parameters
    ----------
    fps : float
        Frames per second of the video.
    speed : float
        Flight seconds per video second (so ``fps / speed`` frames per flight second).
    """
    if not (fps > 0 and speed > 0):
        raise ValueError(f"fps and speed must be positive, got {fps} and {speed}")
    dt = speed / fps
    n = int(np.floor((track.t1 - track.t0) / dt + 1e-9)) + 1
    times = track.t0 + dt * np.arange(n)
    if track.t1 - times[-1] > 1e-9:
        times = np.append(times, track.t1)
    return times


def _faults_at(track: Track, t: float) -> dict[str, object]:
    out: dict[str, object] = {u: "none" for u in track.ids}
    for tf, u, f in track.faults:
        if tf <= t + 1e-9:
            out[u] = combine_faults(out.get(u, "none"), f)
    return out


def _positions_at(track: Track, t: float) -> np.ndarray:
    k = int(np.searchsorted(track.times, t, side="right"))
    if k <= 0:
        return track.positions[0].copy()
    if k >= len(track.times):
        return track.positions[-1].copy()
    t0, t1 = track.times[k - 1], track.times[k]
    a = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
    return (1 - a) * track.positions[k - 1] + a * track.positions[k]


def _pieces_at(track: Track, t: float, pos: np.ndarray) -> list[list[int]]:
    if track.bodies is None:
        return touching_pieces(pos, track.unit_type.spacing)
    index = {u: i for i, u in enumerate(track.ids)}
    chosen = track.bodies[-1][2] if t >= track.bodies[-1][0] else track.bodies[0][2]
    for t0, t1, bodies in track.bodies:
        if t0 <= t < t1:
            chosen = bodies
            break
    groups = [sorted(index[u] for u in b if u in index) for b in chosen]
    seen = {i for g in groups for i in g}
    groups += [[i] for i in range(len(track.ids)) if i not in seen]
    return sorted(g for g in groups if g)


def frame_at(track: Track, t: float, cache: dict | None = None) -> Frame:
    """The state of ``track`` at time ``t`` (s): positions interpolated between samples.

    ``cache`` (a dict kept across calls) memoises the CM per piece shape and fault set.
    """
    from transformars.cm import controllability_margin

    cache = {} if cache is None else cache
    pos = _positions_at(track, t)
    faults = _faults_at(track, t)
    ut = track.unit_type
    w = ut.spacing
    pieces = []
    for g in _pieces_at(track, t, pos):
        ref = pos[g[0], :2]
        cells = tuple(tuple(int(v) for v in np.rint((pos[i, :2] - ref) / w)) for i in g)
        units = tuple(track.ids[i] for i in g)
        key = (cells, tuple(str(faults[u]) for u in units),
               tuple(track.base_efficiency.get(u) for u in units))
        if key not in cache:
            eff = np.array([effective_efficiency(faults[u], track.base_efficiency.get(u),
                                                 ut.n_rotors) for u in units])
            cache[key] = float(controllability_margin(cells, eff, ut))
        pieces.append(Piece(units, cells, cache[key]))
    label = ""
    for t0, t1, text in track.phases:
        if t0 <= t <= t1:
            label = text
    if track.n_steps is not None and not label:
        done = sum(1 for t0, t1, text in track.phases if text.startswith("step") and t1 <= t)
        label = f"hover, {done} of {track.n_steps} steps done"
    event = ""
    docks = 0
    for te, text in track.events:
        if te <= t:
            event = text
            docks += text.startswith("dock:")
    if track.n_steps is None and track.events:
        label = (label + "; " if label else "") + f"{docks} docks so far"
    return Frame(float(t), pos, faults, tuple(pieces), label, event)
