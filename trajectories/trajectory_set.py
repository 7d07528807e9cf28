"""A trajectory set: one piecewise polynomial per unit on one clock, plus its manifest.

On disk (``transformars trajectories ... --out DIR``): ``DIR/<unit id>.csv`` per unit (the
33-column uav_trajectories format, t = 0 at take-off, ending when the unit has landed) and
``DIR/manifest.json`` (what the flight driver and the validator need: geometry, limits,
steps with their undock and dock instants, contact windows, bodies over time, uploads, and
the SHA-256 of every unit file, ``units[id].sha256``).

The hash of a set (:func:`set_sha256`) is the SHA-256 of the bytes of ``manifest.json``
followed by the bytes of the files named in its ``units[*].file``, in ``sorted()`` order of
those names, as on disk; a set held in memory is hashed as :func:`write_trajectory_dir` would
write it (:func:`encode_trajectory_set`), a directory as it is (:func:`directory_sha256`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from trajectories.csv_format import encode_csv, read_csv
from trajectories.pieces import PiecewisePolynomial
from transformars.errors import SwarmFileError
from transformars.plan_io import loads_json_strict
from transformars.swarmfile import check_id, read_regular_file

__all__ = ["TrajectorySet", "write_trajectory_dir", "read_trajectory_dir", "unit_file_name",
           "MANIFEST", "MAX_MANIFEST_BYTES", "encode_trajectory_set", "set_sha256",
           "trajectory_set_sha256", "directory_sha256", "file_digest_problems"]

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


def encode_trajectory_set(tset: TrajectorySet) -> dict[str, bytes]:
    """The files of ``tset`` as :func:`write_trajectory_dir` writes them: file name -> bytes.

    The manifest written is ``tset.manifest`` with ``units[id].sha256``, the SHA-256 (hex) of
    each unit file's bytes, added.
    """
    manifest = dict(tset.manifest)
    units = {u: dict(e) for u, e in (manifest.get("units") or {}).items()}
    files: dict[str, bytes] = {}
    for uid, traj in tset.trajectories.items():
        name = unit_file_name(uid)  # ids are plain names: the file stays in its folder
        entry = units.setdefault(uid, {})
        entry["file"] = name
        data = encode_csv(traj)
        files[name] = data
        entry["sha256"] = hashlib.sha256(data).hexdigest()
    manifest["units"] = units
    text = json.dumps(manifest, indent=1) + "\n"
    return {MANIFEST: text.encode("utf-8"), **files}


def set_sha256(files: Mapping[str, bytes]) -> str:
    """SHA-256 (hex) of a set's files: ``manifest.json`` first, then the unit files in
    ``sorted()`` order of their names."""
    h = hashlib.sha256(files[MANIFEST])
    for name in sorted(n for n in files if n != MANIFEST):
        h.update(files[name])
    return h.hexdigest()


def trajectory_set_sha256(tset: TrajectorySet) -> str:
    """The hash of ``tset`` as it would be written (:func:`set_sha256`)."""
    return set_sha256(encode_trajectory_set(tset))


def _unit_files(manifest: Mapping) -> dict[str, str]:
    units = manifest.get("units") or {}
    return {uid: (e.get("file", f"{uid}.csv") if isinstance(e, dict) else f"{uid}.csv")
            for uid, e in units.items()}


def directory_sha256(directory: str | os.PathLike) -> str:
    """The hash of a trajectory directory as it is on disk (:func:`set_sha256`).

    Raises
    ------
    SwarmFileError
        When the manifest or a unit file cannot be read.
    """
    d = Path(directory)
    files = {MANIFEST: _read_bytes(d / MANIFEST, "manifest")}
    manifest = json.loads(files[MANIFEST])
    for uid, name in _unit_files(manifest).items():
        files[name] = _read_bytes(d / name, f"units.{uid}.file")
    return set_sha256(files)


def file_digest_problems(directory: str | os.PathLike) -> list[str]:
    """Unit files of a trajectory directory whose bytes do not match the manifest's
    ``sha256`` (an edit after generation, however small), or that have none: one sentence
    each; empty when every file is as generated."""
    d = Path(directory)
    manifest = json.loads(_read_bytes(d / MANIFEST, "manifest"))
    out = []
    for uid, name in _unit_files(manifest).items():
        entry = manifest["units"][uid]
        want = entry.get("sha256") if isinstance(entry, dict) else None
        got = hashlib.sha256(_read_bytes(d / name, f"units.{uid}.file")).hexdigest()
        if want is None:
            out.append(f"{name} has no sha256 in the manifest")
        elif got != want:
            out.append(f"{name} changed after generation (sha256 {got[:12]}..., the manifest "
                       f"says {str(want)[:12]}...)")
    return out


def _read_bytes(path: Path, field: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise SwarmFileError(str(path), None, field, exc.strerror or str(exc)) from None


def write_trajectory_dir(tset: TrajectorySet, out_dir: str | os.PathLike) -> str:
    """Write ``<id>.csv`` per unit and ``manifest.json`` (with each unit file's sha256) into
    ``out_dir`` (created if needed); returns the set's hash (:func:`set_sha256`)."""
    out = Path(out_dir)
    for uid in tset.trajectories:
        problem = check_id(uid)
        if problem:
            raise SwarmFileError(str(out), None, "units", problem)
    out.mkdir(parents=True, exist_ok=True)
    files = encode_trajectory_set(tset)
    for name, data in files.items():
        (out / name).write_bytes(data)
    return set_sha256(files)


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
