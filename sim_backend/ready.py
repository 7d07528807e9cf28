"""The readiness line each SITL process prints on stdout once it serves.

Four kinds of SITL process print one (:class:`SitlKind`): the Zenoh server
(``python -m sim_backend``), the CRTP endpoints (``python -m sim_backend.crtp``), the MAVLink
endpoints (``python -m sim_backend.mavlink``) and the watcher (``python -m sim_backend.watch``:
live view, recording); ``transformars sim --crtp`` / ``--mavlink``
prints the server's and the endpoints'. A line is the kind's prefix and ``name=value`` fields::

    READY transformars-sim swarm=<name> units=<n> listen=<endpoints> connect=<endpoints> ...
    READY transformars-crtp swarm=<name> units=<n> ... connect=<endpoint> latency=<s>
    READY transformars-mavlink swarm=<name> units=<n> ... sitl=<endpoint>
    READY transformars-watch swarm=<name> listen=<endpoint>

The processes write their line with :attr:`SitlKind.prefix`; :mod:`sim_backend.launch` waits
for it and reads its fields with :func:`ready_fields`. Standard library only.
"""

from __future__ import annotations

import enum

__all__ = ["SitlKind", "ready_fields"]


class SitlKind(enum.Enum):
    """A kind of SITL process; the value is its command module (``python -m <value>``)."""

    SERVER = "sim_backend"
    """The Zenoh SITL server (``READY transformars-sim``)."""
    CRTP = "sim_backend.crtp"
    """The Crazyflie endpoints, a CRTP bridge onto a server (``READY transformars-crtp``)."""
    MAVLINK = "sim_backend.mavlink"
    """The PX4-like MAVLink endpoints onto a server (``READY transformars-mavlink``)."""
    WATCH = "sim_backend.watch"
    """The watcher of a server's traffic: live view, MCAP recording (``READY
    transformars-watch``)."""

    @property
    def prefix(self) -> str:
        """Start of the readiness line, e.g. ``"READY transformars-sim"``."""
        return _PREFIX[self]

    @property
    def endpoint_field(self) -> str:
        """The field naming the server's Zenoh endpoint (where it listens, or the bridge
        connects to)."""
        return _ENDPOINT_FIELD[self]


_PREFIX = {SitlKind.SERVER: "READY transformars-sim", SitlKind.CRTP: "READY transformars-crtp",
           SitlKind.MAVLINK: "READY transformars-mavlink",
           SitlKind.WATCH: "READY transformars-watch"}
_ENDPOINT_FIELD = {SitlKind.SERVER: "listen", SitlKind.CRTP: "connect",
                   SitlKind.MAVLINK: "sitl", SitlKind.WATCH: "listen"}


def ready_fields(line: str) -> dict[str, str]:
    """The ``name=value`` fields of a readiness line (words without ``=`` are left out)."""
    out = {}
    for word in line.split():
        name, eq, value = word.partition("=")
        if eq:
            out[name] = value
    return out
