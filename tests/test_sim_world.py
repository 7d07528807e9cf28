"""SITL physics and firmware: take-off, go-to, trajectories, faults, docking, events, watchdog."""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend import protocol as p
from sim_backend import world as W
from sim_backend.brake import brake_piece
from sim_backend.protocol import EventKind, Mode
from sim_backend.sim import Sim, SimOptions
from transformars.cm import controllability_margin
from transformars.model import MARS_QUAD, FlightParams, Swarm, Unit

UT = MARS_QUAD
SP = UT.spacing


def make_swarm(cells, faults=None, name="t", geofence=None, mission=None):
    faults = faults or {}
    units = []
    for k, c in enumerate(cells):
        f = faults.get(k, "none")
        eff = [1.0] * 4
        if f == "unit":
            eff = [0.0] * 4
        elif isinstance(f, tuple):
            for r in f:
                eff[r] = 0.0
        units.append(Unit(id=f"u{k + 1}", cell=tuple(c), fault=f, efficiency=tuple(eff)))
    return Swarm(name=name, unit_type=UT, units=tuple(units),
                 flight=FlightParams(geofence=geofence), mission=mission)


def fly_up(sim, height=1.0, duration=2.0, units=None):
    for u in units or sim.ids:
        assert sim.arm(u).ok
        assert sim.takeoff(u, height, duration).ok
    sim.run_until(sim.t + duration + 1.0)


def kinds(events):
    return [e.kind for e in events]


def test_swarm_starts_as_one_body_on_the_ground_per_component():
    sim = Sim(make_swarm([(0, 0), (1, 0), (0, 1), (3, 3)]))
    w = sim.world
    assert w.n_bodies == 2
    assert w.ubody[0] == w.ubody[1] == w.ubody[2] != w.ubody[3]
    np.testing.assert_allclose(sim.positions()[3], [3 * SP, 3 * SP, 0.0])
    # the body's CM is the transformars CM of its cells
    cm = controllability_margin([(0, 0), (1, 0), (0, 1)], np.ones((3, 4)), UT)
    assert w.bcm[w.ubody[0]] == pytest.approx(cm)


def test_takeoff_reaches_height_and_land_comes_down_and_stops_motors():
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0)]))
    fly_up(sim, 1.2, 2.0)
    pos = sim.positions()
    np.testing.assert_allclose(pos[:, 2], 1.2, atol=2e-3)
    np.testing.assert_allclose(pos[:, 0], [0.0, SP, 2 * SP], atol=1e-6)
    assert (sim.world.mode == Mode.HOVER).all()
    for u in sim.ids:
        assert sim.land(u, 2.0).ok
    sim.run_until(sim.t + 3.0)
    assert (sim.world.mode == Mode.LANDED).all()
    assert sim.positions()[:, 2] == pytest.approx(0.0, abs=1e-9)
    assert EventKind.CRASH not in kinds(sim.pop_events())


def test_dock_or_undock_with_an_unknown_unit_is_refused_not_raised():
    sim = Sim(make_swarm([(0, 0), (1, 0)]))
    sim.submit("u1", p.Dock(("ghost",)), seq=3)
    sim.submit("u1", p.Undock(("ghost",)), seq=4)
    sim.advance(1)
    acks = sim.pop_acks()
    assert [a.status for a in acks] == [p.AckStatus.REJECTED] * 2
    assert "ghost" in acks[0].text


def test_commands_need_arming_and_flight():
    sim = Sim(make_swarm([(0, 0)]))
    assert not sim.takeoff("u1", 1.0, 2.0).ok
    assert sim.arm("u1").ok
    res = sim.go_to("u1", (1, 0, 1), 0.0, 2.0)
    assert not res.ok and "take off" in res.text
    assert sim.rejected == 2


def test_go_to_converges_and_relative_go_to_adds_to_the_setpoint():
    sim = Sim(make_swarm([(0, 0), (1, 0)]))
    fly_up(sim)
    for u in sim.ids:
        sim.go_to(u, (1.0, -0.5, 0.5), 0.3, 3.0, relative=True)
    start = sim.positions().mean(axis=0)
    sim.run_until(sim.t + 4.0)
    pos = sim.positions()
    # the body's centre reaches the goal; the body turned to the yaw about its centre
    np.testing.assert_allclose(pos.mean(axis=0), start + [1.0, -0.5, 0.5], atol=5e-3)
    assert sim.world.byaw[0] == pytest.approx(0.3, abs=1e-2)
    d = pos[1] - pos[0]
    assert np.arctan2(d[1], d[0]) == pytest.approx(0.3, abs=1e-2)
    # the two units stay one rigid body: their distance is one spacing
    assert np.linalg.norm(pos[1] - pos[0]) == pytest.approx(SP)


