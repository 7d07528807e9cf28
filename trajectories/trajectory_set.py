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

__all__ = ["TrajectorySet", "write_trajectory_dir", "read_trajectory_dir", "MANIFEST"]

MANIFEST = "manifest.json"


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
    out.mkdir(parents=True, exist_ok=True)
    units = tset.manifest.get("units", {})
    for uid, traj in tset.trajectories.items():
        name = units.get(uid, {}).get("file", f"{uid}.csv")
        write_csv(out / name, traj)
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
        with open(mpath, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise SwarmFileError(str(mpath), None, "manifest", "no manifest.json in the directory"
                             ) from None
    except json.JSONDecodeError as exc:
        raise SwarmFileError(str(mpath), exc.lineno, "manifest", exc.msg) from None
    units = manifest.get("units")
    if not isinstance(units, dict) or not units:
        raise SwarmFileError(str(mpath), None, "units", "must map unit ids to {file: ...}")
    trajs = {}
    for uid, entry in units.items():
        name = entry.get("file", f"{uid}.csv") if isinstance(entry, dict) else f"{uid}.csv"
        try:
            trajs[uid] = read_csv(d / name)
        except (OSError, ValueError) as exc:
            raise SwarmFileError(str(d / name), None, f"units.{uid}.file", str(exc)) from None
    return TrajectorySet(trajs, manifest)
