"""Lock-step ordering across keys, on the flight side: what the SITL publishes on its events,
states and clock keys reaches the transport in whatever order Zenoh delivers the three keys
(it orders the samples of one key only), and the transport's clock must not read t before it
holds every state and event the SITL published up to t.

The samples are handed to the transport's receive callback directly, in the worst orders, as
Zenoh's receive threads would; no process is started.
"""

from __future__ import annotations

from types import SimpleNamespace

from flight.backends.zenoh_sim import ZenohSimTransport
from flight.transport import EventKind
from sim_backend import protocol as P


def _sample(msg, seq):
    data = P.encode(msg, seq)
    return SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: data))


def _state(t, z=1.0):
    return P.State("u1", t, (0.0, 0.0, z), (0.0, 0.0, 0.0), 1)


def _clock(t, last_batch, last_event):
    return P.Clock(t, 0.0, 0.0, True, int(round(t / 0.01)), last_batch, last_event)


def test_the_clock_waits_for_the_batch_and_events_it_names_and_events_keep_the_sitl_order():
    tr = ZenohSimTransport("sw", ["u1"], lockstep=True)
    feed = tr._on_sample  # Zenoh's receive callback
    # the SITL's first outputs: a batch and the clock at t = 0 (seqs 10, 11)
    feed(_sample(P.StateBatch(0.0, (_state(0.0, 0.0),)), 10))
    feed(_sample(_clock(0.0, 10, 0), 11))
    assert tr.time() == 0.0
    # then, stepping to 0.02: a fault (seq 12), the batch at 0.01 naming it (13), a landing
    # (14), the batch at 0.02 (15), the clock at 0.02 (16). Delivered clock first, events
    # last (each key in its own order, as Zenoh keeps it)
    feed(_sample(_clock(0.02, 15, 14), 16))
    assert tr.time() == 0.0  # its batch and events have not come
    feed(_sample(P.StateBatch(0.01, (_state(0.01, 0.8),), 12), 13))
    feed(_sample(P.StateBatch(0.02, (_state(0.02, 0.5),), 14), 15))
    assert tr.time() == 0.0 and tr.states()["u1"].t == 0.0 and tr.poll_events() == []
    feed(_sample(P.Event(P.EventKind.FAULT, 0.005, ("u1",), "u1 failed", P.WHOLE_UNIT_MASK),
                 12))
    # the fault is in: the batch at 0.01 is taken, not yet the one at 0.02 (it names the
    # landing), nor the clock
    assert tr.time() == 0.0 and tr.states()["u1"].t == 0.01
    (fault,) = tr.poll_events()
    assert fault.kind is EventKind.FAULT and fault.t == 0.005
    feed(_sample(P.Event(P.EventKind.LANDED, 0.015, ("u1",), "landed"), 14))
    assert tr.time() == 0.02 and tr.states()["u1"].t == 0.02
    assert [e.kind for e in tr.poll_events()] == [EventKind.LANDED]
    # while it waits for the next tick the SITL repeats its last batch and clock; an event
    # published meanwhile (a refusal of a command, seq 17) belongs to the next step, however
    # soon the repeats come
    feed(_sample(P.Event(P.EventKind.REJECTED, 0.02, ("u1",), "no"), 17))
    feed(_sample(P.StateBatch(0.02, (_state(0.02, 0.5),), 17), 18))
    feed(_sample(_clock(0.02, 18, 17), 19))
    assert tr.time() == 0.02 and tr.poll_events() == []
    feed(_sample(P.StateBatch(0.03, (_state(0.03, 0.4),), 17), 20))
    feed(_sample(_clock(0.03, 20, 17), 21))
    assert tr.time() == 0.03 and [e.kind for e in tr.poll_events()] == [EventKind.REJECTED]


def test_free_running_takes_every_message_as_it_comes():
    tr = ZenohSimTransport("sw", ["u1"], lockstep=False)
    tr._on_sample(_sample(_clock(0.02, 15, 14), 16))
    assert tr._clock_t == 0.02  # no waiting for what the clock names (free-running)
    tr._on_sample(_sample(P.Event(P.EventKind.LANDED, 0.015, ("u1",), "landed"), 14))
    assert [e.kind for e in tr.poll_events()] == [EventKind.LANDED]


def test_a_batch_whose_event_never_comes_is_taken_after_the_hang_guard_with_a_warning(caplog):
    tr = ZenohSimTransport("sw", ["u1"], lockstep=True)
    tr._on_sample(_sample(P.StateBatch(0.0, (_state(0.0, 0.0),)), 10))
    tr._on_sample(_sample(_clock(0.0, 10, 0), 11))
    # the event (seq 12) the batch and clock name is lost on the way
    tr._on_sample(_sample(P.StateBatch(0.01, (_state(0.01),), 12), 13))
    tr._on_sample(_sample(_clock(0.01, 13, 12), 14))
    assert tr.time() == 0.0
    with tr._cond:  # as wait_until does between its tick resends, lock held
        tr._take_late(0.0)  # not waited long enough (arrival times are monotonic s)
        assert tr._clock_t == 0.0
        with caplog.at_level("WARNING", logger="flight.backends.zenoh_sim"):
            tr._take_late(1e9)
    assert tr.time() == 0.01 and tr.states()["u1"].t == 0.01
    assert "may not repeat" in caplog.text
