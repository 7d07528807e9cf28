"""The shipped swarm files: the paper's scenarios and a Crazyflie lab set-up.

Each YAML file starts with a comment header saying what it is, which figure of the paper it
comes from and how the paper's position numbering maps to grid cells. Load one with
:func:`transformars.swarmfile.load_swarm`.

Examples
--------
>>> sorted(p.name for p in scenario_paths())[:2]
['3x2_fault_pos3.yaml', '3x2_two_faults.yaml']
"""

from __future__ import annotations

import pathlib

__all__ = ["SCENARIO_DIR", "scenario_paths", "scenario_path"]

SCENARIO_DIR: pathlib.Path = pathlib.Path(__file__).resolve().parent
"""The directory holding the scenario files (inside the installed package)."""


def scenario_paths() -> list[pathlib.Path]:
    """Every shipped swarm file (``*.yaml``), sorted by name."""
    return sorted(SCENARIO_DIR.glob("*.yaml"))


def scenario_path(name: str) -> pathlib.Path:
    """The path of one shipped swarm file, by file name with or without ``.yaml``.

    Raises
    ------
    FileNotFoundError
        When no shipped file has that name (the message lists the ones that exist).
    """
    stem = name[:-5] if name.endswith(".yaml") else name
    path = SCENARIO_DIR / f"{stem}.yaml"
    if not path.is_file():
        known = ", ".join(p.stem for p in scenario_paths())
        raise FileNotFoundError(f"no scenario named {name!r} (known: {known})")
    return path
