"""The CRTP firmware emulation on its own (no sockets): packets in, packets and SITL commands
out, checked against the firmware's documented behaviour."""

from __future__ import annotations

import errno
import struct

import numpy as np
import pytest

from sim_backend import protocol as P
from sim_backend.crtp import firmware as F
from trajectories.pieces import Piece
from trajectories.poly4d import pack_poly4d


def make_fw(**kw: object) -> tuple[F.CrazyflieFirmware, list[P.Command]]:
    sent: list[P.Command] = []
    fw = F.CrazyflieFirmware("u1", sent.append, **kw)
    fw.on_state(P.State("u1", 1.0, (0.1, 0.2, 0.0), (0.0, 0.0, 0.0), 0))
    return fw, sent


def pk(port: int, ch: int, data: bytes) -> bytes:
    return bytes([F.header(port, ch)]) + data


def piece(k: int) -> Piece:
    c = np.arange(32, dtype=float).reshape(4, 8) * 0.01 + k
    return Piece(1.0 + 0.25 * k, c)


def test_toc_crc_changes_with_the_table_and_matches_the_info_packet() -> None:
    entries = [(v.group, v.name, v.type_id) for v in F.LOG_TOC]
    assert F.toc_crc(entries) == F.LOG_TOC_CRC
    renamed = list(entries)
    renamed[0] = ("stateEstimate", "xx", 7)
    assert F.toc_crc(renamed) != F.LOG_TOC_CRC
    retyped = list(entries)
    retyped[0] = ("stateEstimate", "x", 8)
    assert F.toc_crc(retyped) != F.LOG_TOC_CRC
    fw, _ = make_fw()
    (reply,) = fw.handle(pk(F.PORT_LOG, 0, b"\x03"))
    cmd, count, crc, blocks, ops = struct.unpack("<BHIBB", reply[1:])
    assert (cmd, count, crc, blocks, ops) == (3, len(F.LOG_TOC), F.LOG_TOC_CRC, 16, 128)
    (reply,) = fw.handle(pk(F.PORT_PARAM, 0, b"\x03"))
    assert struct.unpack("<BHI", reply[1:]) == (3, len(F.PARAM_TOC), F.PARAM_TOC_CRC)


def test_toc_items_carry_group_and_name_and_out_of_range_is_short() -> None:
    fw, _ = make_fw()
    (reply,) = fw.handle(pk(F.PORT_LOG, 0, struct.pack("<BH", 2, 0)))
    assert reply[1:4] == struct.pack("<BH", 2, 0)
    assert reply[4] == 7  # float
    assert reply[5:] == b"stateEstimate\0x\0"
    (reply,) = fw.handle(pk(F.PORT_LOG, 0, struct.pack("<BH", 2, 999)))
    assert reply[1:] == b"\x02"
    assert fw.toc_item_requests["log"] == 2


def test_trajectory_memory_write_read_and_size_limit() -> None:
    fw, _ = make_fw()
    data = pack_poly4d([piece(0)])[:24]
    (ok,) = fw.handle(pk(F.PORT_MEM, 2, struct.pack("<BI", 0, 100) + data))
    assert ok[1:] == struct.pack("<BI", 0, 100) + b"\0"
    assert bytes(fw.memory[100:124]) == data
    # a write that would run past 4096 bytes is refused with EIO and writes nothing
    before = bytes(fw.memory)
    (bad,) = fw.handle(pk(F.PORT_MEM, 2, struct.pack("<BI", 0, 4096 - 10) + data))
    assert bad[-1] == errno.EIO
    assert bytes(fw.memory) == before
    (rd,) = fw.handle(pk(F.PORT_MEM, 1, struct.pack("<BIB", 0, 100, 24)))
    assert rd[6] == 0 and rd[7:] == data
    (rd,) = fw.handle(pk(F.PORT_MEM, 1, struct.pack("<BIB", 0, 4090, 24)))
    assert rd[6] == errno.EIO
    (info,) = fw.handle(pk(F.PORT_MEM, 0, b"\x02\x00"))
    assert struct.unpack_from("<BBBI", info, 1) == (2, 0, F.MEM_TYPE_TRAJ, 4096)


def test_high_level_commands_need_arming_and_answer_ebusy() -> None:
    fw, sent = make_fw(arming="required")  # a build with CONFIG_MOTORS_REQUIRE_ARMING
    takeoff = struct.pack("<BBff?f", 7, 0, 0.5, 0.0, True, 2.0)
    (reply,) = fw.handle(pk(F.PORT_HL, 0, takeoff))
    assert reply[1:4] == takeoff[:3] and reply[4] == errno.EBUSY
    assert not sent
    (arm,) = fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x01\x01"))
    assert arm[1:] == bytes([0x81, 1, 1])
    assert sent == [P.Arm(True)]
    (reply,) = fw.handle(pk(F.PORT_HL, 0, takeoff))
    assert reply[4] == 0
    assert sent[-1] == P.Takeoff(0.5, 2.0)


