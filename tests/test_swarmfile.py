"""Swarm-file loading: what a valid file becomes, and where each mistake is reported."""

from __future__ import annotations

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from transformars.cm import controllability_margin
from transformars.errors import SwarmFileError, TransforMARSError
from transformars.model import MARS_QUAD, FlightParams, PlannerParams
from transformars.swarmfile import load_swarm, loads_swarm, swarm_to_dict

FULL = """\
name: heart-ish                  # free text
unit_type: hexa
unit_types:
  hexa:
    mass: 1.2
    spacing: 0.6
    arm_length: 0.2
    rotor_angles_deg: [0, 60, 120, 180, 240, 300]
    rotor_spins: [1, -1, 1, -1, 1, -1]
    max_rotor_thrust: 4.5
    yaw_torque_coeff: 0.05
origin: [1.0, -2.0, 0.5]
units:
  - id: u1
    cell: [0, 0]
    uri: radio://0/80/2M/E7E7E7E701
    fault: none
    efficiency: [1, 1, 1, 0.6, 1, 1]
  - {id: 7, cell: [1, 0], fault: [5, 0]}
  - {id: u3, cell: [1, 1], fault: unit, uri: udp://127.0.0.1:19850}
  - {id: u4, cell: [2, 1]}
target: {cells: [[0, 0], [0, 1], [0, 2], [0, 3]]}
planner: {c1: 4, c2: -0.2, min_cm: 0.5}
flight: {altitude: 1.5, max_velocity: 0.4, max_acceleration: 0.8, max_jerk: 1.6,
         clearance: 0.1, geofence: [[-5, -5, 0], [5, 5, 3]]}
mission:
  waypoints: [[0, 0, 1.5], [2, 0, 1.5]]
  speed: 0.3
  hover: 4
  faults:
    - {t: 2.5, unit: u4, fault: [3, 1]}
    - {t: 10, unit: 7, fault: unit}
"""

MINIMAL = """\
unit_type: mars_quad
units:
  - {id: a, cell: [0, 0]}
  - {id: b, cell: [1, 0]}
"""


def test_full_file_gives_every_value():
    s = loads_swarm(FULL, path="full.yaml")
    assert s.name == "heart-ish" and s.path == "full.yaml"
    ut = s.unit_type
    assert (ut.name, ut.mass, ut.spacing, ut.arm_length) == ("hexa", 1.2, 0.6, 0.2)
    assert ut.rotor_angles_deg == (0, 60, 120, 180, 240, 300)
    assert ut.rotor_spins == (1, -1, 1, -1, 1, -1) and ut.n_rotors == 6
    assert (ut.max_rotor_thrust, ut.yaw_torque_coeff, ut.gravity) == (4.5, 0.05, 9.8)
    assert s.origin == (1.0, -2.0, 0.5)
    assert s.ids == ("u1", "7", "u3", "u4")  # an integer id becomes text
    u1, u7, u3, u4 = s.units
    assert u1.cell == (0, 0) and u1.uri == "radio://0/80/2M/E7E7E7E701"
    assert u1.fault == "none" and u1.efficiency == (1, 1, 1, 0.6, 1, 1)
    assert u7.fault == (0, 5) and u7.efficiency == (0, 1, 1, 1, 1, 0) and u7.uri is None
    assert u3.fault == "unit" and u3.efficiency == (0,) * 6
    assert u4.fault == "none" and u4.efficiency == (1,) * 6
    assert s.target == ((0, 0), (0, 1), (0, 2), (0, 3))
    assert s.planner == PlannerParams(c1=4.0, c2=-0.2, min_cm=0.5)
    assert s.flight == FlightParams(altitude=1.5, max_velocity=0.4, max_acceleration=0.8,
                                    max_jerk=1.6, clearance=0.1,
                                    geofence=((-5, -5, 0), (5, 5, 3)))
    assert s.mission == {
        "hover": 4.0, "waypoints": [[0.0, 0.0, 1.5], [2.0, 0.0, 1.5]], "speed": 0.3,
        "faults": [{"t": 2.5, "unit": "u4", "fault": (1, 3)},
                   {"t": 10.0, "unit": "7", "fault": "unit"}],
    }


