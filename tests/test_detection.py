"""Telemetry-signature fault detection (flight.detection) and the rotor numbering."""

import math

import pytest

from flight.detection import (
    DetectionParams,
    EscFailureWatch,
    MotorSaturationWatch,
    Signature,
    TrackingWatch,
    attribute_straying,
)
from flight.recovery import fault_from_event
from flight.transport import EventKind
from transformars.model import MARS_QUAD
from transformars.rotor_numbering import (
    CRAZYFLIE_MOTOR_OF_ROTOR,
    PX4_QUAD_X_MOTOR_OF_ROTOR,
    motor_of_rotor,
    rotor_of_motor,
)

HOVER = 0.55


def _feed(watch, samples):
    out = []
    for t, cmds, flying in samples:
        d = watch.update(t, cmds, flying)
        if d is not None:
            out.append(d)
    return out


def test_saturated_rotor_is_reported_once_after_the_hold_with_its_onset():
    w = MotorSaturationWatch("u1", 4, DetectionParams(saturation_hold_s=0.25))
    samples = [(k * 0.05, [HOVER] * 4, True) for k in range(10)]
    samples += [(0.5 + k * 0.05, [HOVER, 1.0, HOVER, HOVER], True) for k in range(20)]
    found = _feed(w, samples)
    assert len(found) == 1
    d = found[0]
    assert d.unit == "u1" and d.fault == (1,) and d.signature is Signature.MOTOR_SATURATION
    assert d.onset_t == pytest.approx(0.5)
    assert d.t == pytest.approx(0.75)
    ev = d.event()
    assert ev.kind is EventKind.FAULT and ev.t == pytest.approx(0.5)
    # the flight driver reads the same fault back from the event
    assert fault_from_event(ev) == ("u1", (1,))


def test_short_saturations_and_saturation_on_the_ground_are_not_faults():
    w = MotorSaturationWatch("u1", 4, DetectionParams(saturation_hold_s=0.25))
    t = 0.0
    samples = []
    for _ in range(10):  # 0.2 s bursts of full scale (an aggressive manoeuvre)
        samples += [(t + k * 0.05, [1.0, HOVER, HOVER, HOVER], True) for k in range(4)]
        t += 0.2
        samples += [(t + k * 0.05, [HOVER] * 4, True) for k in range(2)]
        t += 0.1
    samples += [(t + k * 0.05, [1.0] * 4, False) for k in range(40)]  # spin-up on the ground
    assert _feed(w, samples) == []


def test_every_rotor_saturated_is_a_whole_unit_fault_and_rotors_add_up():
    w = MotorSaturationWatch("u2", 4, DetectionParams(saturation_hold_s=0.1))
    found = _feed(w, [(k * 0.05, [1.0, HOVER, HOVER, HOVER], True) for k in range(5)])
    assert [d.fault for d in found] == [(0,)]
    found = _feed(w, [(1 + k * 0.05, [1.0, 1.0, 1.0, 1.0], True) for k in range(5)])
    assert [d.fault for d in found] == ["unit"]
    assert fault_from_event(found[0].event()) == ("u2", "unit")


def test_motor_watch_refuses_a_wrong_number_of_commands():
    with pytest.raises(ValueError, match="3 motor commands for 4 rotors"):
        MotorSaturationWatch("u1", 4).update(0.0, [0.5] * 3, True)


def test_esc_failures_are_immediate_and_reported_once_each():
    w = EscFailureWatch("u3", 4)
    assert w.update(1.0, []) is None
    d = w.update(1.2, [2])
    assert d.fault == (2,) and d.signature is Signature.ESC_FAILURE and d.onset_t == 1.2
    assert w.update(1.4, [2]) is None
    d = w.update(1.6, [0, 1, 2, 3])
    assert d.fault == "unit"
    with pytest.raises(ValueError, match="out of range"):
        w.update(2.0, [4])


def test_straying_is_attributed_only_to_a_minority_of_the_fleet():
    errs = {f"u{k}": 0.01 for k in range(9)}
    assert attribute_straying(errs, 0.15) == ([], False)
    errs["u4"] = 0.4
    assert attribute_straying(errs, 0.15) == (["u4"], True)
    many = {u: (0.5 if k < 5 else 0.01) for k, u in enumerate(errs)}
    assert attribute_straying(many, 0.15)[1] is False  # common cause: fail-safe
    assert attribute_straying({"u1": 0.5}, 0.15) == (["u1"], False)  # nobody holds


def test_tracking_watch_needs_the_error_to_persist():
    w = TrackingWatch(DetectionParams(tracking_bound_m=0.15, tracking_hold_s=0.3))
    base = {f"u{k}": 0.02 for k in range(6)}
    assert w.update(0.0, {**base, "u2": 0.3}) == []
    assert w.update(0.2, {**base, "u2": 0.05}) == []  # came back: the clock restarts
    assert w.update(0.4, {**base, "u2": 0.3}) == []
    found = w.update(0.75, {**base, "u2": 0.35})
    assert [(d.unit, d.fault, d.signature) for d in found] == [("u2", "unit", Signature.TRACKING)]
    assert found[0].onset_t == pytest.approx(0.4)
    assert w.update(1.0, {**base, "u2": 0.4}) == []  # once


def test_detection_params_are_checked():
    with pytest.raises(ValueError, match="saturation"):
        DetectionParams(saturation=1.5)
    with pytest.raises(ValueError, match="tracking_bound_m"):
        DetectionParams(tracking_bound_m=0.0)


@pytest.mark.parametrize("numbering", [CRAZYFLIE_MOTOR_OF_ROTOR, PX4_QUAD_X_MOTOR_OF_ROTOR])
def test_motor_numbering_matches_rotor_positions(numbering):
    # position of each autopilot motor in the body frame (x forward, y left), degrees
    where = {CRAZYFLIE_MOTOR_OF_ROTOR: {1: -45, 2: -135, 3: 135, 4: 45},
             PX4_QUAD_X_MOTOR_OF_ROTOR: {1: -45, 2: 135, 3: 45, 4: -135}}[numbering]
    for k, angle in enumerate(MARS_QUAD.rotor_angles_deg):
        m = motor_of_rotor(k, numbering)
        assert rotor_of_motor(m, numbering) == k
        d = math.remainder(where[m] - angle, 360.0)
        assert abs(d) < 1e-9
    with pytest.raises(ValueError):
        rotor_of_motor(5, numbering)
