"""Every scenario file: plan, generate, validate; then the written CSVs checked independently.

The independent check reads the CSV text with numpy and evaluates each row with
numpy.polynomial (not the trajectories package), then confirms the limits, the separation of
different bodies outside the contact windows, and the final positions.
"""

import glob
import os

import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from trajectories.generate import generate
from trajectories.trajectory_set import write_trajectory_dir
from trajectories.validate import validate
from transformars.plan_io import plan_document
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm

HERE = os.path.dirname(__file__)
CONFIGS = sorted(glob.glob(os.path.join(HERE, "..", "swarm_configs", "*.yaml")))
_PLANS = {}


def plan_for(path):
    if path not in _PLANS:
        sw = load_swarm(path)
        _PLANS[path] = plan_document(sw, plan_swarm(sw))
    return _PLANS[path]


def test_there_are_scenario_files():
    assert len(CONFIGS) >= 5


def read_rows(path):
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[1] == 33
    return rows


def eval_rows(rows, times, deriv=0):
    """Evaluate the CSV rows at global times with numpy.polynomial, shape (m, 3)."""
    starts = np.concatenate([[0.0], np.cumsum(rows[:, 0])])
    out = np.empty((len(times), 3))
    for k, t in enumerate(times):
        i = min(max(int(np.searchsorted(starts, t, side="right")) - 1, 0), len(rows) - 1)
        tau = min(max(t - starts[i], 0.0), rows[i, 0])
        for a in range(3):
            c = rows[i, 1 + 8 * a: 9 + 8 * a]
            out[k, a] = P.polyval(tau, P.polyder(c, deriv) if deriv else c)
    return out


def independent_check(out_dir, manifest, plan):
    limits = plan["flight"]
    w, clr = plan["spacing"], plan["flight"]["clearance"]
    o = plan["origin"]
    files = {u: read_rows(os.path.join(out_dir, f"{u}.csv")) for u in plan["units"]}
    # limits, piece by piece at 21 local times
    for u, rows in files.items():
        for row in rows:
            tau = np.linspace(0, row[0], 21)
            for a in range(3):
                c = row[1 + 8 * a: 9 + 8 * a]
                for d, key in ((1, "max_velocity"), (2, "max_acceleration"), (3, "max_jerk")):
                    assert np.abs(P.polyval(tau, P.polyder(c, d))).max() <= \
                        limits[key] * (1 + 1e-6), (u, key)
    # final positions: landed on the target cell
    for u, rows in files.items():
        i, j = plan["target"][u]
        end = eval_rows(rows, [rows[:, 0].sum()])[0]
        np.testing.assert_allclose(end, [o[0] + i * w, o[1] + j * w, o[2]], atol=1e-6)
    # separation of different bodies outside the contact windows, at 10 Hz
    ids = list(files)
    t_end = manifest["land"]["t1"]
    times = np.arange(0.0, t_end, 0.1)
    pos = {u: eval_rows(files[u], times) for u in ids}
    closest = np.inf
    for k, t in enumerate(times):
        iv = next(b for b in manifest["bodies"] if b["t0"] - 1e-9 <= t <= b["t1"] + 1e-9)
        body = {u: n for n, bs in enumerate(iv["bodies"]) for u in bs}
        for a in range(len(ids)):
            for b in range(a + 1, len(ids)):
                ua, ub = ids[a], ids[b]
                if body[ua] == body[ub]:
                    continue
                if any(win["t0"] <= t <= win["t1"] and ua in win["units"] and ub in win["units"]
                       for win in manifest["contact_windows"]):
                    continue
                d = np.hypot(*(pos[ua][k, :2] - pos[ub][k, :2]))
                closest = min(closest, d)
                assert d >= w + clr - 1e-6, (ua, ub, t, d)
    return closest


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: os.path.basename(p))
def test_scenario_generates_validates_and_reads_back_independently(path, tmp_path):
    plan = plan_for(path)
    tset = generate(plan)
    rep = validate(tset, plan)
    assert rep.ok, rep.format()
    write_trajectory_dir(tset, tmp_path)
    independent_check(tmp_path, tset.manifest, plan)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: os.path.basename(p))
def test_scenario_concurrent_mode_passes_the_same_checks_and_is_not_longer(path):
    plan = plan_for(path)
    seq = generate(plan)
    con = generate(plan, concurrent=True)
    rep = validate(con, plan)
    assert rep.ok, rep.format()
    assert con.manifest["duration"] <= seq.manifest["duration"] + 1e-9


def test_concurrent_mode_shortens_some_scenario():
    gains = [generate(plan_for(p)).manifest["duration"]
             - generate(plan_for(p), concurrent=True).manifest["duration"] for p in CONFIGS]
    assert max(gains) > 1.0
