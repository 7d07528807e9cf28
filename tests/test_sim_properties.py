"""Property tests of the SITL: random command sequences never break the world's invariants."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_backend import protocol as p
from sim_backend.sim import Sim
from sim_backend.world import body_members
from transformars.cm import controllability_margin
from transformars.grid import components
from transformars.model import MARS_QUAD, Swarm, Unit

SP = MARS_QUAD.spacing


@st.composite
def polyomino(draw, max_cells=6):
    n = draw(st.integers(1, max_cells))
    cells = [(0, 0)]
    while len(cells) < n:
        base = cells[draw(st.integers(0, len(cells) - 1))]
        d = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        c = (base[0] + d[0], base[1] + d[1])
        if c not in cells:
            cells.append(c)
    return cells


def op(n):
    u = st.integers(0, n - 1)
    return st.one_of(
        st.tuples(st.just("goto"), u, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
                  st.floats(-0.3, 0.3)),
        st.tuples(st.just("undock"), st.lists(u, min_size=1, max_size=n, unique=True)),
        st.tuples(st.just("dock"), u, st.lists(u, min_size=1, max_size=3, unique=True)),
        st.tuples(st.just("fault"), u, st.one_of(st.just("unit"),
                                                  st.lists(st.integers(0, 3), min_size=1,
                                                           max_size=2, unique=True))),
        st.tuples(st.just("estop"), u),
        st.tuples(st.just("land"), u),
        st.tuples(st.just("steps"), st.integers(1, 60)),
    )


def check_invariants(sim):
    w = sim.world
    n = w.n_units
    assert w.bcount.sum() == n and np.bincount(w.ubody, minlength=w.n_bodies).tolist() == \
        w.bcount.tolist()
    assert np.isfinite(w.bpos).all() and np.isfinite(w.bvel).all()
    assert (w.bpos[:, 2] >= w.config.ground_z - 1e-12).all()
    pos = sim.positions()
    for b, members in enumerate(body_members(w)):
        cells = [tuple(c) for c in w.cell[members]]
        assert len(set(cells)) == len(cells)
        assert len(components(cells)) == 1  # a body is one 4-connected piece
        # rigid: unit distances are the grid distances
        d = pos[members][:, None, :] - pos[members][None, :, :]
        g = (w.cell[members][:, None, :] - w.cell[members][None, :, :]) * SP
        np.testing.assert_allclose(np.linalg.norm(d, axis=2), np.linalg.norm(g, axis=2),
                                   atol=1e-9)
        eff = w.eff[members].copy()
        eff[w.estop[members]] = 0.0
        cm = controllability_margin(w.cell[members], eff, MARS_QUAD)
        assert abs(w.bcm[b] - cm) < 1e-9
    # a unit never flies in a body that is not airworthy
    flying_bad = w.airborne[w.ubody] & (w.bcm[w.ubody] <= 0) & (w.mode != p.Mode.FALLING)
    assert not flying_bad.any()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_random_command_sequences_keep_the_world_consistent(data):
    cells = data.draw(polyomino())
    units = tuple(Unit(id=f"u{k}", cell=c) for k, c in enumerate(cells))
    sim = Sim(Swarm(name="prop", unit_type=MARS_QUAD, units=units))
    ids = sim.ids
    for u in ids:
        sim.arm(u)
        sim.takeoff(u, 1.0, 1.0)
    sim.run_until(1.5)
    for action in data.draw(st.lists(op(len(ids)), max_size=12)):
        kind = action[0]
        if kind == "goto":
            _, k, dx, dy, dz = action
            sim.go_to(ids[k], (dx, dy, dz), 0.0, 1.0, relative=True)
        elif kind == "undock":
            sim.undock(ids[action[1][0]], [ids[k] for k in action[1][1:]])
        elif kind == "dock":
            sim.dock(ids[action[1]], [ids[k] for k in action[2]])
        elif kind == "fault":
            sim.inject_fault(ids[action[1]], action[2])
        elif kind == "estop":
            sim.execute(ids[action[1]], p.EmergencyStop())
        elif kind == "land":
            sim.land(ids[action[1]], 1.0)
        else:
            sim.advance(action[1])
        sim.advance(1)
        check_invariants(sim)
    sim.run_until(sim.t + 3.0)
    check_invariants(sim)
    # every event is well-formed on the wire
    for ev in sim.pop_events():
        assert p.decode(p.encode(ev)) == ev
