"""A locked-down Zenoh deployment (docs/security.md, the example files of docs/zenoh/): TLS
only, user/password authentication, access control. The certificates are made here (a test
CA and the SITL's certificate, with openssl), the example configurations are used as
written, with their file names pointed at this test's folder and their port at a free one.

Shown: a flight with the flight side's credentials flies over TLS; a viewer sees the states
but cannot command; a client without credentials reaches nothing. The refusals are judged
over a bounded number of the SITL's state batches (each 20 ms of SITL time), enough for a
command that got through to show in the unit's ARMED flag many times over.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import free_tcp_port, poll_until

from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports, start_child
from sim_backend.observe import Observer
from sim_backend.ready import SitlKind

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "docs" / "zenoh"
SOLO = str(Path(__file__).parent / "data" / "mav_solo.yaml")

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("zenoh_security")]


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True)


def make_certificates(folder: Path) -> None:
    """certs/ca.pem (a test CA) and certs/sitl.pem, certs/sitl_key.pem (the SITL's
    certificate for 127.0.0.1 and localhost, signed by it): P-256 keys, valid 2 days."""
    c = folder / "certs"
    c.mkdir()
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl("req", "-x509", *ec, "-days", "2", "-subj", "/CN=transformars test CA",
             "-keyout", str(c / "ca_key.pem"), "-out", str(c / "ca.pem"))
    _openssl("req", *ec, "-subj", "/CN=localhost", "-keyout", str(c / "sitl_key.pem"),
             "-out", str(c / "sitl.csr"))
    (c / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("x509", "-req", "-in", str(c / "sitl.csr"), "-CA", str(c / "ca.pem"), "-CAkey",
             str(c / "ca_key.pem"), "-CAcreateserial", "-days", "2", "-extfile",
             str(c / "san.cnf"), "-out", str(c / "sitl.pem"))


def example(name: str, folder: Path, port: int, out_name: str | None = None,
            replace: dict[str, str] | None = None) -> str:
    """docs/zenoh/NAME written to ``folder/out_name`` (default NAME) with its relative paths
    under ``folder``, its port ``port`` and the ``replace`` texts replaced."""
    text = (EXAMPLES / name).read_text()
    text = text.replace('"certs/', f'"{folder}/certs/').replace('"users.txt"',
                                                               f'"{folder}/users.txt"')
    text = text.replace("127.0.0.1:7447", f"127.0.0.1:{port}")
    for old, new in (replace or {}).items():
        assert old in text
        text = text.replace(old, new)
    out = folder / (out_name or name)
    out.write_text(text)
    return str(out)


@pytest.fixture(scope="module")
def locked_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple]:
    """(endpoint, folder with the configurations, SITL process) of a real-time SITL behind
    TLS, user/password and access control."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    folder = tmp_path_factory.mktemp("zenoh_security")
    make_certificates(folder)
    shutil.copy(EXAMPLES / "users.txt", folder / "users.txt")
    port = free_tcp_port()
    endpoint = f"tls/127.0.0.1:{port}"
    conf = example("sitl.json5", folder, port)
    for name in ("flight.json5", "viewer.json5"):
        example(name, folder, port)
    # no credentials: the flight side's file without its user and password
    example("flight.json5", folder, port, "nobody.json5", {
        'auth: { usrpwd: { user: "flight", password: "change-me-flight" } },': ""})
    mav_port = free_udp_ports(1)
    # the SITL with its MAVLink vehicle, both from the SITL's file (the endpoints log in as
    # the user "sitl", a commander)
    sitl = start_child([sys.executable, "-m", "transformars.cli", "sim", SOLO, "--mavlink",
                        "--mavlink-base-port", str(mav_port), "--zenoh-config", conf,
                        "--listen", endpoint], [SitlKind.SERVER, SitlKind.MAVLINK])
    try:
        yield endpoint, folder, sitl, mav_port
    finally:
        sitl.stop()


def test_the_example_configurations_lock_the_sitl_to_tls(locked_sitl):
    endpoint, folder, sitl, _ = locked_sitl
    ready = next(line for line in sitl.output_lines()
                 if line.startswith(SitlKind.SERVER.prefix))
    assert f"listen={endpoint}" in ready  # TLS only: no plain tcp endpoint
    assert "usrpwd" in (folder / "sitl.json5").read_text()
    assert "user:" not in (folder / "nobody.json5").read_text()


