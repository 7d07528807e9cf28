"""``Crazyswarm()``: the robots of a ``crazyflies.yaml`` (or a swarm file) connected through one
transport, with the time helper and the input, configured from the environment.

Settings (:func:`settings_from_env`, set by ``transformars run``; docs/crazyswarm.md):
``TRANSFORMARS_CRAZYFLIES`` (the configuration, required), ``TRANSFORMARS_BACKEND`` (``sim``,
``cflib`` or ``mavlink``), ``TRANSFORMARS_SPEED`` (SITL s per wall s), ``TRANSFORMARS_LOCKSTEP=1``
and ``TRANSFORMARS_LOG`` (LOG.csv, ``t`` the transport clock in s, ``unit`` the robot's name). Once
connected, each robot's ``firmware_params`` are set and the robots armed (a Crazyflie 2.1 arms by
itself); the swarm closes at process exit (``atexit``): the log is written, the links closed, the
SITL stopped."""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import os
import sys
import threading
from collections.abc import Mapping
from typing import Any

from flight.crazyswarm.config import CrazyswarmConfig, load_config, robot_number
from flight.crazyswarm.crazyflie import Crazyflie, CrazyflieServer, TimeHelper
from transformars.errors import SwarmFileError

__all__ = ["Crazyswarm", "Settings", "settings_from_env", "Input"]

ENV_CRAZYFLIES = "TRANSFORMARS_CRAZYFLIES"
ENV_BACKEND = "TRANSFORMARS_BACKEND"
ENV_SPEED = "TRANSFORMARS_SPEED"
ENV_LOCKSTEP = "TRANSFORMARS_LOCKSTEP"
ENV_LOG = "TRANSFORMARS_LOG"


@dataclasses.dataclass(frozen=True)
class Settings:
    """How :class:`Crazyswarm` connects.

    Attributes
    ----------
    crazyflies : str
        Configuration file.
    backend : str
        ``sim``, ``cflib`` or ``mavlink``.
    speed : float
        SITL s per wall s (embedded SITL).
    lockstep : bool
    log : str or None
        LOG.csv path.
    """

    crazyflies: str
    backend: str = "sim"
    speed: float = 1.0
    lockstep: bool = False
    log: str | None = None


def settings_from_env(env: Mapping[str, str] | None = None) -> Settings:
    """The :class:`Settings` the environment names.

    Raises
    ------
    SwarmFileError
        When ``TRANSFORMARS_CRAZYFLIES`` is unset, or a value is malformed (named).
    """
    env = os.environ if env is None else env
    path = env.get(ENV_CRAZYFLIES, "").strip()
    if not path:
        raise SwarmFileError("environment", None, ENV_CRAZYFLIES,
                             "not set: name the crazyflies.yaml or swarm file (or run the "
                             "script with `transformars run SCRIPT.py --crazyflies FILE`)")
    raw_speed = env.get(ENV_SPEED, "1").strip() or "1"
    try:
        speed = float(raw_speed)
    except ValueError:
        raise SwarmFileError("environment", None, ENV_SPEED,
                             f"{raw_speed!r}: expected a number") from None
    if not (speed > 0 and speed < float("inf")):
        raise SwarmFileError("environment", None, ENV_SPEED,
                             f"{raw_speed!r}: expected a positive finite number")
    lock = env.get(ENV_LOCKSTEP, "").strip().lower()
    if lock not in ("", "0", "1", "true", "false", "yes", "no"):
        raise SwarmFileError("environment", None, ENV_LOCKSTEP, f"{lock!r}: expected 1 or 0")
    return Settings(crazyflies=path, backend=env.get(ENV_BACKEND, "sim").strip() or "sim",
                    speed=speed, lockstep=lock in ("1", "true", "yes"),
                    log=env.get(ENV_LOG, "").strip() or None)


class Input:
    """Crazyswarm's ``swarm.input``: wait for the operator.

    Parameters
    ----------
    simulated : bool
        True when the vehicles are simulated: the waits return at once.
    """

    def __init__(self, simulated: bool) -> None:
        self.simulated = simulated

    def waitUntilButtonPressed(self) -> None:
        """Block until the operator presses Enter (a line on standard input; end of input
        counts); returns at once in simulation."""
        if self.simulated:
            return
        sys.stdin.readline()


