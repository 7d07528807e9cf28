"""Start a SITL server and a CRTP bridge beside it (for ``fly``, tests, benchmarks, scripts).

Built on the one launcher, :mod:`sim_backend.launch`. :func:`crtp_sitl` starts a SITL server
process for the Crazyflie view of a swarm (:func:`~sim_backend.crtp.bridge.crazyflie_swarm`:
no rotor faults) and a :class:`~sim_backend.crtp.bridge.CrtpBridge` in this process on free UDP
ports, so that a test can read the firmware objects (the raw trajectory memory) directly.
:func:`start_crtp_sitl` starts both as child processes (what ``fly --backend cflib`` runs for
a simulated swarm), the bridge playing the swarm's ``mission.faults`` in the motor logs;
:func:`bridge_beside_server` starts the bridge process for a server this process runs
(``transformars sim --crtp``).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import threading
from collections.abc import Sequence
from typing import Any

import yaml

from sim_backend.crtp.bridge import BridgeError, CrtpBridge, crazyflie_swarm, played_faults_of
from sim_backend.launch import ChildProcess, free_udp_ports, start_endpoints, start_server
from sim_backend.ready import SitlKind
from transformars.errors import SitlStartError
from transformars.model import Swarm

__all__ = ["CrtpSitl", "crtp_sitl", "with_uris", "start_bridge_process", "BridgeBesideServer",
           "bridge_beside_server", "CrtpSitlProcesses", "start_crtp_sitl"]


def _write_swarm(swarm: Swarm) -> str:
    from transformars.swarmfile import swarm_to_dict

    fd, path = tempfile.mkstemp(prefix="crtp_sitl_", suffix=".yaml")
    with os.fdopen(fd, "w") as fh:
        yaml.safe_dump(swarm_to_dict(swarm), fh, sort_keys=False)
    return path


def _start_crazyflie_server(swarm: Swarm, speed: float, extra_args: Sequence[str]
                            ) -> tuple[ChildProcess, str]:
    """A SITL server of ``crazyflie_swarm(swarm)`` (from a temporary swarm file, removed when
    it stops) and that file's path."""
    path = _write_swarm(crazyflie_swarm(swarm))
    try:
        return start_server(path, ["--speed", repr(float(speed)), *extra_args],
                            remove_on_stop=(path,)), path
    except BaseException:
        os.unlink(path)
        raise


def start_bridge_process(swarm_file: str, endpoint: str, base_port: int, *,
                         latency_s: float = 0.0, extra_args: Sequence[str] = (),
                         ready_timeout_s: float = 60.0) -> ChildProcess:
    """Run ``python -m sim_backend.crtp SWARM --connect ENDPOINT`` as a child process (the
    bridge in its own process, as ``transformars sim --crtp`` runs it) and wait until ready.

    Raises
    ------
    SitlStartError
        When it does not start (its ports taken meanwhile among others).
    """
    return start_endpoints(SitlKind.CRTP, swarm_file, endpoint, base_port,
                           ["--latency", repr(float(latency_s)), *extra_args],
                           timeout_s=ready_timeout_s)


def with_uris(swarm: Swarm, base_port: int, host: str = "127.0.0.1") -> Swarm:
    """The swarm with unit k addressed as ``udp://host:base_port + k``."""
    units = tuple(dataclasses.replace(u, uri=f"udp://{host}:{base_port + k}")
                  for k, u in enumerate(swarm.units))
    return dataclasses.replace(swarm, units=units)


