"""PLAN.json: the plan as a document other stages read (format ``transformars-plan/1``).

Keys (see docs/planner.md for the full reference):

``format``, ``method``, ``verified``, ``violations``, ``swarm``, ``unit_type``,
``unit_type_params``, ``spacing``, ``origin``, ``flight``, ``planner``, ``ids``, ``units``,
``requested_target``, ``target``, ``initial_cm``, ``target_cm``, ``vmcs``, ``steps``,
``metrics``.

Floats are rounded to 10 decimals so that the same input gives the same bytes.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

from transformars.errors import SwarmFileError
from transformars.model import Swarm

__all__ = ["FORMAT", "REQUIRED_KEYS", "MAX_PLAN_BYTES", "PlanFileError", "plan_document",
           "write_plan", "read_plan", "dumps_plan", "validate_document", "loads_json_strict"]

MAX_PLAN_BYTES = 16 * 1024 * 1024
"""Largest PLAN.json read, bytes (a 50-unit plan is about 100 KiB)."""

FORMAT = "transformars-plan/1"
"""Value of the ``format`` key."""

REQUIRED_KEYS: tuple[str, ...] = (
    "method", "verified", "unit_type", "spacing", "origin", "flight", "units", "target",
    "initial_cm", "target_cm", "steps", "metrics",
)
"""Keys every PLAN.json holds (the issue's minimum)."""

_STEP_KEYS = ("kind", "units", "path", "transit_cm", "cm")
_KINDS = ("vmcs", "clearance", "transfer", "assembly")


class PlanFileError(SwarmFileError):
    """A PLAN.json file is malformed; names the file and the key (exit status 2)."""

    def __init__(self, path: str, key: str, message: str) -> None:
        super().__init__(path, None, key, message)


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 10)


def _fault(fault: object) -> object:
    return list(fault) if isinstance(fault, tuple) else fault


def plan_document(swarm: Swarm, plan: Any) -> dict:
    """The PLAN.json content of a plan made for ``swarm``.

    Parameters
    ----------
    swarm : Swarm
        The swarm the plan was made for (its ids must be the plan's).
    plan : transformars.planner.Plan

    Returns
    -------
    dict
        Plain JSON data; :func:`write_plan` stores it.
    """
    if tuple(swarm.ids) != tuple(plan.ids):
        raise ValueError("the plan was not made for this swarm (unit ids differ)")
    ut = plan.unit_type
    flight = asdict(swarm.flight)
    if flight.get("geofence") is not None:
        flight["geofence"] = [list(p) for p in flight["geofence"]]
    units = {}
    for k, u in enumerate(swarm.units):
        entry = {"cell": list(plan.initial_cells[k]), "fault": _fault(u.fault),
                 "faulty": bool(plan.faulty[k]),
                 "efficiency": [_r(e) for e in plan.efficiency[k]]}
        if u.uri is not None:
            entry["uri"] = u.uri
        units[u.id] = entry
    steps = []
    for s in plan.steps:
        steps.append({"kind": s.kind, "units": list(s.units), "path": [list(c) for c in s.path],
                      "path_length": s.path_length, "transit_cm": _r(s.transit_cm),
                      "cm": _r(s.cm)})
    m = plan.metrics
    planner = {"c1": plan.params.c1, "c2": plan.params.c2, "min_cm": plan.params.min_cm,
               "clearance_rule": plan.clearance_rule, "vmcs_choice": plan.vmcs_choice}
    fence = getattr(plan, "geofence", None)
    if fence is not None:
        planner["geofence_margin"] = _r(fence.margin)
    from transformars.swarmfile import swarm_file_reference

    doc: dict[str, Any] = {
        "format": FORMAT,
        "method": plan.method,
        "verified": bool(plan.verified),
        "violations": list(plan.violations),
        "swarm": swarm.name,
        "unit_type": ut.name,
        "unit_type_params": {
            "name": ut.name, "mass": ut.mass, "spacing": ut.spacing,
            "arm_length": ut.arm_length, "rotor_angles_deg": list(ut.rotor_angles_deg),
            "rotor_spins": list(ut.rotor_spins), "max_rotor_thrust": ut.max_rotor_thrust,
            "yaw_torque_coeff": ut.yaw_torque_coeff, "gravity": ut.gravity,
            "inertia": None if ut.inertia is None else list(ut.inertia),
            "motor_time_constant": ut.motor_time_constant,
        },
        "spacing": ut.spacing,
        "origin": list(swarm.origin),
        "flight": flight,
        "planner": planner,
        "ids": list(plan.ids),
        "units": units,
        "requested_target": {i: list(c) for i, c in zip(plan.ids, plan.requested_target)},
        "target": {i: list(c) for i, c in zip(plan.ids, plan.target)},
        "initial_cm": _r(plan.initial_cm),
        "target_cm": _r(plan.target_cm),
        "vmcs": [{"faulty": v.faulty, "units": list(v.units), "cm": _r(v.cm)}
                 for v in plan.vmcs],
        "steps": steps,
        "metrics": {"steps": m["steps"], "min_cm": _r(m["min_cm"]),
                    "mean_cm": _r(m["mean_cm"]), "path_length": m["path_length"],
                    "mean_cm_all_states": _r(m["mean_cm_all_states"]),
                    "operations": m["operations"]},
    }
    ref = None if swarm.path.startswith("<") else swarm_file_reference(swarm.path)
    if ref is not None:
        doc["swarm_file"] = ref  # the dry run checks limits and geofence against it
    return doc


