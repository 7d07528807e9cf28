"""The dry run: every check a trajectory set must pass before it goes near hardware.

:func:`validate` evaluates the pieces themselves (not the generator's bookkeeping) and reports,
per check, whether it holds, its worst value and where (unit, time):

- ``velocity``, ``acceleration``, ``jerk``: per-axis maxima against the limits (each piece
  sampled at 33 points of its local time, ends included; refitted pieces above 3rd order also
  at the roots of the next derivative, so their extrema are exact);
- ``continuity``: position, velocity and acceleration gaps at every joint;
- ``start``: every unit on the ground at its initial cell, at rest, at t = 0 (hovering at
  ``altitude`` over it when the manifest has no take-off: a set flown from the air);
- ``clock``: every trajectory ends when the landing ends;
- ``rigidity``: units of one body keep their offsets;
- ``stillness``: a unit that is not moving (take-off, landing, its own steps) holds its pose;
- ``separation``: outside the contact windows no two units of different bodies come closer
  than ``spacing + clearance`` (centre to centre, horizontal plane);
- ``contact``: even inside the windows no two units of different bodies come closer than
  ``spacing`` (less 1 mm): docking touches, it does not overlap;
- ``downwash``: no unit flies more than 5 cm above another within ``spacing + clearance``;
- ``geofence``: every position inside the fence, when the plan has one;
- ``memory``: every upload of the manifest's table fits its part of the trajectory memory
  and holds the pieces it says it holds;
- ``final_positions``: before landing every unit hovers over its target cell, and it lands
  there (a set that ends in the air: it hovers there at its end, displaced by the manifest's
  ``displacement`` for mission legs);
- ``plan_verified``: the plan did not fail its verification (a baseline's plan may have, and
  must not be flown);
- ``plan`` (with a plan document): the steps and the target are the plan's.

Positions are sampled at ``rate_hz`` (50 Hz by default: 1 cm between samples at 0.5 m/s, so a
smooth closest approach is missed by less than 0.1 mm; the generator keeps 5 mm beyond the
separation on its free legs), plus every contact window's ends.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from trajectories.pieces import PiecewisePolynomial, _horner, derivative_coeffs
from trajectories.poly4d import PIECE_BYTES
from trajectories.trajectory_set import TrajectorySet
from trajectories.uploads import MEMORY_BYTES, split_uploads
from transformars.errors import SwarmFileError
from transformars.model import Swarm

__all__ = ["Check", "ValidationReport", "validate", "validate_directory", "recompute_plan",
           "swarm_check", "DOWNWASH_DZ"]

DOWNWASH_DZ = 0.05
"""Largest height difference (m) of two units closer than spacing + clearance."""

_REQUIRED = ("spacing", "origin", "clearance", "altitude", "limits", "takeoff", "land",
             "steps", "contact_windows", "bodies", "initial", "target")
_POS_TOL = 1e-6
_VEL_TOL = 1e-5
_ACC_TOL = 1e-4
_FINAL_TOL = 1e-3
_STILL_TOL = 1e-6


@dataclass(frozen=True)
class Check:
    """The outcome of one check.

    Attributes
    ----------
    name : str
    ok : bool
    worst : float or None
        The worst value found (its unit in ``detail``), None when nothing was measured.
    where_unit : str or None
        Unit (or ``"a/b"`` pair) where the worst value happened.
    where_time : float or None
        Time of it, s on the trajectory clock.
    detail : str
        One line: the value with its unit and the bound.
    """

    name: str
    ok: bool
    worst: float | None
    where_unit: str | None
    where_time: float | None
    detail: str


@dataclass(frozen=True)
class ValidationReport:
    """All checks of one dry run.

    Attributes
    ----------
    ok : bool
        True when every check holds.
    checks : tuple of Check
    """

    ok: bool
    checks: tuple[Check, ...]

    def check(self, name: str) -> Check:
        """The check called ``name`` (KeyError if absent)."""
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the checks that do not hold."""
        return tuple(c.name for c in self.checks if not c.ok)

    def format(self) -> str:
        """A table, one line a check, for the terminal."""
        lines = []
        for c in self.checks:
            where = ""
            if c.where_unit is not None:
                where = f" at {c.where_unit}"
            if c.where_time is not None:
                where += f", t = {c.where_time:.3f} s"
            lines.append(f"{'ok  ' if c.ok else 'FAIL'}  {c.name:<16} {c.detail}{where}")
        lines.append("all checks pass" if self.ok else f"FAILED: {', '.join(self.failed)}")
        return "\n".join(lines)


