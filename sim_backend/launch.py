"""Start SITL processes as children: the one launcher for the server and both kinds of endpoints.

Every SITL process (:class:`~sim_backend.ready.SitlKind`: the Zenoh server, the CRTP endpoints,
the MAVLink endpoints) is started the same way: :func:`start_child` runs the command, reads its
stdout until the readiness line of each kind it serves (:mod:`sim_backend.ready`), and returns a
:class:`ChildProcess` whose :meth:`~ChildProcess.stop` is bounded (SIGTERM, then SIGKILL).
:func:`start_server` starts ``python -m sim_backend`` on a free loopback port (another port if
the chosen one was taken meanwhile); :func:`start_endpoints` starts the CRTP or MAVLink
endpoints of a running server; :func:`start_watcher` the live view and recorder of one.
:func:`free_tcp_port` and :func:`free_udp_ports` choose ports.

Used by the flight side's SITL backends (:mod:`flight.backends.zenoh_sim`,
:mod:`flight.backends.embedded`), by :mod:`sim_backend.crtp.launch` and
:mod:`sim_backend.mavlink.launch`, and by the tests and benches. Standard library only.
"""

from __future__ import annotations

import collections
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import IO

from sim_backend.ready import SitlKind, ready_fields
from transformars.errors import SitlStartError

__all__ = ["ChildProcess", "start_child", "start_server", "start_endpoints", "start_watcher",
           "module_command", "free_tcp_port", "free_udp_ports", "ephemeral_low"]

OUTPUT_LINES = 1000
"""Lines of a child's stdout kept (the last ones) for :meth:`ChildProcess.output_lines`."""