def dumps_plan(doc: Mapping[str, Any]) -> str:
    """The document as JSON text (2-space indent, trailing newline, key order kept)."""
    return json.dumps(doc, indent=2) + "\n"


def write_plan(path: str | os.PathLike, doc: Mapping[str, Any]) -> None:
    """Write a PLAN.json document (validated first; nothing is written if it is bad)."""
    validate_document(doc, str(path))
    text = dumps_plan(doc)
    tmp = f"{os.fspath(path)}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_document(doc: Any, path: str = "<plan>") -> None:
    """Raise :class:`PlanFileError` naming the first missing or malformed key.

    Checked: the keys, unit ids (plain names, :func:`transformars.swarmfile.check_id`),
    cells, efficiencies (one per rotor, 0..1), faults, the unit type (built-in, or
    ``unit_type_params`` inside the ranges of a swarm file), finite numbers everywhere
    (CMs, spacing, origin), the flight limits and geofence within the swarm-file ranges,
    the steps.
    """
    from transformars.model import BUILTIN_UNIT_TYPES, UnitType
    from transformars.swarmfile import RANGES, check_id, unit_type_problems

    if not isinstance(doc, Mapping):
        raise PlanFileError(path, "<root>", "a plan is a JSON object")
    for key in REQUIRED_KEYS:
        if key not in doc:
            raise PlanFileError(path, key, "missing")
    if not isinstance(doc["verified"], bool):
        raise PlanFileError(path, "verified", "must be true or false")
    if not isinstance(doc["unit_type"], str):
        raise PlanFileError(path, "unit_type", "must be text")
    params = doc.get("unit_type_params")
    if params is not None:
        if not isinstance(params, Mapping):
            raise PlanFileError(path, "unit_type_params", "must be an object")
        try:
            ut = UnitType(
                name=str(params["name"]), mass=params["mass"], spacing=params["spacing"],
                arm_length=params["arm_length"],
                rotor_angles_deg=tuple(params["rotor_angles_deg"]),
                rotor_spins=tuple(params["rotor_spins"]),
                max_rotor_thrust=params["max_rotor_thrust"],
                yaw_torque_coeff=params["yaw_torque_coeff"],
                gravity=params.get("gravity", 9.8))
        except (KeyError, TypeError) as exc:
            raise PlanFileError(path, "unit_type_params", f"incomplete or malformed ({exc})"
                                ) from None
        for field, problem in unit_type_problems(ut):
            raise PlanFileError(path, f"unit_type_params.{field}", problem)
        if ut.name != doc["unit_type"]:
            raise PlanFileError(path, "unit_type_params.name", "differs from unit_type")
    elif doc["unit_type"] not in BUILTIN_UNIT_TYPES:
        raise PlanFileError(path, "unit_type", f"unknown unit type {str(doc['unit_type'])!r} "
                                               "and no unit_type_params")
    else:
        ut = BUILTIN_UNIT_TYPES[doc["unit_type"]]
    if not isinstance(doc["units"], Mapping) or not doc["units"]:
        raise PlanFileError(path, "units", "must be a non-empty object of unit ids")
    for uid, u in doc["units"].items():
        bad_id = check_id(uid)
        if bad_id:
            raise PlanFileError(path, "units", bad_id)
        if not isinstance(u, Mapping) or "cell" not in u:
            raise PlanFileError(path, f"units.{uid}.cell", "missing")
        if not _is_cell(u["cell"]):
            raise PlanFileError(path, f"units.{uid}.cell", "must be [i, j] integers")
        eff = u.get("efficiency")
        if eff is not None and not (
                isinstance(eff, list) and len(eff) == ut.n_rotors
                and all(_finite(e) and 0.0 <= e <= 1.0 for e in eff)):
            raise PlanFileError(path, f"units.{uid}.efficiency",
                                f"must be {ut.n_rotors} numbers in 0..1")
        fault = u.get("fault", "none")
        if not (fault in ("none", "unit") or (
                isinstance(fault, list) and all(
                    isinstance(r, int) and not isinstance(r, bool) and 0 <= r < ut.n_rotors
                    for r in fault) and len(set(fault)) == len(fault))):
            raise PlanFileError(path, f"units.{uid}.fault",
                                f"must be none, unit or rotor indices 0..{ut.n_rotors - 1}")
    if "ids" in doc and doc["ids"] != list(doc["units"]):
        raise PlanFileError(path, "ids", "must list the ids of units, in order")
    if not isinstance(doc["target"], Mapping):
        raise PlanFileError(path, "target", "must be an object of unit id -> [i, j]")
    for uid in doc["units"]:
        if uid not in doc["target"] or not _is_cell(doc["target"][uid]):
            raise PlanFileError(path, f"target.{uid}", "missing or not [i, j] integers")
    if not isinstance(doc["steps"], list):
        raise PlanFileError(path, "steps", "must be a list")
    for s, st in enumerate(doc["steps"]):
        where = f"steps[{s}]"
        if not isinstance(st, Mapping):
            raise PlanFileError(path, where, "must be an object")
        for key in _STEP_KEYS:
            if key not in st:
                raise PlanFileError(path, f"{where}.{key}", "missing")
        if st["kind"] not in _KINDS:
            raise PlanFileError(path, f"{where}.kind", f"must be one of {', '.join(_KINDS)}")
        if not isinstance(st["units"], list) or not st["units"] or any(
                u not in doc["units"] for u in st["units"]):
            raise PlanFileError(path, f"{where}.units", "must list known unit ids")
        if not isinstance(st["path"], list) or not st["path"] or not all(
                _is_cell(c) for c in st["path"]):
            raise PlanFileError(path, f"{where}.path", "must be a non-empty list of [i, j]")
        for key in ("transit_cm", "cm"):
            if st[key] is not None and not _finite(st[key]):
                raise PlanFileError(path, f"{where}.{key}", "must be a finite number or null")
    if not isinstance(doc["metrics"], Mapping):
        raise PlanFileError(path, "metrics", "must be an object")
    for key in ("steps", "min_cm", "mean_cm", "path_length"):
        if key not in doc["metrics"]:
            raise PlanFileError(path, f"metrics.{key}", "missing")
    for key in ("initial_cm", "target_cm"):
        if doc[key] is not None and not _finite(doc[key]):
            raise PlanFileError(path, key, "must be a finite number or null")
    if not _finite(doc["spacing"]) or RANGES["spacing"].problem(float(doc["spacing"])):
        raise PlanFileError(path, "spacing", "must be a number in "
                                             f"{RANGES['spacing'].lo}..{RANGES['spacing'].hi} m")
    if abs(float(doc["spacing"]) - ut.spacing) > 1e-9:
        raise PlanFileError(path, "spacing", "differs from the unit type's spacing")
    coord = RANGES["coordinate"]
    if not isinstance(doc["origin"], list) or len(doc["origin"]) != 3 or not all(
            _finite(v) and not coord.problem(float(v)) for v in doc["origin"]):
        raise PlanFileError(path, "origin", f"must be [x, y, z], each in {coord.lo:g}.."
                                            f"{coord.hi:g} m")
    flight = doc["flight"]
    if not isinstance(flight, Mapping):
        raise PlanFileError(path, "flight", "must be an object")
    for key in ("altitude", "max_velocity", "max_acceleration", "max_jerk", "clearance"):
        if key in flight:
            v = flight[key]
            problem = RANGES[key].problem(float(v)) if _finite(v) else "must be a number"
            if problem:
                raise PlanFileError(path, f"flight.{key}", problem)
    fence = flight.get("geofence")
    if fence is not None and not (
            isinstance(fence, list) and len(fence) == 2
            and all(isinstance(c, list) and len(c) == 3 and all(
                _finite(v) and not coord.problem(float(v)) for v in c) for c in fence)
            and all(a < b for a, b in zip(fence[0], fence[1]))):
        raise PlanFileError(path, "flight.geofence", "must be [[xmin, ymin, zmin], [xmax, ymax, "
                                                     "zmax]] with min < max, finite")