def test_full_file_round_trips_through_swarm_to_dict():
    s = loads_swarm(FULL)
    data = swarm_to_dict(s)
    text = yaml.safe_dump(data, sort_keys=False)
    assert loads_swarm(text) == s
    # plain data only: the safe dumper refuses anything else (tuples, numpy scalars)
    assert yaml.safe_load(text) == data


@pytest.mark.parametrize("text", [MINIMAL, MINIMAL + "mission: {hover: 3}\n",
                                  MINIMAL.replace("mars_quad", "cf21")])
def test_round_trip_of_other_files(text):
    s = loads_swarm(text)
    assert loads_swarm(yaml.safe_dump(swarm_to_dict(s))) == s


def test_defaults_when_optional_sections_are_absent(tmp_path):
    path = tmp_path / "two_units.yaml"
    path.write_text(MINIMAL)
    s = load_swarm(path)
    assert s.name == "two_units" and s.path == str(path)
    assert s.unit_type == MARS_QUAD
    assert s.origin == (0.0, 0.0, 0.0)
    assert s.target == "same_shape"
    assert s.planner == PlannerParams(c1=2.0, c2=-0.1, min_cm=0.0)
    assert s.flight == FlightParams(altitude=1.0, max_velocity=0.5, max_acceleration=1.0,
                                    max_jerk=2.0, clearance=0.05, geofence=None)
    assert s.mission is None
    assert [u.uri for u in s.units] == [None, None]
    assert all(u.fault == "none" and u.efficiency == (1.0,) * 4 for u in s.units)
    assert loads_swarm(MINIMAL).name == "unnamed"


def test_empty_optional_values_take_their_defaults():
    s = loads_swarm(MINIMAL.replace("[0, 0]}", "[0, 0], fault: , uri: }")
                    + "planner:\nflight: {geofence: }\ntarget:\nmission:\n")
    assert s.units[0].fault == "none" and s.units[0].uri is None
    assert s.planner == PlannerParams() and s.flight == FlightParams()
    assert s.target == "same_shape" and s.mission is None


def test_partial_sections_keep_the_other_defaults():
    s = loads_swarm(MINIMAL + "planner: {c1: 4}\nflight: {max_jerk: 3}\ntarget: free\n")
    assert s.planner == PlannerParams(c1=4.0)
    assert s.flight == FlightParams(max_jerk=3.0)
    assert s.target == "free"


def test_hover_mission_is_normalised():
    s = loads_swarm(MINIMAL + "mission: {hover: 12, faults: [{t: 0, unit: b, fault: [2]}]}\n")
    assert s.mission == {"hover": 12.0, "waypoints": [], "speed": None,
                         "faults": [{"t": 0.0, "unit": "b", "fault": (2,)}]}


@pytest.mark.parametrize("fault,efficiency,faulty", [
    ("none", None, False),
    ("none", "[1, 1, 1, 1]", False),
    ("[2]", None, True),
    ("[0, 3]", None, True),
    ("unit", None, True),
    ("none", "[1, 1, 1, 0.6]", True),
    ("none", "[1, 0.999, 1, 1]", True),
])
def test_faulty_detection(fault, efficiency, faulty):
    extra = f", efficiency: {efficiency}" if efficiency else ""
    s = loads_swarm(MINIMAL.replace("[1, 0]}", f"[1, 0], fault: {fault}{extra}}}"))
    assert s.unit("b").faulty is faulty
    assert s.faulty_mask().tolist() == [False, faulty]


def test_failed_rotors_zero_their_efficiency_on_top_of_the_declared_one():
    s = loads_swarm(MINIMAL.replace("[1, 0]}", "[1, 0], fault: [1], efficiency: [0.5, 1, 1, 1]}"))
    assert s.unit("b").efficiency == (0.5, 0.0, 1.0, 1.0)


RECT_3X2 = "units:\n" + "".join(
    f"  - {{id: u{i}{j}, cell: [{i}, {j}]{', fault: unit' if (i, j) == (0, 0) else ''}}}\n"
    for i in range(3) for j in range(2)
)
QUAD_FIELDS = """\
    mass: 0.925
    spacing: 0.53
    arm_length: 0.16975
    rotor_angles_deg: [45, 135, 225, 315]
    rotor_spins: [1, -1, 1, -1]
    max_rotor_thrust: {thrust}
    yaw_torque_coeff: 0.1
"""


