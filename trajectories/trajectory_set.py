"""A trajectory set: one piecewise polynomial per unit on one clock, plus its manifest.

On disk (``transformars trajectories ... --out DIR``): ``DIR/<unit id>.csv`` per unit (the
33-column uav_trajectories format, t = 0 at take-off, ending when the unit has landed) and
``DIR/manifest.json`` (what the flight executor and the validator need: geometry, limits,
steps with their undock and dock instants, contact windows, bodies over time, uploads).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from trajectories.csv_format import read_csv, write_csv
from trajectories.pieces import PiecewisePolynomial
from transformars.errors import SwarmFileError
from transformars.plan_io import loads_json_strict
from transformars.swarmfile import check_id, read_regular_file

__all__ = ["TrajectorySet", "write_trajectory_dir", "read_trajectory_dir", "unit_file_name",
           "MANIFEST", "MAX_MANIFEST_BYTES"]

MANIFEST = "manifest.json"
MAX_MANIFEST_BYTES = 64 * 1024 * 1024
"""Largest manifest.json read, bytes."""


@dataclass(frozen=True)
class TrajectorySet:
    """Per-unit trajectories and their manifest.

    Attributes
    ----------
    trajectories : dict of str to PiecewisePolynomial
        Per unit id, all starting at t = 0 (take-off); a unit holds its last pose afterwards.
    manifest : dict
        The ``manifest.json`` content (plain JSON data).
    """

    trajectories: dict[str, PiecewisePolynomial]
    manifest: dict


def write_trajectory_dir(tset: TrajectorySet, out_dir: str | os.PathLike) -> None:
    """Write ``<id>.csv`` per unit and ``manifest.json`` into ``out_dir`` (created if needed)."""
    out = Path(out_dir)
    for uid in tset.trajectories:
        problem = check_id(uid)
        if problem:
            raise SwarmFileError(str(out), None, "units", problem)
    out.mkdir(parents=True, exist_ok=True)
    for uid, traj in tset.trajectories.items():
        write_csv(out / unit_file_name(uid), traj)
    with open(out / MANIFEST, "w", encoding="utf-8") as f:
        json.dump(tset.manifest, f, indent=1)
        f.write("\n")


def read_trajectory_dir(directory: str | os.PathLike) -> TrajectorySet:
    """Read a directory written by :func:`write_trajectory_dir`.

    Raises
    ------
    SwarmFileError
        When the manifest is missing or malformed, or a unit's CSV cannot be read.
    """
    d = Path(directory)
    mpath = d / MANIFEST
    try:
        data = read_regular_file(mpath, MAX_MANIFEST_BYTES)
    except FileNotFoundError:
        raise SwarmFileError(str(mpath), None, "manifest", "no manifest.json in the directory"
                             ) from None
    except (OSError, ValueError) as exc:
        raise SwarmFileError(str(mpath), None, "manifest", f"cannot be read: {exc}") from None
    manifest = loads_json_strict(data, str(mpath))
    if not isinstance(manifest, dict):
        raise SwarmFileError(str(mpath), None, "manifest", "must be a JSON object")
    units = manifest.get("units")
    if not isinstance(units, dict) or not units:
        raise SwarmFileError(str(mpath), None, "units", "must map unit ids to {file: ...}")
    trajs = {}
    for uid, entry in units.items():
        problem = check_id(uid)
        if problem:
            raise SwarmFileError(str(mpath), None, "units", problem)
        name = unit_file_name(uid)
        if isinstance(entry, dict) and entry.get("file", name) != name:
            raise SwarmFileError(str(mpath), None, f"units.{uid}.file",
                                 f"must be {name!r} (a unit's file is named by its id, inside "
                                 "the folder)")
        path = d / name
        if not path.exists():
            raise SwarmFileError(str(path), None, f"units.{uid}.file",
                                 f"the manifest lists unit {uid} but its file is missing")
        try:
            trajs[uid] = read_csv(path)
        except (OSError, ValueError) as exc:
            raise SwarmFileError(str(path), None, f"units.{uid}.file", str(exc)) from None
    _check_times(manifest, trajs, str(mpath), d)
    return TrajectorySet(trajs, manifest)


def unit_file_name(uid: str) -> str:
    """The file of a unit's trajectory inside its folder: ``<id>.csv`` (ids are plain names)."""
    problem = check_id(uid)
    if problem:
        raise SwarmFileError("<trajectories>", None, "units", problem)
    return f"{uid}.csv"


def _check_times(manifest: dict, trajs: dict, mpath: str, d: Path) -> None:
    """The manifest's end time (``duration``, the landing's end) against every file's."""
    ends = [manifest.get("duration")]
    land = manifest.get("land")
    if isinstance(land, dict):
        ends.append(land.get("t1"))
    for end in ends:
        if end is None:
            continue
        if isinstance(end, bool) or not isinstance(end, (int, float)) or not end >= 0:
            raise SwarmFileError(mpath, None, "duration", f"must be a time >= 0 s, got {end!r}")
        for uid, tr in trajs.items():
            if abs(tr.duration - float(end)) > 1e-6 * max(1.0, float(end)):
                raise SwarmFileError(str(d / unit_file_name(uid)), None, "duration",
                                     f"lasts {tr.duration:.6f} s but the manifest says the "
                                     f"flight ends at {float(end):.6f} s")
