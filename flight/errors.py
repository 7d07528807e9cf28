"""Typed exceptions of the flight stack (all are :class:`TransforMARSError`).

``SitlStartError`` is :class:`transformars.errors.SitlStartError` (the SITL's launcher in
:mod:`sim_backend.launch` raises it, and ``sim_backend`` never imports ``flight``).

The CLI turns each into one line on stderr and exit status 1, never a traceback.
"""

from __future__ import annotations

from transformars.errors import SitlStartError, TransforMARSError, UnsupportedError

__all__ = [
    "FlightError",
    "BackendUnavailableError",
    "LinkLostError",
    "SitlStartError",
    "CommandRejectedError",
]


class FlightError(TransforMARSError):
    """A flight could not be started or carried on (the swarm was made safe where possible)."""


class BackendUnavailableError(UnsupportedError):
    """The transport backend asked for does not exist (yet) in this build."""


class LinkLostError(FlightError):
    """The flight side stopped hearing the vehicles (or the SITL) within the link timeout."""


class CommandRejectedError(FlightError):
    """A transport refused a command (unknown unit, bad argument, not connected)."""
