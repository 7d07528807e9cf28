"""Who knows about a fault, and when: the flight side's detection declares it to the vehicle.

A SITL that never declares its faults itself (``--fault-declare-delay inf``, as a vehicle that
does not detect them) keeps allocating to a failed rotor; the flight side reads the fault from
the allocated rotor commands in the states (a rotor pinned at full command), its session
declares it (``DeclareFault`` on the wire), and from then on the allocation leaves the rotor
out. Real processes, Zenoh on loopback, lock-step.
"""

from __future__ import annotations

import pytest

from tests.conftest import zenoh_sitl

pytestmark = [pytest.mark.integration, pytest.mark.lockstep]

SWARM = """name: one
unit_type: mars_quad
units:
  - {id: u0, cell: [0, 0]}
"""


def test_a_fault_read_from_telemetry_is_declared_and_the_rotor_left_out(tmp_path):
    from flight.backends.zenoh_sim import ZenohSimTransport
    from flight.detection import DetectionParams, Signature
    from flight.params import DriverParams
    from flight.session import Session, Watch
    from flight.transport import EventKind

    path = tmp_path / "one.yaml"
    path.write_text(SWARM)
    lines: list[str] = []
    with zenoh_sitl(str(path), lockstep=True, extra_args=[
            "--physics", "rigid", "--fault-declare-delay", "inf"]) as sitl:
        tr = ZenohSimTransport(sitl.swarm_key, ["u0"], connect=[sitl.endpoint], lockstep=True,
                               motor_watch=DetectionParams())
        try:
            tr.connect(timeout_s=30.0)
            session = Session(tr, DriverParams(), faults={"u0": "none"}, on_line=lines.append)
            tr.arm(["u0"])
            tr.takeoff(["u0"], 1.0, 2.0)
            tr.wait_until(3.5)
            t_fault = tr.time()
            tr.inject_fault("u0", rotors=[0], at_time=t_fault)
            faults, before, after = [], [], []
            t = t_fault
            while t < t_fault + 1.0 and len(after) < 10:
                t += 0.02
                tr.wait_until(t)
                for ev in tr.poll_events():
                    if ev.kind is EventKind.FAULT:  # the rest (the unit then falls) is not
                        session.dispatch(ev, Watch.FLIGHT)  # what this test is about
                        faults.append(ev)
                cmd = tr.states()["u0"].rotor_cmd
                (after if faults else before).append(cmd)
        finally:
            tr.close()
    # no SITL event: the one fault came from the motor signature, 0.25 s of full command
    (ev,) = faults
    assert ev.data["signature"] == Signature.MOTOR_SATURATION.value
    assert ev.data["fault"] == [0] and ev.units == ("u0",)
    assert ev.t >= t_fault and ev.data["confirmed_t"] - ev.t >= 0.25
    # before the declaration the controller drove the failed rotor to full command ...
    assert max(c[0] for c in before) > 0.97
    # ... after it (sent as the event was dispatched) the allocation leaves it out for good,
    # from the very next step on: the states read with the event are those of its own step
    # (before the declaration), and the tick that follows counts the declaration (Tick.sent),
    # so the SITL applies it before stepping, and the states of that step come with the clock
    assert lines and "declared to u0: rotor 0 failed" in lines[-1]
    assert len(after) == 10 and after[0][0] > 0.97, after
    assert all(c[0] == 0.0 for c in after[1:]), after