def _limits(tset: TrajectorySet, plan_doc: Mapping | None, swarm: Swarm | None = None) -> dict:
    lim = dict(tset.manifest.get("limits", {}))
    if swarm is not None:  # the swarm file's limits, never the plan's or the manifest's claims
        f = swarm.flight
        return {"max_velocity": f.max_velocity, "max_acceleration": f.max_acceleration,
                "max_jerk": f.max_jerk}
    if plan_doc is not None:
        fl = plan_doc.get("flight", {})
        for k in ("max_velocity", "max_acceleration", "max_jerk"):
            if k in fl:
                lim[k] = float(fl[k])
    return lim


def _limit_checks(trajs: Mapping[str, PiecewisePolynomial], lim: Mapping) -> list[Check]:
    out = []
    frac = np.linspace(0.0, 1.0, 33)
    for d, (name, key, unit) in enumerate(
            (("velocity", "max_velocity", "m/s"), ("acceleration", "max_acceleration", "m/s^2"),
             ("jerk", "max_jerk", "m/s^3")), start=1):
        bound = float(lim[key])
        worst, wu, wt = -1.0, None, None
        for u, tr in trajs.items():
            c = derivative_coeffs(tr.coeff_array, d)
            tau = tr.durations[:, None] * frac[None, :]
            vals = np.abs(_horner(c[:, None, :, :], tau)[..., :3])  # (P, 33, 3)
            k = int(np.argmax(vals))
            p, s, _ = np.unravel_index(k, vals.shape)
            v = float(vals.reshape(-1)[k])
            if v > worst:
                worst, wu, wt = v, u, float(tr.start_times[p] + tau[p, s])
            # exact extrema of the higher-order (refitted) pieces: roots of the next derivative
            high = np.nonzero(np.abs(tr.coeff_array[:, :3, 4:]).max(axis=(1, 2)) > 0)[0]
            cn = derivative_coeffs(tr.coeff_array, d + 1)
            for q in high:
                for a in range(3):
                    r = np.polynomial.polynomial.polyroots(np.trim_zeros(cn[q, a], "b")) \
                        if np.any(cn[q, a]) else np.array([])
                    r = r.real[(np.abs(r.imag) < 1e-9) & (r.real > 0)
                               & (r.real < tr.durations[q])]
                    if len(r) == 0:
                        continue
                    ext = np.abs(np.polynomial.polynomial.polyval(r, c[q, a]))
                    if ext.max() > worst:
                        worst, wu = float(ext.max()), u
                        wt = float(tr.start_times[q] + r[int(np.argmax(ext))])
        ok = worst <= bound * (1.0 + 1e-6) + 1e-9
        out.append(Check(name, ok, worst, wu, wt,
                         f"max |{name[0]}| {worst:.4f} {unit} per axis (limit {bound:g})"))
    return out


def _continuity(trajs: Mapping[str, PiecewisePolynomial]) -> Check:
    tols = ((_POS_TOL, "position", "m"), (_VEL_TOL, "velocity", "m/s"),
            (_ACC_TOL, "acceleration", "m/s^2"))
    worst, ratio, wu, wt, kind, units = 0.0, -1.0, None, None, "position", "m"
    for u, tr in trajs.items():
        g = np.abs(tr.joints()[..., :3])  # (P-1, 3 derivatives, 3 axes)
        if len(g) == 0:
            continue
        for d, (tol, nm, un) in enumerate(tols):
            gd = g[:, d, :].max(axis=1)
            k = int(np.argmax(gd))
            if gd[k] / tol > ratio:
                ratio, worst, wu, kind, units = gd[k] / tol, float(gd[k]), u, nm, un
                wt = float(tr.start_times[k + 1])
    ok = ratio <= 1.0
    return Check("continuity", ok, worst, wu, wt,
                 f"largest joint gap {worst:.2e} {units} in {kind} (tolerance "
                 f"{_POS_TOL:g} m, {_VEL_TOL:g} m/s, {_ACC_TOL:g} m/s^2)")


def _cell_xy(m: Mapping, cell: Sequence[int]) -> np.ndarray:
    o = m["origin"]
    w = float(m["spacing"])
    return np.array([o[0] + cell[0] * w, o[1] + cell[1] * w])


