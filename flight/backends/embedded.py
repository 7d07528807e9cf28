"""Which vehicles a hardware backend flies, and the SITL ``fly`` starts for it when simulated.

The swarm file's ``uri`` fields decide: for ``cflib`` a unit without one or with
``udp://127.0.0.1:PORT`` (or ``localhost``) is simulated, ``radio://``, ``usb://`` or another host
is a real Crazyflie; for ``mavlink`` no ``uri`` or a UDP/TCP loopback address is simulated, serial
devices and other hosts are real. A file that mixes both is refused. For a simulated swarm,
:func:`start_embedded` starts the SITL and the matching endpoints as child processes on free
loopback ports; ``fly --no-sim`` flies the file's addresses as they are. docs/backends.md has the
details."""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["HARDWARE_BACKENDS", "check_request", "simulated_units", "wants_sitl", "EmbeddedSitl",
           "start_embedded"]

HARDWARE_BACKENDS = ("cflib", "mavlink")
"""Backends that speak a vehicle protocol (real radios, or the SITL's endpoints)."""

_LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def _cflib_loopback(uri: str) -> bool:
    if not uri.startswith("udp://"):
        return False
    host = uri[len("udp://"):].rsplit(":", 1)[0]
    return host in _LOOPBACK


def _mavlink_loopback(uri: str) -> bool:
    for prefix in ("udpout:", "udpin:", "udp:", "tcp:", "tcpin:"):
        if uri.startswith(prefix) and "://" not in uri:
            host = uri[len(prefix):].rsplit(":", 1)[0]
            return host in _LOOPBACK
    return False


def check_request(backend: str, *, lockstep: bool = False, connect: Sequence[str] = (),
                  no_sim: bool = False) -> None:
    """Refuse, before any planning, what ``backend`` cannot fly.

    Raises
    ------
    UnsupportedError
        ``lockstep`` or ``connect`` with ``cflib`` / ``mavlink`` (their vehicles run on their
        own clock and are reached through the swarm file's ``uri`` fields); ``no_sim`` with
        ``sim`` but no ``connect``.
    """
    from transformars.errors import UnsupportedError

    if backend == "sim":
        if no_sim and not connect:
            raise UnsupportedError("backend 'sim' without its embedded SITL needs "
                                   "--connect ENDPOINT (a running 'transformars sim')")
        return
    if lockstep:
        raise UnsupportedError(
            f"backend {backend!r} cannot fly in lock-step: its vehicles (and the SITL's "
            f"{'CRTP' if backend == 'cflib' else 'MAVLink'} endpoints) run on their own clock")
    if connect:
        raise UnsupportedError(
            f"--connect names a Zenoh SITL (backend 'sim'); backend {backend!r} reaches its "
            "vehicles through the swarm file's uri fields (against a running 'transformars "
            f"sim SWARM {'--crtp' if backend == 'cflib' else '--mavlink'}', fly with --no-sim)")


def simulated_units(backend: str, swarm: Any) -> tuple[list[str], list[str]]:
    """The units of ``swarm`` whose address is a simulated one for ``backend``, and the others.

    Parameters
    ----------
    backend : str
        ``cflib`` or ``mavlink``.
    swarm : transformars.model.Swarm

    Returns
    -------
    (simulated, real) : tuple of list of str
        Unit ids, in file order.
    """
    test: Callable[[str], bool] = _cflib_loopback if backend == "cflib" else _mavlink_loopback
    sim, real = [], []
    for u in swarm.units:
        (sim if not u.uri or test(str(u.uri).strip()) else real).append(u.id)
    return sim, real


def wants_sitl(backend: str, swarm: Any) -> bool:
    """True when every unit of ``swarm`` is addressed as simulated for ``backend`` (no
    ``uri``, or a loopback one), False when every unit is a real vehicle.

    Raises
    ------
    UnsupportedError
        When the file mixes simulated and real addresses (naming both kinds of units).
    """
    from transformars.errors import UnsupportedError

    if backend not in HARDWARE_BACKENDS:
        return backend == "sim"
    sim, real = simulated_units(backend, swarm)
    if sim and real:
        raise UnsupportedError(
            f"{swarm.path}: units {', '.join(sim)} are addressed as simulated (no uri or a "
            f"loopback one) and units {', '.join(real)} as real vehicles; backend {backend!r} "
            "flies either the SITL or real vehicles, not both (give every unit a real uri, "
            "or use --no-sim to fly the addresses as they are)")
    return bool(sim)


@dataclasses.dataclass
class EmbeddedSitl:
    """The SITL and endpoint processes ``fly`` started for a hardware backend.

    Attributes
    ----------
    swarm : transformars.model.Swarm
        The swarm to give the transport (with the endpoints' addresses for cflib).
    options : dict
        Keyword options for :func:`flight.backends.open_transport`.
    description : str
        One line naming the processes and ports (for progress output).
    """

    swarm: Any
    options: dict
    description: str
    _stop: Callable[[], None]

    def stop(self) -> None:
        """Stop the endpoints and the SITL (idempotent)."""
        stop, self._stop = self._stop, (lambda: None)
        stop()