def custom_3x2(thrust: float) -> str:
    return ("unit_type: my_quad\nunit_types:\n  my_quad:\n" + QUAD_FIELDS.format(thrust=thrust)
            + RECT_3X2)


def swarm_cm(s) -> float:
    return controllability_margin(s.cells(), s.efficiencies(), s.unit_type)


def test_custom_unit_type_feeds_the_cm():
    builtin = loads_swarm("unit_type: mars_quad\n" + RECT_3X2)
    custom = loads_swarm(custom_3x2(5.125))
    assert custom.unit_type.name == "my_quad"
    # the same numbers as mars_quad give the table value of unit-model.md
    assert swarm_cm(custom) == pytest.approx(3.4264, abs=1e-4)
    assert swarm_cm(custom) == pytest.approx(swarm_cm(builtin), abs=1e-12)
    # stronger rotors: a larger margin; too weak to carry the dead unit: negative
    assert swarm_cm(loads_swarm(custom_3x2(6.0))) > swarm_cm(custom)
    assert swarm_cm(loads_swarm(custom_3x2(2.0))) < 0.0


def test_custom_hexarotor_allows_rotor_indices_up_to_five():
    s = loads_swarm(FULL.replace("fault: [5, 0]", "fault: [5]"))
    assert s.unit("7").fault == (5,)
    assert s.efficiencies().shape == (4, 6)
    assert swarm_cm(s) == pytest.approx(controllability_margin(
        s.cells(), s.efficiencies(), s.unit_type))


def test_yaml_anchors_and_merge_keys_are_understood():
    s = loads_swarm("""\
unit_type: mars_quad
units:
  - &base {id: a, cell: [0, 0], fault: [1]}
  - {<<: *base, id: b, cell: [1, 0]}
""")
    assert s.unit("b").fault == (1,) and s.unit("b").cell == (1, 0)


