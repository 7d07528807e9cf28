"""MAVLink 2 signing on the SITL's vehicles: the swarm's key lets its ground station in, and
nobody else.

A vehicle with the key (from ``mavlink.signing_key_file`` or ``--mavlink-signing-key``)
signs what it sends and refuses, counts and logs an unsigned or wrongly signed message.
Ground stations here are plain pymavlink (its own signing implementation). Refusals are
judged from the vehicle's counters (the datagrams were handled) and the SITL's state, never
from a wait that runs out.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import poll_until, zenoh_sitl

from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports
from sim_backend.mavlink.bridge import run_mavlink_bridge
from sim_backend.observe import Observer
from transformars.swarmfile import load_swarm

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

R = mavutil.mavlink
SOLO = str(Path(__file__).parent / "data" / "mav_solo.yaml")
KEY = hashlib.sha256(b"the swarm's passphrase").digest()
NAN = math.nan

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("mavlink_signing")]


@pytest.fixture(scope="module")
def signed_vehicle() -> Iterator[tuple]:
    """(bridge, observer, port) of a vehicle of mav_solo.yaml that signs with KEY."""
    with zenoh_sitl(SOLO, exit_on_idle_s=None) as sim:
        swarm = load_swarm(SOLO)
        base = free_udp_ports(1)
        bridge = run_mavlink_bridge(swarm, sim.endpoint, base_port=base, signing_key=KEY)
        obs = Observer(swarm.name, connect=[sim.endpoint])
        try:
            poll_until(lambda: "s" in obs.snapshot().states, 10.0, "a SITL state")
            yield bridge, obs, base
        finally:
            obs.close()
            bridge.stop()


def gcs(port: int, key: bytes | None) -> object:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="common")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def drain(conn: object) -> list:
    out = []
    m = conn.recv_match(blocking=False)
    while m is not None:
        out.append(m)
        m = conn.recv_match(blocking=False)
    return out


def arm_command(conn: object, confirmation: int = 0) -> None:
    conn.mav.heartbeat_send(R.MAV_TYPE_GCS, R.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    conn.mav.command_long_send(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, confirmation, 1, NAN, NAN,
                               NAN, NAN, NAN, NAN)


@pytest.mark.parametrize("key", [None, hashlib.sha256(b"another swarm").digest()],
                         ids=["unsigned", "wrong key"])
def test_an_unsigned_or_wrongly_signed_command_is_refused_and_counted(signed_vehicle, key):
    bridge, obs, port = signed_vehicle
    st = bridge.stats["s"]
    field = "unsigned" if key is None else "bad_signature"
    before = getattr(st, field)
    conn = gcs(port, key)
    try:
        for k in range(3):
            arm_command(conn, k)
        # each datagram carries a heartbeat and a command: six refusals once all are handled
        poll_until(lambda: getattr(st, field) >= before + 6, 10.0, f"six {field} refusals")
        assert not drain(conn)  # no ack, no telemetry: the sender is nobody's ground station
        assert not obs.snapshot().states["s"].flags & P.StateFlags.ARMED
    finally:
        conn.close()


def test_the_swarms_ground_station_is_let_in_and_sees_the_refusals(signed_vehicle):
    bridge, obs, port = signed_vehicle
    conn = gcs(port, KEY)
    try:
        def ack() -> object:
            arm_command(conn)
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
            return m if m is not None and m.command == R.MAV_CMD_COMPONENT_ARM_DISARM else None

        assert poll_until(ack, 10.0, "the arm ack", interval_s=0.0).result == \
            R.MAV_RESULT_ACCEPTED
        poll_until(lambda: obs.snapshot().states["s"].flags & P.StateFlags.ARMED, 10.0,
                   "armed")
        ss = conn.recv_match(type="SYS_STATUS", blocking=True, timeout=5.0)
        refused = bridge.stats["s"].unsigned + bridge.stats["s"].bad_signature
        assert ss is not None and ss.errors_count1 == refused  # the counters, on the link
        assert ss.get_signed()  # signed by the vehicle, with the key
        assert conn.mav.signing.goodsig_count > 0 and conn.mav.signing.badsig_count == 0
        conn.mav.command_long_send(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, NAN, NAN, NAN,
                                   NAN, NAN, NAN)
        poll_until(lambda: not obs.snapshot().states["s"].flags & P.StateFlags.ARMED, 10.0,
                   "disarmed")
    finally:
        conn.close()


def test_a_signed_flight_flies_and_a_wrongly_keyed_flight_side_reaches_nothing(signed_vehicle):
    from flight.backends.mavlink_backend import create_transport
    from flight.errors import LinkLostError

    bridge, obs, port = signed_vehicle
    swarm = load_swarm(SOLO)
    wrong = create_transport(swarm, base_port=port, signing_key=bytes(32))
    with pytest.raises(LinkLostError, match="nothing was armed"):
        wrong.connect(timeout_s=2.0)  # hang guard: heard nothing, refused everything
    st = bridge.stats["s"]
    refused = st.unsigned + st.bad_signature
    assert st.bad_signature > 0
    tr = create_transport(swarm, base_port=port, signing_key=KEY)
    tr.connect(timeout_s=10.0)
    try:
        z0 = obs.snapshot().states["s"].pos[2]
        tr.arm(["s"])
        tr.takeoff(["s"], z0 + 0.5, 1.0)
        poll_until(lambda: abs(obs.snapshot().states["s"].pos[2] - z0 - 0.5) < 0.02
                   and obs.snapshot().states["s"].mode == P.Mode.HOVER, 20.0, "hover 0.5 m up")
        goal = tr.states()["s"].position + [0.3, 0.0, 0.0]
        tr.go_to(["s"], goal, 0.0, 1.0)
        poll_until(lambda: abs(obs.snapshot().states["s"].pos[0] - goal[0]) < 0.02, 20.0,
                   "the go-to goal")
        tr.land(["s"], z0, 1.0)
        poll_until(lambda: obs.snapshot().states["s"].mode == P.Mode.LANDED, 20.0, "landed")
        tr.arm(["s"], False)
        assert st.unsigned + st.bad_signature == refused  # every message of it was signed
    finally:
        tr.close()
