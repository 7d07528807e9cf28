"""Flight stack pieces that need no SITL: backend registry, contacts, encodings, scripts, CLI."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from flight.backends import BACKENDS, open_transport, require_backend
from flight.errors import BackendUnavailableError
from flight.log import LOG_HEADER, StateRecorder, read_log
from flight.report import FlightReport, Outcome
from flight.segment import ContactAction, contact_actions
from flight.transport import EventKind, TransportEvent, UnitState
from sim_backend import protocol as P

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(ROOT, "flight", "scripts")


def _tset(name: str):
    from trajectories.generate import generate
    from transformars.plan_io import plan_document
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", name))
    return swarm, generate(plan_document(swarm, plan_swarm(swarm)))


@pytest.mark.parametrize("name", ["cflib", "mavlink"])
def test_hardware_backends_are_registered_and_refuse_bad_addresses_naming_the_unit(name):
    import dataclasses

    from flight.errors import FlightError
    from transformars.errors import TransforMARSError
    from transformars.swarmfile import load_swarm

    assert name in BACKENDS
    assert require_backend(name) == f"flight.backends.{name}_backend"
    swarm = load_swarm(os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml"))
    # a unit without a Crazyflie address, or with an address that is not MAVLink: refused
    # when the transport is created (before anything connects), naming the unit
    units = list(swarm.units)
    units[2] = dataclasses.replace(units[2], uri="ftp://nowhere")
    bad = dataclasses.replace(swarm, units=tuple(units))
    victim = "u1" if name == "cflib" else "u3"
    with pytest.raises((FlightError, TransforMARSError), match=victim):
        open_transport(name, bad)


def test_unknown_backend_lists_the_known_ones():
    with pytest.raises(BackendUnavailableError, match="sim, cflib, mavlink"):
        require_backend("ros2")


@pytest.mark.parametrize("name", ["cflib", "mavlink"])
def test_cli_refuses_lockstep_on_a_hardware_backend_before_planning(capsys, name):
    from transformars.cli import main

    code = main(["fly", os.path.join(ROOT, "swarm_configs", "heart_11.yaml"),
                 "--backend", name, "--lockstep"])
    assert code == 1
    out = capsys.readouterr()
    assert "lock-step" in out.err and name in out.err
    assert "planned in" not in out.out


def test_contacts_follow_the_manifest_steps():
    _, tset = _tset("3x2_fault_pos3.yaml")
    acts = contact_actions(tset.manifest, undock_lead_s=0.2, dock_delay_s=0.05)
    steps = tset.manifest["steps"]
    undocks = [a for a in acts if a.kind == "undock"]
    docks = [a for a in acts if a.kind == "dock"]
    assert len(undocks) == sum(1 for s in steps if s["undock"] is not None)
    assert {a.t for a in docks} == {s["dock"] + 0.05 for s in steps
                                    if s["dock"] is not None and s["joins"]}
    for s in steps:
        if s["undock"] is not None:
            a = next(a for a in undocks if a.units == tuple(s["units"]))
            # before the group moves, never before the previous step is over
            assert a.t <= s["undock"] + 1e-12
            assert all(a.t >= p["t1"] - 1e-12 for p in steps if p["index"] < s["index"])
        if s["dock"] is not None and s["joins"]:
            mine = [a for a in docks if a.units[0] in s["units"] and a.t >= s["dock"]
                    and set(a.units[1:]) <= set(s["joins"])]
            assert sorted(v for a in mine for v in a.units[1:]) == sorted(s["joins"])
            for a in mine:  # each dock joins grid-adjacent units
                g = s["end_cells"][a.units[0]]
                for v in a.units[1:]:
                    cv = _cell_before(tset.manifest, s["index"], v)
                    assert abs(g[0] - cv[0]) + abs(g[1] - cv[1]) == 1
    assert [a.t for a in acts] == sorted(a.t for a in acts)


def _cell_before(manifest, index, unit):
    cell = manifest["initial"][unit]
    for s in manifest["steps"]:
        if s["index"] >= index:
            break
        cell = s["end_cells"].get(unit, cell)
    return cell


def test_contacts_empty_without_steps():
    assert contact_actions({}) == []
    assert contact_actions({"steps": [{"units": ["a"], "t0": 0, "t1": 1, "undock": None,
                                       "dock": None, "joins": []}]}) == []


def test_uploads_fit_the_memory_and_rows_round_trip_the_wire():
    from flight.backends.zenoh_sim import piece_rows
    from trajectories.uploads import split_uploads

    _, tset = _tset("heart_11.yaml")
    for traj in tset.trajectories.values():
        ups = split_uploads(traj, 0.0, traj.duration, memory_bytes=4096, halves=2)
        assert abs(sum(u.duration for u in ups) - traj.duration) < 1e-9
        for u in ups:
            assert u.byte_offset + u.n_bytes <= 4096 and u.n_bytes <= 2048
            rows = piece_rows(u.pieces)
            msg = P.decode(P.encode(P.UploadTrajectory(1, 0, rows)))
            back = np.array(msg.pieces)
            # float32 on the wire, as on a Crazyflie
            np.testing.assert_allclose(back, rows.astype(np.float32), rtol=0, atol=0)


def test_shipped_figure8_csv_is_the_generated_one_and_rests_at_its_ends():
    sys.path.insert(0, SCRIPTS)
    try:
        from figure8 import CSV_PATH, figure8_trajectory
    finally:
        sys.path.remove(SCRIPTS)
    from trajectories.csv_format import read_csv

    shipped = read_csv(CSV_PATH)
    made = figure8_trajectory()
    t = np.linspace(0.0, made.duration, 801)
    # The CSV holds the coefficients exactly (repr), but regenerating them is not bit-exact
    # across numpy builds (SIMD pow and sin differ by ULPs), and the script amplifies those:
    # the smoothstep s sums terms up to 84, so s carries ~209 eps = 2.3e-14, and the offsets
    # (0.5 sin 2 pi s, 0.25 sin 4 pi s) carry df <= pi * 2.3e-14 = 7e-14 m; the central
    # difference for the jerk divides by 2 h^3 = 2e-9 s^3 with weights summing to 6, so
    # d(jerk) <= 3 df / h^3 = 2e-4 m/s^3; the Hermite basis of a jerk condition on a 1 s piece
    # peaks at 1.4e-3 s^3, at both ends: dx <= 2 * 1.4e-3 * 2e-4 = 6e-7 m. Seen: 1.6e-8 m
    # (numpy 2.4.6, scipy 1.17.1). A micrometre is still far below any flight tolerance.
    np.testing.assert_allclose(shipped.evaluate(t), made.evaluate(t), rtol=0, atol=1e-6)
    for d in (0, 1, 2):
        np.testing.assert_allclose(made.evaluate(0.0, d), 0.0, atol=1e-6)
        np.testing.assert_allclose(made.evaluate(made.duration, d), 0.0, atol=1e-6)
    # it is a figure-8: crosses the origin mid-way, spans its width
    np.testing.assert_allclose(made.evaluate(made.duration / 2)[:2], 0.0, atol=1e-6)
    xs = made.evaluate(t)[:, 0]
    assert 0.49 < xs.max() <= 0.5 + 1e-6 and -0.5 - 1e-6 <= xs.min() < -0.49
    assert len(made.pieces) <= P.MAX_PIECES


def test_state_recorder_writes_the_log_header_and_rows(tmp_path):
    rec = StateRecorder()
    for k in range(3):
        rec(UnitState("u2", 0.1 * k, np.array([1.0, 2.0, 0.5 * k]), np.zeros(3)))
        rec(UnitState("u1", 0.1 * k, np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 1.0])))
    path = tmp_path / "LOG.csv"
    assert rec.write_csv(path) == 6
    assert path.read_text().splitlines()[0] == ",".join(LOG_HEADER)
    rows = read_log(path)
    assert [r["unit"] for r in rows[:2]] == ["u1", "u2"]
    assert rows[-1]["z"] == pytest.approx(1.0) and rows[1]["vz"] == 0.0


def test_report_json_has_the_promised_fields():
    ev = TransportEvent(EventKind.CRASH, 3.0, ("u1",), "hit the ground at 2 m/s")
    rep = FlightReport(False, Outcome.FAILSAFE, "crash", (ev,), {"u1": (1.0, 2.0, 0.0)},
                       {"u1": (1.0, 2.0, 0.0)}, {"u1": (1.0, 2.0, 0.0)}, 0.0, 0.1, 12.0, 3.0,
                       2, 1)
    d = rep.to_dict()
    for key in ("ok", "events", "final", "target", "landing_target", "flown",
                "max_tracking_error", "duration"):
        assert key in d
    assert d["final"] == {"u1": [1.0, 2.0, 0.0]}
    assert d["events"][0]["kind"] == "crash" and d["events"][0]["units"] == ["u1"]
    assert ContactAction(1.0, "dock", ("a", "b")).units == ("a", "b")


def test_fly_refuses_trajectories_that_fail_validation_and_says_why():
    from flight.pipeline import prepare
    from transformars.errors import VerificationError

    path = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")
    # vehicles with a 512-byte trajectory memory cannot hold the generated uploads
    with pytest.raises(VerificationError, match=r"refusing to fly .*memory"):
        prepare(path, memory_bytes=512)
    assert prepare(path).validation.ok
