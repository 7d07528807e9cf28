"""The SITL's Crazyflie endpoints seen through cflib's own Crazyflie / SyncCrazyflie objects:
real cflib, real UDP on loopback, a real SITL process behind the bridge (over Zenoh)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import crtp_sitl, poll_until

from sim_backend.crtp import firmware as F
from sim_backend.crtp.launch import CrtpSitl
from trajectories.pieces import Piece
from trajectories.poly4d import PIECE_BYTES, pack_poly4d, unpack_poly4d
from transformars.swarmfile import load_swarm
from transformars.vehicle_links.crtp import TRAJECTORY_MEMORY_BYTES

# every test here starts processes; with pytest-xdist, one worker runs them all (they share
# module fixtures that start processes)
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("crtp_bridge")]

DATA = os.path.join(os.path.dirname(__file__), "data")


@pytest.fixture(scope="module")
def env() -> Iterator[CrtpSitl]:
    import cflib.crtp

    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    with crtp_sitl(load_swarm(os.path.join(DATA, "cf_trio_udp.yaml"))) as e:
        yield e


def sync_cf(uri: str, cache: str | None) -> object:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()

    return SyncCrazyflie(uri, cf=Crazyflie(rw_cache=cache))


def pieces(n: int, seed: int = 0) -> list[Piece]:
    rng = np.random.default_rng(seed)
    return [Piece(0.5 + rng.random(), rng.normal(size=(4, 8))) for _ in range(n)]


def poly4d(p: Piece) -> object:
    from cflib.crazyflie.mem import Poly4D

    c = p.coeffs
    return Poly4D(p.duration, Poly4D.Poly(list(c[0])), Poly4D.Poly(list(c[1])),
                  Poly4D.Poly(list(c[2])), Poly4D.Poly(list(c[3])))


def test_cflib_connects_reads_the_tocs_and_caches_them(env: CrtpSitl, tmp_path: object) -> None:
    cache = str(tmp_path)
    uri1, uri2 = env.swarm.units[0].uri, env.swarm.units[1].uri
    with sync_cf(uri1, cache) as scf:
        scf.wait_for_params()
        cf = scf.cf
        assert cf.platform.get_protocol_version() == F.PROTOCOL_VERSION
        log_toc = cf.log.toc.toc
        assert {"x", "y", "z", "vx", "vy", "vz", "yaw"} <= set(log_toc["stateEstimate"])
        assert log_toc["supervisor"]["info"].ctype == "uint16_t"
        assert log_toc["pm"]["vbat"].ctype == "float"
        ptoc = cf.param.toc.toc
        assert ptoc["kalman"]["resetEstimation"].ctype == "uint8_t"
        assert ptoc["firmware"]["revision0"].get_readable_access() == "RO"
        assert float(cf.param.get_value("hlCommander.vtoff")) == pytest.approx(0.5)
        cf.param.set_value("hlCommander.groupmask", 5)
        poll_until(lambda: env.bridge.firmware["c1"].group_mask == 5, 5.0, "the group mask")
        assert "Can be armed" in cf.supervisor.read_state_list()
    assert env.bridge.firmware["c1"].toc_item_requests["log"] == len(F.LOG_TOC)
    assert env.bridge.firmware["c1"].toc_item_requests["param"] == len(F.PARAM_TOC)
    # cflib stored both TOCs under their CRC; another unit with the same TOCs hits the cache
    names = set(os.listdir(cache))
    assert {f"{F.LOG_TOC_CRC:08X}.json", f"{F.PARAM_TOC_CRC:08X}.json"} <= names
    with sync_cf(uri2, cache) as scf:
        scf.wait_for_params()
        assert set(scf.cf.log.toc.toc["stateEstimate"]) >= {"x", "y", "z"}
    assert sum(env.bridge.firmware["c2"].toc_item_requests.values()) == 0


def test_log_blocks_stream_the_sitl_state(env: CrtpSitl) -> None:
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncLogger import SyncLogger

    with sync_cf(env.swarm.units[1].uri, None) as scf:
        conf = LogConfig("pos", period_in_ms=20)
        for v in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "pm.vbat"):
            conf.add_variable(v, "float")
        got = []
        with SyncLogger(scf, conf) as logger:
            for entry in logger:
                got.append(entry)
                if len(got) == 5:
                    break
    stamps = [ts for ts, _, _ in got]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    _, data, _ = got[-1]
    spacing = env.swarm.unit_type.spacing
    assert data["stateEstimate.x"] == pytest.approx(spacing, abs=1e-6)  # cell (1, 0)
    assert data["stateEstimate.y"] == pytest.approx(0.0, abs=1e-6)
    assert data["pm.vbat"] == pytest.approx(4.1)


def test_trajectory_upload_is_decoded_byte_for_byte(env: CrtpSitl) -> None:
    from cflib.crazyflie.mem import MemoryElement

    ps = pieces(7, seed=3)
    with sync_cf(env.swarm.units[2].uri, None) as scf:
        mem = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        assert mem.size == TRAJECTORY_MEMORY_BYTES
        mem.trajectory = [poly4d(p) for p in ps]
        assert mem.write_data_sync(start_addr=2048)
        scf.cf.high_level_commander.define_trajectory(4, 2048, len(ps))
        fw = env.bridge.firmware["c3"]
        poll_until(lambda: 4 in fw.definitions, 5.0, "trajectory 4 defined")
    raw = bytes(fw.memory[2048 : 2048 + PIECE_BYTES * len(ps)])
    assert raw == pack_poly4d(ps)
    back = unpack_poly4d(raw)
    for a, b in zip(back, ps, strict=True):
        assert a.duration == np.float32(b.duration)
        assert np.array_equal(a.coeffs, b.coeffs.astype(np.float32).astype(float))
    assert fw.definitions[4] == F.TrajectoryDefinition(1, 0, 2048, len(ps))


def test_upload_past_the_memory_end_is_refused_as_the_firmware_does(env: CrtpSitl) -> None:
    from cflib.crazyflie.mem import MemoryElement

    ps = pieces(3, seed=5)
    start = TRAJECTORY_MEMORY_BYTES - 2 * PIECE_BYTES  # room for two pieces only
    fw = env.bridge.firmware["c1"]
    with sync_cf(env.swarm.units[0].uri, None) as scf:
        mem = scf.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
        mem.trajectory = [poly4d(p) for p in ps]
        assert mem.write_data_sync(start_addr=start) is False
    # cflib writes 24-byte chunks: those inside the memory were stored, the first chunk that
    # would pass the end was answered EIO, and the write failed
    assert bytes(fw.memory[start:]) == pack_poly4d(ps)[: 2 * PIECE_BYTES]


def test_the_bridge_command_serves_cflib_from_its_own_process() -> None:
    from sim_backend.crtp.__main__ import parse_silence
    from sim_backend.crtp.launch import start_crtp_sitl

    assert parse_silence("c2@1.5") == ("c2", 1.5) and parse_silence("c3") == ("c3", 0.0)
    swarm = load_swarm(os.path.join(DATA, "cf_trio_udp.yaml"))
    sim = start_crtp_sitl(swarm, play_faults=False)
    base, bridge = sim.base_port, sim.bridge
    try:
        try:
            assert f"ports={base}-{base + 2}" in bridge.ready_line
            assert f"broadcast={base - 1}" in bridge.ready_line
            with sync_cf(sim.swarm.units[1].uri, None) as scf:
                assert scf.cf.platform.get_protocol_version() == F.PROTOCOL_VERSION
                scf.wait_for_params()
                assert float(scf.cf.param.get_value("hlCommander.vland")) == pytest.approx(0.5)
        finally:
            assert bridge.stop() == 0  # SIGTERM: a clean exit
    finally:
        sim.stop()


def test_a_broadcast_carries_a_group_mask_and_only_that_group_acts(env: CrtpSitl) -> None:
    import cflib.crtp
    from cflib.crazyflie.high_level_commander import HighLevelCommander

    class Shim:  # what HighLevelCommander needs of a Crazyflie, for a raw broadcast link
        class platform:  # noqa: N801 - mirrors cflib's attribute name
            @staticmethod
            def get_protocol_version() -> int:
                return F.PROTOCOL_VERSION

        def __init__(self, link: object) -> None:
            self.link = link

        def send_packet(self, pk: object) -> None:
            self.link.send_packet(pk)

    fw = env.bridge.firmware
    link = cflib.crtp.get_link_driver(f"udp://127.0.0.1:{env.bridge.broadcast_port}", None,
                                      lambda msg: None)
    try:
        bcast = HighLevelCommander(Shim(link))
        with sync_cf(env.swarm.units[0].uri, None) as s1, \
                sync_cf(env.swarm.units[1].uri, None) as s2:
            s1.wait_for_params()
            s2.wait_for_params()
            s1.cf.param.set_value("hlCommander.groupmask", 0b01)
            s2.cf.param.set_value("hlCommander.groupmask", 0b10)
            for s in (s1, s2):
                s.cf.supervisor.send_arming_request(True)
                # cflib's close_link sends a zero-thrust setpoint (earlier tests' links): a
                # streamed setpoint, which outranks the high-level commander until
                # notifySetpointsStop, as in the firmware's commander.c
                s.cf.commander.send_notify_setpoint_stop()
            poll_until(lambda: fw["c1"].arming and fw["c2"].arming and fw["c1"].group_mask == 1
                       and fw["c2"].group_mask == 2, 5.0, "both armed with their group masks")
            bcast.takeoff(0.3, 1.0, group_mask=0b01)  # group 1 only: c1
            poll_until(lambda: fw["c1"].position[2] > 0.2, 10.0, "c1 above 0.2 m")
            assert fw["c1"].is_flying
            assert not fw["c2"].is_flying and fw["c2"].position[2] < 0.01
            bcast.land(0.0, 1.0, group_mask=0)  # everyone
            poll_until(lambda: not fw["c1"].is_flying, 10.0, "c1 landed")
            for s in (s1, s2):
                s.cf.supervisor.send_arming_request(False)
                s.cf.param.set_value("hlCommander.groupmask", 0)
    finally:
        link.close()


SERVER_WITH_CRTP = """
import sys
from sim_backend.crtp.bridge import crazyflie_swarm
from sim_backend.crtp.launch import bridge_beside_server
from sim_backend.server import ServerOptions, run_server
from transformars.swarmfile import load_swarm

