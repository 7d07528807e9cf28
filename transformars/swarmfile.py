"""Swarm files: load and validate the YAML description of a MARS.

A swarm file names the unit type, the units (id, grid cell, fault, transport address) and,
optionally, custom unit types, the world origin of the grid, the reconfiguration target, the
planner weights, the flight limits and a mission. See ``docs/swarmfile.md`` for the reference.

The file is parsed with :func:`yaml.compose` (the node API of pyyaml's ``SafeLoader``), so
every value keeps the line it came from: any problem raises
:class:`transformars.errors.SwarmFileError` with the file, the 1-based line of the offending
node and a dotted field path such as ``units[3].cell``, ``flight.max_jerk``,
``unit_types.big.mass`` or ``target.cells[2]`` (list indices are 0-based).

Examples
--------
>>> swarm = loads_swarm('''
... unit_type: mars_quad
... units:
...   - {id: a, cell: [0, 0]}
...   - {id: b, cell: [1, 0], fault: unit}
... ''')
>>> swarm.ids, swarm.unit("b").faulty
(('a', 'b'), True)
"""

from __future__ import annotations

import difflib
import math
import os
import re
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import yaml
from yaml.constructor import SafeConstructor
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from transformars.errors import SwarmFileError
from transformars.grid import components
from transformars.model import (
    BUILTIN_UNIT_TYPES,
    GRAVITY,
    FlightParams,
    MavlinkParams,
    PlannerParams,
    Swarm,
    Unit,
    UnitType,
    effective_efficiency,
)
from transformars.vehicle_links.geodetic import home_problem

__all__ = [
    "load_swarm",
    "loads_swarm",
    "swarm_to_dict",
    "TOP_LEVEL_KEYS",
    "UNIT_KEYS",
    "UNIT_TYPE_KEYS",
    "PLANNER_KEYS",
    "FLIGHT_KEYS",
    "MISSION_KEYS",
    "MISSION_FAULT_KEYS",
    "MAVLINK_KEYS",
    "TARGET_MODES",
    "Range",
    "RANGES",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_NODES",
    "MAX_TEXT_CHARS",
    "MAX_UNITS",
    "MAX_FAULTY_UNITS",
    "MAX_ROTORS",
    "MAX_CELL",
    "MAX_TARGET_DISTANCE",
    "MAX_FREE_UNITS",
    "MAX_WAYPOINTS",
    "MAX_MISSION_FAULTS",
    "ID_PATTERN",
    "check_id",
    "placement_count",
    "unit_type_problems",
    "target_size_problem",
    "read_regular_file",
    "swarm_file_reference",
]

TOP_LEVEL_KEYS: tuple[str, ...] = (
    "name", "unit_type", "unit_types", "origin", "units", "target", "planner", "flight",
    "mission", "mavlink",
)
"""Keys allowed at the top level of a swarm file."""

UNIT_KEYS: tuple[str, ...] = ("id", "cell", "position", "uri", "fault", "efficiency")
"""Keys allowed in one entry of ``units``."""

UNIT_TYPE_KEYS: tuple[str, ...] = (
    "mass", "spacing", "arm_length", "rotor_angles_deg", "rotor_spins", "max_rotor_thrust",
    "yaw_torque_coeff", "gravity", "inertia", "motor_time_constant",
)
"""Keys of a custom unit type; all but ``gravity``, ``inertia`` (Ixx, Iyy, Izz kg m^2) and
``motor_time_constant`` (s) are required."""

PLANNER_KEYS: tuple[str, ...] = ("c1", "c2", "min_cm")
"""Keys of the ``planner`` section."""

FLIGHT_KEYS: tuple[str, ...] = (
    "altitude", "max_velocity", "max_acceleration", "max_jerk", "clearance", "geofence",
)
"""Keys of the ``flight`` section."""

MISSION_KEYS: tuple[str, ...] = ("hover", "waypoints", "speed", "faults")
"""Keys of the ``mission`` section."""

MISSION_FAULT_KEYS: tuple[str, ...] = ("t", "unit", "fault")
"""Keys of one entry of ``mission.faults``."""

MAVLINK_KEYS: tuple[str, ...] = ("home", "signing_key_file")
"""Keys of the ``mavlink`` section."""

TARGET_MODES: tuple[str, ...] = ("same_shape", "free")
"""The scalar forms of ``target`` (the other form is ``{cells: [[i, j], ...]}``)."""

_T_STR = "tag:yaml.org,2002:str"
_T_INT = "tag:yaml.org,2002:int"
_T_FLOAT = "tag:yaml.org,2002:float"
_T_BOOL = "tag:yaml.org,2002:bool"
_T_NULL = "tag:yaml.org,2002:null"


# ------------------------------------------------------------------------------------------
# limits (docs/swarmfile.md, "Limits", gives the reason for each)
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """The closed range ``lo..hi`` a physical quantity of a swarm file must lie in.

    Attributes
    ----------
    lo, hi : float
        Bounds, in ``unit``.
    unit : str
        The SI unit, for messages (empty for a pure number).
    """

    lo: float
    hi: float
    unit: str = ""

    def problem(self, value: float) -> str | None:
        """None when ``value`` is finite and inside, else what is wrong (a sentence fragment)."""
        suffix = f" {self.unit}" if self.unit else ""
        if not math.isfinite(value):
            return f"must be a finite number, got {value}"
        if not self.lo <= value:
            return (f"must be at least {_fmt_num(self.lo)}{suffix} (range "
                    f"{_fmt_num(self.lo)}..{_fmt_num(self.hi)}), got {_fmt_num(value)}")
        if not value <= self.hi:
            return (f"must be at most {_fmt_num(self.hi)}{suffix} (range "
                    f"{_fmt_num(self.lo)}..{_fmt_num(self.hi)}), got {_fmt_num(value)}")
        return None


RANGES: dict[str, Range] = {
    "mass": Range(0.001, 100.0, "kg"),
    "spacing": Range(0.02, 10.0, "m"),
    "arm_length": Range(0.005, 5.0, "m"),
    "rotor_angle": Range(-360.0, 360.0, "deg"),
    "max_rotor_thrust": Range(0.001, 2000.0, "N"),
    "yaw_torque_coeff": Range(1e-4, 1.0, "m"),
    "gravity": Range(0.1, 100.0, "m/s^2"),
    "inertia": Range(1e-7, 1e3, "kg m^2"),
    "motor_time_constant": Range(1e-4, 1.0, "s"),
    "efficiency": Range(0.0, 1.0),
    "coordinate": Range(-1e4, 1e4, "m"),
    "altitude": Range(0.05, 100.0, "m"),
    "max_velocity": Range(0.01, 20.0, "m/s"),
    "max_acceleration": Range(0.01, 50.0, "m/s^2"),
    "max_jerk": Range(0.01, 500.0, "m/s^3"),
    "clearance": Range(0.0, 10.0, "m"),
    "c1": Range(-1e6, 1e6),
    "c2": Range(-1e6, 1e6),
    "min_cm": Range(0.0, 1e6),
    "hover": Range(0.0, 3600.0, "s"),
    "speed": Range(0.01, 20.0, "m/s"),
    "fault_time": Range(0.0, 3600.0, "s"),
}
"""Physical range of every number of a swarm file, by quantity (``coordinate``: origin,
geofence corners and waypoints; ``rotor_angle``: each entry of ``rotor_angles_deg``)."""

