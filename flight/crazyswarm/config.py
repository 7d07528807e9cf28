"""Crazyswarm configuration without ROS: ``crazyflies.yaml`` (Crazyswarm2 fileversion 3, and
Crazyswarm v1) or a swarm file, read into robots and a swarm model the transports fly.

Enabled robots keep their file order; each becomes an independent ``cf21`` vehicle at its initial
position, named by its robot name (a v1 robot ``id: 7, channel: 100`` is ``cf7`` at
``radio://0/100/2M/E7E7E7E707``). The ``firmware_params`` of ``all``, the robot's type and the robot
are merged in that order, the later winning (as Crazyswarm2's ``crazyflie_server``), into
:attr:`Robot.firmware_params`; other keys are accepted and ignored. A swarm file is read by
:func:`transformars.swarmfile.load_swarm` as it is. docs/crazyswarm.md shows both file formats."""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from typing import Any

import numpy as np
import yaml

from transformars.errors import SwarmFileError
from transformars.model import CF21, Swarm, Unit

__all__ = ["Robot", "CrazyswarmConfig", "load_config", "robot_number"]


@dataclasses.dataclass(frozen=True)
class Robot:
    """One robot of the configuration.

    Attributes
    ----------
    name : str
        Its name (``cf231``), the unit id on the transport.
    uri : str or None
        Its address (``radio://...``, ``udp://...``).
    initial_position : ndarray, shape (3,)
        m, world frame.
    type : str
        Its robot type in the file (``cf21``).
    firmware_params : dict of str to float
        Parameters to set once connected (``group.name`` -> value), merged from ``all``,
        the robot's type and the robot (fileversion 3; empty otherwise).
    """

    name: str
    uri: str | None
    initial_position: np.ndarray
    type: str = "cf21"
    firmware_params: Mapping[str, float] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class CrazyswarmConfig:
    """What :func:`load_config` read: the robots in file order and the swarm model.

    Attributes
    ----------
    robots : tuple of Robot
    swarm : transformars.model.Swarm
        Independent ``cf21`` vehicles for a ``crazyflies.yaml``; the swarm file as loaded.
    path : str
    """

    robots: tuple[Robot, ...]
    swarm: Swarm
    path: str


def robot_number(name: str) -> int | None:
    """The number at the end of a robot's name (``cf231`` -> 231), or None."""
    m = re.search(r"(\d+)$", name)
    return int(m.group(1)) if m else None


def _fail(path: str, field: str, message: str) -> SwarmFileError:
    return SwarmFileError(path, None, field, message)


def _position(path: str, field: str, value: Any) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float).reshape(3)
    except (TypeError, ValueError):
        raise _fail(path, field, f"expected [x, y, z] in m, got {value!r}") from None
    if not np.all(np.isfinite(p)):
        raise _fail(path, field, f"expected finite numbers, got {value!r}")
    return p


def _number(path: str, field: str, value: Any) -> float:
    """A parameter value: a number, a boolean (1/0) or a string YAML 1.1 leaves unparsed
    (``1e-3``, which Crazyswarm2's YAML reader takes as a number)."""
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)):
        v = float(value)
    elif isinstance(value, str):
        try:
            v = float(value)
        except ValueError:
            raise _fail(path, field, f"expected a number, got {value!r}") from None
    else:
        raise _fail(path, field, f"expected a number, got {value!r}")
    if not np.isfinite(v):
        raise _fail(path, field, f"expected a finite number, got {value!r}")
    return v


def _firmware_params(path: str, field: str, section: Any) -> dict[str, float]:
    """The ``firmware_params`` of one section (``group: {name: value}``), flattened to
    ``group.name`` -> value; {} when the section has none."""
    if not isinstance(section, Mapping) or section.get("firmware_params") is None:
        return {}
    groups = section["firmware_params"]
    field = f"{field}.firmware_params" if field else "firmware_params"
    if not isinstance(groups, Mapping):
        raise _fail(path, field, "expected a mapping of parameter groups ({group: {name: "
                    "value}})")
    out: dict[str, float] = {}
    for group, names in groups.items():
        if not isinstance(names, Mapping):
            raise _fail(path, f"{field}.{group}", "expected a mapping of parameter names to "
                        "values")
        for name, value in names.items():
            out[f"{group}.{name}"] = _number(path, f"{field}.{group}.{name}", value)
    return out