def ephemeral_low() -> int:
    """Lowest port of the kernel's ephemeral range (Linux's ``ip_local_port_range``; 32768
    where it cannot be read): outgoing connections take their local ports from that range."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_tcp_port(host: str = "127.0.0.1", attempts: int = 200) -> int:
    """A TCP port on ``host`` that was free a moment ago, drawn at random from 10000 up to the
    kernel's ephemeral range (a port the kernel hands out by itself can be taken as the local
    port of any outgoing connection before the caller's child binds it, which happens on a
    busy machine with many Zenoh links); checked free on the wildcard address too.

    Raises
    ------
    OSError
        When no free port is found in ``attempts`` random tries.
    """
    rng = random.Random()  # seeded from the OS: concurrent runs pick different ports
    top = max(ephemeral_low(), 10001)
    for _ in range(attempts):
        port = rng.randrange(10000, top)
        try:
            for addr in (host, "0.0.0.0"):
                with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                    s.bind((addr, port))
        except OSError:
            continue
        return port
    raise OSError(f"no free TCP port on {host} in {attempts} tries below {top}")


def free_udp_ports(n: int, *, broadcast: bool = False, host: str = "127.0.0.1",
                   attempts: int = 200) -> int:
    """A base port such that UDP ports ``base .. base + n - 1`` on ``host`` were free a moment
    ago; with ``broadcast``, ``base - 1`` too (the CRTP endpoints' broadcast port).

    Raises
    ------
    OSError
        When no such range is found in ``attempts`` random tries from 10000 up to the kernel's
        ephemeral range (whose ports client sockets take by themselves, as with TCP).
    """
    rng = random.Random()  # seeded from the OS: concurrent runs pick different ranges
    first = 1 if broadcast else 0
    top = max(ephemeral_low(), 10000 + first + n + 1)
    for _ in range(attempts):
        base = rng.randrange(10000 + first, top - n)
        socks = []
        try:
            for port in range(base - first, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(f"no {n + first} consecutive free UDP ports on {host}")


def module_command(kind: SitlKind, *args: str) -> list[str]:
    """``python -m <kind's module> ARGS`` with this interpreter."""
    return [sys.executable, "-m", kind.value, *args]


@dataclass(eq=False)
class ChildProcess:
    """A SITL process started by :func:`start_child`, ready.

    Attributes
    ----------
    proc : subprocess.Popen
        The process (its stdout is read by a thread of this object; its stderr goes to an
        unnamed temporary file, so neither pipe can fill up).
    ready_lines : dict of SitlKind to str
        The readiness line it printed for each kind it serves.
    endpoint : str
        The server's Zenoh endpoint: where it listens (server) or what it connects to
        (endpoints), from the first kind's readiness line.
    swarm_key : str
        The swarm's chunk in the key expressions (``swarm=`` of that line).
    """

    proc: subprocess.Popen
    ready_lines: dict[SitlKind, str]
    endpoint: str
    swarm_key: str
    _output: collections.deque = field(repr=False)
    _reader: threading.Thread = field(repr=False)
    _stderr: IO[str] = field(repr=False)
    _remove_on_stop: tuple[str, ...] = ()
    _stopped: bool = field(default=False, repr=False)

    @property
    def ready_line(self) -> str:
        """The first readiness line."""
        return next(iter(self.ready_lines.values()))

    def alive(self) -> bool:
        """True while the process runs."""
        return self.proc.poll() is None

    def output_lines(self) -> list[str]:
        """The last :data:`OUTPUT_LINES` lines of its stdout so far (all of it once stopped)."""
        return list(self._output)

    def stderr_text(self) -> str:
        """What it wrote on stderr so far."""
        return _read_all(self._stderr)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, SIGKILL after ``timeout_s`` wall seconds; close its pipes and remove its
        temporary files. Idempotent; blocks at most about ``3 * timeout_s``.

        Returns
        -------
        int or None
            Its exit status (negative: the signal that ended it).
        """
        if not self._stopped:
            self._stopped = True
            _terminate(self.proc, timeout_s)
            self._reader.join(timeout_s)
            for stream in (self.proc.stdout, self._stderr):
                if stream is not None:
                    try:
                        stream.close()
                    except OSError:
                        pass
            for path in self._remove_on_stop:
                try:
                    os.unlink(path)
                except OSError:
                    pass
        return self.proc.returncode

    def __enter__(self) -> ChildProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_child(cmd: Sequence[str], ready: SitlKind | Sequence[SitlKind], *,
                timeout_s: float = 60.0, remove_on_stop: Sequence[str] = ()) -> ChildProcess:
    """Run ``cmd`` and wait until it printed the readiness line of each kind in ``ready``;
    blocks.

    Parameters
    ----------
    cmd : sequence of str
        The command (:func:`module_command`, or ``transformars sim ...``).
    ready : SitlKind or sequence of SitlKind
        The kinds whose readiness lines it prints (``transformars sim --crtp``: the server's
        and the CRTP endpoints').
    timeout_s : float
        Wall seconds to wait for the lines.
    remove_on_stop : sequence of str
        Files the child reads (a temporary swarm file), removed by :meth:`ChildProcess.stop`.

    Raises
    ------
    SitlStartError
        When it exits or stays silent; names the command and quotes its last stderr line.
    """
    kinds = (ready,) if isinstance(ready, SitlKind) else tuple(ready)
    err_fd, err_path = tempfile.mkstemp(prefix="sitl_", suffix=".stderr")
    err_reader = open(err_path, encoding="utf-8", errors="replace")  # noqa: SIM115 - kept
    os.unlink(err_path)
    with os.fdopen(err_fd, "w") as err_writer:
        proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=err_writer, text=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: dict[SitlKind, str] = {}
    output: collections.deque = collections.deque(maxlen=OUTPUT_LINES)
    ready_now = threading.Event()

    def read() -> None:
        try:
            for raw in proc.stdout or ():
                line = raw.rstrip("\n")
                output.append(line)
                for kind in kinds:
                    if kind not in lines and line.startswith(kind.prefix):
                        lines[kind] = line.strip()
                if len(lines) == len(kinds):
                    ready_now.set()
        except (OSError, ValueError):  # closed by stop()
            pass
        finally:
            ready_now.set()

    reader = threading.Thread(target=read, name=f"{kinds[0].value}-stdout", daemon=True)
    reader.start()
    ready_now.wait(timeout_s)
    if len(lines) < len(kinds):
        _terminate(proc, 5.0)
        reader.join(5.0)
        why = (_read_all(err_reader).strip().splitlines() or ["(nothing on stderr)"])[-1]
        err_reader.close()
        if proc.stdout is not None:
            proc.stdout.close()
        missing = ", ".join(k.prefix for k in kinds if k not in lines)
        status = f"exit status {proc.returncode}" if ready_now.is_set() else \
            f"no {missing!r} within {timeout_s:g} s"
        raise SitlStartError(f"{' '.join(cmd[1:4])} ... did not start ({status}): {why}")
    first = ready_fields(lines[kinds[0]])
    endpoint = first.get(kinds[0].endpoint_field, "-").split(",")[0]
    return ChildProcess(proc, {k: lines[k] for k in kinds}, endpoint, first.get("swarm", ""),
                        output, reader, err_reader, tuple(remove_on_stop))


def start_server(swarm_path: str, args: Sequence[str] = (), *, timeout_s: float = 60.0,
                 attempts: int = 3, remove_on_stop: Sequence[str] = ()) -> ChildProcess:
    """``python -m sim_backend SWARM --listen tcp/127.0.0.1:<free port> ARGS``, ready.

    Parameters
    ----------
    swarm_path : str
        The swarm file it serves.
    args : sequence of str
        More ``python -m sim_backend`` options (``--lockstep``, ``--speed``, ``--seed``, ...).
    timeout_s : float
        Wall seconds to wait for its readiness line.
    attempts : int
        Tries, each on a new port, while the chosen port was taken meanwhile.
    remove_on_stop : sequence of str
        See :func:`start_child`.

    Raises
    ------
    SitlStartError
        When it does not start.
    """
    attempt = 0
    while True:
        attempt += 1
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        cmd = module_command(SitlKind.SERVER, str(swarm_path), "--listen", endpoint, *args)
        try:
            child = start_child(cmd, SitlKind.SERVER, timeout_s=timeout_s,
                                remove_on_stop=remove_on_stop)
        except SitlStartError as exc:
            text = str(exc).lower()
            if attempt >= attempts or ("in use" not in text and "address" not in text):
                raise
            continue
        if child.endpoint in ("", "-"):
            child.endpoint = endpoint
        return child


def start_endpoints(kind: SitlKind, swarm_path: str, endpoint: str, base_port: int,
                    args: Sequence[str] = (), *, timeout_s: float = 60.0) -> ChildProcess:
    """``python -m sim_backend.crtp|mavlink SWARM --connect ENDPOINT --base-port BASE ARGS``:
    the vehicle endpoints of the server at ``endpoint``, ready.

    Parameters
    ----------
    kind : SitlKind
        ``SitlKind.CRTP`` or ``SitlKind.MAVLINK``.
    swarm_path : str
        The swarm file (unit ``k`` of it listens on UDP ``base_port + k``).
    endpoint : str
        The server's Zenoh endpoint.
    base_port : int
        UDP port of the first unit (:func:`free_udp_ports`; CRTP with ``broadcast=True``).
    args : sequence of str
        More options of the endpoints' command.

    Raises
    ------
    ValueError
        For ``SitlKind.SERVER``.
    SitlStartError
        When they do not start (a port taken meanwhile among others).
    """
    if kind is SitlKind.SERVER:
        raise ValueError("start_endpoints starts CRTP or MAVLink endpoints, not a server")
    cmd = module_command(kind, str(swarm_path), "--connect", endpoint, "--base-port",
                         str(int(base_port)), *args)
    return start_child(cmd, kind, timeout_s=timeout_s)


def start_watcher(swarm_path: str, args: Sequence[str] = (), *, timeout_s: float = 60.0
                  ) -> ChildProcess:
    """``python -m sim_backend.watch SWARM --listen tcp/127.0.0.1:<free port> ARGS`` (the live
    view and the MCAP recorder of :mod:`sim_backend.watch`), ready: its ``endpoint`` is where
    the server must ``--connect``; its ``VIEW`` line, if any, is in
    :meth:`ChildProcess.output_lines`. :meth:`ChildProcess.stop` finishes the recording.

    Raises
    ------
    SitlStartError
        When it does not start (viser or mcap missing: its error line says how to install).
    """
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    cmd = module_command(SitlKind.WATCH, str(swarm_path), "--listen", endpoint, *args)
    child = start_child(cmd, SitlKind.WATCH, timeout_s=timeout_s)
    if child.endpoint in ("", "-"):
        child.endpoint = endpoint
    return child


def _terminate(proc: subprocess.Popen, timeout_s: float) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pass  # unkillable (stopped by a debugger): left to the OS


def _read_all(stream: IO[str]) -> str:
    try:
        stream.seek(0)
        return stream.read()
    except (OSError, ValueError):
        return ""