def _is_cell(c: Any) -> bool:
    return (isinstance(c, list) and len(c) == 2
            and all(isinstance(v, int) and not isinstance(v, bool) for v in c))


def read_plan(path: str | os.PathLike) -> dict:
    """Read and validate a PLAN.json file.

    Raises
    ------
    PlanFileError
        When the file cannot be read, is not JSON, or a key is missing or malformed; the
        message names the file and the key.
    """
    from transformars.swarmfile import read_regular_file

    p = os.fspath(path)
    try:
        data = read_regular_file(p, MAX_PLAN_BYTES)
    except OSError as exc:
        raise PlanFileError(p, "<file>", f"cannot be read ({exc.strerror})") from None
    except ValueError as exc:
        raise PlanFileError(p, "<file>", str(exc)) from None
    doc = loads_json_strict(data, p)
    validate_document(doc, p)
    return doc


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number JSON allows")


def loads_json_strict(data: bytes | str, path: str) -> Any:
    """JSON without NaN or Infinity, nested at most a few hundred levels.

    Raises
    ------
    PlanFileError
        Not UTF-8, not JSON (a truncated file, say), NaN/Infinity, or nested too deep.
    """
    try:
        text = data.decode("utf-8") if isinstance(data, bytes) else data
        return json.loads(text, parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise PlanFileError(path, "<json>", "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise PlanFileError(path, "<json>", f"not JSON: {exc.msg} at line {exc.lineno} "
                                            "(truncated or edited?)") from None
    except ValueError as exc:
        raise PlanFileError(path, "<json>", str(exc)) from None
    except RecursionError:
        raise PlanFileError(path, "<json>", "nested too deeply") from None