def test_group_masks_select_who_acts() -> None:
    fw, sent = make_fw()
    fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x01\x01"))
    sent.clear()
    land = lambda g: struct.pack("<BBff?f", 8, g, 0.0, 0.0, True, 1.0)  # noqa: E731
    fw.handle(pk(F.PORT_HL, 0, land(0b0100)))  # not in group 3: ignored
    assert sent == []
    # join groups 1 and 3 through the parameter (hlCommander.groupmask)
    ident = [f"{v.group}.{v.name}" for v in F.PARAM_TOC].index("hlCommander.groupmask")
    (echo,) = fw.handle(pk(F.PORT_PARAM, 2, struct.pack("<HB", ident, 0b0101)))
    assert echo[1:] == struct.pack("<HB", ident, 0b0101)
    fw.handle(pk(F.PORT_HL, 0, land(0b0100)))
    fw.handle(pk(F.PORT_HL, 0, land(0b0010)))  # group 2: still ignored
    fw.handle(pk(F.PORT_HL, 0, land(0)))  # mask 0: everyone
    assert sent == [P.Land(1.0, 0.0), P.Land(1.0, 0.0)]
    # the deprecated set-group-mask command works too
    fw.handle(pk(F.PORT_HL, 0, bytes([0, 0b0010])))
    fw.handle(pk(F.PORT_HL, 0, land(0b0010)))
    assert len(sent) == 3


def test_start_trajectory_reads_the_defined_pieces_from_memory() -> None:
    fw, sent = make_fw()
    fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x01\x01"))
    pieces = [piece(0), piece(1)]
    raw = pack_poly4d(pieces)
    for a in range(0, len(raw), 24):
        fw.handle(pk(F.PORT_MEM, 2, struct.pack("<BI", 0, 2048 + a) + raw[a : a + 24]))
    (r,) = fw.handle(pk(F.PORT_HL, 0, struct.pack("<BBBBIB", 6, 3, 1, 0, 2048, 2)))
    assert r[4] == 0
    sent.clear()
    (r,) = fw.handle(pk(F.PORT_HL, 0, struct.pack("<BBBBBBf", 13, 0, 0, 0, 0, 3, 1.0)))
    assert r[4] == 0
    up, start = sent
    assert isinstance(up, P.UploadTrajectory) and isinstance(start, P.StartTrajectory)
    rows = np.asarray(up.pieces, dtype="<f4")
    assert rows.tobytes() == raw  # byte for byte what was written
    assert start.start_time == pytest.approx(1.0) and start.time_scale == 1.0  # handled at t=1
    # an id beyond the 31 definitions is refused
    (r,) = fw.handle(pk(F.PORT_HL, 0, struct.pack("<BBBBIB", 6, 31, 1, 0, 0, 1)))
    assert r[4] == errno.ENOEXEC


def test_log_block_errors_follow_the_firmware() -> None:
    fw, _ = make_fw()
    floats = b"".join(struct.pack("<BH", 7, k) for k in range(6))
    (r,) = fw.handle(pk(F.PORT_LOG, 1, bytes([6, 1]) + floats))
    assert r[1:] == bytes([6, 1, 0])
    (r,) = fw.handle(pk(F.PORT_LOG, 1, bytes([6, 1]) + floats))
    assert r[3] == errno.EEXIST
    (r,) = fw.handle(pk(F.PORT_LOG, 1, bytes([7, 1]) + struct.pack("<BH", 7, 6)))
    assert r[3] == errno.E2BIG  # 28 bytes > 26
    (r,) = fw.handle(pk(F.PORT_LOG, 1, bytes([6, 2]) + struct.pack("<BH", 7, 500)))
    assert r[3] == errno.ENOENT
    (r,) = fw.handle(pk(F.PORT_LOG, 1, bytes([3, 1, 2])))  # start, 20 ms
    assert r[3] == 0
    out = fw.due_log_packets(1.0)
    assert len(out) == 1
    blk, t0, t1, t2 = out[0][1:5]
    assert blk == 1 and (t0 | t1 << 8 | t2 << 16) == 1000  # the SITL clock in ms
    x, y = struct.unpack_from("<ff", out[0], 5)
    assert (x, y) == pytest.approx((0.1, 0.2))
    assert fw.due_log_packets(1.01) == []
    assert len(fw.due_log_packets(1.02)) == 1


def test_emergency_stop_locks_and_unknown_ports_are_ignored() -> None:
    fw, sent = make_fw()
    assert fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x03")) == []
    assert sent[-1] == P.EmergencyStop()
    (arm,) = fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x01\x01"))
    assert arm[1:] == bytes([0x81, 0, 0])  # refused: locked
    (bits,) = fw.handle(pk(F.PORT_SUPERVISOR, 0, b"\x0c"))
    assert struct.unpack_from("<H", bits, 2)[0] & 0x40
    assert fw.handle(pk(0x1, 0, b"\x00")) == []
    assert fw.unsupported
    assert fw.handle(b"\xff") == [b"\xff"]  # null packet answered (cflib's UDP scan)


def test_pm_state_reads_low_power_after_five_seconds_below_3_2_volts() -> None:
    from transformars.vehicle_links.crtp import PmState

    fw, _ = make_fw(vbat=3.1)
    pm = next(v for v in fw.log_toc if (v.group, v.name) == ("pm", "state"))
    fw.tick(1.0)  # below 3.2 V from here (SITL time, s)
    fw.tick(5.9)
    assert pm.get(fw) == PmState.BATTERY  # not yet 5 s (pmUpdateState's timeout)
    fw.tick(6.1)
    assert pm.get(fw) == PmState.LOW_POWER
    fw.vbat = 3.9  # a fresh battery
    fw.tick(6.2)
    assert pm.get(fw) == PmState.BATTERY
