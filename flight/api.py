"""A Crazyswarm-style flight API: a swarm, its units by id, and a time helper.

::

    from flight.api import Swarm

    with Swarm.from_file("swarm_configs/heart_11.yaml", backend="sim", speed=5.0) as swarm:
        swarm.all.takeoff(height_m=1.0, duration_s=2.5)
        swarm.time.sleep(4.0)
        swarm.units["u3"].go_to((0.0, 1.06, 1.2), yaw=0.0, duration_s=2.0)  # its body follows
        swarm.time.sleep(3.0)
        swarm.all.land(height_m=0.0, duration_s=2.5)
        swarm.time.sleep(3.5)

Every command returns at once (as on Crazyswarm); wait with ``swarm.time.sleep``, which
follows the transport clock (the SITL's simulated clock at its ``speed``, or lock-step), so a
script runs unchanged in real time, faster than real time, or on hardware. Positions are
metres in the world frame (ENU), yaw radians, durations seconds.

Docked units fly as one body: the SITL moves a body to the mean of its units' setpoints minus
their offsets, so commanding one unit of a body moves the body by a fraction of the command;
command every unit of a body (or ``swarm.all``) to move it as a whole.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from flight.errors import CommandRejectedError
from flight.transport import Transport, TransportEvent, UnitState
from trajectories.poly4d import PIECE_BYTES

__all__ = ["TimeHelper", "Unit", "Group", "Swarm"]


class TimeHelper:
    """Time on the transport clock (the SITL's clock, or the wall clock on hardware).

    Parameters
    ----------
    transport : Transport
    """

    def __init__(self, transport: Transport) -> None:
        self._transport = transport
        self._rate_next: float | None = None

    def time(self) -> float:
        """The transport clock now, s. Returns at once."""
        return self._transport.time()

    def sleep(self, duration_s: float) -> None:
        """Block for ``duration_s`` seconds of transport clock (lock-step: advance the SITL)."""
        self._transport.wait_until(self._transport.time() + max(0.0, float(duration_s)))

    def sleep_until(self, t: float) -> None:
        """Block until the transport clock reaches ``t`` (s)."""
        self._transport.wait_until(float(t))

    def sleep_for_rate(self, rate_hz: float) -> None:
        """Block until the next tick of a ``rate_hz`` loop (Hz) on the transport clock.

        The ticks are fixed on the clock from the first call, so a loop body that takes
        time does not slow the loop down (Crazyswarm's ``sleepForRate``).
        """
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        period = 1.0 / float(rate_hz)
        now = self._transport.time()
        if self._rate_next is None or self._rate_next < now - period:
            self._rate_next = now + period
        self._transport.wait_until(self._rate_next)
        self._rate_next += period

    def restart_rate(self) -> None:
        """Forget the ticks of :meth:`sleep_for_rate`: the next call fixes them anew."""
        self._rate_next = None


class _Commands:
    """Commands shared by a unit and a group (``self._ids``)."""

    _transport: Transport
    _ids: tuple[str, ...]

    def arm(self, armed: bool = True) -> None:
        """Arm (or disarm) the motors. Returns at once."""
        self._transport.arm(self._ids, armed)

    def takeoff(self, height_m: float, duration_s: float) -> None:
        """Rise vertically to ``height_m`` (m, world z) in ``duration_s`` (s). Returns at once."""
        self._transport.takeoff(self._ids, height_m, duration_s)

    def land(self, height_m: float = 0.0, duration_s: float = 2.0) -> None:
        """Descend to ``height_m`` (m) in ``duration_s`` (s), then idle. Returns at once."""
        self._transport.land(self._ids, height_m, duration_s)

    def go_to(
        self, goal: Sequence[float], yaw: float, duration_s: float, *, relative: bool = False
    ) -> None:
        """Fly to ``goal`` (x, y, z in m; an offset from the current setpoint if ``relative``)
        with ``yaw`` (rad) in ``duration_s`` (s), then hover. Returns at once."""
        if len(goal) != 3:
            raise CommandRejectedError(f"goal must be (x, y, z) in m, got {goal!r}")
        self._transport.go_to(self._ids, goal, yaw, duration_s, relative=relative)

    def start_trajectory(
        self,
        trajectory_id: int,
        time_scale: float = 1.0,
        *,
        reverse: bool = False,
        relative: bool = False,
        start_time: float | None = None,
    ) -> None:
        """Fly an uploaded trajectory.

        Parameters
        ----------
        trajectory_id : int
        time_scale : float
            > 1 flies slower (2: half speed).
        reverse : bool
        relative : bool
            Shift it to start at the current setpoint.
        start_time : float or None
            Transport-clock time (s) of its local time 0 (None: now); the same value for
            every unit starts them together.

        Returns at once.
        """
        self._transport.start_trajectory(self._ids, trajectory_id, start_time=start_time,
                                         time_scale=time_scale, relative=relative,
                                         reverse=reverse)

    def stop(self) -> None:
        """Abandon the current motion and hover in place. Returns at once."""
        self._transport.stop(self._ids)


class Unit(_Commands):
    """One unit, addressed by its id (``swarm.units["u1"]``)."""

    def __init__(self, transport: Transport, uid: str) -> None:
        self._transport = transport
        self._ids = (uid,)
        self.id = uid

    def __repr__(self) -> str:
        return f"Unit({self.id!r})"

    def state(self) -> UnitState:
        """The latest measured state. Raises CommandRejectedError if never heard."""
        s = self._transport.states().get(self.id)
        if s is None:
            raise CommandRejectedError(f"unit {self.id} has not been heard yet")
        return s

    def position(self) -> np.ndarray:
        """Latest measured world position, m, shape (3,)."""
        return self.state().position.copy()

    def velocity(self) -> np.ndarray:
        """Latest measured world velocity, m/s, shape (3,)."""
        return self.state().velocity.copy()

    def upload_trajectory(self, trajectory_id: int, trajectory: Any,
                          piece_offset: int = 0) -> None:
        """Upload a :class:`trajectories.pieces.PiecewisePolynomial` as ``trajectory_id``.

        ``piece_offset`` is where it goes in the 4096-byte memory, in 132-byte pieces (as
        Crazyswarm's ``pieceOffset``). Returns once sent; a later ``start_trajectory`` waits
        for its acknowledgement.
        """
        pieces = getattr(trajectory, "pieces", trajectory)
        self._transport.upload_trajectory(self.id, trajectory_id, list(pieces),
                                          piece_offset * PIECE_BYTES)

    def dock(self, others: Iterable[str]) -> None:
        """Dock this unit's body with the bodies of ``others`` (ids). Returns at once."""
        self._transport.dock([self.id, *others])

    def undock(self, group: Iterable[str] = ()) -> None:
        """Leave the body, with the units of ``group``. Returns at once."""
        self._transport.undock([self.id, *group])


class Group(_Commands):
    """Several units commanded together (``swarm.all``, or ``swarm.group(ids)``)."""

    def __init__(self, transport: Transport, ids: Sequence[str]) -> None:
        self._transport = transport
        self._ids = tuple(ids)

    @property
    def ids(self) -> tuple[str, ...]:
        """The member ids."""
        return self._ids

    def upload_trajectory(self, trajectory_id: int, trajectory: Any,
                          piece_offset: int = 0) -> None:
        """Upload the same trajectory to every member (see :meth:`Unit.upload_trajectory`)."""
        pieces = list(getattr(trajectory, "pieces", trajectory))
        for u in self._ids:
            self._transport.upload_trajectory(u, trajectory_id, pieces,
                                              piece_offset * PIECE_BYTES)

    def positions(self) -> dict[str, np.ndarray]:
        """Latest measured positions of the members heard so far, m."""
        st = self._transport.states()
        return {u: st[u].position.copy() for u in self._ids if u in st}


class Swarm:
    """A connected swarm: its units by id, a group of all, and the time helper.

    Build it with :meth:`from_file`; close it (or use ``with``) to stop the heartbeats and,
    for an embedded SITL, the SITL process.

    Attributes
    ----------
    model : transformars.model.Swarm
        The loaded swarm file.
    transport : Transport
    units : dict of str to Unit
        In swarm-file order.
    all : Group
    time : TimeHelper
    """

    def __init__(self, model: Any, transport: Transport, *, owned: Any = None) -> None:
        self.model = model
        self.transport = transport
        self._owned = owned
        self.units: dict[str, Unit] = {u: Unit(transport, u) for u in transport.unit_ids}
        self.all = Group(transport, transport.unit_ids)
        self.time = TimeHelper(transport)
        self._events: list[TransportEvent] = []

    @classmethod
    def from_file(
        cls,
        path: str,
        backend: str = "sim",
        *,
        speed: float = 1.0,
        lockstep: bool = False,
        seed: int | None = None,
        connect: Sequence[str] = (),
        zenoh_config: str | None = None,
        arm: bool = True,
        connect_timeout_s: float = 30.0,
        **options: Any,
    ) -> Swarm:
        """Load a swarm file and connect to its units; blocks until every unit is heard.

        Parameters
        ----------
        path : str
            Swarm file (YAML).
        backend : str
            ``sim``, ``cflib`` or ``mavlink``. For ``cflib``/``mavlink``, a file whose units
            have no ``uri`` or loopback ones gets the SITL and its CRTP/MAVLink endpoints
            started as child processes (:mod:`flight.backends.embedded`; ``no_sim=True``
            in ``options`` flies the file's addresses as they are); real addresses fly the
            vehicles.
        speed : float
            For ``sim`` without ``connect``: the embedded SITL's speed (SITL s per wall s).
        lockstep : bool
            Drive the SITL clock from this process (``time.sleep`` advances it).
        seed : int or None
            Noise seed of the embedded SITL.
        connect : sequence of str
            Endpoints of a running SITL; empty: start one as a child process.
        zenoh_config : str or None
            Zenoh configuration file.
        arm : bool
            Arm every unit once connected (the SITL refuses flight commands otherwise).
        connect_timeout_s : float
            Wall seconds to wait for every unit.
        """
        import contextlib

        from flight.backends import require_backend
        from flight.pipeline import open_flight
        from transformars.swarmfile import load_swarm

        require_backend(backend)
        no_sim = bool(options.pop("no_sim", False))
        model = load_swarm(path)
        owned = contextlib.ExitStack()  # the transport, and the SITL started for it
        transport = owned.enter_context(open_flight(
            model, backend=backend, speed=speed, lockstep=lockstep, seed=seed,
            connect=tuple(connect), zenoh_config=zenoh_config, no_sim=no_sim,
            connect_timeout_s=connect_timeout_s, transport_options=options))
        swarm = cls(model, transport, owned=owned)
        if arm:
            swarm.all.arm()
        return swarm

    def unit(self, uid: str) -> Unit:
        """The unit with id ``uid``; CommandRejectedError names an unknown id."""
        try:
            return self.units[uid]
        except KeyError:
            raise CommandRejectedError(
                f"no unit {uid!r} in swarm {self.model.name!r} (units: "
                f"{', '.join(self.units)})"
            ) from None

    def group(self, ids: Iterable[str]) -> Group:
        """A group of the given units (checked)."""
        return Group(self.transport, [self.unit(u).id for u in ids])

    def emergency(self) -> None:
        """Cut every motor now (airborne bodies fall). Returns at once."""
        self.transport.emergency_stop()

    def events(self) -> list[TransportEvent]:
        """Every event reported since the swarm was connected (cumulative)."""
        self._events.extend(self.transport.poll_events())
        return list(self._events)

    def positions(self) -> dict[str, np.ndarray]:
        """Latest measured position of every unit, m."""
        return self.all.positions()

    def execute(self, tset: Any, params: Any = None, **kwargs: Any) -> Any:
        """Fly a trajectory set with :func:`flight.driver.execute`; blocks until landed.

        Returns the :class:`flight.report.FlightReport`.
        """
        from flight.driver import execute

        self.events()  # keep what came before in this swarm's log; the driver reads anew
        faulty = kwargs.pop("faulty", [u.id for u in self.model.units if u.faulty])
        return execute(self.transport, tset, params, faulty=faulty, **kwargs)

    def close(self) -> None:
        """Close the transport and stop an embedded SITL (idempotent)."""
        try:
            self.transport.close()
        finally:
            if self._owned is not None:
                self._owned.close()
                self._owned = None

    def __enter__(self) -> Swarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Swarm({self.model.name!r}, units={list(self.units)})"