path, endpoint, base = sys.argv[1], sys.argv[2], int(sys.argv[3])
options = ServerOptions(listen=(endpoint,), duration=float(sys.argv[4]))
bridge = bridge_beside_server(path, options, base_port=base)
try:
    sys.exit(run_server(crazyflie_swarm(load_swarm(path)), options))
finally:
    bridge.stop()
"""


def test_a_server_run_with_the_bridge_beside_it_serves_cflib() -> None:
    """What ``transformars sim SWARM --crtp`` does: the server in this process, the bridge
    as its child process connected to the server's listen endpoint."""
    import sys

    from sim_backend.crtp.launch import with_uris
    from sim_backend.launch import free_tcp_port, free_udp_ports, start_child
    from sim_backend.ready import SitlKind

    path = os.path.join(DATA, "cf_trio_udp.yaml")
    swarm = load_swarm(path)
    base = free_udp_ports(len(swarm.units), broadcast=True)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    srv = start_child([sys.executable, "-c", SERVER_WITH_CRTP, path, endpoint, str(base), "30"],
                      (SitlKind.SERVER, SitlKind.CRTP))
    try:
        line = srv.ready_lines[SitlKind.CRTP]
        assert f"ports={base}-{base + 2}" in line and f"connect={endpoint}" in line
        with sync_cf(with_uris(swarm, base).units[2].uri, None) as scf:
            assert scf.cf.platform.get_protocol_version() == F.PROTOCOL_VERSION
    finally:
        assert srv.stop(timeout_s=30.0) == 0