MAX_FILE_BYTES = 256 * 1024
"""Largest swarm file read, bytes (a 225-unit file with a comment per unit is about 45 KiB)."""

MAX_DEPTH = 16
"""Deepest nesting of lists and mappings, counted through aliases (the schema needs 6)."""

MAX_NODES = 20_000
"""Most YAML nodes in the document with every alias expanded (a 225-unit file has ~2,000)."""

MAX_TEXT_CHARS = 256
"""Longest scalar (text or number), characters."""

MAX_NUMBER_CHARS = 40
"""Longest number as written, characters (so no integer of thousands of digits is parsed)."""

MAX_UNITS = 225
"""Most units in a swarm: a 15x15, the largest the anytime target search is benchmarked on
(README performance table); ``plan`` beyond a 10x10 is bounded by its time limit."""

MAX_FAULTY_UNITS = 9
"""Most faulty units: a 10x10's dead 3x3 corner block, the largest fault set benchmarked (each
faulty unit needs its own VMCS of normal units)."""

MAX_ROTORS = 12
"""Most rotors of a unit type (a dodecacopter)."""

MAX_CELL = 1000
"""Largest ``|i|`` or ``|j|`` of a grid cell."""

MAX_TARGET_DISTANCE = 20
"""Largest grid distance (cells, per axis) of a target cell from the box of the start cells."""

MAX_FREE_UNITS = 30
"""Most units for ``target: free`` (shape search on top of the placement search)."""

MAX_WAYPOINTS = 100
"""Most mission waypoints."""

MAX_MISSION_FAULTS = 100
"""Most injected mission faults."""

ID_PATTERN = r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}"
"""Unit ids: a name of 1 to 64 letters, digits, ``_``, ``.``, ``-``, not starting with ``.``
or ``-`` (so never a path, ``..`` or an option), used as file names by the trajectory stage."""

_ID_RE = re.compile(ID_PATTERN)


def check_id(uid: str) -> str | None:
    """None when ``uid`` is a valid unit id (:data:`ID_PATTERN`), else what is wrong."""
    if not isinstance(uid, str) or _ID_RE.fullmatch(uid) is None:
        return (f"unit id {str(uid)[:70]!r} is not a plain name (1 to 64 of A-Z a-z 0-9 _ . -, "
                "not starting with . or -)")
    return None


def placement_count(n_cells: int, fault_patterns: Sequence[Sequence[float]]) -> int:
    """Placements of the faulty units on ``n_cells`` cells the target search enumerates.

    Faulty units with identical efficiency patterns are interchangeable:
    ``n! / (n - nf)! / prod(k_g!)`` over the groups ``g`` of identical patterns.
    """
    groups: dict[tuple, int] = {}
    for pat in fault_patterns:
        key = tuple(float(x) for x in pat)
        groups[key] = groups.get(key, 0) + 1
    nf = sum(groups.values())
    if nf > n_cells:
        return 0
    count = math.perm(n_cells, nf)
    for k in groups.values():
        count //= math.factorial(k)
    return count