def _fit_pieces(f, t_end, piece=1.0):
    """Poly4D pieces (rows of 33) fitted to f(t) -> (x, y, z) by least squares."""
    rows = []
    t0 = 0.0
    while t0 < t_end - 1e-9:
        tl = np.linspace(0.0, piece, 60)
        xyz = np.array([f(t0 + s) for s in tl])
        coefs = [np.polyfit(tl, xyz[:, a], 7)[::-1] for a in range(3)]
        rows.append(np.concatenate(coefs + [np.zeros(8), [piece]]))
        t0 += piece
    return np.array(rows)


def test_uploaded_trajectory_is_tracked_within_2_cm():
    sim = Sim(make_swarm([(0, 0)]))
    fly_up(sim)

    def circle(t):
        # a closed loop starting and ending at rest at (0, 0, 1)
        s = np.sin(np.pi * t / 8.0)
        c = np.cos(np.pi * t / 8.0)
        return np.array([0.8 * s**2, 0.6 * s**3 * c, 1.0 + 0.2 * s**2])

    pieces = _fit_pieces(circle, 8.0)
    assert sim.upload_trajectory("u1", 2, pieces).ok
    t0 = sim.t + 0.5
    assert sim.start_trajectory("u1", 2, start_time=t0).ok
    sim.run_until(t0)
    worst = 0.0
    while sim.t < t0 + 8.0 - 0.1:
        sim.advance(5)
        ref = circle(sim.t - t0)
        worst = max(worst, float(np.linalg.norm(sim.positions()[0] - ref)))
        # the firmware's polynomial evaluation matches the reference curve
        assert np.linalg.norm(sim.world.sp[0, :3] - circle(sim.t - t0 - sim.dt)) < 2e-3
    assert worst < 0.005
    sim.run_until(sim.t + 0.5)
    assert sim.world.mode[0] == Mode.HOVER


def test_trajectory_with_missing_pieces_or_unknown_id_is_refused():
    sim = Sim(make_swarm([(0, 0)]))
    fly_up(sim)
    pieces = _fit_pieces(lambda t: np.array([t, 0.0, 1.0]), 3.0)
    assert sim.execute("u1", p.UploadTrajectory(0, 0, pieces[:1], total_pieces=3)).ok
    assert not sim.start_trajectory("u1", 0).ok
    assert sim.execute("u1", p.UploadTrajectory(0, 1, pieces[1:], total_pieces=3)).ok
    assert sim.start_trajectory("u1", 0, relative=True).ok
    assert not sim.start_trajectory("u1", 5).ok


def test_relative_trajectory_starts_where_the_unit_is():
    sim = Sim(make_swarm([(2, 2)]))
    fly_up(sim)
    start = sim.positions()[0].copy()
    pieces = _fit_pieces(lambda t: np.array([0.2 * t, 0.0, 0.0]), 2.0)
    assert sim.upload_trajectory("u1", 0, pieces).ok
    assert sim.start_trajectory("u1", 0, relative=True).ok
    sim.run_until(sim.t + 3.5)
    np.testing.assert_allclose(sim.positions()[0], start + [0.4, 0.0, 0.0], atol=5e-3)


def test_body_with_non_positive_cm_falls_and_crashes():
    sim = Sim(make_swarm([(0, 0), (1, 0)]))
    fly_up(sim)
    sim.pop_events()
    sim.inject_fault("u2", "unit")
    sim.advance(1)
    assert sim.world.bcm[0] < 0
    sim.run_until(sim.t + 2.0)
    evs = sim.pop_events()
    assert kinds(evs)[0] == EventKind.FAULT and "CM" in evs[0].text
    crash = [e for e in evs if e.kind == EventKind.CRASH]
    assert len(crash) == 1 and set(crash[0].units) == {"u1", "u2"}
    assert (sim.world.mode == Mode.CRASHED).all()
    flags = sim.states()[0].flags
    assert flags & p.StateFlags.CRASHED and flags & p.StateFlags.CM_NONPOSITIVE
    assert not sim.arm("u1").ok


