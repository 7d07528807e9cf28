"""How ``fly`` and ``sim`` pick and refuse the cflib and MAVLink transports (issue 6 wiring).

The routing (simulated or real vehicles, from the swarm file's ``uri`` fields) is tested as a
pure function; the command line through ``transformars.cli.main`` and real subprocesses:
refusals before anything flies, a Crazyflie that does not answer named with nothing taken
off, ``sim --crtp`` freeing its ports when stopped, and a Crazyflie file with the default
loopback addresses flown against the SITL that ``fly`` starts by itself.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys

import pytest
import yaml
from conftest import poll_until

from flight.backends.embedded import check_request, simulated_units, wants_sitl
from sim_backend.launch import free_tcp_port, free_udp_ports, start_child
from sim_backend.ready import SitlKind
from transformars.errors import UnsupportedError
from transformars.swarmfile import load_swarm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENARIO = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")
TRIO = os.path.join(ROOT, "tests", "data", "cf_trio_udp.yaml")


def _swarm(uris):
    sw = load_swarm(SCENARIO)
    units = tuple(dataclasses.replace(u, uri=uri) for u, uri in zip(sw.units, uris))
    return dataclasses.replace(sw, units=units)


def _cmd() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "transformars")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "transformars.cli"]


# ------------------------------------------------------------------ routing (pure)


def test_loopback_or_missing_addresses_are_simulated_real_ones_are_not():
    loop = [f"udp://127.0.0.1:{19850 + k}" for k in range(6)]
    assert wants_sitl("cflib", _swarm(loop))
    assert wants_sitl("cflib", _swarm([None] * 6))
    assert wants_sitl("cflib", _swarm(["udp://localhost:19850"] * 6))
    radio = [f"radio://0/80/2M/E7E7E7E70{k}" for k in range(6)]
    assert not wants_sitl("cflib", _swarm(radio))
    assert not wants_sitl("cflib", _swarm(["usb://0"] + [f"udp://10.0.0.7:{k}" for k in range(5)]))

    assert wants_sitl("mavlink", _swarm([None] * 6))
    assert wants_sitl("mavlink", _swarm([f"udpout:127.0.0.1:{14560 + k}" for k in range(6)]))
    assert wants_sitl("mavlink", _swarm(["tcp:localhost:5760"] * 6))
    assert not wants_sitl("mavlink", _swarm(["serial:/dev/ttyUSB0:57600", "/dev/ttyACM0",
                                             "udpout:192.168.1.20:14550", "COM3",
                                             "udpin:0.0.0.0:14550", "tcp:10.1.1.1:5760"]))
    # a Crazyflie address is not a MAVLink one: not simulated for mavlink (the transport then
    # names it as a bad address)
    assert simulated_units("mavlink", _swarm(loop)) == ([], [u.id for u in _swarm(loop).units])


def test_a_file_mixing_simulated_and_real_addresses_is_refused_naming_the_units():
    mixed = ["radio://0/80/2M/E7E7E7E701", None, None, None, None, "radio://0/80/2M/E7E7E7E706"]
    with pytest.raises(UnsupportedError, match=r"units u2, u3, u4, u5 .* units u1, u6"):
        wants_sitl("cflib", _swarm(mixed))


def test_requests_a_hardware_backend_cannot_fly_are_refused():
    for backend in ("cflib", "mavlink"):
        with pytest.raises(UnsupportedError, match="lock-step"):
            check_request(backend, lockstep=True)
        with pytest.raises(UnsupportedError, match="--no-sim"):
            check_request(backend, connect=("tcp/127.0.0.1:7447",))
        check_request(backend, no_sim=True)
    with pytest.raises(UnsupportedError, match="--connect"):
        check_request("sim", no_sim=True)
    check_request("sim", lockstep=True, connect=("tcp/127.0.0.1:7447",), no_sim=True)


# ------------------------------------------------------------------ command line


@pytest.mark.parametrize("argv, code, needle", [
    (["fly", SCENARIO, "--backend", "cflib", "--connect", "tcp/127.0.0.1:7447"], 1,
     "uri fields"),
    (["fly", SCENARIO, "--backend", "sim", "--no-sim"], 1, "--connect"),
    (["fly", SCENARIO, "--backend", "mavlink", "--speed", "2"], 1, "real-time SITL"),
    (["fly", TRIO, "--backend", "mavlink"], 2, "unit c1: 'udp://127.0.0.1:19850' is not a "
                                               "MAVLink address"),
    (["sim", SCENARIO, "--crtp", "--mavlink"], 1, "one vehicle protocol"),
    (["sim", SCENARIO, "--mavlink", "--lockstep"], 1, "no --lockstep"),
    (["fly", SCENARIO, "--upload-timeout", "30"], 1, "--upload-timeout is for --backend cflib"),
    (["fly", SCENARIO, "--backend", "cflib", "--upload-timeout", "0"], 2,
     "--upload-timeout: must lie in (0, 3600]"),
    (["fly", SCENARIO, "--connect-timeout", "0"], 2, "--connect-timeout: must lie in (0, 3600]"),
    (["fly", SCENARIO, "--telemetry-faults"], 1, "--telemetry-faults applies to"),
])
def test_cli_refuses_clearly(capsys, argv, code, needle):
    from transformars.cli import main

    assert main(argv) == code
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err


@pytest.mark.integration
def test_a_crazyflie_that_does_not_answer_is_named_and_nothing_takes_off(tmp_path):
    base = free_udp_ports(3)  # nobody listens there
    doc = yaml.safe_load(open(TRIO))
    for k, u in enumerate(doc["units"]):
        u["uri"] = f"udp://127.0.0.1:{base + k}"
    path = tmp_path / "trio_dead.yaml"
    path.write_text(yaml.safe_dump(doc))
    r = subprocess.run([*_cmd(), "fly", str(path), "--backend", "cflib", "--no-sim",
                        "--connect-timeout", "4", "--report", str(tmp_path / "R.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: flight refused, nothing took off")
    assert last.endswith("within 4 s")  # --connect-timeout, not the default 30 s
    for k, u in enumerate(("c1", "c2", "c3")):
        assert f"{u} (udp://127.0.0.1:{base + k}" in last


@pytest.mark.integration
def test_sim_crtp_opens_the_units_ports_and_frees_them_when_stopped():
    base = free_udp_ports(6, broadcast=True)
    srv = start_child([*_cmd(), "sim", SCENARIO, "--crtp", "--crtp-base-port", str(base),
                       "--listen", f"tcp/127.0.0.1:{free_tcp_port()}"],
                      (SitlKind.SERVER, SitlKind.CRTP))
    try:
        ready = srv.ready_lines[SitlKind.CRTP]
        assert f"ports={base}-{base + 5}" in ready and "units=6" in ready
        for k in range(6):  # taken by the bridge
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s, \
                    pytest.raises(OSError):
                s.bind(("127.0.0.1", base + k))
    finally:
        assert srv.stop(timeout_s=30.0) == 0

    def free(port: int) -> bool:
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True

    for k in range(6):  # the bridge child is gone with the server
        poll_until(lambda k=k: free(base + k), 10.0, f"port {base + k} free again")


@pytest.mark.integration
def test_fly_cflib_on_a_loopback_file_starts_its_own_sitl_and_lands(tmp_path):
    # cf_trio_udp.yaml names udp://127.0.0.1:19850..52: simulated, so fly starts the SITL and
    # its CRTP endpoints on free ports (not the file's, which another run may hold)
    rep = tmp_path / "R.json"
    r = subprocess.run([*_cmd(), "fly", TRIO, "--backend", "cflib", "--report", str(rep),
                        "--quiet"], capture_output=True, text=True, timeout=150)
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(rep.read_text())
    assert d["ok"] and d["outcome"] == "completed"
    sw = load_swarm(TRIO)
    for u in sw.units:
        x = sw.origin[0] + u.cell[0] * sw.unit_type.spacing
        assert abs(d["final"][u.id][0] - x) <= 0.02
        assert abs(d["final"][u.id][2]) <= 0.02
