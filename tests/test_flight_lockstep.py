"""Lock-step flights repeat: the flight side's clock drives the SITL, so two runs of the same
swarm file fly the same motion at the same SITL times.

The SITL alone repeats bit for bit under lock-step (tests/test_sim_server.py). A whole flight
through the flight driver repeats exactly too: the driver reacts to the states and events it
receives, and the transport's clock reaches t only once it holds everything the SITL published
up to t (each StateBatch and Clock names the last event and batch before it), so a dock
confirmed, a landing or a fault seen cannot shift by a step with the load on the machine. Both
runs compute the same floating-point operations in the same order, in one process (one numpy
build), so the comparisons are exact.
"""

from __future__ import annotations

import os

import pytest

from flight.log import StateRecorder
from flight.pipeline import fly_prepared, prepare
from flight.transport import EventKind

pytestmark = [pytest.mark.integration, pytest.mark.lockstep]  # lock-step flights only

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x2_two_faults.yaml")


def test_two_lockstep_runs_fly_the_same_states():
    prep = prepare(SWARM)
    runs = []
    for _ in range(2):
        rec = StateRecorder()
        rep = fly_prepared(prep, lockstep=True, seed=5, recorder=rec,
                           sitl_args=("--latency", "0.02"))
        assert rep.ok, rep.reason
        runs.append((rep, rec.rows()))
    (a, rows_a), (b, rows_b) = runs
    assert a.final == b.final
    assert a.max_tracking_error == b.max_tracking_error
    assert [(e.kind, e.t, e.units, e.detail) for e in a.events] == \
        [(e.kind, e.t, e.units, e.detail) for e in b.events]
    assert any(e.kind is EventKind.LANDED for e in a.events)
    assert len(rows_a) > 1000 and rows_a == rows_b


HOVER_3X3 = os.path.join(ROOT, "swarm_configs", "mission_3x3_hover.yaml")

# the FaultRecord fields on the SITL clock (the others, plan_s ... compute_wall_s, are wall s)
_SITL_TIME_FIELDS = ("unit", "fault", "t_fault", "t_detected", "mission_t", "phase",
                     "decision", "steps", "planned_min_cm", "measured_min_cm", "t_first_move",
                     "t_end", "flight_time_s", "resumed")


def test_two_lockstep_runs_of_a_faulted_mission_repeat_exactly():
    """The fault is seen at the same SITL step, the same events come at the same SITL times,
    the same states are measured and the flight ends in the same place, in two runs: exact
    equality, since both runs compute the same floating-point operations in the same order in
    one process (one numpy build) and lock-step leaves nothing to the wall clock. The SITL
    publishes its events on one key and its states on another, which Zenoh does not order
    against each other; each batch counts the events before it (StateBatch.events) and the
    flight side takes it only once it has them, so a fault or a landing can no longer be seen
    one step late under load, nor a fault injected on the control key applied late."""
    from flight.mission import mission_from_swarm

    prep = prepare(HOVER_3X3)
    mission = mission_from_swarm(prep.swarm)
    runs = []
    for _ in range(2):
        rec = StateRecorder()
        rep = fly_prepared(prep, mission=mission, lockstep=True, seed=7, recorder=rec,
                           sitl_args=("--no-unit-states", "--noise", "0.002",
                                      "--latency", "0.01"))
        assert rep.ok, rep.reason
        runs.append((rep, rec.rows()))
    (a, rows_a), (b, rows_b) = runs
    (fa,), (fb,) = a.faults, b.faults
    assert fa.unit == "u8" and fa.phase == "mission"
    assert [getattr(fa, k) for k in _SITL_TIME_FIELDS] == \
        [getattr(fb, k) for k in _SITL_TIME_FIELDS]
    assert [(e.kind, e.t, e.units, e.detail) for e in a.events] == \
        [(e.kind, e.t, e.units, e.detail) for e in b.events]
    assert any(e.kind is EventKind.FAULT for e in a.events)
    assert any(e.kind is EventKind.LANDED for e in a.events)
    assert a.final == b.final and a.duration == b.duration
    assert a.recoveries == b.recoveries and a.cm_trace == b.cm_trace
    assert rows_a == rows_b
