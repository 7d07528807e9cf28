"""Holding and landing: the end of every flight, nominal or not.

* :func:`land_units` sends the landing command (grouped by ground height) and returns.
* :func:`land_all` lands every airborne unit and waits until all are down and at rest
  (a unit still up after ``settle_timeout_s`` ends it in :class:`FlightAborted`).
* :func:`hold` stops units in place and lets them settle.
* :func:`hold_and_land` is the fail-safe: record it, stop in place, hover ``hold_s``, land;
  while it lands only a lost link stops it (nothing can be commanded any more; the vehicles
  land on their own when they stop hearing the heartbeat).
"""

from __future__ import annotations

from collections.abc import Sequence

from flight.report import Outcome
from flight.session import FlightAborted, Session, Watch
from flight.transport import EventKind

__all__ = ["land_units", "land_all", "hold", "hold_and_land"]


def _ground(session: Session, u: str) -> float:
    return session.ground.get(u, session.origin[2])


def land_units(session: Session, units: Sequence[str], duration_s: float | None = None
               ) -> float:
    """Send the landing command to ``units`` (to their ground height) without waiting;
    returns its duration, s (default: the height over ``land_speed_mps``, at least 1 s)."""
    st = session.transport.states()
    if duration_s is None:
        rise = max((float(st[u].position[2]) - _ground(session, u) for u in units if u in st),
                   default=0.0)
        duration_s = max(1.0, rise / session.params.land_speed_mps)
    by_ground: dict[float, list[str]] = {}
    for u in units:
        by_ground.setdefault(round(_ground(session, u), 6), []).append(u)
    for g, us in by_ground.items():
        session.transport.land(us, g, duration_s)
    return duration_s


def land_all(session: Session, duration_s: float | None = None, *,
             watch: Watch = Watch.FLIGHT) -> None:
    """Land every airborne unit and wait until every unit is down and at rest, s.

    Raises
    ------
    FlightAborted
        A unit did not touch down within ``settle_timeout_s`` (named), or what
        :meth:`Session.wait` raises.
    """
    session.set_progress("landing")
    up = session.airborne()
    if up:
        session.sleep(land_units(session, up, duration_s), watch=watch)
    deadline = session.now() + session.params.settle_timeout_s
    ids = [u for u in session.transport.unit_ids if u not in session.given_up]
    while not session.landed(ids):
        if session.now() >= deadline:
            raise FlightAborted(f"units {', '.join(session.airborne()) or '?'} did not touch "
                                f"down within {session.params.settle_timeout_s:g} s")
        session.sleep(session.params.tick_s, watch=watch)
    # a short settle, so that the final positions are at rest and the touch-down reported
    session.sleep(0.5, watch=watch)


def hold(session: Session, units: Sequence[str], settle_s: float) -> None:
    """Stop ``units`` in place and wait until they are at rest (at most ``settle_s``)."""
    if units:
        session.transport.stop(list(units))
        session.settle(units, settle_s)


def hold_and_land(session: Session, reason: str) -> tuple[Outcome, str]:
    """The fail-safe: stop in place, hover ``hold_s``, land; blocks until down.

    Returns the outcome (FAILSAFE, or LINK_LOST when the link went meanwhile: the vehicles
    land on their own) and ``reason``, with what went wrong while landing added.
    """
    session.record(EventKind.FAILSAFE, f"hold then land: {reason}")
    session.set_progress("failsafe")
    session.transport.set_failsafe_status(True)
    try:
        up = session.airborne()
        if up:
            session.transport.stop(up)
            session.sleep(session.params.hold_s, watch=Watch.LANDING)
        land_all(session, watch=Watch.LANDING)
    except FlightAborted as exc:
        return (Outcome.LINK_LOST if exc.outcome is Outcome.LINK_LOST else Outcome.FAILSAFE,
                f"{reason}; then {exc.reason}")
    return Outcome.FAILSAFE, reason