@dataclasses.dataclass
class CrtpSitl:
    """A SITL process and its CRTP bridge; ``swarm`` has the bridge's URIs."""

    sitl: ChildProcess
    bridge: CrtpBridge
    swarm: Swarm

    def stop(self) -> None:
        self.bridge.stop()
        self.sitl.stop()

    def __enter__(self) -> CrtpSitl:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def crtp_sitl(swarm: Swarm, *, speed: float = 1.0, sitl_args: Sequence[str] = (),
              attempts: int = 2, play_faults: bool = True, **bridge_options: Any) -> CrtpSitl:
    """A SITL serving ``crazyflie_swarm(swarm)`` and a bridge on free UDP ports.

    ``bridge_options`` go to :class:`CrtpBridge` (``latency_s``, ``silent_units``, ``vbat``,
    ``no_motor_log``, ...). With ``play_faults`` the bridge plays ``swarm``'s
    ``mission.faults`` in the motor logs. The returned ``swarm`` is ``swarm`` with the bridge's
    ``udp://`` URIs. A start that fails on ports (taken meanwhile by another process) is tried
    again ``attempts`` times.
    """
    fixed_base = bridge_options.pop("base_port", None)
    if play_faults and "played_faults" not in bridge_options:
        bridge_options["played_faults"] = played_faults_of(swarm)
    for attempt in range(attempts):
        sitl, _ = _start_crazyflie_server(swarm, speed, sitl_args)
        try:
            base = fixed_base or free_udp_ports(len(swarm.units), broadcast=True)
            bridge = CrtpBridge(swarm, sitl.endpoint, base_port=base, **bridge_options)
            bridge.start()
        except (BridgeError, OSError):
            # a port taken between choosing and binding it, or a SITL that never published:
            # start afresh on new ports
            sitl.stop()
            if attempt + 1 >= attempts:
                raise
            continue
        except BaseException:
            sitl.stop()
            raise
        return CrtpSitl(sitl, bridge, with_uris(swarm, base))
    raise BridgeError("unreachable")


@dataclasses.dataclass
class CrtpSitlProcesses:
    """A SITL process and a CRTP bridge process (:func:`start_crtp_sitl`).

    Attributes
    ----------
    swarm : Swarm
        The swarm with the bridge's ``udp://127.0.0.1:PORT`` URIs (give it to the transport).
    description : str
        One line naming the SITL endpoint and the UDP ports.
    sitl, bridge : sim_backend.launch.ChildProcess
        The two child processes.
    base_port : int
        UDP port of the first unit (the broadcast endpoint is ``base_port - 1``).
    played_file : str or None
        The swarm file the bridge plays the faults of (a temporary copy, removed on stop).
    """

    swarm: Swarm
    description: str
    sitl: ChildProcess
    bridge: ChildProcess
    base_port: int
    played_file: str | None = None
    _stopped: bool = False

    @property
    def broadcast_uri(self) -> str:
        """The bridge's broadcast endpoint (``CflibTransport(broadcast_uri=...)``)."""
        return f"udp://127.0.0.1:{self.base_port - 1}"

    def stop(self) -> None:
        """Stop the bridge, then the SITL (idempotent; each SIGTERM then SIGKILL, bounded by
        about 10 s a process)."""
        if self._stopped:
            return
        self._stopped = True
        try:
            self.bridge.stop()
        finally:
            self.sitl.stop()
            if self.played_file:
                try:
                    os.unlink(self.played_file)
                except OSError:
                    pass

    def __enter__(self) -> CrtpSitlProcesses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_crtp_sitl(swarm: Swarm, *, speed: float = 1.0, extra_args: Sequence[str] = (),
                    play_faults: bool = True, bridge_args: Sequence[str] = ()
                    ) -> CrtpSitlProcesses:
    """Start a SITL serving ``crazyflie_swarm(swarm)`` and a CRTP bridge for it, both as child
    processes on free loopback ports.

    Parameters
    ----------
    swarm : Swarm
        The swarm as loaded (its ``mission.faults`` are played by the bridge, never injected
        by the SITL, whose copy has neither rotor nor mission faults).
    speed : float
        SITL seconds per wall second.
    extra_args : sequence of str
        More ``python -m sim_backend`` options (``--seed``, ``--noise``, ``--latency``).
    play_faults : bool
        Have the bridge play ``swarm``'s ``mission.faults`` in the units' motor logs
        (``python -m sim_backend.crtp --play-faults FILE``; mission time from the first
        take-off command the bridge received).
    bridge_args : sequence of str
        More ``python -m sim_backend.crtp`` options (``--latency``, ``--silence UNIT@T``,
        ``--no-motor-log UNIT``).

    Returns
    -------
    CrtpSitlProcesses
        ``.swarm`` (with the bridge's ``udp://`` URIs), ``.stop()``, ``.description``.

    Raises
    ------
    SitlStartError
        When a process does not start (the bridge is tried once more on new ports if its
        ports were taken meanwhile).
    """
    played_file = None
    if play_faults and played_faults_of(swarm):
        played_file = _write_swarm(swarm)
    sitl = None
    try:
        sitl, served_file = _start_crazyflie_server(swarm, speed, extra_args)
        extra = (["--play-faults", played_file] if played_file else []) + list(bridge_args)
        base, bridge = _start_bridge_on_free_ports(sitl, served_file, len(swarm.units), extra)
    except BaseException:
        if sitl is not None:
            sitl.stop()
        if played_file:
            os.unlink(played_file)
        raise
    last = base + len(swarm.units) - 1
    desc = (f"SITL at {sitl.endpoint}, CRTP endpoints udp://127.0.0.1:{base}..{last} "
            f"(broadcast {base - 1})")
    if played_file:
        desc += f", {len(played_faults_of(swarm))} mission fault(s) played in the motor logs"
    return CrtpSitlProcesses(with_uris(swarm, base), desc, sitl, bridge, base, played_file)


