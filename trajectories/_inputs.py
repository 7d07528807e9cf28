"""Shared input handling of the two CLI commands: PLAN.json, a swarm file or a directory."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["load_plan_doc", "source_swarm"]


def load_plan_doc(path: str, method: str = "transformars") -> dict:
    """The plan document of a PLAN.json file, or of a swarm file planned on the fly.

    Raises
    ------
    SwarmFileError
        A malformed file (names the file and the field).
    InfeasibleError
        The planner found no safe plan for the swarm file.
    """
    from transformars.errors import SwarmFileError

    p = Path(path)
    if not p.exists():
        raise SwarmFileError(os.fspath(p), None, "<file>", "no such file or directory")
    if p.suffix.lower() == ".json":
        from transformars.plan_io import read_plan

        return read_plan(p)
    from transformars.plan_io import plan_document
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(p)
    return plan_document(swarm, plan_swarm(swarm, method=method))


def source_swarm(explicit: str | None, doc: dict, source: str) -> object:
    """The swarm file a plan or a manifest was made from, loaded and checked.

    Parameters
    ----------
    explicit : str or None
        A swarm file given by the user (``--swarm``); its hash is not compared.
    doc : dict
        The PLAN.json document or the manifest, with its ``swarm_file`` reference.
    source : str
        The input, for messages (a swarm file given as the input is its own source).

    Raises
    ------
    SwarmFileError
        No swarm file named, the named one changed (SHA-256) or is malformed.
    """
    from transformars.errors import SwarmFileError
    from transformars.swarmfile import load_swarm, swarm_file_reference

    if explicit is not None:
        return load_swarm(explicit)
    if Path(source).suffix.lower() in (".yaml", ".yml"):
        return load_swarm(source)
    ref = doc.get("swarm_file")
    if not isinstance(ref, dict) or not isinstance(ref.get("path"), str):
        raise SwarmFileError(source, None, "swarm_file", "names no swarm file to check the "
                             "limits and the geofence against; give it with --swarm")
    now = swarm_file_reference(ref["path"])
    if now is None:
        raise SwarmFileError(source, None, "swarm_file", f"{ref['path']} cannot be read; "
                             "give the swarm file with --swarm")
    if now["sha256"] != ref.get("sha256"):
        raise SwarmFileError(source, None, "swarm_file.sha256",
                             f"{ref['path']} changed since the plan was made (SHA-256 "
                             "differs); re-plan, or give it with --swarm")
    return load_swarm(ref["path"])