def _moving_intervals(m: Mapping, uid: str) -> list[tuple[float, float]]:
    iv = [(m[k]["t0"], m[k]["t1"]) for k in ("takeoff", "land") if m.get(k) is not None]
    iv += [(s["t0"], s["t1"]) for s in m["steps"] if uid in s["units"]]
    if m.get("displacement") is not None:  # mission legs: the whole assembly moves
        iv.append((0.0, float(m["duration"])))
    return sorted(iv)


def _end_time(m: Mapping) -> float:
    """End of the set: the landing's end, or the duration of a set that ends in the air."""
    if m.get("land") is not None:
        return float(m["land"]["t1"])
    return float(m["duration"])


def validate(tset: TrajectorySet, plan_doc: Mapping | None = None, *, rate_hz: float = 50.0,
             memory_bytes: int | None = None, halves: int | None = None,
             swarm: Swarm | None = None) -> ValidationReport:
    """Dry-run a trajectory set.

    Parameters
    ----------
    tset : TrajectorySet
        Trajectories and manifest (as generated, or read from a directory).
    plan_doc : mapping, optional
        The PLAN.json document: its limits and target take precedence over the manifest's,
        and its steps must be the manifest's.
    rate_hz : float
        Sampling rate of the position checks, Hz.
    memory_bytes, halves : int, optional
        Trajectory memory to check the uploads against (default: the manifest's, else 4096
        bytes in 2 halves).
    swarm : Swarm, optional
        The swarm file the plan was made from: the limits and the geofence are its own (not
        the plan's or the manifest's), and the ``swarm`` check compares the plan and the
        manifest with it (unit type, origin, cells, faults, limits, fence).

    Returns
    -------
    ValidationReport

    Raises
    ------
    SwarmFileError
        When the manifest lacks a key the checks need.
    """
    m = tset.manifest
    missing = [k for k in _REQUIRED if k not in m]
    if missing:
        raise SwarmFileError("manifest", None, missing[0], "missing from the manifest")
    trajs = tset.trajectories
    ids = list(trajs)
    n = len(ids)
    index = {u: k for k, u in enumerate(ids)}
    checks: list[Check] = []
    lim = _limits(tset, plan_doc, swarm)
    checks += _limit_checks(trajs, lim)
    checks.append(_continuity(trajs))

    w = float(m["spacing"])
    R = w + float(m["clearance"])
    ground = float(m.get("ground_z", m["origin"][2]))
    hover = float(m["altitude"])
    t_end = _end_time(m)
    start_z = ground if m.get("takeoff") is not None else hover

    # start and clock
    worst, wu = 0.0, None
    for u in ids:
        want = np.array([*_cell_xy(m, m["initial"][u]), start_z])
        p0 = trajs[u].evaluate(0.0)[:3]
        v0 = np.abs(trajs[u].evaluate(0.0, 1)[:3]).max()
        e = max(float(np.linalg.norm(p0 - want)), float(v0))
        if e > worst or wu is None:
            worst, wu = e, u
    where = "on the ground" if m.get("takeoff") is not None else "hovering"
    checks.append(Check("start", worst <= _FINAL_TOL, worst, wu, 0.0,
                        f"largest distance from the initial cell {where} {worst:.2e} m"))
    diffs = {u: abs(trajs[u].duration - t_end) for u in ids}
    u = max(diffs, key=diffs.get)
    checks.append(Check("clock", diffs[u] <= 1e-6, diffs[u], u, trajs[u].duration,
                        f"largest end-time difference from the landing end {diffs[u]:.2e} s"))

    # sampled positions
    times = np.arange(0.0, t_end, 1.0 / rate_hz)
    extra = [t_end] + [x for wd in m.get("contact_windows", []) for x in (wd["t0"], wd["t1"])]
    times = np.unique(np.concatenate([times, np.asarray(extra, dtype=float)]))
    P = np.stack([trajs[u].evaluate(times)[:, :3] for u in ids], axis=1)  # (T, n, 3)

    # rigidity and separation per bodies interval
    rig = (0.0, None, None)
    sep = (np.inf, None, None)
    con = (np.inf, None, None)
    dwn = (0.0, None, None)
    windows = m["contact_windows"]
    covered = np.zeros(len(times), dtype=bool)
    for iv in m["bodies"]:
        inside = (times >= iv["t0"] - 1e-9) & (times <= iv["t1"] + 1e-9)
        covered |= inside
        sel = np.nonzero(inside)[0]
        if len(sel) == 0:
            continue
        ts = times[sel]
        Pi = P[sel]
        label = np.full(n, -1)
        for b, body in enumerate(iv["bodies"]):
            for uid in body:
                if uid in index:
                    label[index[uid]] = b
            members = [index[uid] for uid in body if uid in index]
            if len(members) > 1:
                rel = Pi[:, members, :] - Pi[:, members[:1], :]
                dev = np.linalg.norm(rel - rel[:1], axis=2)
                k = np.unravel_index(int(np.argmax(dev)), dev.shape)
                if dev[k] > rig[0]:
                    rig = (float(dev[k]), ids[members[k[1]]], float(ts[k[0]]))
        moving = np.ptp(Pi, axis=0).max(axis=1) > 1e-9
        ia, ja = np.triu_indices(n, 1)
        for dyn in (True, False):
            pm = (moving[ia] | moving[ja]) == dyn
            if not pm.any():
                continue
            ii, jj = ia[pm], ja[pm]
            rows = slice(None) if dyn else slice(0, 1)
            d = Pi[rows][:, ii, :] - Pi[rows][:, jj, :]
            dh = np.hypot(d[..., 0], d[..., 1])
            dz = np.abs(d[..., 2])
            near = dh < R
            if near.any():
                dzn = np.where(near, dz, 0.0)
                k = np.unravel_index(int(np.argmax(dzn)), dzn.shape)
                if dzn[k] > dwn[0]:
                    dwn = (float(dzn[k]), f"{ids[ii[k[1]]]}/{ids[jj[k[1]]]}", float(ts[k[0]]))
            diff = label[ii] != label[jj]
            if not diff.any():
                continue
            dh = dh[:, diff]
            ii, jj = ii[diff], jj[diff]
            k = np.unravel_index(int(np.argmin(dh)), dh.shape)
            if dh[k] < con[0]:
                con = (float(dh[k]), f"{ids[ii[k[1]]]}/{ids[jj[k[1]]]}", float(ts[k[0]]))
            exempt = np.zeros(dh.shape, dtype=bool)
            tt = ts[rows]
            for wd in windows:
                tm = (tt >= wd["t0"] - 1e-9) & (tt <= wd["t1"] + 1e-9)
                if not tm.any():
                    continue
                inw = np.zeros(n, dtype=bool)
                inw[[index[x] for x in wd["units"] if x in index]] = True
                exempt |= tm[:, None] & (inw[ii] & inw[jj])[None, :]
            dh_ne = np.where(exempt, np.inf, dh)
            k = np.unravel_index(int(np.argmin(dh_ne)), dh_ne.shape)
            if dh_ne[k] < sep[0]:
                sep = (float(dh_ne[k]), f"{ids[ii[k[1]]]}/{ids[jj[k[1]]]}", float(tt[k[0]]))
    checks.append(Check("rigidity", rig[0] <= _POS_TOL * 10, rig[0], rig[1], rig[2],
                        f"largest change of an offset within a body {rig[0]:.2e} m"))

    # stillness
    still = (0.0, None, None)
    for u in ids:
        k = index[u]
        mv = _moving_intervals(m, u)
        t_prev = 0.0
        spans = []
        for a, b in mv:
            if a > t_prev:
                spans.append((t_prev, a))
            t_prev = max(t_prev, b)
        if t_end > t_prev:
            spans.append((t_prev, t_end))
        for a, b in spans:
            sel = (times >= a + 1e-9) & (times <= b - 1e-9)
            if not sel.any():
                continue
            ref = trajs[u].evaluate(a)[:3]
            dev = np.linalg.norm(P[sel, k, :] - ref, axis=1)
            j = int(np.argmax(dev))
            if dev[j] > still[0]:
                still = (float(dev[j]), u, float(times[sel][j]))
    checks.append(Check("stillness", still[0] <= _STILL_TOL, still[0], still[1], still[2],
                        f"largest drift of a unit that should hold {still[0]:.2e} m"))
    sv = sep[0] if np.isfinite(sep[0]) else None
    if not covered.all():
        t_gap = float(times[np.argmin(covered)])
        checks.append(Check("separation", False, sv, None, t_gap,
                            "the manifest declares no bodies for part of the flight"))
    else:
        checks.append(Check("separation", sv is None or sv >= R - 1e-6, sv, sep[1], sep[2],
                            (f"closest approach of different bodies outside contact windows "
                             f"{sv:.4f} m (at least {R:g} m)") if sv is not None else
                            "no two bodies in the air"))
    cv = con[0] if np.isfinite(con[0]) else None
    checks.append(Check("contact", cv is None or cv >= w - 1e-3, cv, con[1], con[2],
                        (f"closest approach of different bodies {cv:.4f} m (at least "
                         f"{w:g} m, less 1 mm)") if cv is not None else "no two bodies"))
    checks.append(Check("downwash", dwn[0] <= DOWNWASH_DZ, dwn[0], dwn[1], dwn[2],
                        f"largest height difference within {R:g} m horizontally {dwn[0]:.4f} m "
                        f"(at most {DOWNWASH_DZ:g} m)"))

    # geofence
    fence = m.get("geofence") if swarm is None else swarm.flight.geofence
    if fence is not None:
        lo, hi = np.asarray(fence[0], dtype=float), np.asarray(fence[1], dtype=float)
        exc = np.maximum(lo - P, P - hi).max(axis=2)
        k = np.unravel_index(int(np.argmax(exc)), exc.shape)
        ev = max(float(exc[k]), 0.0)
        checks.append(Check("geofence", ev <= 1e-9, ev, ids[k[1]], float(times[k[0]]),
                            f"largest excursion outside the fence {ev:.4f} m"))
    else:
        checks.append(Check("geofence", True, None, None, None, "no geofence declared"))

    checks.append(_memory(tset, memory_bytes, halves))

    # final positions
    target = m["target"]
    if plan_doc is not None and isinstance(plan_doc.get("target"), Mapping):
        target = plan_doc["target"]
    worst, wu, wt = 0.0, None, None
    disp = np.asarray(m.get("displacement") or (0.0, 0.0, 0.0), dtype=float)
    if m.get("land") is not None:
        ends = ((float(m["land"]["t0"]), hover), (t_end, ground))
    else:
        ends = ((t_end, hover + disp[2]),)
    for u in ids:
        if u not in target:
            worst, wu, wt = float("inf"), u, None
            break
        xy = _cell_xy(m, target[u]) + disp[:2]
        for t, z in ends:
            e = float(np.linalg.norm(trajs[u].evaluate(t)[:3] - np.array([*xy, z])))
            if e > worst or wu is None:
                worst, wu, wt = e, u, t
    checks.append(Check("final_positions", worst <= _FINAL_TOL, worst, wu, wt,
                        f"largest distance from the target cell (hovering, landed) {worst:.2e} m"))

    verified = plan_doc.get("verified") if plan_doc is not None else m.get("verified")
    if verified is False:
        why = "; ".join(str(v) for v in (plan_doc or {}).get("violations", [])[:2])
        checks.append(Check("plan_verified", False, None, None, None,
                            "the plan failed its verification" + (f": {why}" if why else "")))
    else:
        checks.append(Check("plan_verified", True, None, None, None,
                            "plan verified" if verified else "no verification status given"))
    if plan_doc is not None:
        checks.append(_plan_check(m, plan_doc))
        checks.append(recompute_plan(plan_doc, swarm))
    if swarm is not None:
        checks.append(swarm_check(m, plan_doc, swarm))
    return ValidationReport(all(c.ok for c in checks), tuple(checks))