def test_body_with_non_positive_cm_cannot_take_off():
    sim = Sim(make_swarm([(0, 0), (1, 0)], faults={1: "unit"}))
    sim.arm("u1")
    res = sim.takeoff("u1", 1.0, 2.0)
    assert not res.ok and "CM" in res.text


def test_rotor_fault_in_a_strong_body_keeps_it_flying():
    sim = Sim(make_swarm([(i, j) for i in range(3) for j in range(3)]))
    fly_up(sim)
    cm0 = float(sim.world.bcm[0])
    sim.inject_fault("u3", [0, 1])  # a corner unit, cell (0, 2)
    sim.run_until(sim.t + 2.0)
    assert 0 < sim.world.bcm[0] < cm0
    np.testing.assert_allclose(sim.positions()[:, 2], 1.0, atol=5e-3)
    assert sim.faulty()[2] and sim.states()[2].flags & p.StateFlags.FAULTY
    assert not sim.faulty()[4]


def _two_bodies_side_by_side(gap_cells=2):
    """u1..u3 a line at (0..2, 0), and u4 alone at (2 + gap, 0), all hovering at 1 m."""
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0), (2 + gap_cells, 0)], faults={1: "unit"}))
    fly_up(sim)
    return sim


def test_dock_merges_adjacent_bodies_and_refuses_distant_ones():
    sim = _two_bodies_side_by_side(gap_cells=2)
    assert sim.world.n_bodies == 2
    res = sim.dock("u3", ["u4"])
    assert not res.ok and "not grid-adjacent" in res.text
    # fly u4 next to u3, 2 cm off its grid place, then dock
    sim.go_to("u4", (3 * SP + 0.02, 0.01, 1.0), 0.0, 3.0)
    sim.run_until(sim.t + 4.0)
    sim.pop_events()
    assert sim.dock("u3", ["u4"]).ok
    w = sim.world
    assert w.n_bodies == 1 and w.bcount[0] == 4
    assert EventKind.DOCK in kinds(sim.pop_events())
    # snapped to the grid: exactly one spacing apart
    pos = sim.positions()
    assert pos[3, 0] - pos[2, 0] == pytest.approx(SP, abs=1e-9)
    assert pos[3, 1] - pos[2, 1] == pytest.approx(0.0, abs=1e-9)
    # the merged body's CM is that of the 1x4 line with unit 2 dead
    eff = np.ones((4, 4))
    eff[1] = 0.0
    cm = controllability_margin([(0, 0), (1, 0), (2, 0), (3, 0)], eff, UT)
    assert w.bcm[0] == pytest.approx(cm)
    sim.run_until(sim.t + 1.0)
    assert EventKind.CRASH not in kinds(sim.pop_events())


def test_scheduled_dock_waits_for_the_units_to_be_in_place():
    sim = _two_bodies_side_by_side(gap_cells=2)
    # u4 arrives next to u3 at about t + 3 s; the dock is scheduled a little early
    t_arrive = sim.t + 3.0
    sim.go_to("u4", (3 * SP, 0.0, 1.0), 0.0, 3.0)
    t_dock = t_arrive - 0.8  # still about 5 cm away, closing at 0.15 m/s
    res = sim.execute("u3", p.Dock(("u4",), at_time=t_dock))
    assert res.ok and "scheduled" in res.text
    sim.run_until(t_dock - 0.05)
    assert sim.world.n_bodies == 2
    sim.run_until(t_arrive + 0.5)
    assert sim.world.n_bodies == 1
    dock = [e for e in sim.pop_events() if e.kind == EventKind.DOCK]
    assert len(dock) == 1 and t_dock + 0.05 < dock[0].t < t_dock + p.DOCK_WINDOW
    assert sim.rejected == 0


def test_scheduled_dock_gives_up_after_its_window_and_says_why():
    sim = _two_bodies_side_by_side(gap_cells=2)
    assert sim.execute("u3", p.Dock(("u4",), at_time=sim.t + 0.5)).ok
    sim.run_until(sim.t + 0.5 + p.DOCK_WINDOW + 0.1)
    assert sim.world.n_bodies == 2
    rej = [e for e in sim.pop_events() if e.kind == EventKind.REJECTED]
    assert len(rej) == 1 and "not grid-adjacent" in rej[0].text
    assert sim.rejected == 1