def test_error_from_a_file_names_file_line_and_field(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(MINIMAL + "flight:\n  altitude: 1.0\n  max_jerk: -2\n")
    with pytest.raises(SwarmFileError) as info:
        load_swarm(path)
    err = info.value
    assert (err.path, err.line, err.field) == (str(path), 7, "flight.max_jerk")
    assert str(err) == (f"{path}:7: flight.max_jerk: must be at least 0.01 m/s^3 "
                        "(range 0.01..500), got -2")
    assert isinstance(err, TransforMARSError)


def test_unreadable_file_is_a_swarm_file_error(tmp_path):
    with pytest.raises(SwarmFileError, match="cannot read the file") as info:
        load_swarm(tmp_path / "missing.yaml")
    assert info.value.line is None and info.value.field == "<document>"


# --- the error table ------------------------------------------------------------------------
# Every document starts with these six lines; the offending line is given for each case.
HEAD = """\
name: table
unit_type: mars_quad
units:
  - {id: a, cell: [0, 0]}
  - {id: b, cell: [1, 0]}
  - {id: c, cell: [2, 0]}
"""
L7 = 7  # first line after HEAD


def head(**replace: str) -> str:
    """HEAD with whole lines replaced: head(l5="  - {id: b, ...}")."""
    lines = HEAD.splitlines()
    for key, text in replace.items():
        lines[int(key[1:]) - 1] = text
    return "\n".join(lines) + "\n"


HEXA = """\
unit_types:
  big:
    mass: 1.0
    spacing: 0.5
    arm_length: 0.1
    rotor_angles_deg: [0, 120, 240]
    rotor_spins: [1, -1, 1]
    max_rotor_thrust: 5
    yaw_torque_coeff: 0.1
"""  # lines 7..15 after HEAD; 'big' at 8, mass at 9, ..., yaw_torque_coeff at 15

ERRORS = [
    # document level
    pytest.param("", "<document>", None, "empty", id="empty-file"),
    pytest.param("# nothing but a comment\n", "<document>", None, "empty", id="comment-only"),
    pytest.param("- 1\n- 2\n", "<document>", 1, "got a list", id="top-level-list"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0}"), "<document>", 5, "YAML syntax",
                 id="syntax-error"),
    pytest.param(HEAD + "flight: {altitude: 1.0\nplanner: {}\n", "<document>", 8,
                 "YAML syntax", id="syntax-error-unclosed-mapping"),
    pytest.param(HEAD + "---\nname: two\n", "<document>", L7, "single document",
                 id="two-documents"),
    pytest.param("name: x\nunits: []\n", "unit_type", 1, "missing required", id="no-unit_type"),
    pytest.param("name: x\nunit_type: mars_quad\n", "units", 1, "missing required",
                 id="no-units"),
    pytest.param("name: x\nunit_type: mars_quad\nunits: ~\n", "units", 3, "empty",
                 id="units-null"),
    pytest.param("name: x\nunit_type: mars_quad\nunits: []\n", "units", 3, "at least 1",
                 id="units-empty"),
    pytest.param("name: x\nunit_type: mars_quad\nunits: {a: [0, 0]}\n", "units", 3,
                 "expected a list", id="units-mapping"),
    # unknown and duplicate keys, at every level
    pytest.param(HEAD + "flihgt: {altitude: 1.0}\n", "flihgt", L7, "did you mean 'flight'",
                 id="unknown-top-key"),
    pytest.param(head(l5="  - {id: b, cel: [1, 0]}"), "units[1].cel", 5,
                 "did you mean 'cell'", id="unknown-unit-key"),
    pytest.param(HEAD + "flight:\n  altitude: 1.0\n  max_jerck: 2.0\n", "flight.max_jerck", 9,
                 "did you mean 'max_jerk'", id="unknown-flight-key"),
    pytest.param(HEAD + "planner: {c1: 2, c3: 1}\n", "planner.c3", L7, "unknown key",
                 id="unknown-planner-key"),
    pytest.param(HEAD + HEXA.replace("    mass: 1.0", "    mas: 1.0"), "unit_types.big.mas", 9,
                 "did you mean 'mass'", id="unknown-unit-type-key"),
    pytest.param(HEAD + "target: {cels: []}\n", "target.cels", L7, "did you mean 'cells'",
                 id="unknown-target-key"),
    pytest.param(HEAD + "mission:\n  hover: 1\n  faults:\n    - {t: 1, unit: a, falt: unit}\n",
                 "mission.faults[0].falt", 10, "did you mean 'fault'",
                 id="unknown-mission-fault-key"),
    pytest.param(HEAD + "mission: {hovr: 3}\n", "mission.hovr", L7, "did you mean 'hover'",
                 id="unknown-mission-key"),
    pytest.param(HEAD + "flight:\n  altitude: 1.0\n  altitude: 2.0\n", "flight.altitude", 9,
                 "duplicate key", id="duplicate-key"),
    pytest.param(HEAD + "1: 2\n", "<document>", L7, "keys must be text", id="non-text-key"),
    # unit fields
    pytest.param(head(l5="  - {id: b}"), "units[1].cell", 5, "missing required",
                 id="missing-cell"),
    pytest.param(head(l5="  - {cell: [1, 0]}"), "units[1].id", 5, "missing required",
                 id="missing-id"),
    pytest.param(head(l5="  - [b, 1, 0]"), "units[1]", 5, "expected a unit",
                 id="unit-not-mapping"),
    pytest.param(head(l5="  - {id: true, cell: [1, 0]}"), "units[1].id", 5, "boolean",
                 id="id-bool"),
    pytest.param(head(l5="  - {id: 1.5, cell: [1, 0]}"), "units[1].id", 5,
                 "text or integer id", id="id-float"),
    pytest.param(head(l5="  - {id: a, cell: [1, 0]}"), "units[1].id", 5, "duplicate id 'a'",
                 id="duplicate-id"),
    pytest.param(head(l4="  - {id: 1, cell: [0, 0]}", l6="  - {id: '1', cell: [2, 0]}"),
                 "units[2].id", 6, "duplicate id '1'", id="duplicate-id-int-and-text"),
    pytest.param(head(l5="  - {id: b, cell: [1.0, 0]}"), "units[1].cell[0]", 5,
                 "expected an integer", id="cell-float"),
    pytest.param(head(l5="  - {id: b, cell: [1, false]}"), "units[1].cell[1]", 5, "boolean",
                 id="cell-bool"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0, 0]}"), "units[1].cell", 5, "of 2 entries",
                 id="cell-three-numbers"),
    pytest.param(head(l5="  - {id: b, cell: '1, 0'}"), "units[1].cell", 5, "grid cell",
                 id="cell-text"),
    pytest.param(head(l6="  - {id: c, cell: [1, 0]}"), "units[2].cell", 6,
                 "already taken by unit 'b'", id="duplicate-cell"),
    pytest.param(head(l6="  - {id: c, cell: [3, 0]}"), "units[2].cell", 6, "unit c cut off",
                 id="disconnected-unit"),
    pytest.param(head(l6="  - {id: c, cell: [1, 1]}").replace("[1, 0]}", "[2, 2]}"),
                 "units[1].cell", 5, "units b, c cut off", id="disconnected-two-units"),
    pytest.param(head(l5="  - {id: b, cell: [2, 1]}", l6="  - {id: c, cell: [1, 0]}"),
                 "units[1].cell", 5, "unit b cut off", id="diagonal-is-not-connected"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], uri: radio://0/80/2M/E7E7E7E701}",
                      l6="  - {id: c, cell: [2, 0], uri: radio://0/80/2M/E7E7E7E701}"),
                 "units[2].uri", 6, "already used by unit 'b'", id="duplicate-uri"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], uri: 7}"), "units[1].uri", 5,
                 "expected text", id="uri-not-text"),
    # faults and efficiency
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: [4]}"), "units[1].fault[0]", 5,
                 "out of range for unit type mars_quad (rotors 0..3)", id="rotor-out-of-range"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: [-1]}"), "units[1].fault[0]", 5,
                 "out of range", id="rotor-negative"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: [1, 1]}"), "units[1].fault[1]", 5,
                 "listed twice", id="rotor-twice"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: [true]}"), "units[1].fault[0]", 5,
                 "rotor index", id="rotor-bool"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: dead}"), "units[1].fault", 5,
                 "unknown fault 'dead'", id="fault-unknown-word"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], fault: 2}"), "units[1].fault", 5,
                 "write [2] for rotor 2", id="fault-bare-integer"),
    pytest.param(head(l2="unit_type: big", l5="  - {id: b, cell: [1, 0], fault: [3]}") + HEXA,
                 "units[1].fault[0]", 5, "unit type big (rotors 0..2)",
                 id="rotor-out-of-range-custom-type"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], efficiency: [1, 1]}"),
                 "units[1].efficiency", 5, "of 4 entries", id="efficiency-length"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], efficiency: [1, 1, 1.2, 1]}"),
                 "units[1].efficiency[2]", 5, "at most 1", id="efficiency-above-one"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], efficiency: [1, -0.1, 1, 1]}"),
                 "units[1].efficiency[1]", 5, "at least 0", id="efficiency-negative"),
    pytest.param(head(l5="  - {id: b, cell: [1, 0], efficiency: [1, 1, '0.5', 1]}"),
                 "units[1].efficiency[2]", 5, "expected a number", id="efficiency-text"),
    # unit types
    pytest.param(head(l2="unit_type: mars_qaud"), "unit_type", 2,
                 "did you mean 'mars_quad'? (known: mars_quad, cf21)", id="unknown-unit-type"),
    pytest.param(head(l2="unit_type: hexa") + HEXA, "unit_type", 2, "known: mars_quad, cf21, big",
                 id="unknown-unit-type-lists-custom"),
    pytest.param(head(l2="unit_type: [mars_quad]"), "unit_type", 2, "expected text",
                 id="unit-type-not-text"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("    yaw_torque_coeff: 0.1\n", ""),
                 "unit_types.big.yaw_torque_coeff", 8, "missing required",  # at 'big:'
                 id="custom-type-missing-field"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("mass: 1.0", "mass: -1.0"),
                 "unit_types.big.mass", 9, "at least 0.001 kg", id="custom-mass-negative"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("spacing: 0.5", "spacing: 0"),
                 "unit_types.big.spacing", 10, "at least 0.02 m", id="custom-spacing-zero"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("arm_length: 0.1", "arm_length: 0.3"),
                 "unit_types.big.arm_length", 11, "half the spacing", id="custom-arm-too-long"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("[1, -1, 1]", "[1, 2, 1]"),
                 "unit_types.big.rotor_spins[1]", 13, "+1 (counter-clockwise) or -1",
                 id="custom-spin-not-unit"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("[1, -1, 1]", "[1, -1]"),
                 "unit_types.big.rotor_spins", 13, "one spin per rotor",
                 id="custom-spin-count"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("[0, 120, 240]", "[]"),
                 "unit_types.big.rotor_angles_deg", 12, "at least 1",
                 id="custom-no-rotors"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("thrust: 5", "thrust: yes"),
                 "unit_types.big.max_rotor_thrust", 14, "boolean", id="custom-thrust-bool"),
    pytest.param(head(l2="unit_type: big") + HEXA.replace("coeff: 0.1", "coeff: 0"),
                 "unit_types.big.yaw_torque_coeff", 15, "at least 0.0001 m",
                 id="custom-yaw-coeff-zero"),
    pytest.param(HEAD + "unit_types:\n  cf21: {mass: 1}\n", "unit_types.cf21", 8,
                 "built-in unit type", id="custom-shadows-builtin"),
    pytest.param(HEAD + "unit_types: [big]\n", "unit_types", L7, "mapping of type name",
                 id="unit-types-list"),
    # origin, target, planner
    pytest.param(HEAD + "origin: [0, 0]\n", "origin", L7, "of 3 entries", id="origin-two"),
    pytest.param(HEAD + "origin: [0, .nan, 0]\n", "origin[1]", L7, "finite",
                 id="origin-nan"),
    pytest.param(HEAD + "target: same-shape\n", "target", L7, "did you mean 'same_shape'",
                 id="target-unknown-word"),
    pytest.param(HEAD + "target: 3\n", "target", L7, "same_shape, free or", id="target-int"),
    pytest.param(HEAD + "target:\n  cells: [[0, 0], [1, 0]]\n", "target.cells", 8,
                 "has 2 cells but the swarm has 3 units", id="target-cell-count"),
    pytest.param(HEAD + "target:\n  cells:\n    - [0, 0]\n    - [0, 1]\n    - [0, 0]\n",
                 "target.cells[2]", 11, "listed twice", id="target-duplicate-cell"),
    pytest.param(HEAD + "target:\n  cells:\n    - [0, 0]\n    - [0, 1]\n    - [0, 3]\n",
                 "target.cells[2]", 11, "target cell [0, 3] cut off", id="target-disconnected"),
    pytest.param(HEAD + "target:\n  cells:\n    - [0, 0]\n    - [0.5, 1]\n    - [0, 2]\n",
                 "target.cells[1][0]", 10, "expected an integer", id="target-cell-float"),
    pytest.param(HEAD + "planner:\n  c1: 2\n  min_cm: -1\n", "planner.min_cm", 9, "at least 0",
                 id="min-cm-negative"),
    pytest.param(HEAD + "planner: {c1: two}\n", "planner.c1", L7, "expected a number",
                 id="c1-text"),
    pytest.param(HEAD + "planner: [2, -0.1]\n", "planner", L7, "expected a mapping",
                 id="planner-list"),
    # flight
    pytest.param(HEAD + "flight:\n  altitude: 0\n", "flight.altitude", 8, "at least 0.05 m",
                 id="altitude-zero"),
    pytest.param(HEAD + "flight:\n  max_velocity: true\n", "flight.max_velocity", 8,
                 "boolean", id="bool-is-not-a-number"),
    pytest.param(HEAD + "flight:\n  max_acceleration: -1\n", "flight.max_acceleration", 8,
                 "at least 0.01 m/s^2", id="acceleration-negative"),
    pytest.param(HEAD + "flight:\n  max_jerk: 1e3\n", "flight.max_jerk", 8, "1.0e3",
                 id="exponent-without-point"),
    pytest.param(HEAD + "flight:\n  clearance: -0.01\n", "flight.clearance", 8, "at least 0",
                 id="clearance-negative"),
    pytest.param(HEAD + "flight:\n  geofence: [[-5, -5, 0], [5, -5, 3]]\n", "flight.geofence", 8,
                 "ymin (-5 m) must be below ymax (-5 m)", id="geofence-empty-box"),
    pytest.param(HEAD + "flight:\n  geofence: [[-5, -5, 0]]\n", "flight.geofence", 8,
                 "of 2 entries", id="geofence-one-corner"),
    pytest.param(HEAD + "flight:\n  geofence:\n    - [-5, -5, 0]\n    - [5, 5]\n",
                 "flight.geofence[1]", 10, "of 3 entries", id="geofence-corner-2d"),
    pytest.param(HEAD + "flight:\n  geofence: [[0.2, -5, 0], [5, 5, 3]]\n", "flight.geofence", 8,
                 "unit 'a' at (0, 0, 0) m", id="geofence-excludes-a-unit"),
    pytest.param(HEAD + "flight:\n  altitude: 4\n  geofence: [[-5, -5, 0], [5, 5, 3]]\n",
                 "flight.geofence", 9, "(0, 0, 4) m", id="geofence-below-altitude"),
    pytest.param(HEAD + "origin: [10, 0, 0]\nflight: {geofence: [[-5, -5, 0], [5, 5, 3]]}\n",
                 "flight.geofence", 8, "unit 'a' at (10, 0, 0) m", id="geofence-with-origin"),
    # mission
    pytest.param(HEAD + "mission: {faults: []}\n", "mission", L7, "needs hover",
                 id="mission-without-hover-or-waypoints"),
    pytest.param(HEAD + "mission: {hover: -1}\n", "mission.hover", L7, "at least 0 s",
                 id="mission-hover-negative"),
    pytest.param(HEAD + "mission:\n  waypoints: [[0, 0, 1]]\n", "mission.speed", L7,
                 "waypoints need a speed", id="mission-waypoints-without-speed"),
    pytest.param(HEAD + "mission:\n  hover: 2\n  speed: 0.5\n", "mission.speed", 9,
                 "only applies to waypoints", id="mission-speed-without-waypoints"),
    pytest.param(HEAD + "mission:\n  waypoints: [[0, 0, 1], [0, 1]]\n  speed: 1\n",
                 "mission.waypoints[1]", 8, "of 3 entries", id="mission-waypoint-2d"),
    pytest.param(HEAD + "flight: {geofence: [[-5, -5, 0], [5, 5, 3]]}\nmission:\n"
                 "  waypoints:\n    - [0, 0, 1]\n    - [9, 0, 1]\n  speed: 1\n",
                 "mission.waypoints[1]", 11, "outside the geofence",
                 id="mission-waypoint-outside-fence"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: 1, unit: d, fault: unit}\n",
                 "mission.faults[0].unit", 10, "no unit has id 'd'", id="mission-unknown-unit"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: -1, unit: a, fault: unit}\n",
                 "mission.faults[0].t", 10, "at least 0 s", id="mission-fault-time-negative"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: 1, unit: a, fault: none}\n",
                 "mission.faults[0].fault", 10, "unknown fault 'none'",
                 id="mission-fault-none"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: 1, unit: a, fault: [7]}\n",
                 "mission.faults[0].fault[0]", 10, "out of range", id="mission-fault-rotor"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: 1, unit: a, fault: []}\n",
                 "mission.faults[0].fault", 10, "at least one rotor", id="mission-fault-empty"),
    pytest.param(HEAD + "mission:\n  hover: 5\n  faults:\n    - {t: 1, unit: a}\n",
                 "mission.faults[0].fault", 10, "missing required",
                 id="mission-fault-missing-fault"),
    pytest.param(head(l1="name: [a]"), "name", 1, "expected text", id="name-list"),
]