def test_a_flight_with_the_flight_credentials_flies_over_tls(locked_sitl):
    from flight.api import Swarm

    endpoint, folder, _, _ = locked_sitl
    viewer = Observer("mav_solo", listen=[], connect=[endpoint],
                      zenoh_config=str(folder / "viewer.json5"))
    try:
        # the transport's own watchdog (0.75 s of silence) is not under test here: TLS through
        # the router on a loaded machine may delay a state batch that long
        swarm = Swarm.from_file(SOLO, connect=[endpoint],
                                zenoh_config=str(folder / "flight.json5"), link_timeout_s=3.0)
        try:
            z0 = poll_until(lambda: viewer.snapshot().states.get("s"), 10.0,
                            "the viewer sees the unit").pos[2]
            swarm.all.takeoff(0.5, 1.0)
            poll_until(lambda: abs(viewer.snapshot().states["s"].pos[2] - z0 - 0.5) < 0.02
                       and viewer.snapshot().states["s"].mode == P.Mode.HOVER, 20.0,
                       "hovering 0.5 m up, seen by the viewer")
            swarm.all.land(z0, 1.0)
            poll_until(lambda: viewer.snapshot().states["s"].mode == P.Mode.LANDED, 20.0,
                       "landed")
            swarm.all.arm(False)
        finally:
            swarm.close()
    finally:
        viewer.close()


def test_the_sitls_mavlink_vehicle_commands_through_the_access_control(locked_sitl):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    endpoint, folder, _, mav_port = locked_sitl
    watcher = Observer("mav_solo", listen=[], connect=[endpoint],
                       zenoh_config=str(folder / "viewer.json5"))
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mav_port}", source_system=255,
                                      dialect="common")
    R = mavutil.mavlink

    def command(arm: int) -> bool:
        conn.mav.heartbeat_send(R.MAV_TYPE_GCS, R.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        conn.mav.command_long_send(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 0, arm, math.nan, 0,
                                   0, 0, 0, 0)
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        return m is not None and m.result == R.MAV_RESULT_ACCEPTED

    try:
        poll_until(lambda: command(1), 10.0, "the arm acknowledged", interval_s=0.0)
        poll_until(lambda: watcher.snapshot().states.get("s") and
                   watcher.snapshot().states["s"].flags & P.StateFlags.ARMED, 10.0,
                   "armed, seen by the viewer")
        poll_until(lambda: command(0), 10.0, "the disarm acknowledged", interval_s=0.0)
        poll_until(lambda: not watcher.snapshot().states["s"].flags & P.StateFlags.ARMED,
                   10.0, "disarmed")
    finally:
        conn.close()
        watcher.close()


@pytest.mark.parametrize("who", ["viewer", "nobody"])
def test_a_viewer_or_a_client_without_credentials_cannot_command(locked_sitl, who):
    import zenoh

    from sim_backend.server import zenoh_config

    endpoint, folder, _, _ = locked_sitl
    watcher = Observer("mav_solo", listen=[], connect=[endpoint],
                       zenoh_config=str(folder / "flight.json5"))
    name = "viewer.json5" if who == "viewer" else "nobody.json5"
    session = zenoh.open(zenoh_config((), (endpoint,), str(folder / name), default_listen=()))
    try:
        pub = session.declare_publisher(P.unit_cmd_key("mav_solo", "s"))
        batches: list[int] = []
        watcher.add_listener(lambda key, msg: isinstance(msg, P.StateBatch) and
                             batches.append(1))
        armed: list[bool] = []
        seq = 0

        def fifty_batches_of_commands() -> bool:
            nonlocal seq
            seq += 1
            pub.put(P.encode(P.Arm(True), seq))
            armed.append(bool(watcher.snapshot().states.get("s") and
                              watcher.snapshot().states["s"].flags & P.StateFlags.ARMED))
            return len(batches) >= 50  # 1 s of SITL time, an Arm sent every 20 ms of wall

        poll_until(fifty_batches_of_commands, 30.0, "50 state batches", interval_s=0.02)
        assert armed and not any(armed)
        if who == "nobody":
            assert not list(session.info.peers_zid()) and not list(session.info.routers_zid())
    finally:
        session.close()
        watcher.close()
