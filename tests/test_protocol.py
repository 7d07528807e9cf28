"""The SITL wire protocol: round trips, keys, and rejection of malformed bytes."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_backend import protocol as p

PIECE = tuple(float(i) * 0.5 for i in range(32)) + (1.5,)

STATE = p.State("u1", 3.25, (1.0, 2.0, 0.5), (0.0, -0.5, 0.25), 7,
                p.StateFlags.ARMED | p.StateFlags.AIRBORNE, 0.5, 1.375, p.Mode.TRAJECTORY)

SAMPLES = [
    p.Arm(True),
    p.Arm(False),
    p.Takeoff(1.0, 2.5),
    p.Land(2.0, 0.0),
    p.GoTo(1.0, -2.0, 0.75, 0.5, 3.0, relative=True),
    p.UploadTrajectory(3, 0, (PIECE,) * 31),
    p.UploadTrajectory(1, 10, (PIECE,) * 2, total_pieces=20),
    p.StartTrajectory(3, 2.0, relative=True, start_time=12.5, reverse=True),
    p.Setpoint((1.0, 2.0, 3.0), (0.5, 0.0, -0.25), (0.0, 1.0, 0.0), 1.5),
    p.Dock(("u1", "u2", "ü-3")),
    p.Undock(("u4",)),
    p.Undock(),
    p.Dock(("u7",), at_time=12.5),
    p.Undock(("u8", "u9"), at_time=3.25),
    p.Stop(),
    p.EmergencyStop(),
    p.DeclareFault(p.FaultKind.ROTORS, 0b0100),
    p.DeclareFault(p.FaultKind.UNIT),
    p.FlightHeartbeat(1.7e9 + 0.25, 1),
    p.Tick(10.0, 1234),
    p.Tick(10.0, 1234, 5),
    p.InjectFault("u3", p.FaultKind.ROTORS, 0b0101, 4.0),
    p.InjectFault("u3", p.FaultKind.UNIT),
    p.SilenceUnit("u5", 3.0, 2.0),
    p.Shutdown(),
    STATE,
    p.StateBatch(3.25, (p.State("a", 3.25, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0),
                        p.State("b", 3.25, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1,
                                p.StateFlags.CRASHED, mode=p.Mode.CRASHED)), 3),
    p.Clock(3.25, 1.7e9, 10.0, False, 325),
    p.Event(p.EventKind.COLLISION, 2.0, ("u1", "u2"), "footprints overlap by 3 cm"),
    p.Event(p.EventKind.FAULT, 4.0, ("u4",), "u4: rotors 0, 1 failed; body CM 1 -> 0", 0b0011),
    p.Event(p.EventKind.FAULT, 4.5, ("u5",), "u5: whole unit failed", p.WHOLE_UNIT_MASK),
    p.Event(p.EventKind.FAULT, 5.0, ("u6",), "u6: link cut by fault injection"),
    p.SimHeartbeat(1.7e9, 5.0, 3, 1, 9, True, 0),
    p.UnitLink("u1", 5.0, 0.25, True, False),
    p.Ack("u1", 42, int(p.MsgType.DOCK), p.AckStatus.REJECTED, 5.0, "not adjacent"),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    data = p.encode(msg, seq=77)
    assert p.decode(data) == msg
    assert p.decode_header(data) == (msg.TYPE, 77)
    assert data[:2] == b"TM" and data[2] == p.PROTOCOL_VERSION


def test_per_type_helpers_round_trip_and_refuse_other_types():
    data = p.encode_takeoff(1.2, 2.0, seq=5)
    msg = p.decode_takeoff(data)
    assert isinstance(msg, p.Takeoff) and msg.duration == 2.0
    with pytest.raises(p.ProtocolError) as err:
        p.decode_land(data)
    assert err.value.reason == "type"
    assert isinstance(p.decode_command(p.encode_go_to(1, 2, 3, 0, 1.0)), p.GoTo)
    with pytest.raises(p.ProtocolError):
        p.decode_command(p.encode(p.Shutdown()))
    assert isinstance(p.decode_control(p.encode(p.Shutdown())), p.Shutdown)


def test_state_is_compact():
    # a state stream at 100 Hz for 1000 units must stay small
    assert len(p.encode(STATE)) <= 80  # 74 bytes: version 4 added roll, pitch, rotor_cmd (16)
    assert len(p.encode(p.Takeoff(1.0, 2.0))) == 16


def test_upload_of_31_pieces_is_132_bytes_each():
    data = p.encode(p.UploadTrajectory(0, 0, (PIECE,) * 31))
    assert len(data) == p.HEADER.size + 4 + 31 * 132


@pytest.mark.parametrize(
    "make",
    [
        lambda: p.UploadTrajectory(0, 0, (PIECE,) * 32),
        lambda: p.UploadTrajectory(0, 30, (PIECE,) * 2),
        lambda: p.UploadTrajectory(p.MAX_TRAJECTORIES, 0, (PIECE,)),
        lambda: p.UploadTrajectory(0, 0, (PIECE[:-1] + (0.0,),)),
        lambda: p.UploadTrajectory(0, 0, (PIECE[:10],)),
        lambda: p.Dock(("bad/id",)),
        lambda: p.InjectFault("u*"),
    ],
)
def test_encode_refuses_out_of_range(make):
    with pytest.raises(p.ProtocolError):
        p.encode(make())


def test_wrong_version_magic_and_type_are_typed_errors():
    good = p.encode(p.Takeoff(1.0, 2.0))
    bad_version = good[:2] + bytes([p.PROTOCOL_VERSION + 1]) + good[3:]
    with pytest.raises(p.ProtocolError) as err:
        p.decode(bad_version)
    assert err.value.reason == "version"
    with pytest.raises(p.ProtocolError) as err:
        p.decode(b"XX" + good[2:])
    assert err.value.reason == "magic"
    with pytest.raises(p.ProtocolError) as err:
        p.decode(good[:3] + b"\xee" + good[4:])
    assert err.value.reason == "type"
    with pytest.raises(p.ProtocolError) as err:
        p.decode(good + b"\x00")
    assert err.value.reason == "length"
    with pytest.raises(p.ProtocolError) as err:
        p.decode(good[:-1])
    assert err.value.reason == "length"


def test_non_finite_and_bad_values_are_rejected_on_decode():
    hdr = p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, p.MsgType.TAKEOFF, 0)
    with pytest.raises(p.ProtocolError):
        p.decode(hdr + struct.pack("<ff", float("nan"), 2.0))
    with pytest.raises(p.ProtocolError):
        p.decode(hdr + struct.pack("<ff", 1.0, 0.0))
    hdr_s = p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, p.MsgType.STATE, 0)
    state = p.encode(STATE)
    # unknown mode byte (followed by roll, pitch and rotor_cmd since version 4)
    with pytest.raises(p.ProtocolError):
        p.decode(state[:-17] + b"\xff" + state[-16:])
    # a unit id that is not UTF-8
    with pytest.raises(p.ProtocolError):
        p.decode(hdr_s + b"\x02\xff\xfe" + state[8 + 3:])


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_raise_only_protocol_error(data):
    try:
        p.decode(data)
    except p.ProtocolError:
        pass


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(SAMPLES), st.data())
def test_mutated_messages_decode_or_raise_protocol_error(msg, data):
    raw = bytearray(p.encode(msg))
    pos = data.draw(st.integers(0, len(raw) - 1))
    raw[pos] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    try:
        p.decode(bytes(raw[:cut]))
    except p.ProtocolError:
        pass


def test_keys():
    assert p.unit_cmd_key("heart", "u1") == "transformars/heart/unit/u1/cmd"
    assert p.unit_state_key("heart", "*") == "transformars/heart/unit/*/state"
    assert p.unit_traj_key("s", "u1").endswith("/unit/u1/traj")
    assert p.states_key("s") == "transformars/s/states"
    assert p.sim_tick_key("s") == "transformars/s/sim/tick"
    assert p.flight_heartbeat_key("s") == "transformars/s/flight/heartbeat"
    assert p.unit_id_from_key("transformars/s/unit/u7/state") == "u7"
    assert p.unit_id_from_key("transformars/s/clock") is None
    keys = {
        p.unit_cmd_key("s", "u"), p.unit_traj_key("s", "u"), p.unit_state_key("s", "u"),
        p.unit_link_key("s", "u"), p.unit_ack_key("s", "u"), p.all_cmd_key("s"),
        p.states_key("s"), p.clock_key("s"), p.events_key("s"), p.flight_heartbeat_key("s"),
        p.sim_heartbeat_key("s"), p.sim_control_key("s"), p.sim_tick_key("s"),
    }
    assert len(keys) == 13
    for bad in ("", "a/b", "a*", "a b", "$x"):
        with pytest.raises(p.ProtocolError):
            p.unit_cmd_key("s", bad)
        with pytest.raises(p.ProtocolError):
            p.clock_key(bad)


@pytest.mark.integration
def test_module_does_not_import_zenoh():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", "import sys, sim_backend.protocol; print('zenoh' in sys.modules)"],
        capture_output=True, text=True, check=True,
    )
    assert out.stdout.strip() == "False"


def test_protocol_version_is_6():
    assert p.PROTOCOL_VERSION == 6
    assert p.encode(p.Stop())[2] == 6


def test_batch_and_clock_name_what_came_before_and_tick_counts_control_messages():
    """Version 6: a StateBatch names the seq of the last event the SITL published before it,
    a Clock the last batch and event, a Tick counts the control messages the flight side sent
    (lock-step ordering across keys, docs/protocol.md)."""
    batch = p.StateBatch(1.5, (p.State("a", 1.5, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0),), 7)
    data = p.encode(batch)
    assert p.decode(data) == batch
    assert struct.unpack_from("<dHI", data, p.HEADER.size) == (1.5, 1, 7)
    clock = p.Clock(1.5, 1.7e9, 0.0, True, 150, 41, 7)
    data = p.encode(clock)
    assert p.decode(data) == clock and data[-8:] == struct.pack("<II", 41, 7)
    tick = p.Tick(2.0, 11, 3)
    data = p.encode(tick)
    assert p.decode(data) == tick and len(data) == p.HEADER.size + 24
    with pytest.raises(p.ProtocolError) as err:  # a version-5 tick (no control count) is short
        p.decode(data[:-8])
    assert err.value.reason == "length"


def test_declare_fault_is_a_unit_command_naming_its_rotors():
    msg = p.decode_command(p.encode(p.DeclareFault(p.FaultKind.ROTORS, 0b1001)))
    assert isinstance(msg, p.DeclareFault) and msg.rotors(4) == (0, 3)
    assert p.DeclareFault(p.FaultKind.UNIT).rotors(4) == (0, 1, 2, 3)
    head = p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, int(p.MsgType.DECLARE_FAULT), 0)
    with pytest.raises(p.ProtocolError):  # a rotor declaration naming no rotor
        p.decode(head + struct.pack("<BH", int(p.FaultKind.ROTORS), 0))
    with pytest.raises(p.ProtocolError):  # an unknown kind
        p.decode(head + struct.pack("<BH", 7, 1))


def test_event_rotor_mask_is_a_trailing_u16_and_names_the_failed_rotors():
    text = "u4: rotors 1, 3 failed; body CM 1 -> 0"
    ev = p.Event(p.EventKind.FAULT, 4.0, ("u4",), text, 0b1010)
    data = p.encode(ev)
    assert data[-2:] == struct.pack("<H", 0b1010)
    # the bytes of version 2 plus the mask: kind, t, ids, text, mask
    body = struct.pack("<Bd", 7, 4.0) + b"\x01\x02u4" + struct.pack("<H", len(text)) + \
        text.encode()
    assert data[p.HEADER.size:] == body + struct.pack("<H", 0b1010)
    got = p.decode_event(data)
    assert got.rotor_mask == 0b1010 and got.failed_rotors() == (1, 3)
    whole = p.decode(p.encode(p.Event(p.EventKind.FAULT, 1.0, ("u1",), "", 0xFFFF)))
    assert whole.failed_rotors() == "unit"
    # no rotor failed (a cut link), or not a fault at all
    assert p.decode(p.encode(p.Event(p.EventKind.FAULT, 1.0, ("u1",)))).failed_rotors() is None
    assert p.Event(p.EventKind.DOCK, 1.0, ("u1", "u2")).failed_rotors() is None


def test_event_decoding_is_strict_about_the_mask():
    good = p.encode(p.Event(p.EventKind.FAULT, 4.0, ("u4",), "u4: rotor 2 failed", 0b100))
    # a version-2 payload (no mask) and a half mask are short; a byte more is too long
    for cut in (good[:-2], good[:-1]):
        with pytest.raises(p.ProtocolError) as err:
            p.decode(cut)
        assert err.value.reason == "length"
    with pytest.raises(p.ProtocolError) as err:
        p.decode(good + b"\x00")
    assert err.value.reason == "length"
    # a mask on an event that is not a fault: refused on both sides
    dock = p.encode(p.Event(p.EventKind.DOCK, 4.0, ("u1", "u2"), "docked"))
    with pytest.raises(p.ProtocolError) as err:
        p.decode(dock[:-2] + struct.pack("<H", 1))
    assert err.value.reason == "value"
    for bad in (p.Event(p.EventKind.DOCK, 1.0, ("u1",), "", 1),
                p.Event(p.EventKind.FAULT, 1.0, ("u1",), "", 0x10000),
                p.Event(p.EventKind.FAULT, 1.0, ("u1",), "", -1),
                p.Event(p.EventKind.FAULT, 1.0, ("u1",), "", 1.5)):
        with pytest.raises(p.ProtocolError):
            p.encode(bad)
    # a version-2 sender's event is refused on its header
    with pytest.raises(p.ProtocolError) as err:
        p.decode(good[:2] + b"\x02" + good[3:-2])
    assert err.value.reason == "version"