@pytest.mark.parametrize("text,field,line,message", ERRORS)
def test_error_names_path_line_and_field(text, field, line, message):
    with pytest.raises(SwarmFileError) as info:
        loads_swarm(text, path="swarm.yaml")
    err = info.value
    assert (err.path, err.line, err.field) == ("swarm.yaml", line, field), str(err)
    assert message in err.message, str(err)
    assert str(err).startswith(f"swarm.yaml:{line}: " if line else "swarm.yaml: ")


def test_every_error_case_is_a_valid_file_once_fixed():
    # the table's base document is itself valid, so each case fails for its own reason only
    assert loads_swarm(HEAD).ids == ("a", "b", "c")
    assert loads_swarm(head(l2="unit_type: big") + HEXA).unit_type.n_rotors == 3


# --- properties ---------------------------------------------------------------------------


@st.composite
def polyomino(draw, max_cells: int = 12) -> list[list[int]]:
    n = draw(st.integers(1, max_cells))
    cells = [(0, 0)]
    while len(cells) < n:
        i, j = draw(st.sampled_from(cells))
        di, dj = draw(st.sampled_from([(1, 0), (-1, 0), (0, 1), (0, -1)]))
        if (i + di, j + dj) not in cells:
            cells.append((i + di, j + dj))
    return [list(c) for c in cells]


