"""Missions as plain data: the swarm file's mission section and ``fly --inject``."""

from __future__ import annotations

import pytest

from flight.mission import (
    DEFAULT_HOVER_S,
    FaultSpec,
    Mission,
    mission_from_swarm,
    parse_inject,
    with_injected,
)
from swarm_configs import scenario_path
from transformars.errors import SwarmFileError
from transformars.swarmfile import load_swarm, loads_swarm

IDS = ["u1", "u2", "u4"]


def test_inject_whole_unit_and_rotor_faults():
    assert parse_inject("t=12,unit=u4,fault=unit", IDS, 4) == FaultSpec(12.0, "u4", "unit",
                                                                         "--inject")
    f = parse_inject(" t = 3.5 , unit=u2, fault=1+0 ", IDS, 4)
    assert (f.t, f.unit, f.fault) == (3.5, "u2", (0, 1))
    assert f.describe() == "u2: rotors 0, 1"


@pytest.mark.parametrize("text,field,words", [
    ("t=1,unit=u9,fault=unit", "unit", "unknown unit 'u9'"),
    ("t=1,unit=u1,fault=4", "fault", "out of range"),
    ("t=1,unit=u1,fault=0+0", "fault", "twice"),
    ("t=1,unit=u1,fault=left", "fault", "'unit' or rotor indices"),
    ("t=-1,unit=u1,fault=unit", "t", ">= 0"),
    ("t=soon,unit=u1,fault=unit", "t", "number of seconds"),
    ("unit=u1,fault=unit", "t", "missing t"),
    ("t=1,unit=u1,fault=unit,when=now", "when", "unknown key"),
    ("t=1,u1,fault=unit", "inject", "not key=value"),
])
def test_bad_inject_text_names_the_field(text, field, words):
    with pytest.raises(SwarmFileError, match=words) as info:
        parse_inject(text, IDS, 4)
    assert info.value.field == field and info.value.path == "--inject"


def test_shipped_mission_files_read_as_plain_data():
    m = mission_from_swarm(load_swarm(scenario_path("mission_heart_waypoints")))
    assert m.speed == 0.3 and len(m.waypoints) == 3 and m.hover_s == 45.0
    assert [(f.t, f.unit, f.fault) for f in m.faults] == [(6.0, "u4", "unit"), (90.0, "u9", (1,))]
    h = mission_from_swarm(load_swarm(scenario_path("mission_3x3_hover")))
    assert h.waypoints == () and h.speed is None and h.hover_s == 8.0
    assert mission_from_swarm(load_swarm(scenario_path("heart_11"))) is None


def test_injected_faults_join_the_mission_in_time_order():
    base = Mission(hover_s=10.0, faults=(FaultSpec(5.0, "u1", "unit"),))
    both = with_injected(base, [FaultSpec(2.0, "u2", (1,), "--inject")])
    assert [f.t for f in both.faults] == [2.0, 5.0] and both.hover_s == 10.0
    # no mission in the file: a hover long enough for the last injected fault
    made = with_injected(None, [FaultSpec(12.0, "u2", "unit", "--inject")])
    assert made.hover_s == 12.0 + DEFAULT_HOVER_S and len(made.faults) == 1
    assert with_injected(None, []) is None


def test_mission_to_dict_is_json_ready():
    sw = loads_swarm("unit_type: mars_quad\nunits: [{id: a, cell: [0, 0]}, {id: b, cell: [1, 0]}]\n"
                     "mission: {waypoints: [[1, 2, 1]], speed: 0.2, hover: 1,"
                     " faults: [{t: 1, unit: b, fault: [2]}]}\n")
    d = mission_from_swarm(sw).to_dict()
    assert d == {"hover": 1.0, "waypoints": [[1.0, 2.0, 1.0]], "speed": 0.2,
                 "faults": [{"t": 1.0, "unit": "b", "fault": [2], "source": "swarm file"}]}
