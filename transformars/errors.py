"""Typed exceptions of the TransforMARS packages.

Every error is one clear sentence naming the culprit; the CLI turns them into a
message on stderr and an exit status, never a traceback.
"""

from __future__ import annotations

__all__ = [
    "TransforMARSError",
    "SwarmFileError",
    "InfeasibleError",
    "PlanTimeLimitError",
    "UnsupportedError",
    "VerificationError",
    "SitlStartError",
]


class TransforMARSError(Exception):
    """Base class of every error this project raises on purpose."""


class SwarmFileError(TransforMARSError):
    """A swarm file is malformed; names the file, the line and the field.

    Parameters
    ----------
    path : str
        The swarm file (or ``"<string>"``).
    line : int or None
        1-based line of the offending node, when known.
    field : str
        Dotted path of the field, e.g. ``units[3].cell``.
    message : str
        What is wrong, as a sentence fragment.
    """

    def __init__(self, path: str, line: int | None, field: str, message: str) -> None:
        self.path = path
        self.line = line
        self.field = field
        self.message = message
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {field}: {message}")


class InfeasibleError(TransforMARSError):
    """A request that cannot be met (no controllable plan, unreachable target, ...)."""


class PlanTimeLimitError(InfeasibleError):
    """The reconfiguration search ran past its time limit (no partial plan is returned)."""


class UnsupportedError(TransforMARSError):
    """A method asked for input outside the limits it was designed for."""


class VerificationError(TransforMARSError):
    """A plan or a trajectory set failed an independent check."""


class SitlStartError(TransforMARSError):
    """A SITL process (server, CRTP or MAVLink endpoints) did not start or did not print its
    readiness line in time; names the command and quotes its last words on stderr."""