def _v3(path: str, doc: Mapping[str, Any]) -> list[Robot]:
    robots = doc.get("robots")
    if not isinstance(robots, Mapping):
        raise _fail(path, "robots", "expected a mapping of robot names to robots")
    types = doc.get("robot_types") or {}
    if not isinstance(types, Mapping):
        raise _fail(path, "robot_types", "expected a mapping of type names to robot types")
    common = _firmware_params(path, "all", doc.get("all"))
    out = []
    for name, r in robots.items():
        field = f"robots.{name}"
        if not isinstance(r, Mapping):
            raise _fail(path, field, "expected a mapping (enabled, uri, initial_position, type)")
        if not r.get("enabled", True):
            continue
        if "initial_position" not in r:
            raise _fail(path, f"{field}.initial_position", "missing")
        uri = r.get("uri")
        kind = str(r.get("type", "cf21"))
        params = {**common,
                  **_firmware_params(path, f"robot_types.{kind}", types.get(kind)),
                  **_firmware_params(path, field, r)}
        out.append(Robot(str(name), None if uri is None else str(uri),
                         _position(path, f"{field}.initial_position", r["initial_position"]),
                         kind, params))
    return out


def _v1(path: str, doc: Mapping[str, Any]) -> list[Robot]:
    items = doc.get("crazyflies")
    if not isinstance(items, list):
        raise _fail(path, "crazyflies", "expected a list of robots")
    out = []
    for k, r in enumerate(items):
        field = f"crazyflies[{k}]"
        if not isinstance(r, Mapping) or "id" not in r:
            raise _fail(path, field, "expected a mapping with id, channel and initialPosition")
        try:
            rid, channel = int(r["id"]), int(r.get("channel", 100))
        except (TypeError, ValueError):
            raise _fail(path, field, "id and channel must be integers") from None
        if not 0 <= rid <= 255:
            raise _fail(path, f"{field}.id", f"must be 0..255 (the address byte), got {rid}")
        pos = _position(path, f"{field}.initialPosition", r.get("initialPosition"))
        out.append(Robot(f"cf{rid}", f"radio://0/{channel}/2M/E7E7E7E7{rid:02X}", pos,
                         str(r.get("type", "default"))))
    return out


def load_config(path: str | os.PathLike) -> CrazyswarmConfig:
    """Read a ``crazyflies.yaml`` (fileversion 3 or v1) or a swarm file.

    Raises
    ------
    SwarmFileError
        For a file that is none of them, or a robot without a usable initial position, or
        no enabled robot (the message names the file and the field).
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except OSError as exc:
        raise _fail(path, "<file>", f"cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise _fail(path, "<document>", f"not YAML: {exc}") from None
    if isinstance(doc, Mapping) and "units" in doc and "unit_type" in doc:
        from transformars.swarmfile import load_swarm

        swarm = load_swarm(path)
        starts = swarm.start_positions()
        robots = tuple(Robot(u.id, u.uri, starts[k], swarm.unit_type.name)
                       for k, u in enumerate(swarm.units))
        return CrazyswarmConfig(robots, swarm, path)
    if not isinstance(doc, Mapping):
        raise _fail(path, "<document>", "expected a crazyflies.yaml (robots, fileversion 3; "
                    "or crazyflies, v1) or a swarm file (unit_type, units)")
    if "robots" in doc:
        version = doc.get("fileversion", 3)
        if version != 3:
            raise _fail(path, "fileversion", f"expected 3 (Crazyswarm2), got {version!r}")
        robots = _v3(path, doc)
    elif "crazyflies" in doc:
        robots = _v1(path, doc)
    else:
        raise _fail(path, "<document>", "expected robots (Crazyswarm2) or crazyflies "
                    "(Crazyswarm v1) at the top level")
    if not robots:
        raise _fail(path, "robots", "no enabled robot")
    names = [r.name for r in robots]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise _fail(path, "robots", f"robot names used twice: {', '.join(dup)}")
    units = tuple(Unit(id=r.name, cell=(2 * k, 0), uri=r.uri,
                       position=tuple(float(v) for v in r.initial_position))
                  for k, r in enumerate(robots))
    name = re.sub(r"[^A-Za-z0-9_-]", "_", os.path.splitext(os.path.basename(path))[0]) or "cfs"
    # the path of a swarm model that is no file: the SITL is served a swarm file written from
    # it (flight.pipeline.open_flight), never the crazyflies.yaml
    swarm = Swarm(name=name, unit_type=CF21, units=units, path=f"{path} (robots)")
    return CrazyswarmConfig(tuple(robots), swarm, path)