FAULTS = st.one_of(st.just("none"), st.just("unit"),
                   st.sets(st.integers(0, 3), min_size=1).map(sorted))
EFFICIENCY = st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4)


@st.composite
def swarm_docs(draw) -> dict:
    cells = draw(polyomino())
    units = []
    for k, c in enumerate(cells):
        u = {"id": draw(st.sampled_from([f"u{k}", k, f"unit-{k}"])), "cell": c,
             "fault": draw(FAULTS) if k < 4 else "none"}  # within MAX_FAULTY_UNITS
        if k < 4 and draw(st.booleans()):
            u["efficiency"] = draw(EFFICIENCY)
        if draw(st.booleans()):
            u["uri"] = f"radio://0/80/2M/E7E7E7E7{k:02X}"
        units.append(u)
    doc: dict = {"unit_type": draw(st.sampled_from(["mars_quad", "cf21"])), "units": units}
    if draw(st.booleans()):
        doc["target"] = draw(st.sampled_from(["same_shape", "free", "cells"]))
        if doc["target"] == "cells":
            doc["target"] = {"cells": [[i + 5, -j] for i, j in cells]}
    if draw(st.booleans()):
        doc["planner"] = {"c1": draw(st.floats(-10, 10)), "min_cm": draw(st.floats(0, 5))}
    if draw(st.booleans()):
        doc["flight"] = {"max_jerk": draw(st.floats(0.1, 10)),
                         "geofence": [[-20, -20, 0], [20, 20, 5]]}
    if draw(st.booleans()):
        doc["mission"] = {"hover": draw(st.floats(0, 60)),
                          "faults": [{"t": 1.5, "unit": units[-1]["id"], "fault": "unit"}]}
    return doc


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(swarm_docs())
def test_random_valid_swarms_load_as_written_and_round_trip(doc):
    s = loads_swarm(yaml.safe_dump(doc))
    assert s.ids == tuple(str(u["id"]) for u in doc["units"])
    assert [list(u.cell) for u in s.units] == [u["cell"] for u in doc["units"]]
    for u, d in zip(s.units, doc["units"]):
        assert u.fault == (d["fault"] if isinstance(d["fault"], str) else tuple(d["fault"]))
        assert u.faulty == (d["fault"] != "none" or any(e < 1 for e in d.get("efficiency", [])))
    assert loads_swarm(yaml.safe_dump(swarm_to_dict(s))) == s


JUNK = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True),
                 st.text(max_size=6), st.lists(st.integers(-2, 6), max_size=4),
                 st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for k, v in enumerate(obj):
            yield from _paths(v, prefix + (k,))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(swarm_docs(), st.data())
def test_any_mutation_gives_a_swarm_or_a_swarm_file_error(doc, data):
    path = data.draw(st.sampled_from(list(_paths(doc))[1:]))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    action = data.draw(st.sampled_from(["replace", "delete", "add"]))
    if action == "replace":
        parent[path[-1]] = data.draw(JUNK)
    elif action == "delete":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent[data.draw(st.text(min_size=1, max_size=8))] = data.draw(JUNK)
    else:
        parent.append(data.draw(JUNK))
    text = yaml.safe_dump(doc)
    try:
        loads_swarm(text, path="m.yaml")
    except SwarmFileError as err:
        assert err.path == "m.yaml" and err.field
        assert err.line is None or 1 <= err.line <= len(text.splitlines())


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=80))
def test_arbitrary_text_never_raises_anything_but_a_swarm_file_error(text):
    with pytest.raises(SwarmFileError):
        loads_swarm(text)