def test_scheduled_undock_happens_at_its_time():
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0)]))
    fly_up(sim)
    t_split = sim.t + 1.0
    assert sim.execute("u3", p.Undock((), at_time=t_split)).ok
    sim.run_until(t_split - 0.02)
    assert sim.world.n_bodies == 1
    sim.run_until(t_split + 0.02)
    assert sim.world.n_bodies == 2


def test_dock_refused_when_moving_fast_relative_to_each_other():
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0), (3, -2)]))
    fly_up(sim)
    sim.go_to("u4", (3 * SP, 2 * SP, 1.0), 0.0, 2.0)
    sim.run_until(sim.t + 1.0)  # u4 mid-flight, passing its docking place fast
    assert np.linalg.norm(sim.positions()[3] - sim.positions()[2] - [SP, 0, 0]) < 0.04
    res = sim.dock("u3", ["u4"])
    assert not res.ok and "m/s" in res.text


def test_undock_splits_and_a_faulty_unit_left_alone_falls():
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0)], faults={1: "unit"}))
    fly_up(sim)
    assert sim.world.bcm[0] > 0
    sim.pop_events()
    # split the end unit off: the remaining pair holds a dead unit at one end, CM < 0
    assert sim.undock("u3").ok
    w = sim.world
    assert w.n_bodies == 2
    assert w.ubody[0] == w.ubody[1] != w.ubody[2]
    assert w.bcm[w.ubody[0]] < 0
    sim.run_until(sim.t + 2.0)
    evs = sim.pop_events()
    assert kinds(evs)[0] == EventKind.UNDOCK
    crash = [e for e in evs if e.kind == EventKind.CRASH]
    assert len(crash) == 1 and set(crash[0].units) == {"u1", "u2"}
    assert sim.positions()[2, 2] == pytest.approx(1.0, abs=5e-3)


def test_undock_of_a_middle_unit_makes_three_bodies():
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0)]))
    fly_up(sim)
    sim.undock("u2")
    assert sim.world.n_bodies == 3
    sim.run_until(sim.t + 1.0)
    np.testing.assert_allclose(sim.positions()[:, 2], 1.0, atol=5e-3)


def test_collision_is_detected_once_when_footprints_overlap():
    sim = Sim(make_swarm([(0, 0), (3, 0)]))
    fly_up(sim)
    sim.pop_events()
    sim.go_to("u2", (0.3, 0.0, 1.0), 0.0, 3.0)
    sim.run_until(sim.t + 4.0)
    col = [e for e in sim.pop_events() if e.kind == EventKind.COLLISION]
    assert len(col) == 1 and set(col[0].units) == {"u1", "u2"}


def test_units_at_different_heights_do_not_collide():
    sim = Sim(make_swarm([(0, 0), (3, 0)]))
    fly_up(sim)
    sim.go_to("u2", (3 * SP, 0.0, 1.6), 0.0, 2.0)
    sim.run_until(sim.t + 3.0)
    sim.go_to("u2", (0.0, 0.0, 1.6), 0.0, 3.0)
    sim.run_until(sim.t + 4.0)
    assert EventKind.COLLISION not in kinds(sim.pop_events())


def test_geofence_breach_is_reported():
    sim = Sim(make_swarm([(0, 0)], geofence=((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0))))
    fly_up(sim)
    sim.pop_events()
    sim.go_to("u1", (1.5, 0.0, 1.0), 0.0, 2.0)
    sim.run_until(sim.t + 3.0)
    geo = [e for e in sim.pop_events() if e.kind == EventKind.GEOFENCE]
    assert len(geo) == 1 and geo[0].units == ("u1",)
    assert sim.states()[0].flags & p.StateFlags.GEOFENCE


def test_emergency_stop_drops_the_body():
    sim = Sim(make_swarm([(0, 0)]))
    fly_up(sim)
    sim.execute("u1", p.EmergencyStop())
    sim.run_until(sim.t + 1.0)
    assert sim.world.mode[0] == Mode.CRASHED
    assert EventKind.CRASH in kinds(sim.pop_events())


def test_stop_at_rest_holds_the_measured_position():
    sim = Sim(make_swarm([(0, 0)]))
    fly_up(sim)
    assert sim.execute("u1", p.Stop()).ok
    # the setpoint was at rest: the hold is where the unit is measured, at once
    assert sim.world.mode[0] == Mode.HOVER
    np.testing.assert_array_equal(sim.world.plans.hold[0, :3], sim.world.meas_pos[0])


