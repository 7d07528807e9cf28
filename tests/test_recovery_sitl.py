"""The in-flight recovery regression: the real SITL in its own process, Zenoh on loopback,
in lock-step (the flight side's clock drives the SITL, so the order in which the two sides see
an injected fault and what the flight side decides do not depend on the load on the machine);
the flight side detects the faults from the SITL's events."""

from __future__ import annotations

import pytest

from flight.mission import FaultSpec
from flight.params import DriverParams
from flight.pipeline import fly_file
from swarm_configs import scenario_path


def fly_mission(path: str, **kwargs):
    """Fly a swarm file as ``transformars fly --lockstep`` does; the report."""
    return fly_file(path, lockstep=True, **kwargs)[1]

BAD = {"crash", "collision", "geofence", "uncontrollable", "failsafe", "link_lost",
       "heartbeat_lost", "tracking_error", "dock_failed", "rejected"}


def _kinds(d: dict) -> set[str]:
    return {e["kind"] for e in d["events"]}


# The shipped mission files (the 3x3 hovering, the heart on waypoints) are flown in the SITL
# regression (tests/test_sitl_regression.py), which also checks what each of them is for.


def test_fly_rejects_bad_inject_text_with_status_2(capsys):
    from transformars.cli import main

    code = main(["fly", str(scenario_path("mission_3x3_hover")), "--inject",
                 "t=3,unit=u99,fault=unit"])
    assert code == 2
    assert "unknown unit 'u99'" in capsys.readouterr().err


@pytest.mark.lockstep
def test_a_plain_flight_without_a_plan_is_refused_before_anything_flies(tmp_path, capsys):
    # recovery is fly's default for plain files too, but the plan is still made on the
    # ground first: two dead units of four cannot hover, so nothing takes off
    from transformars.cli import main

    path = tmp_path / "dead.yaml"
    path.write_text(SQUARE.replace("fault: [1]", "fault: unit").replace(
        "{id: u2, cell: [1, 0]}", "{id: u2, cell: [1, 0], fault: unit}").replace(
        "mission: {hover: 6}\n", ""))
    report = tmp_path / "REPORT.json"
    assert main(["fly", str(path), "--lockstep", "--report", str(report)]) == 1
    err = capsys.readouterr().err
    assert "cannot hover" in err and "Traceback" not in err
    assert not report.exists()


SQUARE = """unit_type: mars_quad
units:
  - {id: u1, cell: [0, 0], fault: [1]}
  - {id: u2, cell: [1, 0]}
  - {id: u3, cell: [0, 1]}
  - {id: u4, cell: [1, 1]}
flight: {geofence: [[-3, -3, 0], [4, 4, 3]]}
mission: {hover: 6}
"""


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_fault_without_a_controllable_plan_lands_the_assembly_and_says_why(tmp_path):
    path = tmp_path / "square.yaml"
    path.write_text(SQUARE)
    # u2 dies during the take-off (the square still climbs, CM 0.19): once hovering, the
    # re-plan finds too few normal units for the two faulty ones
    rep = fly_mission(str(path), inject=[FaultSpec(2.0, "u2", "unit", "--inject")])
    d = rep.to_dict()
    assert not d["ok"] and d["outcome"] == "landed"
    assert "too few normal units" in d["reason"]
    (f,) = d["faults"]
    assert f["decision"] == "landed" and "too few normal units" in f["reason"]
    assert f["phase"] == "ground" and f["mission_t"] < d["flown"][0]["t1"]
    assert not (_kinds(d) & {"crash", "collision", "uncontrollable"})
    assert all(abs(p[2]) < 0.05 for p in d["final"].values())  # every unit down, gently


