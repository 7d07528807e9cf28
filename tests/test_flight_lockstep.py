"""Lock-step flights repeat: the flight side's clock drives the SITL, so two runs of the same
swarm file fly the same motion at the same SITL times.

The SITL alone repeats bit for bit under lock-step (tests/test_sim_server.py). A whole flight
through the flight driver repeats to within a step: the driver reacts to the states it receives
(docks confirmed, landings seen), the SITL publishes them best-effort (congestion control DROP)
and a state that arrives one tick later shifts a reaction by one 10 ms step. So the two runs
must reach the same final positions, report the same events at times within a few steps (a
last touch-down may come after one run's report closed), and fly states that agree within
1 cm wherever both logs have a row.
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
    for uid, pos in a.final.items():
        assert max(abs(x - y) for x, y in zip(pos, b.final[uid])) < 1e-3, uid
    assert abs(a.max_tracking_error - b.max_tracking_error) < 5e-3
    # the same events at the same times, except that a touch-down reported as the report
    # closes may miss it in one run: the landings of one run start the other's
    ea = [e for e in a.events if e.kind is not EventKind.LANDED]
    eb = [e for e in b.events if e.kind is not EventKind.LANDED]
    assert [(e.kind, e.units) for e in ea] == [(e.kind, e.units) for e in eb], (ea, eb)
    assert all(abs(x.t - y.t) < 0.1 for x, y in zip(ea, eb))
    la = [e.units for e in a.events if e.kind is EventKind.LANDED]
    lb = [e.units for e in b.events if e.kind is EventKind.LANDED]
    short, long_ = sorted((la, lb), key=len)
    assert short and long_[:len(short)] == short, (la, lb)
    # the recorders start and stop at slightly different moments; in between, the same rows
    t0 = max(rows_a[0][0], rows_b[0][0])
    t1 = min(rows_a[-1][0], rows_b[-1][0])
    by_a = {(r[0], r[1]): r for r in rows_a if t0 <= r[0] <= t1}
    by_b = {(r[0], r[1]): r for r in rows_b if t0 <= r[0] <= t1}
    both = by_a.keys() & by_b.keys()
    assert len(both) > 1000 and len(both) >= 0.95 * max(len(by_a), len(by_b))
    worst = max(max(abs(x - y) for x, y in zip(by_a[k][2:5], by_b[k][2:5])) for k in both)
    assert worst < 0.01, f"lock-step runs differ by {worst:.4f} m"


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
