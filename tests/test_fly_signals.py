"""SIGINT, SIGTERM and SIGKILL during ``fly`` (issue 18): the units hold and land, REPORT.json
and LOG.csv are written and the exit status is 130; a killed process leaves a parseable log.

Each test waits (hang guards only) until the streamed LOG.csv shows the swarm in the air,
then signals the process; nothing depends on how fast the machine is.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flight.log import read_log

pytestmark = pytest.mark.integration  # every test here starts processes

SWARM = str(Path(__file__).parent.parent / "swarm_configs" / "3x2_fault_pos3.yaml")


def _airborne(log: Path) -> bool:
    if not log.exists():
        return False
    rows = read_log(log)
    return bool(rows) and max(r["z"] for r in rows) > 0.8


def _fly_until_airborne(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, Path, Path]:
    report, log = tmp_path / "REPORT.json", tmp_path / "LOG.csv"
    proc = subprocess.Popen([sys.executable, "-m", "transformars.cli", "fly", SWARM, "--quiet",
                             "--report", str(report), "--log", str(log), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 180  # hang guard
    while not _airborne(log):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the swarm never took off"
        time.sleep(0.2)
    return proc, report, log


# Ctrl-C on the default path (in-flight recovery on), SIGTERM with --no-recover: one driver,
# two policies, the same interrupt
@pytest.mark.parametrize("sig, policy", [(signal.SIGINT, ()), (signal.SIGTERM, ("--no-recover",))],
                         ids=["SIGINT-default", "SIGTERM-no-recover"])
def test_a_signal_during_fly_lands_the_units_and_writes_both_files(tmp_path, sig, policy):
    proc, report, log = _fly_until_airborne(tmp_path, *policy, "--lockstep")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=180)  # hang guard
    assert proc.returncode == 130, err
    rep = json.loads(report.read_text())
    assert rep["outcome"] == "failsafe" and "interrupted by" in rep["reason"], rep["reason"]
    assert all(p[2] < 0.1 for p in rep["final"].values()), rep["final"]  # every unit down
    rows = read_log(log)
    assert rows and min(r["z"] for r in rows[-6:]) < 0.1
    assert "Traceback" not in err


def test_kill_9_leaves_a_parseable_log(tmp_path):
    proc, _, log = _fly_until_airborne(tmp_path, "--no-recover")
    n = len(read_log(log))
    proc.kill()
    proc.communicate(timeout=60)
    rows = read_log(log)
    assert len(rows) >= n > 0
    assert set(rows[0]) == {"t", "unit", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw"}