@pytest.mark.lockstep
@pytest.mark.integration
def test_no_recover_stops_safely_on_the_fault(tmp_path):
    path = tmp_path / "square.yaml"
    path.write_text(SQUARE.replace("fault: [1]", "fault: none"))
    rep = fly_mission(str(path), params=DriverParams(recover=False),
                      inject=[FaultSpec(5.5, "u4", "unit", "--inject")])
    d = rep.to_dict()
    assert not d["ok"] and "failsafe" in _kinds(d) and "crash" not in _kinds(d)
    assert d["faults"][0]["decision"] == "failsafe"
    assert all(abs(p[2]) < 0.05 for p in d["final"].values())


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_fault_during_a_recovery_is_handled_from_where_the_swarm_then_is():
    # No. 8 dies at 6 s; during its recovery (about 45 s of moves) rotor 1 of No. 2 fails:
    # the move in progress is finished, then the flight re-plans from the pieces in the air
    rep = fly_mission(str(scenario_path("mission_3x3_hover")), seed=5,
                      inject=[FaultSpec(22.0, "u2", (1,), "--inject")])
    d = rep.to_dict()
    assert d["ok"], d["reason"]
    assert not (_kinds(d) & BAD)
    first, second = d["faults"]
    assert first["unit"] == "u8" and "interrupted" in first["reason"]
    assert (second["unit"], second["fault"], second["phase"]) == ("u2", [1], "recovery")
    assert second["decision"] == "recover" and second["steps"] >= 1
    assert first["resumed"] and second["resumed"]
    assert d["min_faulty_cm"] > 0 and second["measured_min_cm"] > 0
    assert d["target_error"] <= 0.02


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_piece_uncontrollable_after_the_fault_is_landed_at_once_and_said_so(tmp_path):
    # rotor 0 of u1 failed (the square hovers, CM 3.27); then u2 next to it dies: CM -0.46
    path = tmp_path / "square.yaml"
    path.write_text(SQUARE.replace("fault: [1]", "fault: [0]"))
    rep = fly_mission(str(path), inject=[FaultSpec(5.5, "u2", "unit", "--inject")])
    d = rep.to_dict()
    assert not d["ok"] and d["outcome"] == "landed"
    (f,) = d["faults"]
    assert f["decision"] == "landed" and "uncontrollable, landed at once" in f["reason"]
    (piece,) = f["landed_pieces"]
    assert sorted(piece["units"]) == ["u1", "u2", "u3", "u4"] and piece["cm"] < 0
    assert "uncontrollable" in d["reason"]
    # the SITL lets a body with CM <= 0 fall: the best a real stack can do was to try
    assert "crash" in _kinds(d)