def test_stop_in_motion_brakes_along_a_limited_smooth_stop_and_holds_where_it_ends():
    sim = Sim(make_swarm([(0, 0)]))
    fly_up(sim)
    sim.go_to("u1", (2.0, 0.0, 1.0), 0.0, 4.0)
    sim.run_until(sim.t + 2.0)
    sp = sim.world.sp[0].copy()  # the go-to's peak: 2.1875 * 2 m / 4 s along x
    assert sp[3] == pytest.approx(1.09375, abs=1e-3)
    assert sim.execute("u1", p.Stop()).ok
    o = sim.options
    goal, T, _ = brake_piece(np.r_[sp[0:3], sp[9]], np.r_[sp[3:6], 0.0], np.r_[sp[6:9], 0.0],
                             o.brake_acceleration, o.brake_jerk)
    # the stop of 1.09 m/s takes sqrt(5.774 v / j_max) = 1.12 s (jerk-bound; a 1 % step more
    # for the setpoint's small acceleration one step before the go-to's peak) and v T / 2
    T_jerk = np.sqrt(10 / np.sqrt(3) * sp[3] / o.brake_jerk)
    assert T_jerk - 1e-9 <= T <= 1.0101 * T_jerk
    assert goal[0] == pytest.approx(sp[0] + sp[3] * T / 2 + sp[6] * T * T / 10, rel=1e-9)
    xs, acc = [], []
    while sim.t < sim.world.plans.t0[0] + T - 1e-9:
        sim.advance()
        xs.append(sim.world.sp[0, 0])
        acc.append(np.linalg.norm(sim.world.sp[0, 6:9]))
        assert sim.world.mode[0] == Mode.GO_TO
    # no velocity step: the setpoint slows monotonically (never back), within the limit (1 %:
    # the piece's peaks are checked on 65 samples, these are the world's 0.01 s steps)
    assert np.all(np.diff(xs) >= 0.0)
    assert max(acc) <= 1.01 * o.brake_acceleration and max(acc) > 0.9 * o.brake_acceleration
    sim.run_until(sim.t + 1.5)
    assert sim.world.mode[0] == Mode.HOVER
    np.testing.assert_allclose(sim.world.plans.hold[0, :3], goal[:3], atol=1e-9)
    # the point mass has settled on it (its PD loop, no noise: well within a millimetre)
    assert np.linalg.norm(sim.positions()[0] - goal[:3]) < 1e-3


def test_heartbeat_loss_holds_then_lands_and_disarms():
    sim = Sim(make_swarm([(0, 0), (1, 0)]))
    sim.heartbeat(0.0)
    fly_up(sim)
    for u in sim.ids:
        sim.go_to(u, (2.0, 0.0, 1.0), 0.0, 6.0, relative=True)
    sim.run_until(sim.t + 1.0)
    sim.heartbeat(10.0)
    sim.check_link(10.4)
    assert not sim.link_lost.any()
    sim.check_link(10.6)  # 0.6 s silence: hold (they were moving: a smooth stop first)
    assert sim.link_lost.all() and (sim.world.mode == Mode.GO_TO).all()
    assert not sim.go_to("u1", (0, 0, 1), 0.0, 1.0).ok  # no motion while the link is lost
    sim.run_until(sim.t + 0.6)
    # the stop from 0.14 m/s (climbing too), accelerating at 0.33 m/s^2, lasts 0.55 s
    assert (sim.world.mode == Mode.HOVER).all()
    sim.check_link(11.2)  # hold time over: land
    assert (sim.world.mode == Mode.LANDING).all()
    sim.run_until(sim.t + 5.0)
    assert (sim.world.mode == Mode.LANDED).all() and not sim.world.armed.any()
    k = kinds(sim.pop_events())
    assert EventKind.LINK_LOSS in k and EventKind.FAILSAFE_LAND in k
    assert EventKind.CRASH not in k


def test_heartbeat_back_before_landing_restores_the_link():
    sim = Sim(make_swarm([(0, 0)]))
    sim.heartbeat(0.0)
    fly_up(sim)
    sim.heartbeat(1.0)
    sim.check_link(1.6)
    assert sim.link_lost[0]
    sim.heartbeat(1.7)
    sim.check_link(2.0)
    assert not sim.link_lost[0] and sim.world.mode[0] == Mode.HOVER
    assert EventKind.LINK_RESTORED in kinds(sim.pop_events())


