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
import os
from collections.abc import Mapping
from dataclasses import asdict
from typing import Any

from transformars.errors import SwarmFileError
from transformars.model import Swarm

__all__ = ["FORMAT", "REQUIRED_KEYS", "PlanFileError", "plan_document", "write_plan",
           "read_plan", "dumps_plan", "validate_document"]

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
    return {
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


def validate_document(doc: Any, path: str = "<plan>") -> None:
    """Raise :class:`PlanFileError` naming the first missing or malformed key."""
    if not isinstance(doc, Mapping):
        raise PlanFileError(path, "<root>", "a plan is a JSON object")
    for key in REQUIRED_KEYS:
        if key not in doc:
            raise PlanFileError(path, key, "missing")
    if not isinstance(doc["units"], Mapping) or not doc["units"]:
        raise PlanFileError(path, "units", "must be a non-empty object of unit ids")
    for uid, u in doc["units"].items():
        if not isinstance(u, Mapping) or "cell" not in u:
            raise PlanFileError(path, f"units.{uid}.cell", "missing")
        if not _is_cell(u["cell"]):
            raise PlanFileError(path, f"units.{uid}.cell", "must be [i, j] integers")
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
            if st[key] is not None and not isinstance(st[key], (int, float)):
                raise PlanFileError(path, f"{where}.{key}", "must be a number or null")
    if not isinstance(doc["metrics"], Mapping):
        raise PlanFileError(path, "metrics", "must be an object")
    for key in ("steps", "min_cm", "mean_cm", "path_length"):
        if key not in doc["metrics"]:
            raise PlanFileError(path, f"metrics.{key}", "missing")
    if not isinstance(doc["spacing"], (int, float)) or doc["spacing"] <= 0:
        raise PlanFileError(path, "spacing", "must be a positive number")
    if not isinstance(doc["origin"], list) or len(doc["origin"]) != 3:
        raise PlanFileError(path, "origin", "must be [x, y, z]")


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
    p = os.fspath(path)
    try:
        with open(p, encoding="utf-8") as fh:
            doc = json.load(fh)
    except OSError as exc:
        raise PlanFileError(p, "<file>", f"cannot be read ({exc.strerror})") from None
    except json.JSONDecodeError as exc:
        raise PlanFileError(p, "<json>", f"not JSON: {exc.msg} at line {exc.lineno}") from None
    validate_document(doc, p)
    return doc