def _hover_only(tmp_path, hover_s: float):
    """A copy of mission_3x3_hover whose mission is a hover of ``hover_s`` s (no faults)."""
    text = scenario_path("mission_3x3_hover").read_text()
    path = tmp_path / "hover.yaml"
    path.write_text(text[:text.index("mission:")] + f"mission: {{hover: {hover_s}}}\n")
    return path


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_unit_that_cannot_hold_its_setpoint_is_landed_and_the_rest_recover(tmp_path):
    # the telemetry signature of a unit that does not follow its setpoint, on the real SITL:
    # at mission t = 8 s (hovering), behind the flight side's back, corner No. 9 is released
    # and sent 0.6 m away (as a unit whose controller misbehaves would go); the flight side sees it
    # stray while the other eight hold, takes it as a whole-unit fault, lands it and
    # re-plans the eight from where they hover
    from flight.driver import FlightDriver
    from flight.mission import Mission
    from flight.pipeline import open_flight, prepare

    prep = prepare(str(_hover_only(tmp_path, 10.0)))
    with open_flight(prep.swarm, lockstep=True, seed=5, sitl_args=("--no-unit-states",)) as tr:
        runner = FlightDriver(tr, prep.ground, mission=Mission(hover_s=10.0))
        pushed: list[float] = []

        def push(s) -> None:  # a state listener: runs on the transport's thread
            if pushed or s.unit != "u9" or s.position[2] < 0.9:
                return
            if s.t - runner.session.t_takeoff >= 8.0:
                pushed.append(s.t)
                tr.undock(["u9"])
                tr.go_to(["u9"], (s.position[0] + 0.0, s.position[1] - 0.6, 1.0), 0.0, 2.0)

        tr.add_state_listener(push)
        d = runner.run().to_dict()
    assert pushed
    (f,) = d["faults"]
    assert (f["unit"], f["fault"], f["signature"]) == ("u9", "unit", "tracking")
    # detected within the hold of the signature (0.5 s) after straying 0.2 m (about 1 s)
    assert 0.0 < f["t_detected"] - pushed[0] < 2.0
    assert f["landed_pieces"] == [{"units": ["u9"], "cm": None}]
    assert "cannot hold its setpoint" in f["reason"]
    assert f["decision"] == "recover" and f["resumed"]
    # the mission was flown, but not by every unit: not ok, and the reason says why
    assert d["outcome"] == "completed" and not d["ok"]
    assert "without u9" in d["reason"] and "cannot hold its setpoint" in d["reason"]
    assert not (_kinds(d) & {"crash", "collision", "failsafe", "uncontrollable"})
    # the eight others landed on the re-planned cells; No. 9 came down on its own
    assert d["target_error"] <= 0.02 and "u9" not in d["landing_target"]
    assert all(abs(p[2]) < 0.05 for p in d["final"].values())


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_piece_that_falls_during_a_recovery_fails_safe_with_the_reason(tmp_path):
    # The heart of Fig. 5 loses No. 4 on its first leg (rigid bodies). This SITL's hold steps
    # the velocity setpoint to zero (--brake-* very large: a vehicle without a braking
    # profile), which tumbles the heart short of one unit: its motors stop and it crashes.
    # Whichever the flight side reads first, the crash event or the states of a heart lying
    # on the ground (the hold's settle ends once it is at rest: FlightDriver.check_down), it
    # must fail safe and say why, and never plan from the ground (that raised ValueError in
    # trajectories.generate before).
    text = scenario_path("mission_heart_waypoints").read_text()
    path = tmp_path / "heart.yaml"
    path.write_text(text.replace("  hover: 45.0\n", "  hover: 5.0\n").replace(
        "    - {t: 90.0, unit: u9, fault: [1]}\n", ""))
    rep = fly_mission(str(path), sitl_args=("--no-unit-states", "--physics", "rigid",
                                            "--brake-acceleration", "1e6",
                                            "--brake-jerk", "1e9"))
    d = rep.to_dict()
    assert not d["ok"] and d["outcome"] == "failsafe"
    said = ("came down without being told to", "crash (")
    assert any(w in d["reason"] for w in said) and "u4" in d["reason"], d["reason"]
    (f,) = d["faults"]
    assert (f["unit"], f["fault"], f["decision"]) == ("u4", "unit", "failsafe")
    assert f["reason"] == d["reason"]
    assert [s["phase"] for s in d["flown"]] == ["ground", "mission"]  # no recovery set flown
    assert "failsafe" in _kinds(d)
    assert all(abs(p[2]) < 0.05 for p in d["final"].values())  # every unit down


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_fleet_landed_behind_the_flight_sides_back_is_not_planned_from(tmp_path):
    # After the ground set, before the mission's hover leg, the assembly is landed by someone
    # else (a pilot, a vehicle's own fail-safe): no event ends the flight (a touch-down is
    # harmless), so the driver must see from the states that the units it would plan the
    # leg for are down, and fail safe saying so, never generate from the ground.
    from flight.driver import FlightDriver
    from flight.mission import Mission
    from flight.pipeline import open_flight, prepare
    from flight.session import FlightAborted

    prep = prepare(str(_hover_only(tmp_path, 5.0)))
    with open_flight(prep.swarm, lockstep=True, sitl_args=("--no-unit-states",)) as tr:
        runner = FlightDriver(tr, prep.ground, mission=Mission(hover_s=5.0))
        runner.fly_ground()
        ids = list(tr.unit_ids)
        tr.land(ids, 0.0, 2.0)
        tr.wait_until(tr.time() + 3.0)
        assert not any(s.flying for s in tr.states().values())
        with pytest.raises(FlightAborted, match="came down without being told to") as exc:
            runner.fly_mission()
        assert "u1" in exc.value.reason and "mission" not in [f.phase for f in runner.flown]
        d = runner.report(exc.value.outcome, exc.value.reason, 0.0, 0.0).to_dict()
    assert not d["ok"] and d["outcome"] == "failsafe" and "came down" in d["reason"]
