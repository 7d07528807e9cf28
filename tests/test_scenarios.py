"""The shipped scenario files: they load, they hover as given, and they say what they are."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
import yaml

from swarm_configs import SCENARIO_DIR, scenario_path, scenario_paths
from transformars.cm import controllability_margin
from transformars.model import effective_efficiency
from transformars.swarmfile import load_swarm, loads_swarm, swarm_to_dict

EXPECTED = {
    "3x2_two_faults", "3x2_fault_pos3", "3x3_fault_pos8_rotor", "3x3_fault_pos8_unit",
    "hollow_3x3", "heart_11", "heart_11_guess", "triangle_9", "cf21_lab",
}
PATHS = scenario_paths()
IDS = [p.stem for p in PATHS]


def whole_cm(swarm) -> float:
    return controllability_margin(swarm.cells(), swarm.efficiencies(), swarm.unit_type)


def cm_with_faults(swarm, cells, faults: dict) -> float:
    """CM of ``cells`` with the given {cell: fault} placed, everything else healthy."""
    n = swarm.unit_type.n_rotors
    eff = [effective_efficiency(faults.get(c, "none"), None, n) for c in cells]
    return controllability_margin(cells, np.array(eff), swarm.unit_type)


def best_placement(swarm) -> tuple[float, list[dict]]:
    """Brute force over every placement of the swarm's faults on its own cells.

    Returns the best CM and every placement ({cell: fault}) reaching it (within 1e-9).
    """
    cells = [u.cell for u in swarm.units]
    faults = [u.fault for u in swarm.units if u.faulty]
    scored = []
    for where in itertools.permutations(cells, len(faults)):
        placement = dict(zip(where, faults))
        scored.append((cm_with_faults(swarm, cells, placement), placement))
    best = max(s for s, _ in scored)
    return best, [p for s, p in scored if s > best - 1e-9]


def test_the_issue_scenarios_are_all_shipped():
    assert EXPECTED <= {p.stem for p in PATHS}  # mission files may be added beside them
    assert all(p.parent == SCENARIO_DIR for p in PATHS)
    assert PATHS == sorted(PATHS)
    assert scenario_path("heart_11") == scenario_path("heart_11.yaml") == SCENARIO_DIR / \
        "heart_11.yaml"
    with pytest.raises(FileNotFoundError, match="known: "):
        scenario_path("no_such_scenario")


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_scenario_loads_and_hovers_as_given(path):
    swarm = load_swarm(path)
    assert swarm.name == path.stem
    assert swarm.faulty_mask().any(), "every scenario has at least one faulty unit"
    assert whole_cm(swarm) > 0.0
    assert swarm.target == "same_shape"
    # the loader's view survives a write/read cycle (later issues write modified files)
    again = loads_swarm(yaml.safe_dump(swarm_to_dict(swarm), sort_keys=False), path=str(path))
    assert again == swarm


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_scenario_header_says_what_it_is_and_its_cm(path):
    text = path.read_text()
    header = list(itertools.takewhile(lambda line: line.startswith("#"), text.splitlines()))
    assert len(header) >= 3
    joined = " ".join(header)
    assert re.search(r"Fig\. \d", joined), "names the paper's figure"
    assert "row by row from the top-left" in joined, "says how the numbering is read"
    m = re.search(r"CM of the assembly as given: (-?\d+\.\d+)", joined)
    assert m, "states the CM of the assembly as given"
    assert float(m.group(1)) == pytest.approx(whole_cm(load_swarm(path)), abs=1e-4)


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_scenario_geofence_leaves_three_spacings_around_the_shape(path):
    swarm = load_swarm(path)
    fence = swarm.flight.geofence
    assert fence is not None
    w = swarm.unit_type.spacing
    xy = swarm.cells() * w + np.array(swarm.origin[:2])
    lo, hi = np.array(fence[0]), np.array(fence[1])
    assert np.all(xy.min(axis=0) - 3 * w >= lo[:2])
    assert np.all(xy.max(axis=0) + 3 * w <= hi[:2])
    assert lo[2] <= swarm.origin[2] and swarm.origin[2] + swarm.flight.altitude < hi[2]


@pytest.mark.parametrize("path", PATHS, ids=IDS)
def test_scenario_unit_type(path):
    swarm = load_swarm(path)
    assert swarm.unit_type.name == ("cf21" if path.stem == "cf21_lab" else "mars_quad")


def faults_by_cell(swarm) -> dict:
    return {u.cell: u.fault for u in swarm.units if u.faulty}


def test_3x2_two_faults_needs_reconfiguring_towards_the_middle_column():
    swarm = load_swarm(scenario_path("3x2_two_faults"))
    assert sorted(swarm.cells().tolist()) == [[i, j] for i in range(3) for j in range(2)]
    assert list(faults_by_cell(swarm).values()) == ["unit", "unit"]
    best, winners = best_placement(swarm)
    # the optimum is reached with a dead unit in the middle of each row of three ...
    assert {(1, 0): "unit", (1, 1): "unit"} in winners
    # ... and the file's own placement is not optimal: the planner must reconfigure
    assert faults_by_cell(swarm) not in winners
    assert 0.0 < whole_cm(swarm) < best


def test_3x2_fault_at_position_3_is_the_top_right_unit():
    swarm = load_swarm(scenario_path("3x2_fault_pos3"))
    assert faults_by_cell(swarm) == {(2, 1): "unit"}
    assert swarm.units[2].id == "u3"
    assert len(swarm.units) == 6


@pytest.mark.parametrize("stem,fault", [("3x3_fault_pos8_rotor", (2,)),
                                        ("3x3_fault_pos8_unit", "unit")])
def test_3x3_fault_at_position_8_is_the_bottom_middle_unit(stem, fault):
    swarm = load_swarm(scenario_path(stem))
    assert sorted(map(tuple, swarm.cells().tolist())) == [(i, j) for i in range(3)
                                                          for j in range(3)]
    assert faults_by_cell(swarm) == {(1, 0): fault}
    assert swarm.units[7].id == "u8" and swarm.units[7].cell == (1, 0)


def test_hollow_square_with_top_left_faulty():
    swarm = load_swarm(scenario_path("hollow_3x3"))
    cells = set(map(tuple, swarm.cells().tolist()))
    assert len(cells) == 8 and (1, 1) not in cells
    assert faults_by_cell(swarm) == {(0, 2): "unit"}
    assert swarm.unit("u3").cell == (2, 2)  # "No. 3, top right"
    assert (swarm.planner.c1, swarm.planner.c2) == (2.0, -0.1)


def shape_rows(swarm) -> list[str]:
    cells = set(map(tuple, swarm.cells().tolist()))
    imax = max(i for i, _ in cells)
    jmax = max(j for _, j in cells)
    return ["".join("X" if (i, j) in cells else "." for i in range(imax + 1))
            for j in range(jmax, -1, -1)]


@pytest.mark.parametrize("stem,rows", [
    ("heart_11", [".X.X.", "XXXXX", ".XXX.", "..X.."]),
    ("heart_11_guess", [".X.X.", "XXXXX", ".XXX.", "..X.."]),
    ("triangle_9", ["..X..", ".XXX.", "XXXXX"]),
    ("cf21_lab", ["..X..", ".XXX.", "XXXXX"]),
])
def test_shaped_scenarios_have_two_faults_off_their_optimal_cells(stem, rows):
    swarm = load_swarm(scenario_path(stem))
    assert shape_rows(swarm) == rows
    assert int(swarm.faulty_mask().sum()) == 2
    best, winners = best_placement(swarm)
    assert faults_by_cell(swarm) not in winners
    assert 0.0 < whole_cm(swarm) < best


def test_cf21_lab_is_a_crazyflie_set_up():
    swarm = load_swarm(scenario_path("cf21_lab"))
    uris = [u.uri for u in swarm.units]
    assert all(re.fullmatch(r"radio://0/80/2M/E7E7E7E7[0-9A-F]{2}", u) for u in uris)
    assert len(set(uris)) == len(uris) == 9
    f = swarm.flight
    assert (f.altitude, f.max_velocity, f.max_acceleration, f.max_jerk, f.clearance) == (
        0.8, 0.5, 1.0, 2.0, 0.05)
    assert f.geofence == ((-2.0, -2.0, 0.0), (2.0, 2.0, 2.0))
    # the same triangle and faults as the simulated one
    tri = load_swarm(scenario_path("triangle_9"))
    assert faults_by_cell(swarm) == faults_by_cell(tri)
