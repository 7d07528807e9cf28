"""Property: for random polyomino swarms that the planner can plan, both generation modes give
trajectories that pass the dry run (and the concurrent one is never longer)."""

import random

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from trajectories.generate import generate
from trajectories.validate import validate
from transformars.errors import TransforMARSError
from transformars.grid import neighbours
from transformars.model import CF21, MARS_QUAD, FlightParams, Swarm, Unit, effective_efficiency
from transformars.plan_io import plan_document
from transformars.planner import plan_swarm


def random_swarm(seed, n, n_faults, clearance, cf21):
    rnd = random.Random(seed)
    cells = {(0, 0)}
    while len(cells) < n:
        cells.add(rnd.choice(neighbours(rnd.choice(sorted(cells)))))
    cells = sorted(cells)
    faulty = set(rnd.sample(range(n), n_faults))
    units = []
    for k, c in enumerate(cells):
        f = (rnd.choice(["unit", (rnd.randrange(4),)]) if k in faulty else "none")
        units.append(Unit(f"u{k}", c, f, effective_efficiency(f, None, 4)))
    return Swarm("random", CF21 if cf21 else MARS_QUAD, tuple(units),
                 flight=FlightParams(geofence=None, clearance=clearance))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6), st.integers(8, 14), st.integers(1, 2),
       st.sampled_from([0.0, 0.05, 0.1]), st.booleans())
def test_random_plans_pass_the_dry_run_in_both_modes(seed, n, n_faults, clearance, cf21):
    sw = random_swarm(seed, n, n_faults, clearance, cf21)
    try:
        plan = plan_swarm(sw)
    except TransforMARSError:
        assume(False)
    doc = plan_document(sw, plan)
    seq = generate(doc)
    rep = validate(seq, doc)
    assert rep.ok, rep.format()
    con = generate(doc, concurrent=True)
    rep = validate(con, doc)
    assert rep.ok, rep.format()
    assert con.manifest["duration"] <= seq.manifest["duration"] + 1e-9
