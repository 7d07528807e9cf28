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
