"""Start a SITL and its MAVLink endpoints as child processes (for ``fly``, tests and benches).

:func:`start_mavlink_sitl` runs ``python -m sim_backend SWARM --listen tcp/127.0.0.1:<free>``
and ``python -m sim_backend.mavlink SWARM --connect <that> --base-port <free range>`` through
the one launcher (:mod:`sim_backend.launch`), waits for both readiness lines and returns a
:class:`MavlinkSitl` whose :attr:`~MavlinkSitl.base_port` goes to the MAVLink transport
(``create_transport(swarm, base_port=...)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sim_backend.launch import ChildProcess, free_udp_ports, start_endpoints, start_server
from sim_backend.ready import SitlKind
from transformars.vehicle_links.mavlink import FAULT_TELEMETRY

__all__ = ["MavlinkSitl", "start_mavlink_sitl"]


@dataclass
class MavlinkSitl:
    """A SITL process and its MAVLink endpoints process.

    Attributes
    ----------
    sitl, bridge : sim_backend.launch.ChildProcess
    endpoint : str
        The SITL's Zenoh endpoint.
    base_port : int
        UDP port of the first unit's MAVLink endpoint.
    """

    sitl: ChildProcess
    bridge: ChildProcess
    endpoint: str
    base_port: int

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop both processes, the endpoints first (each SIGTERM, then SIGKILL after
        ``timeout_s``)."""
        try:
            self.bridge.stop(timeout_s)
        finally:
            self.sitl.stop(timeout_s)

    def __enter__(self) -> MavlinkSitl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_mavlink_sitl(
    swarm_path: str,
    n_units: int,
    *,
    sitl_args: Sequence[str] = (),
    bridge_args: Sequence[str] = (),
    ready_timeout_s: float = 60.0,
    fault_telemetry: str = "both",
) -> MavlinkSitl:
    """Start the SITL and its MAVLink endpoints; blocks until both are ready.

    Parameters
    ----------
    swarm_path : str
    n_units : int
        Units in the swarm file (ports to reserve).
    sitl_args, bridge_args : sequence of str
        More options of ``python -m sim_backend`` and of ``python -m sim_backend.mavlink``
        (e.g. ``["--loss", "0.1"]``).
    ready_timeout_s : float
        Wall seconds to wait for each readiness line.
    fault_telemetry : str
        How the vehicles report a fault (``--fault-telemetry``): ``"both"`` (default),
        ``"sim"`` (the simulator's messages only) or ``"esc"`` (only what a real PX4 vehicle
        sends: ESC_INFO failure flags and SYS_STATUS propulsion health).

    Raises
    ------
    ValueError
        For an unknown ``fault_telemetry``.
    transformars.errors.SitlStartError
        If a process exits or stays silent.
    """
    if fault_telemetry not in FAULT_TELEMETRY:
        raise ValueError(f"fault_telemetry must be 'both', 'sim' or 'esc', not "
                         f"{fault_telemetry!r}")
    sitl = start_server(str(swarm_path), sitl_args, timeout_s=ready_timeout_s)
    try:
        base = free_udp_ports(n_units)
        bridge = start_endpoints(SitlKind.MAVLINK, str(swarm_path), sitl.endpoint, base,
                                 ["--fault-telemetry", fault_telemetry, *bridge_args],
                                 timeout_s=ready_timeout_s)
    except BaseException:
        sitl.stop()
        raise
    return MavlinkSitl(sitl, bridge, sitl.endpoint, base)
