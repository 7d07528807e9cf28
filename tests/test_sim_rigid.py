"""Rigid-body physics (``--physics rigid``): the controllability margin made physical.

A body hovers level when its rotors can give its hover wrench (CM > 0), and tilts and falls
when they cannot (CM < 0), by the physics alone; a failed rotor that the controller does not
know of yet is driven to full command, and once the fault is declared the allocation leaves it
out. Every run is noise- and wind-free (the defaults), so it is deterministic.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend import dynamics_rigid
from sim_backend import protocol as p
from sim_backend import world as W
from sim_backend.control import allocate, physical_columns
from sim_backend.protocol import EventKind, Mode
from sim_backend.sim import Sim, SimOptions
from transformars.cm import allocation_matrix, controllability_margin
from transformars.model import CF21, MARS_QUAD, Swarm, Unit

RIGID = W.WorldConfig(physics="rigid", dt=0.005)


def _swarm(cells, dead=(), unit_type=MARS_QUAD):
    units = tuple(
        Unit(id=f"u{k}", cell=c, fault="unit" if k in dead else "none",
             efficiency=(0.0,) * 4 if k in dead else (1.0,) * 4)
        for k, c in enumerate(cells))
    return Swarm(name="t", unit_type=unit_type, units=units)


def _hovering(cells, dead=(), unit_type=MARS_QUAD, height=1.0):
    """A world whose one body hovers (HOVER at its place) at ``height`` m, at rest, level."""
    w = W.make_world(_swarm(cells, dead, unit_type), RIGID)
    n = w.n_units
    bpos = w.bpos.copy()
    bpos[:, 2] = height
    w = W.set_mode(w, np.arange(n), Mode.HOVER, armed=True)
    from dataclasses import replace

    w = replace(w, bpos=bpos)
    goal = np.zeros((n, 4))
    goal[:, :3] = W.unit_positions(w)
    w = W.set_hold(w, np.arange(n), goal)
    # motors at their hover commands (as after a take-off): the allocation of the hover wrench
    cols = (w.rcol * w.known[:, :, None]).reshape(-1, 4)
    hover = np.array([[n * unit_type.weight, 0.0, 0.0, 0.0]])
    f = allocate(hover, cols, np.zeros(len(cols), dtype=int), unit_type.max_rotor_thrust)
    return replace(w, motor=f.reshape(n, -1))


def _run(w, seconds):
    tilt, lowest = 0.0, np.inf
    for _ in range(int(round(seconds / w.config.dt))):
        w, _ = W.step(w)
        rp = W.attitudes(w)[:, :2]
        tilt = max(tilt, float(np.abs(rp).sum(axis=1).max()))
        lowest = min(lowest, float(w.bpos[:, 2].min()))
    return w, tilt, lowest


@pytest.mark.parametrize("unit_type", [MARS_QUAD, CF21], ids=["mars_quad", "cf21"])
def test_a_single_healthy_unit_takes_off_and_hovers_level(unit_type):
    sim = Sim(_swarm([(0, 0)], unit_type=unit_type), RIGID)
    assert sim.arm("u0").ok and sim.takeoff("u0", 1.0, 2.0).ok
    sim.run_until(6.0)
    w = sim.world
    # symmetric rotors, no wind, no noise: nothing tilts it (only rounding: 1e-9 rad)
    assert np.abs(W.attitudes(w)[0, :2]).max() < 1e-9
    assert abs(w.bpos[0, 2] - 1.0) < 1e-3  # the 7th-order take-off has settled
    # each rotor carries a quarter of the weight
    np.testing.assert_allclose(w.cmd[0], unit_type.weight / 4, rtol=1e-3)


def test_a_1x2_piece_with_a_dead_unit_cannot_hover_and_falls():
    cells = [(0, 0), (1, 0)]
    eff = np.array([[0.0] * 4, [1.0] * 4])
    assert controllability_margin(cells, eff, MARS_QUAD) < 0
    w0 = _hovering(cells, dead=(0,))
    w, tilt, lowest = _run(w0, 0.25)
    # no rule grounds it: the live unit's rotors cannot balance the dead one's weight about
    # the centre of mass, so the allocation (attitude before thrust) cuts the thrust and the
    # piece falls, nearly level, far faster than any descent it was asked for (it holds)
    assert w.bvel[0, 2] < -1.5
    w, tilt, lowest = _run(w, 1.0)
    assert lowest == 0.0 and (w.mode == Mode.CRASHED).all()


@pytest.mark.parametrize("cells, dead, cm", [
    ([(0, 0), (1, 0), (2, 0)], (1,), 1.3736),              # the paper's minimum VMCS
    ([(0, 0), (1, 0), (0, 1), (1, 1)], (0,), 0.3061),      # the smallest positive CM
    ([(i, j) for i in range(3) for j in range(2)], (0,), 3.4264),
])
def test_a_piece_with_positive_cm_holds_its_hover(cells, dead, cm):
    eff = np.ones((len(cells), 4))
    eff[list(dead)] = 0.0
    assert controllability_margin(cells, eff, MARS_QUAD) == pytest.approx(cm, abs=1e-4)
    w0 = _hovering(cells, dead)
    w, tilt, lowest = _run(w0, 3.0)
    # it starts exactly at its hover goal, so the only motion is the settling of the motor
    # shares (1 cm, 0.05 rad are far above that and far below a fall)
    assert tilt < 0.05
    assert np.abs(W.unit_positions(w) - W.unit_positions(w0)).max() < 0.01
    assert (w.mode == Mode.HOVER).all()


def test_a_piece_with_positive_cm_takes_off_and_flies_a_move():
    cells = [(0, 0), (1, 0), (2, 0)]  # dead middle, CM 1.37: the paper's minimum VMCS
    sim = Sim(_swarm(cells, dead=(1,)), RIGID)
    for u in sim.ids:
        assert sim.arm(u).ok and sim.takeoff(u, 1.0, 2.0).ok
    sim.run_until(4.0)
    for u in sim.ids:
        assert sim.go_to(u, (1.0, 0.5, 0.0), 0.0, 3.0, relative=True).ok
    tilt = 0.0
    for _ in range(400):
        sim.advance(5)
        tilt = max(tilt, float(np.abs(W.attitudes(sim.world)[:, :2]).sum(axis=1).max()))
    start = np.array([0.53, 0.0, 1.0])
    assert np.linalg.norm(sim.world.bpos[0] - start - (1.0, 0.5, 0.0)) < 0.01
    assert tilt < 0.6


def test_a_stop_at_speed_brakes_smoothly_where_a_velocity_step_would_tumble_the_piece():
    # a 3x2 with a dead corner (CM 3.43) at the peak of a 2 m go-to, 1.09 m/s: the hold
    # brakes along the limited smooth stop (sim_backend.brake) and the piece stays level
    # enough; the same hold as a velocity step (the setpoint at rest where it is measured)
    # asks kd * 1.09 = 10.9 m/s^2, the whole 0.35 rad tilt at once, which this piece, short
    # of torque on its dead side, overshoots: it tumbles and crashes
    cells = [(i, j) for i in range(3) for j in range(2)]
    worst = {}
    for hold in ("brake", "step"):
        sim = Sim(_swarm(cells, dead=(0,)), RIGID)
        for u in sim.ids:
            assert sim.arm(u).ok and sim.takeoff(u, 1.0, 2.0).ok
        sim.run_until(4.0)
        for u in sim.ids:
            assert sim.go_to(u, (2.0, 0.0, 0.0), 0.0, 4.0, relative=True).ok
        sim.run_until(6.0)
        assert sim.world.sp[0, 3] == pytest.approx(1.09375, abs=1e-3)
        if hold == "brake":
            for u in sim.ids:
                assert sim.execute(u, p.Stop()).ok
        else:
            w = sim.world
            sim.world = W.set_hold(w, np.arange(w.n_units),
                                   np.c_[w.meas_pos, np.zeros(w.n_units)])
        tilt = 0.0
        for _ in range(600):  # 3 s
            sim.advance()
            tilt = max(tilt, float(np.abs(W.attitudes(sim.world)[:, :2]).sum(axis=1).max()))
        worst[hold] = tilt, sim.world
    tilt, w = worst["brake"]
    # the stop asks at most 2 m/s^2, atan(2 / 9.81) = 0.20 rad of tilt
    assert tilt < 0.25 and (w.mode == Mode.HOVER).all()
    assert abs(w.bpos[0, 2] - 1.0) < 0.01 and np.linalg.norm(w.bvel[0]) < 0.01
    tilt, w = worst["step"]
    assert tilt > 1.0 and (w.mode == Mode.CRASHED).all()


def test_an_undeclared_failed_rotor_is_driven_up_and_the_rest_of_its_unit_compensates():
    fmax = MARS_QUAD.max_rotor_thrust
    hover = MARS_QUAD.weight / 4
    # a single unit (a Crazyflie in the paper's flights): its failed rotor is pinned at full
    # command within 0.1 s (the allocation over 4 rotors and 3 rows has leverage 3/4 on it)
    w = W.set_efficiency(_hovering([(0, 0)]), 0, np.array([0.0, 1.0, 1.0, 1.0]),
                         declared=False)
    w1, _, _ = _run(w, 0.1)
    assert w1.cmd[0, 0] == pytest.approx(fmax)
    # a 1x2 piece: the failed rotor rises far above its hover share and the remaining rotors
    # of its unit rise toward saturation with it, the piece still holding
    # (the commands swing as the attitude loop settles on the undeclared fault: the peak over
    # the first 0.2 s, and the level at its end)
    w1 = W.set_efficiency(_hovering([(0, 0), (1, 0)]), 0, np.array([0.0, 1.0, 1.0, 1.0]),
                          declared=False)
    peak, tilt = 0.0, 0.0
    for _ in range(4):
        w1, t, _ = _run(w1, 0.05)
        peak, tilt = max(peak, w1.cmd[0, 0]), max(tilt, t)
    assert peak > 1.8 * hover and w1.cmd[0, 0] > 1.5 * hover
    assert w1.cmd[0, 1] > 1.3 * hover and w1.cmd[0, 2] > 1.3 * hover
    assert tilt < 0.3
    # declared: the allocation leaves rotor 0 out, and the piece (CM > 0) holds
    w2, tilt, _ = _run(W.declare_faults(w1, 0), 3.0)
    assert w2.cmd[0, 0] == 0.0
    assert tilt < 0.5 and (w2.mode == Mode.HOVER).all()  # the bound of the scenarios: 0.6
    assert abs(w2.bpos[0, 2] - 1.0) < 0.05


def test_the_sim_declares_a_fault_after_its_delay_and_the_event_comes_then():
    sim = Sim(_swarm([(i, 0) for i in range(3)]), RIGID, SimOptions(fault_declare_delay=0.2))
    for u in sim.ids:
        sim.arm(u)
        sim.takeoff(u, 1.0, 2.0)
    sim.run_until(4.0)
    sim.pop_events()
    sim.inject_fault("u1", [0])
    sim.run_until(4.1)
    assert not [e for e in sim.pop_events() if e.kind == EventKind.FAULT]
    assert sim.world.cmd[1, 0] > 0.0 and not sim.faulty()[1]
    sim.run_until(4.3)
    faults = [e for e in sim.pop_events() if e.kind == EventKind.FAULT]
    assert len(faults) == 1 and faults[0].t == pytest.approx(4.2, abs=sim.dt)
    assert sim.faulty()[1]
    sim.run_until(4.4)
    assert sim.world.cmd[1, 0] == 0.0


def test_allocation_gives_a_feasible_wrench_exactly_and_yaw_last():
    cells = [(0, 0), (1, 0), (0, 1), (1, 1)]
    eff = np.ones((4, 4))
    eff[0] = 0.0
    cols = physical_columns(allocation_matrix(cells, eff.reshape(-1), MARS_QUAD))
    rb = np.zeros(16, dtype=int)
    fmax = MARS_QUAD.max_rotor_thrust
    hover = np.array([4 * MARS_QUAD.weight, 0.0, 0.0, 0.0])
    f = allocate(hover[None], cols, rb, fmax)
    assert ((f >= 0) & (f <= fmax)).all()
    np.testing.assert_allclose(cols.T @ f, hover, atol=1e-6)  # linear solves: 1e-6 N
    # a yaw demand the rotors cannot add to the hover: thrust, roll and pitch are kept
    big_yaw = hover + (0.0, 0.0, 0.0, 5.0)
    f = allocate(big_yaw[None], cols, rb, fmax)
    np.testing.assert_allclose((cols.T @ f)[:3], hover[:3], atol=1e-6)
    assert 0.0 < (cols.T @ f)[3] < 5.0


def test_docked_inertia_is_own_plus_parallel_axis():
    w = W.make_world(_swarm([(0, 0), (1, 0)]), RIGID)
    J = w.binertia[0]
    j = MARS_QUAD.unit_inertia()
    d = MARS_QUAD.spacing / 2
    m = MARS_QUAD.mass
    np.testing.assert_allclose(np.diag(J), [2 * j[0], 2 * (j[1] + m * d * d),
                                            2 * (j[2] + m * d * d)])
    assert J[0, 1] == 0.0


def test_rigid_lockstep_runs_repeat_exactly():
    def run():
        sim = Sim(_swarm([(0, 0), (1, 0)]), W.WorldConfig(physics="rigid"))
        for u in sim.ids:
            sim.arm(u)
            sim.takeoff(u, 1.0, 1.5)
        sim.run_until(2.5)
        return sim.world.bpos.copy(), sim.world.brot.copy()

    a, b = run(), run()
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_states_carry_attitude_and_the_allocated_rotor_commands_on_the_wire():
    from sim_backend import protocol as p

    sim = Sim(_swarm([(0, 0), (1, 0), (2, 0)], dead=(1,)), RIGID)
    for u in sim.ids:
        sim.arm(u)
        sim.takeoff(u, 1.0, 2.0)
    sim.run_until(1.0)  # climbing: thrust above hover, a small tilt
    states = sim.states()
    batch, singles = sim.encode_states(seq=3)
    assert batch == p.encode(p.StateBatch(states[0].t, tuple(states)), 3)  # the fast path
    w = sim.world
    fmax = MARS_QUAD.max_rotor_thrust
    for k, (_, data) in enumerate(singles):
        got = p.decode(data)
        assert got.flags & p.StateFlags.ROTOR_COMMANDS
        # u16 on the wire: within half a step of 1/65535 of full thrust
        np.testing.assert_allclose(got.rotor_cmd, w.cmd[k] / fmax, atol=0.5 / 65535 + 1e-12)
        rp = W.attitudes(w)[k, :2]
        np.testing.assert_allclose((got.roll, got.pitch), rp, atol=1e-6)  # float32
    assert states[1].rotor_cmd == (0.0, 0.0, 0.0, 0.0)  # the dead unit: nothing allocated


def test_the_emulated_crazyflie_motor_log_reads_the_allocated_commands():
    from sim_backend import protocol as p
    from sim_backend.crtp import firmware as F
    from transformars.rotor_numbering import CRAZYFLIE_MOTOR_OF_ROTOR, motor_of_rotor

    fw = F.CrazyflieFirmware("u1", lambda cmd: None)
    cmd = (0.9, 0.2, 0.4, 0.6)
    fw.on_state(p.State("u1", 1.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0,
                        p.StateFlags.ROTOR_COMMANDS | p.StateFlags.AIRBORNE | p.StateFlags.ARMED,
                        mode=p.Mode.HOVER, rotor_cmd=cmd))
    for rotor, c in enumerate(cmd):
        m = motor_of_rotor(rotor, CRAZYFLIE_MOTOR_OF_ROTOR)
        assert fw.motor_pwm(m) == round(c * F.MOTOR_FULL_SCALE)


CUSTOM = """unit_type: big
unit_types:
  big:
    mass: 1.2
    spacing: 0.6
    arm_length: 0.2
    rotor_angles_deg: [45, 135, 225, 315]
    rotor_spins: [1, -1, 1, -1]
    max_rotor_thrust: 6.0
    yaw_torque_coeff: 0.05
{extra}units:
  - {{id: u1, cell: [0, 0]}}