def start_embedded(backend: str, swarm: Any, *, speed: float = 1.0, seed: int | None = None,
                   sitl_args: Sequence[str] = (), endpoint_args: Sequence[str] = (),
                   vehicle_faults: bool = False) -> EmbeddedSitl:
    """Start the SITL and the ``backend``'s endpoints for ``swarm`` as child processes.

    Parameters
    ----------
    backend : str
        ``cflib`` (CRTP endpoints on UDP, cflib's ``udp://`` driver) or ``mavlink`` (MAVLink
        endpoints on UDP).
    swarm : transformars.model.Swarm
        The loaded swarm file (``swarm.path`` is what the SITL loads for MAVLink).
    speed : float
        SITL seconds per wall second (MAVLink: must be 1, its vehicles live in wall time).
    seed : int or None
        SITL noise seed.
    sitl_args : sequence of str
        More ``python -m sim_backend`` options (``--noise``, ``--latency``, ``--physics``).
    endpoint_args : sequence of str
        More options of the endpoint process (``python -m sim_backend.crtp`` or
        ``python -m sim_backend.mavlink``).
    vehicle_faults : bool
        The endpoints report a fault only as a real vehicle would, so that the flight side
        must detect it from telemetry (MAVLink: ESC_INFO and SYS_STATUS, no simulator
        message). The CRTP endpoints always do: a Crazyflie plays the swarm file's
        ``mission.faults`` in its motor log (:func:`sim_backend.crtp.launch.start_crtp_sitl`).

    Returns
    -------
    EmbeddedSitl

    Raises
    ------
    UnsupportedError
        For MAVLink at a speed other than 1, or an unknown backend.
    SitlStartError
        When a process does not start.
    """
    from transformars.errors import UnsupportedError

    args = list(sitl_args)
    if seed is not None:
        args += ["--seed", str(int(seed))]
    if backend == "cflib":
        from sim_backend.crtp.launch import start_crtp_sitl

        crtp = start_crtp_sitl(swarm, speed=speed, extra_args=args,
                               bridge_args=tuple(endpoint_args))
        return EmbeddedSitl(crtp.swarm, {}, crtp.description, crtp.stop)
    if backend == "mavlink":
        if float(speed) != 1.0:
            raise UnsupportedError(
                f"backend 'mavlink' needs a real-time SITL (MAVLink vehicles live in wall-clock "
                f"time): --speed must be 1, not {speed:g}")
        from flight.backends.mavlink_backend import default_uri
        from sim_backend.mavlink.launch import start_mavlink_sitl

        sim = start_mavlink_sitl(swarm.path, len(swarm.units), sitl_args=args,
                                 bridge_args=endpoint_args,
                                 fault_telemetry="esc" if vehicle_faults else "both")
        uris = {u.id: default_uri(k, sim.base_port) for k, u in enumerate(swarm.units)}
        last = sim.base_port + len(swarm.units) - 1
        return EmbeddedSitl(swarm, {"uris": uris}, f"SITL at {sim.endpoint}, MAVLink "
                            f"endpoints udp 127.0.0.1:{sim.base_port}..{last}", sim.stop)
    raise UnsupportedError(f"no embedded SITL endpoints for backend {backend!r}")


@contextlib.contextmanager
def watching(swarm_path: str, *, view: bool, view_port: int | None = None,
             view_hold_s: float = 0.0, record: str | None = None, connect: Sequence[str] = (),
             zenoh_config: str | None = None) -> Iterator[list[str]]:
    """Watch a flight (``fly --view/--record``) with the SITL's watcher process
    (:func:`sim_backend.launch.start_watcher`: live view, MCAP recording).

    Yields the options for the embedded SITL to start with (``--connect`` to the watcher), or
    none when the SITL runs already (``connect``: the watcher connects to it). Prints the
    view's ``VIEW`` line. On a normal exit the view stays ``view_hold_s`` wall s; then the
    watcher stops and the recording is finished.

    Raises
    ------
    SitlStartError
        When the watcher does not start (viser or mcap missing: the line says how to install).
    """
    import time

    from sim_backend.launch import start_watcher

    args = [a for ep in connect for a in ("--connect", ep)]
    if zenoh_config:
        args += ["--zenoh-config", zenoh_config]
    if view:
        args += ["--view"] + ([] if view_port is None else ["--view-port", str(view_port)])
    if record:
        args += ["--record", os.fspath(record)]
    watcher = start_watcher(swarm_path, args)
    try:
        for line in watcher.output_lines():
            if line.startswith("VIEW "):
                print(line.strip(), flush=True)
        yield [] if connect else ["--connect", watcher.endpoint]
        if view and view_hold_s > 0:
            print(f"the view stays open {view_hold_s:g} s (Ctrl-C ends it)", flush=True)
            time.sleep(view_hold_s)
    finally:
        watcher.stop(timeout_s=30.0)