class Crazyswarm:
    """Crazyswarm2's ``Crazyswarm()``: connects to every robot; blocks until each is heard.

    Parameters
    ----------
    crazyflies_yaml : str or None
        Configuration file (default: ``TRANSFORMARS_CRAZYFLIES``).
    backend, speed, lockstep, log :
        Override the environment's settings when given.
    connect_timeout_s : float
        Wall s to wait for every robot.

    Attributes
    ----------
    allcfs : CrazyflieServer
    timeHelper : TimeHelper
    input : Input
    transport : flight.transport.Transport
    config : CrazyswarmConfig
    """

    def __init__(self, crazyflies_yaml: str | None = None, *, backend: str | None = None,
                 speed: float | None = None, lockstep: bool | None = None,
                 log: str | None = None, connect_timeout_s: float = 30.0) -> None:
        from flight.backends import require_backend
        from flight.log import StateRecorder
        from flight.pipeline import open_flight

        env = settings_from_env() if crazyflies_yaml is None else Settings(crazyflies_yaml)
        s = dataclasses.replace(
            env, **{k: v for k, v in (("backend", backend), ("speed", speed),
                                      ("lockstep", lockstep), ("log", log)) if v is not None})
        self.settings = s
        require_backend(s.backend)
        self.config: CrazyswarmConfig = load_config(s.crazyflies)
        self._stack = contextlib.ExitStack()
        self._close_lock = threading.Lock()
        self._recorder: StateRecorder | None = None
        try:
            # LOG.csv at 50 samples per second or more: an embedded SITL publishes its
            # states at 100 Hz (best effort: one may drop), cflib logs at 100 Hz (10 ms)
            options = {"log_period_ms": 10} if s.backend == "cflib" else {}
            # the SITL's vehicles play Crazyflies: their commander watchdog on streamed
            # setpoints (the emulated Crazyflies of the cflib backend have their own)
            watchdog = ("--stream-watchdog",) if s.backend == "sim" else ()
            self.transport = self._stack.enter_context(open_flight(
                self.config.swarm, backend=s.backend, speed=s.speed, lockstep=s.lockstep,
                connect_timeout_s=connect_timeout_s, transport_options=options,
                sitl_args=("--state-rate", "100", *watchdog)))
            if s.log:
                self._recorder = StateRecorder(stream_to=s.log)
                self.transport.add_state_listener(self._recorder)
            from flight.backends.embedded import wants_sitl

            simulated = wants_sitl(s.backend, self.config.swarm)  # SITL or its endpoints
            rearm = s.backend == "sim"  # the SITL plays Crazyflie 2.1s: this layer re-arms
            cfs = [Crazyflie(self.transport, r.name, r.initial_position, r.uri,
                             robot_number(r.name), rearm=rearm) for r in self.config.robots]
            self.allcfs = CrazyflieServer(self.transport, cfs, rearm=rearm,
                                          spacing_m=self.config.swarm.unit_type.spacing)
            self.timeHelper = TimeHelper(self.transport)
            self.input = Input(simulated)
            for cf, robot in zip(cfs, self.config.robots, strict=True):
                for name, value in robot.firmware_params.items():
                    cf.setParam(name, value)  # as setParam: an unknown name warns once
            self.transport.arm(self.transport.unit_ids, True)
        except BaseException:
            self.close()
            raise
        # the script's process ends when main() returns: the links' threads (Zenoh's are not
        # daemons) end once the swarm is closed, which a watcher does as soon as the main
        # thread is done (before the interpreter waits for the other threads); atexit too
        threading.Thread(target=self._close_after_main, name="crazyswarm-close",
                         daemon=True).start()
        atexit.register(self.close)

    def _close_after_main(self) -> None:
        threading.main_thread().join()
        self.close()

    def close(self) -> None:
        """Write the log, close the links and stop an embedded SITL (idempotent)."""
        with self._close_lock:
            rec, self._recorder = self._recorder, None
            try:
                self._stack.close()
            finally:
                if rec is not None and self.settings.log:
                    rec.write_csv(self.settings.log)

    def __enter__(self) -> Crazyswarm:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
