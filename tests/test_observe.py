"""The SITL watcher behind the live view and the recording: Zenoh on loopback, real messages."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sim_backend import protocol as p
from sim_backend.observe import Observer, reference_position

pytestmark = pytest.mark.integration  # every test here starts processes

HANG_S = 20.0  # hang guard for a message to cross loopback (normally milliseconds)


def _piece(x0: float, vx: float, z: float, duration: float) -> list[float]:
    """A Poly4D row: x = x0 + vx t, y = 0, z constant, yaw 0."""
    row = [0.0] * p.PIECE_FLOATS
    row[0], row[1], row[16], row[32] = x0, vx, z, duration
    return row


def test_reference_position_follows_pieces_scale_and_reverse():
    pieces = np.array([_piece(0.0, 1.0, 1.0, 2.0), _piece(2.0, -0.5, 1.0, 2.0)])
    # exact: linear pieces, float64 arithmetic on small integers and halves
    assert reference_position(pieces, 1.0) == pytest.approx([1.0, 0.0, 1.0])
    assert reference_position(pieces, 3.0) == pytest.approx([1.5, 0.0, 1.0])
    assert reference_position(pieces, 2.0, time_scale=2.0) == pytest.approx([1.0, 0.0, 1.0])
    assert reference_position(pieces, 0.0, reverse=True) == pytest.approx([1.0, 0.0, 1.0])
    assert reference_position(pieces, 99.0) == pytest.approx([1.0, 0.0, 1.0])  # held at the end


def _wait(cond, what: str) -> None:
    end = time.monotonic() + HANG_S
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_observer_mirrors_states_events_and_a_started_trajectory():
    import zenoh

    from sim_backend.server import zenoh_config

    obs = Observer("testswarm")
    heard = []
    obs.add_listener(lambda key, msg: heard.append(type(msg).__name__))
    pub = zenoh.open(zenoh_config(connect=obs.endpoints))
    try:
        def put(key: str, msg: object) -> None:
            pub.put(key, p.encode(msg))

        name = "testswarm"
        state = p.State("u1", 5.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 1)
        _wait(lambda: (put(p.states_key(name), p.StateBatch(5.0, (state,))), obs.snapshot().t)[1]
              is not None, "the first state batch")
        put(p.events_key(name), p.Event(p.EventKind.FAULT, 5.5, ("u1",), "rotor 0",
                                        rotor_mask=1))
        _wait(lambda: len(obs.snapshot().events) == 1, "the event")

        def start() -> bool:
            # Zenoh keeps the order of one key's messages, not across keys: the upload and the
            # start are sent again (both idempotent) until the start has met its upload
            put(p.unit_traj_key(name, "u1"),
                p.UploadTrajectory(0, 0, (_piece(0.0, 1.0, 1.0, 2.0),)))
            time.sleep(0.05)
            put(p.unit_cmd_key(name, "u1"), p.StartTrajectory(0, start_time=5.0))
            time.sleep(0.05)
            return "u1" in obs.setpoints(6.0)

        _wait(start, "the trajectory start")
        assert obs.setpoints(6.0)["u1"] == pytest.approx([1.0, 0.0, 1.0], abs=1e-6)
        put(p.unit_cmd_key(name, "u1"), p.GoTo(3.0, 4.0, 1.5, 0.0, 2.0))
        _wait(lambda: obs.setpoints(9.0)["u1"][0] == pytest.approx(3.0), "the go-to")
        assert obs.snapshot().events[0].failed_rotors() == (0,)
        assert {"StateBatch", "UploadTrajectory", "StartTrajectory", "Event"} <= set(heard)
    finally:
        pub.close()
        obs.close()