def recompute_plan(plan_doc: Mapping, swarm: Swarm | None = None) -> Check:
    """The ``recomputed`` check: the plan's CMs recomputed from the unit type and the faults.

    Every piece of every step is re-simulated (:func:`transformars.verify.verify_plan`) with
    the swarm file's unit type and efficiencies when given (else the plan's, which its loader
    checked against the swarm-file ranges); the plan fails when any piece holding a faulty
    unit loses its margin, when a reported step CM differs, or when it claims ``verified``
    against the recomputation.
    """
    from transformars.verify import verify_plan

    doc = plan_doc
    ut = None
    if swarm is not None:
        ut = swarm.unit_type
        units = {u.id: {**dict(plan_doc["units"].get(u.id, {})),
                        "efficiency": list(u.efficiency), "faulty": bool(u.faulty)}
                 for u in swarm.units}
        doc = {**plan_doc, "units": units,
               "planner": {**(plan_doc.get("planner") or {}), "min_cm": swarm.planner.min_cm}}
    rep = verify_plan(doc, unit_type=ut)
    claimed = plan_doc.get("verified")
    if rep.ok:
        return Check("recomputed", True, rep.min_cm, None, None,
                     "every piece's CM recomputed from the unit type and the faults: "
                     f"lowest {rep.min_cm if rep.min_cm is not None else float('nan'):.4f}")
    why = "; ".join(rep.violations[:2])
    return Check("recomputed", False, rep.min_cm, None, None,
                 ("the plan claims verified, but " if claimed else "") + f"recomputed: {why}")