def unit_type_problems(ut: UnitType) -> list[tuple[str, str]]:
    """(field, problem) for every field of a unit type outside :data:`RANGES`.

    Used for unit types that did not come through this loader (``unit_type_params`` of a
    PLAN.json, say).
    """
    out: list[tuple[str, str]] = []
    for key in ("mass", "spacing", "arm_length", "max_rotor_thrust", "yaw_torque_coeff",
                "gravity"):
        v = getattr(ut, key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            out.append((key, f"expected a number, got {type(v).__name__}"))
            continue
        msg = RANGES[key].problem(float(v))
        if msg:
            out.append((key, msg))
    if not out and not ut.arm_length < ut.spacing / 2:
        out.append(("arm_length", "must be less than half the spacing"))
    angles, spins = ut.rotor_angles_deg, ut.rotor_spins
    if not 1 <= len(angles) <= MAX_ROTORS:
        out.append(("rotor_angles_deg", f"needs 1..{MAX_ROTORS} rotors, got {len(angles)}"))
    for k, a in enumerate(angles):
        if isinstance(a, bool) or not isinstance(a, (int, float)):
            out.append((f"rotor_angles_deg[{k}]", "expected a number"))
        elif RANGES["rotor_angle"].problem(float(a)):
            out.append((f"rotor_angles_deg[{k}]", RANGES["rotor_angle"].problem(float(a))))
    if len(spins) != len(angles) or any(s not in (1, -1) or isinstance(s, bool) for s in spins):
        out.append(("rotor_spins", "needs one spin, +1 or -1, per rotor"))
    return out


def _line(node: Node | None) -> int | None:
    return None if node is None else node.start_mark.line + 1


def _join(parent: str, key: str) -> str:
    return f"{parent}.{key}" if parent else key


def _describe(node: Node) -> str:
    """A short phrase naming what a node is, for 'expected X, got Y' messages."""
    if isinstance(node, MappingNode):
        return "a mapping"
    if isinstance(node, SequenceNode):
        return "a list"
    tag = node.tag
    if tag == _T_NULL:
        return "nothing (null)"
    if tag == _T_BOOL:
        return f"a boolean ({node.value})"
    if tag == _T_INT:
        return f"an integer ({node.value})"
    if tag == _T_FLOAT:
        return f"a number ({node.value})"
    if tag == _T_STR:
        return f"the text {node.value!r}"
    return f"a value tagged {tag}"


def _is_null(node: Node | None) -> bool:
    return node is None or (isinstance(node, ScalarNode) and node.tag == _T_NULL)


def _fmt_num(x: float) -> str:
    return f"{x:g}"


class _Reader:
    """Typed access to composed YAML nodes; every failure names file, line and field."""

    def __init__(self, path: str) -> None:
        self.path = path
        self._ctor = SafeConstructor()
        self._key_of: dict[int, Node] = {}  # id(value node) -> its key node

    def fail(self, node: Node | None, field: str, message: str) -> NoReturn:
        raise SwarmFileError(self.path, _line(node), field, message)

    def owner(self, node: Node) -> Node:
        """The key node a value was given under (for 'missing key' errors), else the node."""
        return self._key_of.get(id(node), node)

    # -- containers ---------------------------------------------------------------------
    def mapping(
        self, node: Node, field: str, keys: Sequence[str], required: Sequence[str] = (),
        what: str = "a mapping (key: value)",
    ) -> dict[str, Node]:
        """The entries of a mapping node, checking for unknown, duplicate and missing keys."""
        entries = self.entries(node, field, what)
        out: dict[str, Node] = {}
        for key_node, value_node in entries:
            key = key_node.value
            if key not in keys:
                close = difflib.get_close_matches(key, keys, n=1, cutoff=0.6)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                self.fail(key_node, _join(field, key), f"unknown key {key!r}{hint} (valid "
                                                       f"keys: {', '.join(keys)})")
            out[key] = value_node
        for key in required:
            if key not in out:
                self.fail(self.owner(node), _join(field, key), "missing required key")
            if _is_null(out[key]):
                self.fail(out[key], _join(field, key), "must not be empty")
        return out

    def entries(self, node: Node, field: str, what: str) -> list[tuple[ScalarNode, Node]]:
        """(key, value) nodes of a mapping: text keys, no duplicates, '<<' merges resolved.

        Keys written in the mapping override merged ones, as in YAML's merge-key spec.
        """
        if not isinstance(node, MappingNode):
            self.fail(node, field or "<document>", f"expected {what}, got {_describe(node)}")
        explicit = [(k, v) for k, v in node.value if k.tag != "tag:yaml.org,2002:merge"]
        first: dict[str, Node] = {}
        for key_node, _ in explicit:
            if not (isinstance(key_node, ScalarNode) and key_node.tag == _T_STR):
                self.fail(key_node, field or "<document>",
                          f"keys must be text, got {_describe(key_node)}")
            if key_node.value in first:
                self.fail(key_node, _join(field, key_node.value),
                          f"duplicate key {key_node.value!r} (first given on line "
                          f"{_line(first[key_node.value])})")
            first[key_node.value] = key_node
        if len(explicit) < len(node.value):
            try:
                self._ctor.flatten_mapping(node)  # resolve '<<' merge keys, in place
            except yaml.YAMLError as exc:
                mark = getattr(exc, "problem_mark", None)
                line = mark.line + 1 if mark is not None else _line(node)
                problem = getattr(exc, "problem", None) or str(exc)
                raise SwarmFileError(self.path, line, field or "<document>",
                                     f"bad merge key: {problem}") from None
        entries: dict[str, tuple[ScalarNode, Node]] = {}
        explicit_ids = {id(k) for k, _ in explicit}
        for key_node, value_node in node.value:
            if not (isinstance(key_node, ScalarNode) and key_node.tag == _T_STR):
                self.fail(key_node, field or "<document>",
                          f"keys must be text, got {_describe(key_node)}")
            key = key_node.value
            if key in entries and id(key_node) not in explicit_ids:
                continue  # a merged key already given (explicitly or by an earlier merge)
            entries[key] = (key_node, value_node)
            self._key_of[id(value_node)] = key_node
        return list(entries.values())

    def seq(
        self, node: Node, field: str, *, length: int | None = None, min_length: int = 0,
        what: str = "a list",
    ) -> list[Node]:
        """The items of a sequence node, with an optional exact or minimum length."""
        if not isinstance(node, SequenceNode):
            self.fail(node, field, f"expected {what}, got {_describe(node)}")
        items = list(node.value)
        if length is not None and len(items) != length:
            self.fail(node, field, f"expected {what} of {length} entries, got {len(items)}")
        if len(items) < min_length:
            self.fail(node, field, f"expected {what} of at least {min_length} entries, "
                                   f"got {len(items)}")
        return items

    # -- scalars ------------------------------------------------------------------------
    def _construct_number(self, node: ScalarNode, field: str, kind: type) -> Any:
        """The int or float of a number node, refusing what cannot be one (``!!int 1.5``,
        ``!!float abc``, an integer too large for a float, thousands of digits)."""
        if len(node.value) > MAX_NUMBER_CHARS:
            self.fail(node, field, f"a number of {len(node.value)} characters is too long "
                                   f"(at most {MAX_NUMBER_CHARS})")
        try:
            value = self._ctor.construct_object(node)
            value = kind(value)
            if kind is int and isinstance(value, int):
                float(value)  # must fit a float too (OverflowError beyond 1.8e308)
        except (ValueError, TypeError, IndexError, KeyError, ArithmeticError, yaml.YAMLError):
            self.fail(node, field, f"{node.value!r} is not a valid "
                                   f"{'integer' if kind is int else 'number'}")
        return value

    def quantity(self, node: Node, field: str, key: str) -> float:
        """A number inside the physical range ``RANGES[key]``."""
        rng = RANGES[key]
        value = self.number(node, field)
        msg = rng.problem(value)
        if msg:
            self.fail(node, field, msg)
        return value

    def number(
        self, node: Node, field: str, *, gt: float | None = None, ge: float | None = None,
        le: float | None = None, unit: str = "",
    ) -> float:
        """A finite int or float (a boolean is not a number), with optional bounds."""
        if not (isinstance(node, ScalarNode) and node.tag in (_T_INT, _T_FLOAT)):
            hint = ""
            if isinstance(node, ScalarNode) and node.tag == _T_STR:
                try:
                    float(node.value)
                    hint = (" (YAML 1.1 reads exponents without a decimal point as text: "
                            "write e.g. 1.0e3, or remove the quotes)")
                except ValueError:
                    pass
            self.fail(node, field, f"expected a number, got {_describe(node)}{hint}")
        value = self._construct_number(node, field, float)
        suffix = f" {unit}" if unit else ""
        if not math.isfinite(value):
            self.fail(node, field, f"must be a finite number, got {node.value}")
        if gt is not None and not value > gt:
            self.fail(node, field, f"must be greater than {_fmt_num(gt)}{suffix}, got "
                                   f"{_fmt_num(value)}")
        if ge is not None and not value >= ge:
            self.fail(node, field, f"must be at least {_fmt_num(ge)}{suffix}, got "
                                   f"{_fmt_num(value)}")
        if le is not None and not value <= le:
            self.fail(node, field, f"must be at most {_fmt_num(le)}{suffix}, got "
                                   f"{_fmt_num(value)}")
        return value

    def integer(
        self, node: Node, field: str, *, ge: int | None = None, le: int | None = None,
        what: str = "an integer",
    ) -> int:
        """An int (not a bool, not a float such as 1.0), with optional bounds."""
        if not (isinstance(node, ScalarNode) and node.tag == _T_INT):
            self.fail(node, field, f"expected {what}, got {_describe(node)}")
        value = self._construct_number(node, field, int)
        if ge is not None and value < ge or le is not None and value > le:
            rng = f"{ge}..{le}" if ge is not None and le is not None else (
                f">= {ge}" if ge is not None else f"<= {le}")
            self.fail(node, field, f"{value} is out of range ({rng})")
        return value

    def string(self, node: Node, field: str) -> str:
        """A text scalar."""
        if not (isinstance(node, ScalarNode) and node.tag == _T_STR):
            self.fail(node, field, f"expected text, got {_describe(node)}")
        return str(node.value)

    def text_like(self, node: Node, field: str) -> str:
        """Free text: any non-null scalar, taken as written."""
        if not isinstance(node, ScalarNode) or node.tag == _T_NULL:
            self.fail(node, field, f"expected text, got {_describe(node)}")
        return str(node.value)

    def ident(self, node: Node, field: str) -> str:
        """A unit id: text or an integer, returned as the text written in the file."""
        if not (isinstance(node, ScalarNode) and node.tag in (_T_STR, _T_INT)):
            self.fail(node, field, f"expected a text or integer id, got {_describe(node)}")
        if node.value == "":
            self.fail(node, field, "must not be empty")
        msg = check_id(str(node.value))
        if msg:
            self.fail(node, field, msg)
        return str(node.value)

    def cell(self, node: Node, field: str) -> tuple[int, int]:
        """A grid cell ``[i, j]`` of two integers."""
        items = self.seq(node, field, length=2, what="a grid cell [i, j]")
        return (self.integer(items[0], f"{field}[0]", ge=-MAX_CELL, le=MAX_CELL),
                self.integer(items[1], f"{field}[1]", ge=-MAX_CELL, le=MAX_CELL))

    def point(self, node: Node, field: str, what: str = "a point [x, y, z]") -> tuple[
        float, float, float
    ]:
        """Three finite numbers, m."""
        items = self.seq(node, field, length=3, what=what)
        x, y, z = (self.quantity(v, f"{field}[{k}]", "coordinate") for k, v in enumerate(items))
        return (x, y, z)

    def rotors(self, node: Node, field: str, n_rotors: int, type_name: str) -> tuple[int, ...]:
        """A list of distinct rotor indices valid for the unit type, sorted."""
        items = self.seq(node, field, what="a list of rotor indices")
        seen: dict[int, int] = {}
        for k, item in enumerate(items):
            sub = f"{field}[{k}]"
            if not (isinstance(item, ScalarNode) and item.tag == _T_INT):
                self.fail(item, sub, f"expected a rotor index, got {_describe(item)}")
            r = self._construct_number(item, sub, int)
            if not 0 <= r < n_rotors:
                self.fail(item, sub, f"rotor index {r} is out of range for unit type "
                                     f"{type_name} (rotors 0..{n_rotors - 1})")
            if r in seen:
                self.fail(item, sub, f"rotor {r} is listed twice")
            seen[r] = k
        return tuple(sorted(seen))


# ------------------------------------------------------------------------------------------
# sections
# ------------------------------------------------------------------------------------------


def _unit_type(rd: _Reader, name: str, node: Node, field: str) -> UnitType:
    m = rd.mapping(node, field, UNIT_TYPE_KEYS, required=UNIT_TYPE_KEYS[:7],
                   what="a unit type (mapping of mass, spacing, ...)")
    mass = rd.quantity(m["mass"], _join(field, "mass"), "mass")
    spacing = rd.quantity(m["spacing"], _join(field, "spacing"), "spacing")
    arm = rd.quantity(m["arm_length"], _join(field, "arm_length"), "arm_length")
    if not arm < spacing / 2:
        rd.fail(m["arm_length"], _join(field, "arm_length"),
                f"must be less than half the spacing ({_fmt_num(spacing / 2)} m), or the rotors "
                "of neighbouring units overlap")
    f_ang = _join(field, "rotor_angles_deg")
    ang_nodes = rd.seq(m["rotor_angles_deg"], f_ang, min_length=1, what="a list of angles")
    if len(ang_nodes) > MAX_ROTORS:
        rd.fail(m["rotor_angles_deg"], f_ang, f"{len(ang_nodes)} rotors are more than the "
                                              f"{MAX_ROTORS} a unit type may have")
    angles = tuple(rd.quantity(v, f"{f_ang}[{k}]", "rotor_angle")
                   for k, v in enumerate(ang_nodes))
    f_spin = _join(field, "rotor_spins")
    spin_nodes = rd.seq(m["rotor_spins"], f_spin, what="a list of spins (+1 or -1)")
    if len(spin_nodes) != len(angles):
        rd.fail(m["rotor_spins"], f_spin, f"has {len(spin_nodes)} entries but rotor_angles_deg "
                                         f"has {len(angles)}; give one spin per rotor")
    spins = []
    for k, v in enumerate(spin_nodes):
        s = rd.integer(v, f"{f_spin}[{k}]", what="a spin (+1 or -1)")
        if s not in (1, -1):
            rd.fail(v, f"{f_spin}[{k}]", f"a spin is +1 (counter-clockwise) or -1 (clockwise), "
                                         f"got {s}")
        spins.append(s)
    thrust = rd.quantity(m["max_rotor_thrust"], _join(field, "max_rotor_thrust"),
                         "max_rotor_thrust")
    k_u = rd.quantity(m["yaw_torque_coeff"], _join(field, "yaw_torque_coeff"),
                      "yaw_torque_coeff")
    gravity = GRAVITY
    if not _is_null(m.get("gravity")):
        gravity = rd.quantity(m["gravity"], _join(field, "gravity"), "gravity")
    inertia = None
    if not _is_null(m.get("inertia")):
        f_in = _join(field, "inertia")
        in_nodes = rd.seq(m["inertia"], f_in, what="a list of 3 moments (Ixx, Iyy, Izz)")
        if len(in_nodes) != 3:
            rd.fail(m["inertia"], f_in, f"needs 3 moments (Ixx, Iyy, Izz), kg m^2; got "
                                        f"{len(in_nodes)}")
        inertia = tuple(rd.quantity(v, f"{f_in}[{k}]", "inertia")
                        for k, v in enumerate(in_nodes))
    tau = UnitType.motor_time_constant
    if not _is_null(m.get("motor_time_constant")):
        tau = rd.quantity(m["motor_time_constant"], _join(field, "motor_time_constant"),
                          "motor_time_constant")
    return UnitType(name=name, mass=mass, spacing=spacing, arm_length=arm,
                    rotor_angles_deg=angles, rotor_spins=tuple(spins), max_rotor_thrust=thrust,
                    yaw_torque_coeff=k_u, gravity=gravity, inertia=inertia,
                    motor_time_constant=tau)


def _unit_types(rd: _Reader, node: Node | None) -> dict[str, UnitType]:
    if _is_null(node):
        return {}
    out: dict[str, UnitType] = {}
    for key_node, value_node in rd.entries(node, "unit_types",
                                            "a mapping of type name to unit type"):
        name = key_node.value
        field = _join("unit_types", name)
        if name in BUILTIN_UNIT_TYPES:
            rd.fail(key_node, field, f"{name!r} is a built-in unit type; give the custom type "
                                     "another name")
        out[name] = _unit_type(rd, name, value_node, field)
    return out


def _resolve_unit_type(rd: _Reader, node: Node, custom: dict[str, UnitType]) -> UnitType:
    name = rd.string(node, "unit_type")
    known = {**BUILTIN_UNIT_TYPES, **custom}
    if name not in known:
        close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        rd.fail(node, "unit_type", f"unknown unit type {name!r}{hint} (known: "
                                   f"{', '.join(known)})")
    return known[name]


def _fault(rd: _Reader, node: Node | None, field: str, ut: UnitType, *, allow_none: bool = True
           ) -> str | tuple[int, ...]:
    choices = "none, unit or a list of rotor indices" if allow_none else (
        "unit or a list of rotor indices")
    if _is_null(node):
        if allow_none:
            return "none"
        rd.fail(node, field, f"expected {choices}")
    if isinstance(node, SequenceNode):
        rotors = rd.rotors(node, field, ut.n_rotors, ut.name)
        if not rotors and not allow_none:
            rd.fail(node, field, "an injected rotor fault needs at least one rotor index")
        return rotors if rotors else "none"
    if isinstance(node, ScalarNode) and node.tag == _T_STR:
        if node.value == "unit" or (allow_none and node.value == "none"):
            return node.value
        rd.fail(node, field, f"unknown fault {node.value!r}; expected {choices}")
    if isinstance(node, ScalarNode) and node.tag == _T_INT:
        rd.fail(node, field, f"expected {choices}, got {_describe(node)} (write "
                             f"[{node.value}] for rotor {node.value})")
    rd.fail(node, field, f"expected {choices}, got {_describe(node)}")


def _connectivity(rd: _Reader, cells: list[tuple[int, int]], names: list[str],
                  nodes: list[Node], fields: list[str], what: str) -> None:
    comps = components(cells)
    if len(comps) <= 1:
        return
    main = max(comps, key=len)  # ties: the earliest component (components() order)
    cut = sorted(k for comp in comps if comp is not main for k in comp)
    listed = ", ".join(names[k] for k in cut)
    plural = "s" if len(cut) > 1 else ""
    rd.fail(nodes[cut[0]], fields[cut[0]],
            f"{what}{plural} {listed} cut off: the {what}s must form one 4-connected assembly "
            f"(joined by shared edges, not corners), but {len(comps)} separate pieces were "
            "found")


def _units(rd: _Reader, node: Node, ut: UnitType) -> list[Unit]:
    items = rd.seq(node, "units", min_length=1, what="a list of units")
    if len(items) > MAX_UNITS:
        rd.fail(node, "units", f"{len(items)} units are more than the {MAX_UNITS} the planner "
                               "is made for")
    units: list[Unit] = []
    cell_nodes: list[Node] = []
    ids: dict[str, int] = {}
    cells: dict[tuple[int, int], int] = {}
    uris: dict[str, int] = {}
    for k, item in enumerate(items):
        field = f"units[{k}]"
        m = rd.mapping(item, field, UNIT_KEYS, required=("id",),
                       what="a unit (mapping with id and cell, or id and position)")
        uid = rd.ident(m["id"], f"{field}.id")
        if uid in ids:
            rd.fail(m["id"], f"{field}.id", f"duplicate id {uid!r} (already used by "
                                            f"units[{ids[uid]}])")
        ids[uid] = k
        has_cell, has_pos = not _is_null(m.get("cell")), not _is_null(m.get("position"))
        if not has_cell and not has_pos:
            rd.fail(item, f"{field}.cell", "missing required field (a grid cell [i, j]; or a "
                                           "position [x, y, z] for an independent vehicle)")
        if has_cell and has_pos:
            rd.fail(item, field, "give either cell (a unit of the assembly) or position (an "
                                 "independent vehicle), not both")
        if k > 0 and has_pos != (units[0].position is not None):
            rd.fail(item, field, "every unit needs a position when one has (independent "
                                 "vehicles), or a cell when one has (one assembly); units[0] "
                                 "has " + ("a position" if units[0].position else "a cell"))
        position = None
        if has_pos:
            position = rd.point(m["position"], f"{field}.position")
            cell = (2 * k, 0)  # a placeholder, adjacent to no other unit's: never docked
        else:
            cell = rd.cell(m["cell"], f"{field}.cell")
        if cell in cells:
            other = cells[cell]
            rd.fail(m["cell"], f"{field}.cell", f"cell [{cell[0]}, {cell[1]}] is already taken "
                                                f"by unit {units[other].id!r} (units[{other}])")
        cells[cell] = k
        uri = None
        if not _is_null(m.get("uri")):
            uri = rd.string(m["uri"], f"{field}.uri")
            if uri in uris:
                rd.fail(m["uri"], f"{field}.uri", f"address {uri!r} is already used by unit "
                                                  f"{units[uris[uri]].id!r} (units[{uris[uri]}])")
            uris[uri] = k
        fault = _fault(rd, m.get("fault"), f"{field}.fault", ut)
        declared = None
        if not _is_null(m.get("efficiency")):
            f_eff = f"{field}.efficiency"
            enodes = rd.seq(m["efficiency"], f_eff, length=ut.n_rotors,
                            what=f"a list of per-rotor efficiencies (one per rotor of {ut.name})")
            declared = tuple(rd.quantity(v, f"{f_eff}[{r}]", "efficiency")
                             for r, v in enumerate(enodes))
        units.append(Unit(id=uid, cell=cell, fault=fault,
                          efficiency=effective_efficiency(fault, declared, ut.n_rotors), uri=uri,
                          position=position))
        cell_nodes.append(m["cell"] if has_cell else m["position"])
    if units[0].position is None:
        _connectivity(rd, [u.cell for u in units], [u.id for u in units], cell_nodes,
                      [f"units[{k}].cell" for k in range(len(units))], "unit")
    n_faulty = sum(u.faulty for u in units)
    if n_faulty > MAX_FAULTY_UNITS:
        rd.fail(node, "units", f"{n_faulty} faulty units are more than {MAX_FAULTY_UNITS} "
                               "(each needs its own VMCS of normal units)")
    return units


def _target(rd: _Reader, node: Node | None, start: Sequence[tuple[int, int]]
            ) -> str | tuple[tuple[int, int], ...]:
    n_units = len(start)
    if _is_null(node):
        return "same_shape"
    if isinstance(node, ScalarNode):
        if node.tag == _T_STR and node.value in TARGET_MODES:
            return node.value
        close = (difflib.get_close_matches(node.value, TARGET_MODES, n=1, cutoff=0.6)
                 if node.tag == _T_STR else [])
        hint = f"; did you mean {close[0]!r}?" if close else ""
        rd.fail(node, "target", f"expected same_shape, free or {{cells: [[i, j], ...]}}, got "
                                f"{_describe(node)}{hint}")
    m = rd.mapping(node, "target", ("cells",), required=("cells",),
                   what="same_shape, free or {cells: [[i, j], ...]}")
    items = rd.seq(m["cells"], "target.cells", what="a list of grid cells")
    if len(items) != n_units:
        rd.fail(m["cells"], "target.cells", f"has {len(items)} cells but the swarm has "
                                            f"{n_units} units; give one cell per unit")
    cells: list[tuple[int, int]] = []
    seen: dict[tuple[int, int], int] = {}
    for k, item in enumerate(items):
        c = rd.cell(item, f"target.cells[{k}]")
        if c in seen:
            rd.fail(item, f"target.cells[{k}]", f"cell [{c[0]}, {c[1]}] is listed twice "
                                                f"(also target.cells[{seen[c]}])")
        seen[c] = k
        cells.append(c)
    _connectivity(rd, cells, [f"[{i}, {j}]" for i, j in cells], items,
                  [f"target.cells[{k}]" for k in range(len(cells))], "target cell")
    for k, c in enumerate(cells):
        far = _target_distance(start, c)
        if far > MAX_TARGET_DISTANCE:
            rd.fail(items[k], f"target.cells[{k}]",
                    f"cell [{c[0]}, {c[1]}] lies {far} cells from the start assembly (at most "
                    f"{MAX_TARGET_DISTANCE})")
    return tuple(cells)


def _target_distance(start: Sequence[tuple[int, int]], cell: tuple[int, int]) -> int:
    """Grid distance (cells, largest per axis) of ``cell`` from the box of ``start``."""
    i0, i1 = min(c[0] for c in start), max(c[0] for c in start)
    j0, j1 = min(c[1] for c in start), max(c[1] for c in start)
    return max(i0 - cell[0], cell[0] - i1, j0 - cell[1], cell[1] - j1, 0)


def target_size_problem(units: Sequence[Unit], spec: object) -> str | None:
    """None when the target search for ``spec`` stays within the limits, else why not.

    Parameters
    ----------
    units : sequence of Unit
        The swarm's units (their effective efficiencies).
    spec : str or sequence of cells
        ``same_shape``, ``free`` or the target cells.
    """
    n = len(units)
    if spec == "free" and n > MAX_FREE_UNITS:
        return (f"target free searches shapes too: at most {MAX_FREE_UNITS} units, got {n} "
                "(give same_shape or the cells)")
    return None  # any number of placements: the anytime search is bounded in time and memory


def _planner(rd: _Reader, node: Node | None) -> PlannerParams:
    if _is_null(node):
        return PlannerParams()
    m = rd.mapping(node, "planner", PLANNER_KEYS)
    d = PlannerParams()
    kw: dict[str, float] = {}
    for key in ("c1", "c2", "min_cm"):
        if not _is_null(m.get(key)):
            kw[key] = rd.quantity(m[key], f"planner.{key}", key)
    return PlannerParams(**{"c1": d.c1, "c2": d.c2, "min_cm": d.min_cm, **kw})


def _flight(rd: _Reader, node: Node | None, units: list[Unit], ut: UnitType,
            origin: tuple[float, float, float]) -> FlightParams:
    if _is_null(node):
        return FlightParams()
    m = rd.mapping(node, "flight", FLIGHT_KEYS)
    d = FlightParams()
    kw: dict[str, Any] = {}
    for key in ("altitude", "max_velocity", "max_acceleration", "max_jerk", "clearance"):
        if not _is_null(m.get(key)):
            kw[key] = rd.quantity(m[key], f"flight.{key}", key)
    altitude = kw.get("altitude", d.altitude)
    if not _is_null(m.get("geofence")):
        gnode = m["geofence"]
        corners = rd.seq(gnode, "flight.geofence", length=2,
                         what="a box [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
        lo = rd.point(corners[0], "flight.geofence[0]", what="a corner [xmin, ymin, zmin]")
        hi = rd.point(corners[1], "flight.geofence[1]", what="a corner [xmax, ymax, zmax]")
        for axis, a, b in zip("xyz", lo, hi):
            if not a < b:
                rd.fail(gnode, "flight.geofence", f"{axis}min ({_fmt_num(a)} m) must be below "
                                                  f"{axis}max ({_fmt_num(b)} m)")
        w = ut.spacing
        for u in units:
            x = origin[0] + u.cell[0] * w
            y = origin[1] + u.cell[1] * w
            for z in (origin[2], origin[2] + altitude):
                if not all(a <= v <= b for v, a, b in zip((x, y, z), lo, hi)):
                    rd.fail(gnode, "flight.geofence",
                            f"unit {u.id!r} at ({x:g}, {y:g}, {z:g}) m (cell "
                            f"[{u.cell[0]}, {u.cell[1]}], between the ground and the hover "
                            "altitude) lies outside the geofence")
        kw["geofence"] = (lo, hi)
    return FlightParams(**{**{f: getattr(d, f) for f in FLIGHT_KEYS}, **kw})


def _mavlink(rd: _Reader, node: Node | None, path: str) -> MavlinkParams:
    if _is_null(node):
        return MavlinkParams()
    m = rd.mapping(node, "mavlink", MAVLINK_KEYS)
    kw: dict[str, Any] = {}
    if not _is_null(m.get("home")):
        items = rd.seq(m["home"], "mavlink.home", length=3,
                       what="a home [latitude deg, longitude deg, altitude m]")
        home = tuple(rd.number(v, f"mavlink.home[{k}]") for k, v in enumerate(items))
        problem = home_problem(home)
        if problem:
            rd.fail(m["home"], "mavlink.home", problem)
        kw["home"] = home
    if not _is_null(m.get("signing_key_file")):
        key = rd.string(m["signing_key_file"], "mavlink.signing_key_file")
        if not key.strip():
            rd.fail(m["signing_key_file"], "mavlink.signing_key_file", "an empty path")
        if not os.path.isabs(key) and not path.startswith("<"):
            key = os.path.join(os.path.dirname(os.path.abspath(path)), key)
        kw["signing_key_file"] = key
    return MavlinkParams(**kw)


def _mission(rd: _Reader, node: Node | None, units: list[Unit], ut: UnitType,
             geofence: tuple | None) -> dict | None:
    if _is_null(node):
        return None
    m = rd.mapping(node, "mission", MISSION_KEYS,
                   what="a mission ({hover: s} or {waypoints: [...], speed: m/s, hover: s})")
    has_wp = not _is_null(m.get("waypoints"))
    has_hover = not _is_null(m.get("hover"))
    if not has_wp and not has_hover:
        rd.fail(rd.owner(node), "mission",
                "a mission needs hover (s) or waypoints ([[x, y, z], ...] with speed)")
    hover = rd.quantity(m["hover"], "mission.hover", "hover") if has_hover else 0.0
    waypoints: list[list[float]] = []
    speed: float | None = None
    if has_wp:
        items = rd.seq(m["waypoints"], "mission.waypoints", min_length=1,
                       what="a list of waypoints [x, y, z]")
        if len(items) > MAX_WAYPOINTS:
            rd.fail(m["waypoints"], "mission.waypoints", f"{len(items)} waypoints are more "
                                                         f"than {MAX_WAYPOINTS}")
        for k, item in enumerate(items):
            p = rd.point(item, f"mission.waypoints[{k}]", what="a waypoint [x, y, z]")
            if geofence is not None and not all(
                a <= v <= b for v, a, b in zip(p, geofence[0], geofence[1])
            ):
                rd.fail(item, f"mission.waypoints[{k}]",
                        f"waypoint ({p[0]:g}, {p[1]:g}, {p[2]:g}) m lies outside the geofence")
            waypoints.append(list(p))
        if _is_null(m.get("speed")):
            rd.fail(rd.owner(node), "mission.speed", "missing: waypoints need a speed (m/s)")
        speed = rd.quantity(m["speed"], "mission.speed", "speed")
    elif not _is_null(m.get("speed")):
        rd.fail(m["speed"], "mission.speed", "speed only applies to waypoints; give waypoints "
                                             "or remove it")
    faults: list[dict] = []
    if not _is_null(m.get("faults")):
        ids = [u.id for u in units]
        fault_items = rd.seq(m["faults"], "mission.faults",
                             what="a list of faults {t, unit, fault}")
        if len(fault_items) > MAX_MISSION_FAULTS:
            rd.fail(m["faults"], "mission.faults", f"{len(fault_items)} faults are more than "
                                                   f"{MAX_MISSION_FAULTS}")
        for k, item in enumerate(fault_items):
            field = f"mission.faults[{k}]"
            fm = rd.mapping(item, field, MISSION_FAULT_KEYS, required=MISSION_FAULT_KEYS,
                            what="a fault {t: s, unit: id, fault: unit | [rotors]}")
            t = rd.quantity(fm["t"], f"{field}.t", "fault_time")
            uid = rd.ident(fm["unit"], f"{field}.unit")
            if uid not in ids:
                close = difflib.get_close_matches(uid, ids, n=1, cutoff=0.6)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                rd.fail(fm["unit"], f"{field}.unit", f"no unit has id {uid!r}{hint}")
            fault = _fault(rd, fm["fault"], f"{field}.fault", ut, allow_none=False)
            faults.append({"t": t, "unit": uid, "fault": fault})
    return {"hover": hover, "waypoints": waypoints, "speed": speed, "faults": faults}


# ------------------------------------------------------------------------------------------
# public API
# ------------------------------------------------------------------------------------------


_ALLOWED_TAGS = frozenset({
    _T_STR, _T_INT, _T_FLOAT, _T_BOOL, _T_NULL, "tag:yaml.org,2002:seq",
    "tag:yaml.org,2002:map", "tag:yaml.org,2002:merge",
    "tag:yaml.org,2002:timestamp",  # an implicit date, only ever read as text
})
_OPENERS = (yaml.BlockMappingStartToken, yaml.BlockSequenceStartToken,
            yaml.FlowMappingStartToken, yaml.FlowSequenceStartToken)
_CLOSERS = (yaml.BlockEndToken, yaml.FlowMappingEndToken, yaml.FlowSequenceEndToken)
_SURROGATE = re.compile("[\ud800-\udfff]")
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f]")
_SCAN_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _prescan(text: str, path: str) -> None:
    """Bound the document's size and nesting before pyyaml's recursive composer sees it."""
    if len(text) > MAX_FILE_BYTES:
        raise SwarmFileError(path, None, "<document>", f"the document is larger than "
                                                       f"{MAX_FILE_BYTES} bytes")
    if _SURROGATE.search(text):
        raise SwarmFileError(path, None, "<document>", "the text holds a lone surrogate "
                                                       "(not valid Unicode)")
    depth = 0
    try:
        for tok in yaml.scan(text, Loader=_SCAN_LOADER):
            if isinstance(tok, _OPENERS):
                depth += 1
                if depth > MAX_DEPTH:
                    raise SwarmFileError(path, tok.start_mark.line + 1, "<document>",
                                         f"nested deeper than {MAX_DEPTH} levels")
            elif isinstance(tok, _CLOSERS):
                depth -= 1
    except yaml.YAMLError as exc:  # libyaml also stops at its own nesting limit
        raise _syntax_error(exc, path) from None


def _syntax_error(exc: yaml.YAMLError, path: str) -> SwarmFileError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    line = mark.line + 1 if mark is not None else None
    problem = getattr(exc, "problem", None) or str(exc)
    context = getattr(exc, "context", None)
    msg = "YAML syntax error: " + (f"{context}; {problem}" if context else problem)
    return SwarmFileError(path, line, "<document>", msg)


def _check_tree(rd: _Reader, root: Node) -> None:
    """Refuse tags outside the schema, over-long or invalid text, and documents whose
    aliases expand beyond :data:`MAX_NODES` nodes or :data:`MAX_DEPTH` levels (an alias
    that contains itself included)."""
    stack: list[tuple[Node, str, int]] = [(root, "", 1)]
    count = 0
    while stack:
        node, field, depth = stack.pop()
        where = field or "<document>"
        count += 1
        if count > MAX_NODES:
            rd.fail(node, where, f"the document expands (aliases counted at every use) to "
                                 f"more than {MAX_NODES} values")
        if depth > MAX_DEPTH:
            rd.fail(node, where, f"nested deeper than {MAX_DEPTH} levels (aliases followed)")
        if node.tag not in _ALLOWED_TAGS:
            rd.fail(node, where, f"tag {node.tag!r} is not allowed here (only text, numbers, "
                                 "booleans, null, lists and mappings)")
        if isinstance(node, ScalarNode):
            if len(node.value) > MAX_TEXT_CHARS:
                rd.fail(node, where, f"a value of {len(node.value)} characters is longer than "
                                     f"{MAX_TEXT_CHARS}")
            if _SURROGATE.search(node.value):
                rd.fail(node, where, "the text holds a lone surrogate (not valid Unicode)")
            if _CONTROL.search(node.value):
                rd.fail(node, where, "the text holds a control character")
        elif isinstance(node, SequenceNode):
            for k, item in enumerate(node.value):
                stack.append((item, f"{field}[{k}]", depth + 1))
        elif isinstance(node, MappingNode):
            for key, value in node.value:
                name = key.value if isinstance(key, ScalarNode) else "?"
                stack.append((key, where, depth + 1))
                stack.append((value, _join(field, str(name)[:40]), depth + 1))



def loads_swarm(text: str, path: str = "<string>") -> Swarm:
    """Parse and validate a swarm file given as text.

    Parameters
    ----------
    text : str
        The YAML document.
    path : str
        Name used in error messages and stored in :attr:`Swarm.path`; when the file has no
        ``name``, the stem of a real path names the swarm.

    Returns
    -------
    Swarm
        Units in file order; unit ids as text; ``Unit.efficiency`` is the effective
        efficiency (failed rotors 0, a failed unit all 0).

    Raises
    ------
    SwarmFileError
        With the file, the 1-based line of the offending node (None for an empty file) and
        the dotted field (``units[3].cell``; ``<document>`` for the document as a whole), for
        a YAML syntax error, an unknown or duplicate key, a wrong type, a duplicate unit id,
        cell or address, units that are not one 4-connected assembly, a rotor index out of
        range, an unknown unit type, or any value out of its range.
    """
    rd = _Reader(path)
    _prescan(text, path)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise _syntax_error(exc, path) from None
    if root is None:
        rd.fail(None, "<document>", "the swarm file is empty; it needs at least unit_type "
                                    "and units")
    _check_tree(rd, root)
    top = rd.mapping(root, "", TOP_LEVEL_KEYS, required=("unit_type", "units"),
                     what="a mapping with unit_type and units at the top level")
    custom = _unit_types(rd, top.get("unit_types"))
    ut = _resolve_unit_type(rd, top["unit_type"], custom)
    origin = (0.0, 0.0, 0.0)
    if not _is_null(top.get("origin")):
        origin = rd.point(top["origin"], "origin", what="an origin [x, y, z]")
    units = _units(rd, top["units"], ut)
    target = _target(rd, top.get("target"), [u.cell for u in units])
    size = target_size_problem(units, target)
    if size:
        rd.fail(top.get("target") or top["units"], "target", size)
    planner = _planner(rd, top.get("planner"))
    flight = _flight(rd, top.get("flight"), units, ut, origin)
    mission = _mission(rd, top.get("mission"), units, ut, flight.geofence)
    mavlink = _mavlink(rd, top.get("mavlink"), path)
    if not _is_null(top.get("name")):
        name = rd.text_like(top["name"], "name")
    else:
        name = Path(path).stem if not path.startswith("<") else "unnamed"
    return Swarm(name=name, unit_type=ut, units=tuple(units), origin=origin, target=target,
                 planner=planner, flight=flight, mission=mission, path=path, mavlink=mavlink)


def load_swarm(path: str | os.PathLike) -> Swarm:
    """Load and validate a swarm file.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file.

    Returns
    -------
    Swarm

    Raises
    ------
    SwarmFileError
        For a file that cannot be read (line None, field ``<document>``) or any problem
        :func:`loads_swarm` reports.
    """
    p = os.fspath(path)
    try:
        data = read_regular_file(p, MAX_FILE_BYTES)
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise SwarmFileError(p, None, "<document>", f"cannot read the file: {reason}") from None
    except ValueError as exc:
        raise SwarmFileError(p, None, "<document>", str(exc)) from None
    return loads_swarm(text, path=p)


def read_regular_file(path: str | os.PathLike, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes.

    Opened without blocking (a FIFO never hangs) and checked on the open descriptor.

    Raises
    ------
    OSError
        The file cannot be opened or read.
    ValueError
        It is not a regular file (a FIFO, a device, a directory), or it is larger.
    """
    fd = os.open(os.fspath(path), os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO"
                    if stat.S_ISFIFO(st.st_mode) else "a device or socket")
            raise ValueError(f"not a regular file ({kind})")
        if st.st_size > max_bytes:
            raise ValueError(f"the file is larger than {max_bytes} bytes ({st.st_size})")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(65536, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise ValueError(f"the file is larger than {max_bytes} bytes")
        return b"".join(chunks)
    finally:
        os.close(fd)


def swarm_file_reference(path: str | os.PathLike) -> dict | None:
    """``{"path": absolute path, "sha256": hex digest}`` of a swarm file, for the plans and
    manifests made from it (None when ``path`` is not a readable regular file)."""
    import hashlib

    try:
        data = read_regular_file(path, MAX_FILE_BYTES)
    except (OSError, ValueError):
        return None
    return {"path": os.path.abspath(os.fspath(path)), "sha256": hashlib.sha256(data).hexdigest()}


def _fault_to_data(fault: str | tuple[int, ...]) -> str | list[int]:
    return list(fault) if isinstance(fault, tuple) else fault


def swarm_to_dict(swarm: Swarm) -> dict:
    """Plain data (dicts, lists, str, float, int) of a swarm, in swarm-file form.

    ``loads_swarm(yaml.safe_dump(swarm_to_dict(s)), path=s.path)`` gives a Swarm equal to
    ``s``. Optional sections equal to their defaults are still written (explicit is safer
    for files meant for flight); ``mission`` and ``geofence`` are omitted when absent.

    Raises
    ------
    ValueError
        When the unit type carries a built-in name but differs from the built-in type.
    """
    ut = swarm.unit_type
    out: dict[str, Any] = {"name": swarm.name, "unit_type": ut.name}
    builtin = BUILTIN_UNIT_TYPES.get(ut.name)
    if builtin is None:
        spec: dict[str, Any] = {
            "mass": ut.mass, "spacing": ut.spacing, "arm_length": ut.arm_length,
            "rotor_angles_deg": list(ut.rotor_angles_deg), "rotor_spins": list(ut.rotor_spins),
            "max_rotor_thrust": ut.max_rotor_thrust, "yaw_torque_coeff": ut.yaw_torque_coeff,
        }
        if ut.gravity != GRAVITY:
            spec["gravity"] = ut.gravity
        if ut.inertia is not None:
            spec["inertia"] = list(ut.inertia)
        if ut.motor_time_constant != UnitType.motor_time_constant:
            spec["motor_time_constant"] = ut.motor_time_constant
        out["unit_types"] = {ut.name: spec}
    elif builtin != ut:
        raise ValueError(f"unit type {ut.name!r} differs from the built-in type of that name; "
                         "rename it to write it as a custom type")
    out["origin"] = list(swarm.origin)
    units = []
    for u in swarm.units:
        d: dict[str, Any] = {"id": u.id, "fault": _fault_to_data(u.fault)}
        if u.position is not None:
            d["position"] = [float(v) for v in u.position]
        else:
            d["cell"] = list(u.cell)
        if u.uri is not None:
            d["uri"] = u.uri
        if tuple(u.efficiency) != effective_efficiency(u.fault, None, ut.n_rotors):
            d["efficiency"] = list(u.efficiency)
        units.append(d)
    out["units"] = units
    out["target"] = (swarm.target if isinstance(swarm.target, str)
                     else {"cells": [list(c) for c in swarm.target]})
    out["planner"] = {"c1": swarm.planner.c1, "c2": swarm.planner.c2,
                      "min_cm": swarm.planner.min_cm}
    f = swarm.flight
    flight: dict[str, Any] = {k: getattr(f, k) for k in FLIGHT_KEYS if k != "geofence"}
    if f.geofence is not None:
        flight["geofence"] = [list(f.geofence[0]), list(f.geofence[1])]
    out["flight"] = flight
    if swarm.mission is not None:
        ms = swarm.mission
        mission: dict[str, Any] = {"hover": ms.get("hover", 0.0)}
        if ms.get("waypoints"):
            mission["waypoints"] = [list(p) for p in ms["waypoints"]]
            mission["speed"] = ms["speed"]
        if ms.get("faults"):
            mission["faults"] = [{"t": x["t"], "unit": x["unit"],
                                  "fault": _fault_to_data(x["fault"])} for x in ms["faults"]]
        out["mission"] = mission
    mav: dict[str, Any] = {"home": list(swarm.mavlink.home)}
    if swarm.mavlink.signing_key_file is not None:
        mav["signing_key_file"] = os.path.abspath(swarm.mavlink.signing_key_file)
    out["mavlink"] = mav
    return out