def test_silenced_unit_loses_its_link_and_lands_alone():
    sim = Sim(make_swarm([(0, 0), (3, 0)]))
    sim.heartbeat(0.0)
    fly_up(sim)
    sim.silence("u2")
    sim.advance(1)
    for w in np.arange(1.0, 3.0, 0.1):
        sim.heartbeat(w)
        sim.check_link(w)
        sim.advance(10)
    sim.run_until(sim.t + 5.0)
    assert sim.world.mode[0] == Mode.HOVER and sim.world.mode[1] == Mode.LANDED
    assert [s.unit for s in sim.states()] == ["u1"]
    sim.submit("u2", p.Arm())  # lost on the cut link: no ack
    sim.advance(1)
    assert not sim.pop_acks()


def test_latency_delays_commands_and_states():
    sim = Sim(make_swarm([(0, 0)]), options=SimOptions(latency=0.2))
    sim.submit("u1", p.Arm())
    sim.submit("u1", p.Takeoff(1.0, 1.0))
    sim.run_until(0.15)
    assert not sim.world.armed[0] and not sim.pop_acks()
    sim.run_until(0.25)
    acks = sim.pop_acks()
    assert [a.status for a in acks] == [p.AckStatus.OK, p.AckStatus.OK]
    sim.run_until(2.0)
    st = sim.states()[0]
    assert st.t == pytest.approx(sim.t - 0.2)


def test_broadcast_commands_reach_every_unit():
    sim = Sim(make_swarm([(0, 0), (1, 0), (5, 5)]))
    sim.submit(None, p.Arm())
    sim.submit(None, p.Takeoff(0.8, 1.5))
    sim.run_until(3.0)
    np.testing.assert_allclose(sim.positions()[:, 2], 0.8, atol=3e-3)
    assert len(sim.pop_acks()) == 6


def test_noise_is_repeatable_for_a_seed():
    def run(seed):
        sim = Sim(make_swarm([(0, 0), (1, 0)]), W.WorldConfig(noise=0.01, seed=seed))
        fly_up(sim)
        return sim.positions(), sim.states()[0].pos

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]
    assert not np.array_equal(a[0], c[0])
    np.testing.assert_allclose(a[0][:, 2], 1.0, atol=0.03)


def test_mission_faults_fire_relative_to_the_first_takeoff():
    mission = {"hover": 5.0, "waypoints": [], "speed": None,
               "faults": [{"t": 1.5, "unit": "u5", "fault": "unit"}]}
    sim = Sim(make_swarm([(i, j) for i in range(3) for j in range(3)], mission=mission))
    sim.run_until(1.0)
    for u in sim.ids:
        sim.arm(u)
        sim.takeoff(u, 1.0, 2.0)
    t_takeoff = sim.t
    sim.run_until(t_takeoff + 1.4)
    assert not sim.faulty().any()
    sim.run_until(t_takeoff + 1.6)
    evs = [e for e in sim.pop_events() if e.kind == EventKind.FAULT]
    assert len(evs) == 1 and evs[0].units == ("u5",)
    assert evs[0].t == pytest.approx(t_takeoff + 1.5, abs=sim.dt)
    assert sim.faulty()[4]


def test_available_acceleration_is_bounded_by_the_thrust_margin():
    # a 1x3 line with a dead middle unit: thrust 8 rotors x 5.125 N for 3 x 0.925 kg
    sim = Sim(make_swarm([(0, 0), (1, 0), (2, 0)], faults={1: "unit"}))
    fly_up(sim, 1.0, 2.0)
    for u in sim.ids:
        sim.go_to(u, (0.0, 0.0, 3.0), 0.0, 0.3, relative=True)  # asks for far more
    z0 = sim.positions()[0, 2]
    v = []
    for _ in range(30):
        sim.advance(1)
        v.append(sim.world.bvel[0, 2])
    a_max = (8 * UT.max_rotor_thrust - 3 * UT.weight) / (3 * UT.mass)
    assert max(np.diff(v)) / sim.dt <= a_max + 1e-6
    assert max(np.diff(v)) / sim.dt > 0.9 * a_max
    assert sim.positions()[0, 2] > z0