def _diff(a: object, b: object, tol: float = 1e-9) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) != len(b) or any(_diff(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(
            a, bool) and not isinstance(b, bool):
        return not abs(float(a) - float(b)) <= tol * max(1.0, abs(float(b)))
    return a != b


def swarm_check(manifest: Mapping, plan_doc: Mapping | None, swarm: Swarm) -> Check:
    """The ``swarm`` check: the plan and the manifest say what the swarm file says.

    Compared: the unit type's spacing (and ``unit_type_params``), the origin, the altitude,
    the clearance, the velocity, acceleration and jerk limits, the geofence, every unit's
    initial cell and fault. The first difference fails the check, naming the key.
    """
    f = swarm.flight
    fence = None if f.geofence is None else [list(f.geofence[0]), list(f.geofence[1])]
    ut = swarm.unit_type
    want_limits = {"max_velocity": f.max_velocity, "max_acceleration": f.max_acceleration,
                   "max_jerk": f.max_jerk}
    facts: list[tuple[str, object, object]] = [
        ("manifest.spacing", manifest.get("spacing"), ut.spacing),
        ("manifest.origin", manifest.get("origin"), list(swarm.origin)),
        ("manifest.altitude", manifest.get("altitude"), f.altitude),
        ("manifest.clearance", manifest.get("clearance"), f.clearance),
        ("manifest.limits", [(manifest.get("limits") or {}).get(k) for k in want_limits],
         list(want_limits.values())),
        ("manifest.geofence", manifest.get("geofence"), fence),
        ("manifest.initial", manifest.get("initial"),
         {u.id: list(u.cell) for u in swarm.units}),
    ]
    if plan_doc is not None:
        pf = plan_doc.get("flight") or {}
        facts += [
            ("plan.unit_type", plan_doc.get("unit_type"), ut.name),
            ("plan.spacing", plan_doc.get("spacing"), ut.spacing),
            ("plan.origin", plan_doc.get("origin"), list(swarm.origin)),
            ("plan.flight", [pf.get(k) for k in ("altitude", "clearance", *want_limits)],
             [f.altitude, f.clearance, *want_limits.values()]),
            ("plan.flight.geofence", pf.get("geofence"), fence),
            ("plan.units", {u: (d.get("cell"), d.get("fault")) for u, d in
                            (plan_doc.get("units") or {}).items()},
             {u.id: (list(u.cell), list(u.fault) if isinstance(u.fault, tuple) else u.fault)
              for u in swarm.units}),
        ]
        params = plan_doc.get("unit_type_params")
        if params is not None:
            facts.append(("plan.unit_type_params",
                          [params.get(k) for k in ("mass", "spacing", "arm_length",
                                                    "rotor_angles_deg", "rotor_spins",
                                                    "max_rotor_thrust", "yaw_torque_coeff",
                                                    "gravity")],
                          [ut.mass, ut.spacing, ut.arm_length, list(ut.rotor_angles_deg),
                           list(ut.rotor_spins), ut.max_rotor_thrust, ut.yaw_torque_coeff,
                           ut.gravity]))
    for key, got, want in facts:
        if isinstance(got, Mapping) and isinstance(want, Mapping):
            if set(got) != set(want) or any(_diff(got[k], want[k]) for k in want):
                return Check("swarm", False, None, None, None,
                             f"{key} differs from the swarm file {swarm.path}")
        elif _diff(got, want):
            return Check("swarm", False, None, None, None,
                         f"{key} is {got!r}, the swarm file {swarm.path} says {want!r}")
    return Check("swarm", True, None, None, None,
                 f"plan and manifest agree with the swarm file {swarm.path}")


def _memory(tset: TrajectorySet, memory_bytes: int | None, halves: int | None) -> Check:
    m = tset.manifest
    mem = m.get("memory", {})
    total = int(memory_bytes if memory_bytes is not None else mem.get("bytes", MEMORY_BYTES))
    parts = int(halves if halves is not None else mem.get("halves", 2))
    part = total // parts
    table = m.get("uploads")
    if table is None:
        table = {}
        for u, tr in tset.trajectories.items():
            moves = [(m[k]["t0"], m[k]["t1"]) for k in ("takeoff", "land")
                     if m.get(k) is not None]
            moves += [(s["t0"], s["t1"]) for s in m["steps"]
                      if u in s["units"] and s["t1"] > s["t0"]]
            table[u] = [{"start_time": up.start_time, "end_time": up.end_time,
                         "n_pieces": len(up.pieces), "n_bytes": up.n_bytes,
                         "byte_offset": up.byte_offset}
                        for a, b in moves for up in split_uploads(tr, a, b, memory_bytes=total,
                                                                  halves=parts)]
    worst, wu, wt, problem = 0.0, None, None, ""
    ok = True
    for u, ups in table.items():
        tr = tset.trajectories.get(u)
        for up in ups:
            nb, off = int(up["n_bytes"]), int(up["byte_offset"])
            ratio = nb / part
            issue = ""
            if nb != PIECE_BYTES * int(up["n_pieces"]):
                issue = f"declares {nb} bytes for {up['n_pieces']} pieces"
            elif nb > part:
                issue = f"{nb} bytes exceed a {part}-byte part"
            elif off % part or off + nb > total:
                issue = f"offset {off} + {nb} bytes does not fit one part of {total} bytes"
            elif tr is not None:
                got = len(tr.slice(up["start_time"], up["end_time"]).pieces)
                if got != int(up["n_pieces"]):
                    issue = f"holds {got} pieces, declares {up['n_pieces']}"
            if issue:
                ok = False
                if not problem:
                    problem, wu, wt = issue, u, float(up["start_time"])
            if ratio > worst:
                worst = ratio
                if not problem:
                    wu, wt = u, float(up["start_time"])
    detail = (f"largest upload {worst * part:.0f} bytes of a {part}-byte part"
              + (f"; {problem}" if problem else ""))
    return Check("memory", ok, worst * part, wu, wt, detail)


def _plan_check(m: Mapping, plan_doc: Mapping) -> Check:
    steps = plan_doc.get("steps", [])
    if len(steps) != len(m["steps"]):
        return Check("plan", False, float(len(m["steps"])), None, None,
                     f"{len(m['steps'])} steps flown, the plan has {len(steps)}")
    for k, (a, b) in enumerate(zip(steps, m["steps"])):
        if [str(u) for u in a.get("units", [])] != list(b["units"]) or [
                list(c) for c in a.get("path", [])] != b["path"]:
            return Check("plan", False, float(k), None, b["t0"],
                         f"step {k} flies {b['units']} along {b['path']}, the plan says "
                         f"{a.get('units')} along {a.get('path')}")
    return Check("plan", True, float(len(steps)), None, None,
                 f"{len(steps)} steps as planned")


def validate_directory(directory: str, *, rate_hz: float = 50.0,
                       memory_bytes: int | None = None, swarm_file: str | None = None,
                       ) -> tuple[TrajectorySet, ValidationReport]:
    """Read a trajectory directory and dry-run it as it is on disk: the one check of a folder
    that ``transformars validate DIR`` and ``transformars fly DIR`` both run.

    :func:`validate` against the swarm file the folder came from (``swarm_file``, or the one
    its manifest names, whose SHA-256 must match), plus ``files``, every unit file's bytes
    matching the manifest's sha256 (a set edited after generation, however small the edit,
    fails it).

    Raises
    ------
    SwarmFileError
        When the directory cannot be read, names no swarm file, or its swarm file changed
        since (SHA-256) or is malformed.
    """
    from trajectories._inputs import source_swarm
    from trajectories.trajectory_set import file_digest_problems, read_trajectory_dir

    tset = read_trajectory_dir(directory)
    swarm = source_swarm(swarm_file, tset.manifest, directory)
    rep = validate(tset, None, rate_hz=rate_hz, memory_bytes=memory_bytes, swarm=swarm)
    problems = file_digest_problems(directory)
    files = Check("files", not problems, float(len(problems)), None, None,
                  "; ".join(problems) if problems
                  else f"{len(tset.trajectories)} unit files as generated (sha256)")
    return tset, ValidationReport(rep.ok and not problems, (files, *rep.checks))