def _start_bridge_on_free_ports(sitl: ChildProcess, swarm_file: str, n_units: int,
                                extra: Sequence[str]) -> tuple[int, ChildProcess]:
    """The bridge process on free UDP ports (tried again once on new ports: a port may be
    taken between choosing and binding it); its base port and the process."""
    attempt = 0
    while True:
        attempt += 1
        base = free_udp_ports(n_units, broadcast=True)
        try:
            return base, start_bridge_process(swarm_file, sitl.endpoint, base, extra_args=extra)
        except SitlStartError:
            if attempt >= 2 or not sitl.alive():
                raise


class BridgeBesideServer:
    """A bridge child process started in the background for a server about to run.

    :meth:`stop` ends it; :attr:`process` is the
    :class:`~sim_backend.launch.ChildProcess` once it is ready (None before), :attr:`error`
    what went wrong if it could not start.
    """

    def __init__(self, cmd_args: dict[str, Any]) -> None:
        self.process: ChildProcess | None = None
        self.error: BaseException | None = None
        self._args = cmd_args
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="crtp-bridge-launcher",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            proc = start_bridge_process(**self._args)
        except BaseException as exc:  # noqa: BLE001 - reported on stderr and kept
            self.error = exc
            print(f"error: the CRTP bridge did not start: {exc}", file=sys.stderr, flush=True)
            return
        if self._stopped.is_set():
            proc.stop()
            return
        self.process = proc
        print(proc.ready_line, flush=True)

    def stop(self) -> None:
        """Stop the bridge process (idempotent)."""
        self._stopped.set()
        self._thread.join(timeout=65.0)
        if self.process is not None:
            self.process.stop()
            self.process = None


def bridge_beside_server(swarm_file: str, server_options: Any, *, base_port: int = 19850,
                         latency_s: float = 0.0, silence: Sequence[str] = (),
                         broadcast_port: int | None = None,
                         play_faults: bool | str = True) -> BridgeBesideServer:
    """Start the CRTP bridge as a child process for a SITL server that this process is about
    to run with ``server_options`` (:class:`sim_backend.server.ServerOptions`).

    The bridge connects to the server's first listen endpoint (``tcp/127.0.0.1:7447`` when
    none is given) and waits for its states; its readiness line (``READY transformars-crtp
    ...``) is printed on stdout once its UDP ports are open. ``silence`` holds ``UNIT@T``
    strings (``--silence`` of ``python -m sim_backend.crtp``). ``play_faults``: True plays
    ``swarm_file``'s own ``mission.faults`` in the motor logs (the server serves
    ``crazyflie_swarm(swarm)``, which has none), a path plays that file's, False none
    (``--play-faults FILE`` of the bridge).
    """
    listen = tuple(getattr(server_options, "listen", ()) or ())
    endpoint = listen[0] if listen else "tcp/127.0.0.1:7447"
    extra: list[str] = []
    for s in silence:
        extra += ["--silence", str(s)]
    if broadcast_port is not None:
        extra += ["--broadcast-port", str(int(broadcast_port))]
    if play_faults:
        extra += ["--play-faults", str(swarm_file if play_faults is True else play_faults)]
    cfg = getattr(server_options, "zenoh_config", None)
    if cfg:
        extra += ["--zenoh-config", str(cfg)]
    return BridgeBesideServer(dict(swarm_file=str(swarm_file), endpoint=endpoint,
                                   base_port=int(base_port), latency_s=float(latency_s),
                                   extra_args=extra))
