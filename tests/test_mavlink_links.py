"""The MAVLink facts both sides share (transformars.vehicle_links): the geodetic frame, the
signing key file, and the swarm file's ``mavlink`` section. Pure: no process started."""

from __future__ import annotations

import hashlib
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from transformars.errors import SwarmFileError
from transformars.swarmfile import loads_swarm, swarm_to_dict
from transformars.vehicle_links.geodetic import (
    DEFAULT_HOME,
    enu_to_geodetic,
    geodetic_to_enu,
    home_problem,
)
from transformars.vehicle_links.signing import key_from_text, read_signing_key

SWARM = """
unit_type: mars_quad
units:
  - {id: a, cell: [0, 0]}
"""


@given(st.floats(-85, 85), st.floats(-180, 180), st.floats(-500, 10000),
       st.tuples(*[st.floats(-2000, 2000)] * 3))
def test_the_geodetic_map_is_its_own_inverse(lat, lon, alt, enu):
    home = (lat, lon, alt)
    back = geodetic_to_enu(enu_to_geodetic(enu, home), home)
    # a linear map and its inverse: only float rounding of ~1e7 m radii remains
    assert back == pytest.approx(enu, abs=1e-6)


def test_the_geodetic_map_agrees_with_the_ellipsoid_nearby():
    # 1 degree of latitude at 52 N is 111 267 m and of longitude 68 677 m on WGS-84 (the
    # meridional and parallel arc lengths); 100 m is well inside the tangent plane's range
    lat, lon, _ = enu_to_geodetic((100.0, 100.0, 5.0), (52.0, 4.37, 10.0))
    assert (lat - 52.0) * 111267.0 == pytest.approx(100.0, rel=1e-3)
    assert (lon - 4.37) * 68677.0 == pytest.approx(100.0, rel=1e-3)
    assert enu_to_geodetic((0, 0, 0)) == DEFAULT_HOME  # the world origin is home
    assert home_problem(DEFAULT_HOME) is None
    assert "latitude" in home_problem((90.0, 0.0, 0.0))
    assert "altitude" in home_problem((0.0, 0.0, math.nan))


def test_swarm_file_mavlink_section(tmp_path):
    assert loads_swarm(SWARM).mavlink.home == DEFAULT_HOME  # the stated default
    s = loads_swarm(SWARM + "mavlink: {home: [52.0, 4.37, -3.5]}\n")
    assert s.mavlink.home == (52.0, 4.37, -3.5) and s.mavlink.signing_key_file is None
    with pytest.raises(SwarmFileError, match=r":5: mavlink.home: latitude must be in -85..85"):
        loads_swarm(SWARM + "mavlink: {home: [95.0, 4.37, 0]}\n")
    with pytest.raises(SwarmFileError, match=r"mavlink.home"):
        loads_swarm(SWARM + "mavlink: {home: [52.0, 4.37]}\n")
    with pytest.raises(SwarmFileError, match=r"mavlink.*signing_key"):
        loads_swarm(SWARM + "mavlink: {signing_key: k}\n")  # did you mean
    path = tmp_path / "swarm.yaml"
    path.write_text(SWARM + "mavlink: {signing_key_file: keys/swarm.key}\n")
    s = loads_swarm(path.read_text(), path=str(path))
    assert s.mavlink.signing_key_file == str(tmp_path / "keys" / "swarm.key")  # the file's dir
    again = loads_swarm(__import__("yaml").safe_dump(swarm_to_dict(s)), path=str(path))
    assert again.mavlink == s.mavlink


def test_signing_key_from_hex_or_a_passphrase(tmp_path):
    hexkey = "00112233445566778899aabbccddeeff" * 2
    f = tmp_path / "k"
    f.write_text(hexkey.upper() + "\n")
    assert read_signing_key(f) == bytes.fromhex(hexkey)
    f.write_text("correct horse battery staple\n")
    # MAVProxy's `signing setup PASSPHRASE`: the key is the passphrase's SHA-256
    assert read_signing_key(f) == hashlib.sha256(b"correct horse battery staple").digest()
    assert len(key_from_text("x")) == 32
    f.write_text("  \n")
    with pytest.raises(SwarmFileError, match="mavlink.signing_key_file: empty"):
        read_signing_key(f)
    with pytest.raises(SwarmFileError, match="cannot read the signing key"):
        read_signing_key(tmp_path / "missing")


def test_px4_port_convention_of_the_command_line():
    import argparse

    from sim_backend.mavlink.bridge import BridgeOptions, remote_port
    from sim_backend.mavlink.cli import add_options, ports_of_args

    parser = argparse.ArgumentParser()
    add_options(parser, prefix="mavlink-")  # as `transformars sim` has them
    args = parser.parse_args(["--mavlink-ports", "px4"])
    assert ports_of_args(args) == (14580, 14540, True)  # PX4 SITL's API/offboard link
    assert ports_of_args(parser.parse_args([])) == (14560, None, False)
    assert ports_of_args(parser.parse_args(["--mavlink-ports", "px4", "--mavlink-base-port",
                                            "20000"])) == (20000, 14540, True)
    px4 = BridgeOptions(base_port=14580, remote_base_port=14540, px4_remote_ports=True)
    # instance k sends to 14540 + k; PX4 puts the 11th instance on 14549 with the 10th
    assert [remote_port(px4, k) for k in (0, 1, 9, 10, 30)] == [14540, 14541, 14549, 14549,
                                                               14549]
    plain = BridgeOptions(base_port=14560, remote_base_port=15000)
    assert [remote_port(plain, k) for k in (0, 10)] == [15000, 15010]


def test_fly_refuses_a_bad_signing_key_before_anything_starts(tmp_path, capsys):
    from pathlib import Path

    from transformars.cli import main

    solo = str(Path(__file__).parent / "data" / "mav_solo.yaml")
    empty = tmp_path / "empty.key"
    empty.write_text("\n")
    assert main(["fly", solo, "--backend", "mavlink", "--mavlink-signing-key",
                 str(empty)]) == 2
    assert "mavlink.signing_key_file: empty" in capsys.readouterr().err
    assert main(["fly", solo, "--backend", "mavlink", "--mavlink-signing-key",
                 str(tmp_path / "missing.key")]) == 2
    key = tmp_path / "k"
    key.write_text("a passphrase\n")
    assert main(["fly", solo, "--mavlink-signing-key", str(key)]) == 1  # not a MAVLink flight
    assert "--backend mavlink" in capsys.readouterr().err