def _stray_flood(port: int, stop: object, counts: dict) -> None:
    """A stray sender on the unit's port: malformed packets (random bytes on ports the
    firmware has no handler for), empty and oversized datagrams, at most about 10,000 a
    second, until ``stop``; counts what it sent and what came back. (A well-formed CRTP
    packet from elsewhere cannot be told from a ground station that reconnected.)"""
    import random
    import socket

    rng = random.Random(5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setblocking(False)
        while not stop.is_set():
            for k in range(100):
                if k % 10 == 0:
                    data = rng.randbytes((0, 65, 200, 1500)[k // 10 % 4])
                else:  # a port without a handler: 1, 0xA, 0xB, 0xC, 0xE
                    head = ((0x1, 0xA, 0xB, 0xC, 0xE)[k % 5] << 4) | rng.randrange(4)
                    data = bytes([head]) + rng.randbytes(rng.randrange(0, 31))
                try:
                    s.sendto(data, ("127.0.0.1", port))
                    counts["sent"] += 1
                except OSError:
                    pass
            try:
                while True:
                    s.recv(2048)
                    counts["replies"] += 1
            except OSError:
                pass
            time.sleep(0.01)


def test_a_stray_flood_neither_takes_the_replies_nor_stops_the_log_stream(env: CrtpSitl) -> None:
    import threading

    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncLogger import SyncLogger

    bridge = env.bridge
    foreign0, malformed0 = bridge.dropped_foreign, bridge.dropped_malformed
    uri = env.swarm.units[2].uri
    port = int(uri.rsplit(":", 1)[1])
    counts = {"sent": 0, "replies": 0}
    stop = threading.Event()
    with sync_cf(uri, None) as scf:  # the owner: it spoke first
        flood = threading.Thread(target=_stray_flood, args=(port, stop, counts), daemon=True)
        conf = LogConfig("pos", period_in_ms=20)
        for v in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z"):
            conf.add_variable(v, "float")
        got = []
        try:
            with SyncLogger(scf, conf) as logger:
                flood.start()
                for entry in logger:
                    got.append(entry)
                    if len(got) == 100 and counts["sent"] > 2000:
                        break
        finally:
            stop.set()
            flood.join()
    assert len(got) >= 100 and counts["sent"] > 2000
    assert counts["replies"] == 0  # the owner's telemetry never went to the stray sender
    assert bridge.dropped_foreign - foreign0 > 0.9 * counts["sent"]  # loopback loses nothing
    assert bridge.dropped_malformed >= malformed0
    _, data, _ = got[-1]
    spacing = env.swarm.unit_type.spacing
    assert data["stateEstimate.x"] == pytest.approx(env.swarm.units[2].cell[0] * spacing,
                                                    abs=1e-6)
    assert bridge.error is None
