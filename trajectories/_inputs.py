"""Shared input handling of the two CLI commands: PLAN.json, a swarm file or a directory."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["load_plan_doc"]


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
