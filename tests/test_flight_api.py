"""The Crazyswarm-style API and the example scripts, flown on an embedded SITL (lock-step)."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from flight.api import Swarm
from flight.errors import CommandRejectedError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")
SCRIPTS = os.path.join(ROOT, "flight", "scripts")


def _script(name: str):
    sys.path.insert(0, SCRIPTS)
    try:
        mod = __import__(name)
    finally:
        sys.path.remove(SCRIPTS)
    return mod


@pytest.mark.lockstep
@pytest.mark.integration
def test_api_flies_a_docked_assembly_by_unit_and_by_group():
    with Swarm.from_file(SWARM, backend="sim", lockstep=True, seed=2) as swarm:
        assert list(swarm.units) == [u.id for u in swarm.model.units]
        assert swarm.unit("u2") is swarm.units["u2"]
        with pytest.raises(CommandRejectedError, match="no unit 'u99'"):
            swarm.unit("u99")
        start = swarm.positions()
        t0 = swarm.time.time()
        swarm.all.takeoff(height_m=1.0, duration_s=2.0)
        swarm.time.sleep(2.5)
        assert swarm.time.time() == pytest.approx(t0 + 2.5, abs=0.011)
        for u, p in swarm.positions().items():
            assert p[2] == pytest.approx(1.0, abs=0.02), u
        # the whole body moves by a relative go-to given to every unit
        swarm.all.go_to((0.5, -0.25, 0.2), yaw=0.0, duration_s=2.0, relative=True)
        swarm.time.sleep(2.5)
        for u, p in swarm.positions().items():
            np.testing.assert_allclose(p, start[u] + [0.5, -0.25, 1.2], atol=0.02)
        # the time helper keeps a fixed rate on the SITL clock
        t1 = swarm.time.time()
        for _ in range(10):
            swarm.time.sleep_for_rate(10.0)
        assert swarm.time.time() - t1 == pytest.approx(1.0, abs=0.11)
        swarm.all.land(0.0, 2.0)
        swarm.time.sleep(3.0)
        for u, p in swarm.positions().items():
            assert p[2] < 0.03, u
            assert not swarm.units[u].state().flying
        kinds = {e.kind.value for e in swarm.events()}
        assert "landed" in kinds and not kinds & {"crash", "collision", "geofence"}


def test_api_refuses_what_a_backend_cannot_fly_before_starting_anything():
    from flight.errors import BackendUnavailableError
    from transformars.errors import UnsupportedError

    with pytest.raises(BackendUnavailableError, match="sim, cflib, mavlink"):
        Swarm.from_file(SWARM, backend="ros2")
    with pytest.raises(UnsupportedError, match="lock-step"):
        Swarm.from_file(SWARM, backend="mavlink", lockstep=True)


@pytest.mark.integration
def test_hello_script_flies_crazyflies_through_cflib_on_the_sitl():
    # the same script, only the backend changed: the file's loopback udp:// addresses make
    # the API start the SITL and its CRTP endpoints, and cflib flies them
    trio = os.path.join(ROOT, "tests", "data", "cf_trio_udp.yaml")
    assert _script("hello").main([trio, "--backend", "cflib"]) == 0


@pytest.mark.lockstep
@pytest.mark.integration
def test_hello_script_takes_off_and_lands():
    assert _script("hello").main([SWARM, "--lockstep"]) == 0


@pytest.mark.lockstep
@pytest.mark.integration
def test_figure8_script_flies_the_csv_and_comes_back():
    assert _script("figure8").main([SWARM, "--lockstep"]) == 0


@pytest.mark.lockstep
@pytest.mark.integration
def test_reconfigure_script_flies_the_whole_mission(tmp_path):
    import json

    report = tmp_path / "REPORT.json"
    assert _script("reconfigure").main([SWARM, "--lockstep", "--report", str(report)]) == 0
    rep = json.loads(report.read_text())
    assert rep["ok"] and rep["steps_done"] == rep["steps_total"] > 0