"""


def test_a_custom_unit_type_may_give_inertia_and_motor_time_constant_else_an_estimate():
    from transformars.errors import SwarmFileError
    from transformars.swarmfile import loads_swarm, swarm_to_dict

    s = loads_swarm(CUSTOM.format(extra="    inertia: [0.01, 0.012, 0.02]\n"
                                        "    motor_time_constant: 0.05\n"))
    np.testing.assert_allclose(s.unit_type.unit_inertia(), [0.01, 0.012, 0.02])
    assert s.unit_type.motor_time_constant == 0.05
    again = loads_swarm(__import__("yaml").safe_dump(swarm_to_dict(s)))
    assert again.unit_type == s.unit_type  # written back as it was read
    # none given: a flat square plate of side spacing, I = m w^2 / 12 (Izz twice that)
    est = loads_swarm(CUSTOM.format(extra="")).unit_type.unit_inertia()
    np.testing.assert_allclose(est, [1.2 * 0.36 / 12, 1.2 * 0.36 / 12, 1.2 * 0.36 / 6])
    with pytest.raises(SwarmFileError, match="inertia"):
        loads_swarm(CUSTOM.format(extra="    inertia: [0.01, 0.02]\n"))
    with pytest.raises(SwarmFileError, match="inertia"):
        loads_swarm(CUSTOM.format(extra="    inertia: [0.01, -0.02, 0.03]\n"))


def test_sim_command_line_selects_the_physics_and_the_wind():
    import argparse

    from sim_backend.cli import configure, options_from_args

    ap = argparse.ArgumentParser()
    configure(ap)
    o = options_from_args(ap.parse_args(["s.yaml", "--physics", "rigid", "--wind", "1", "0",
                                         "0", "--gust", "0.5"]))
    assert (o.physics, o.wind, o.gust) == ("rigid", (1.0, 0.0, 0.0), 0.5)
    assert options_from_args(ap.parse_args(["s.yaml"])).physics == "point"  # the default
    with pytest.raises(SystemExit):
        ap.parse_args(["s.yaml", "--physics", "soft"])


# triangle_9 before its transfer step: u1, u3, u4 leave (a 1x3 with its middle dead, CM 1.37)
# and the rest holds (five units with a dead corner, CM 0.32: 0.7 % of its 45 N weight)
_TRANSFER = {"u1": (2, 2), "u3": (2, 1), "u4": (2, 3), "u2": (1, 1), "u5": (0, 0),
             "u6": (1, 0), "u7": (2, 0), "u8": (2, -1)}


def _transfer_hovering():
    ids = list(_TRANSFER)
    units = tuple(Unit(id=u, cell=c, fault="unit" if u in ("u1", "u5") else "none",
                       efficiency=(0.0,) * 4 if u in ("u1", "u5") else (1.0,) * 4)
                  for u, c in _TRANSFER.items())
    sim = Sim(Swarm(name="t", unit_type=MARS_QUAD, units=units), RIGID)
    for u in ids:
        assert sim.arm(u).ok and sim.takeoff(u, 1.0, 2.0).ok
    sim.run_until(5.0)
    return sim, [sim.index(u) for u in ("u2", "u5", "u6", "u7", "u8")]


def _worst_after(sim, stay, seconds):
    z0 = W.unit_positions(sim.world)[stay, 2].copy()
    sink = tilt = 0.0
    for _ in range(int(round(seconds / sim.dt))):
        sim.advance(1)
        sink = max(sink, float(np.max(z0 - W.unit_positions(sim.world)[stay, 2])))
        tilt = max(tilt, float(np.abs(W.attitudes(sim.world)[stay, :2]).sum(axis=1).max()))
    return sink, tilt


def _piece_wrenches(w):
    """Wrench of each control group's rotors about its own centre of mass minus its weight,
    ``[T - m g, tau_x, tau_y, tau_z]`` (N, N m), shape (G, 4)."""
    _, mass, _, gcol = dynamics_rigid.group_frames(w)
    unit = np.einsum("nrk,nr->nk", gcol, w.eff * w.motor)
    out = np.stack([unit[w.uctl == g].sum(axis=0) for g in range(w.n_groups)])
    out[:, 0] -= mass * w.unit_type.gravity
    return out


def test_an_undock_releases_first_so_a_weak_piece_left_behind_holds():
    sim, stay = _transfer_hovering()
    eff = sim.world.eff[stay]
    assert controllability_margin([sim.world.cell[k] for k in stay], eff, MARS_QUAD) == \
        pytest.approx(0.3247, abs=1e-4)
    # the undock first releases: one body, two controllers (one for each piece to be), for
    # four motor time constants; then it splits
    res = sim.undock("u1", ["u3", "u4"])
    rel = W.release_time(sim.world)
    assert res.ok and rel == pytest.approx(4 * MARS_QUAD.motor_time_constant)
    assert (sim.world.n_bodies, sim.world.n_groups) == (1, 2)
    start = _piece_wrenches(sim.world)
    sim.run_until(sim.t + rel - sim.dt)
    assert sim.world.n_bodies == 1
    # each piece's own rotors now give that piece's weight about its own centre of mass, the
    # latch carrying almost nothing: what they gave at the start, the whole body's shares
    # (torques of several N m about each piece's centre), is down to exp(-4) = 2 % (the
    # motors' first-order lag), 5 % allowed for the pieces' controllers' own corrections
    end = _piece_wrenches(sim.world)
    assert np.abs(start[:, 1:3]).max() > 1.0
    assert np.abs(end[:, 1:3]).max() < 0.05 * np.abs(start[:, 1:3]).max()
    assert np.abs(end[:, 0]).max() < 0.05 * np.abs(start[:, 0]).max() + 0.01
    sink, tilt = _worst_after(sim, stay, 2.0)
    assert sim.world.n_bodies == 2 and [e for e in sim.pop_events() if e.kind == EventKind.UNDOCK]
    # the piece of CM 0.32 left behind holds: within 1 cm, level (no noise, no wind)
    assert sink < 0.01 and tilt < 0.05


def test_without_the_release_the_weak_piece_sinks_at_the_split():
    # the same split at once (what a latch opened under the whole body's allocation does):
    # the motors of the piece left behind carried part of the leaving piece's dead unit and
    # cannot change their thrust at once; with 0.7 % of its weight to spare it sinks
    sim, stay = _transfer_hovering()
    sim.world, _ = W.undock(sim.world, [sim.index(u) for u in ("u1", "u3", "u4")])
    sink, _ = _worst_after(sim, stay, 2.0)
    assert sink > 0.1


def test_a_fault_the_flight_side_declares_is_left_out_of_the_allocation():
    # a SITL that never declares its faults itself (a real vehicle that does not detect
    # them): the controller keeps allocating to the failed rotor until the flight side's
    # DeclareFault, sent as bytes on the wire
    sim = Sim(_swarm([(0, 0), (1, 0)]), RIGID, SimOptions(fault_declare_delay=float("inf")))
    for u in sim.ids:
        assert sim.arm(u).ok and sim.takeoff(u, 1.0, 2.0).ok
    sim.run_until(4.0)
    hover = MARS_QUAD.weight / 4
    sim.inject_fault("u0", [0])
    sim.run_until(4.5)
    assert not [e for e in sim.pop_events() if e.kind == EventKind.FAULT]  # never by itself
    assert sim.world.cmd[0, 0] > 1.3 * hover  # still commanded, driven up (nothing comes)
    data = p.encode(p.DeclareFault(p.FaultKind.ROTORS, 0b0001), seq=9)
    sim.submit("u0", p.decode_command(data), seq=9)
    sim.run_until(4.5 + sim.dt)
    (ack,) = [a for a in sim.pop_acks() if a.seq == 9]
    assert ack.status == p.AckStatus.OK and ack.acked_type == int(p.MsgType.DECLARE_FAULT)
    # from the declaration on rotor 0 gets nothing, the other seven carry the piece (CM > 0)
    assert sim.world.cmd[0, 0] == 0.0 and (sim.world.cmd.reshape(-1)[1:] > 0).all()
    sim.run_until(7.5)
    assert sim.world.cmd[0, 0] == 0.0 and (sim.world.mode == Mode.HOVER).all()
    assert np.abs(W.unit_positions(sim.world)[:, 2] - 1.0).max() < 0.05