def test_fast_state_encoding_is_byte_for_byte_the_protocol_encoding():
    sim = Sim(make_swarm([(0, 0), (1, 0), (4, 4)], faults={1: (0,)}),
              W.WorldConfig(noise=0.01, seed=1))
    fly_up(sim)
    sim.silence("u3")
    sim.advance(1)
    batch, singles = sim.encode_states(seq=10)
    states = sim.states()
    assert [u for u, _ in singles] == ["u1", "u2"]
    assert batch == p.encode(p.StateBatch(states[0].t, tuple(states)), 10)
    for k, (st, (_, data)) in enumerate(zip(states, singles)):
        assert data == p.encode(st, 11 + k)
        np.testing.assert_allclose(p.decode(data).pos, st.pos, atol=1e-6)


def test_step_does_not_modify_the_world_it_is_given():
    sim = Sim(make_swarm([(0, 0), (1, 0), (3, 0)]), W.WorldConfig(noise=0.01))
    fly_up(sim)
    sim.go_to("u3", (0.0, 1.0, 0.0), 0.0, 2.0, relative=True)
    w0 = sim.world
    frozen = {k: v.copy() for k, v in vars(w0).items() if isinstance(v, np.ndarray)}
    w1, _ = W.step(w0)
    w2, _ = W.step(w1)
    for k, v in frozen.items():
        np.testing.assert_array_equal(getattr(w0, k), v, err_msg=k)
    assert w0.t + 2 * w0.config.dt == pytest.approx(w2.t)
    # and stepping the same world twice gives the same result (noise included)
    w1b, _ = W.step(w0)
    np.testing.assert_array_equal(w1.bpos, w1b.bpos)
    np.testing.assert_array_equal(w1.meas_pos, w1b.meas_pos)


@pytest.mark.parametrize("watchdog", [True, False])
def test_the_commander_watchdog_holds_then_stops_a_unit_whose_stream_stopped(watchdog):
    sim = Sim(make_swarm([(0, 0), (3, 0)]), options=SimOptions(stream_watchdog=watchdog))
    fly_up(sim, 0.5, 1.5)
    sim.pop_events()
    goal = np.array([0.2, 0.0, 0.8])
    for _ in range(100):  # 1 s of a 50 Hz position stream to u1
        assert sim.execute("u1", p.Setpoint(tuple(goal))).ok
        sim.run_until(sim.t + 0.02)
    last = sim.t
    sim.run_until(last + 0.45)
    assert sim.world.mode[0] == Mode.STREAM  # 0.45 s: nothing yet
    sim.run_until(last + 0.6)
    held = sim.positions()[0].copy()
    if not watchdog:  # the latest setpoint holds, for good
        sim.run_until(last + 3.0)
        assert sim.world.mode[0] == Mode.STREAM and not sim.world.estop[0]
        assert EventKind.WATCHDOG not in kinds(sim.pop_events())
        return
    # past 0.5 s: a hold where it is (the Crazyflie levels out); past 2 s: motors off
    assert sim.world.mode[0] == Mode.HOVER
    sim.run_until(last + 1.9)
    # 1 cm: it held where it was (point physics tracks a hold setpoint to the mm)
    np.testing.assert_allclose(sim.positions()[0], held, atol=0.01)
    sim.run_until(last + 2.1)
    assert sim.world.estop[0] and sim.world.mode[0] == Mode.FALLING
    evs = [e for e in sim.pop_events() if e.kind == EventKind.WATCHDOG]
    assert [e.units for e in evs] == [("u1",), ("u1",)]
    # the other unit, which streamed nothing, hovers on
    assert sim.world.mode[1] == Mode.HOVER and not sim.world.estop[1]
    # a high-level command ends the watch: a take-off after a stream, no watchdog
    sim2 = Sim(make_swarm([(0, 0)]), options=SimOptions(stream_watchdog=True))
    fly_up(sim2, 0.5, 1.5)
    assert sim2.execute("u1", p.Setpoint((0.0, 0.0, 0.7))).ok
    assert sim2.go_to("u1", (0.0, 0.0, 0.6), 0.0, 1.0).ok
    sim2.run_until(sim2.t + 3.0)
    assert not sim2.world.estop[0] and sim2.positions()[0][2] == pytest.approx(0.6, abs=0.02)
