"""Lock-step flights repeat: the flight side's clock drives the SITL, so two runs of the same
swarm file fly the same states at the same SITL times.

The SITL's noise is off here (with ``--noise`` its random draws differ between runs), and the
SITL publishes states best-effort (congestion control DROP), so a state may be missing from
one run's log: the rows both runs have must be equal, and nearly all rows must be in both.
"""

from __future__ import annotations

import os

from flight.log import StateRecorder
from flight.pipeline import fly_prepared, prepare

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
    assert abs(a.max_tracking_error - b.max_tracking_error) < 1e-3
    assert [e.to_dict() for e in a.events] == [e.to_dict() for e in b.events]
    # the recorders start and stop at slightly different moments; in between, the same rows
    t0 = max(rows_a[0][0], rows_b[0][0])
    t1 = min(rows_a[-1][0], rows_b[-1][0])
    by_a = {(r[0], r[1]): r for r in rows_a if t0 <= r[0] <= t1}
    by_b = {(r[0], r[1]): r for r in rows_b if t0 <= r[0] <= t1}
    both = by_a.keys() & by_b.keys()
    assert len(both) > 1000 and len(both) >= 0.95 * max(len(by_a), len(by_b))
    assert all(by_a[k] == by_b[k] for k in both)
