"""The foundation CLI: cm and target, their JSON, their errors, and a fast start."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from transformars.cli import main

SWARM = textwrap.dedent("""\
    name: three by two
    unit_type: mars_quad
    units:
      - {id: a, cell: [0, 0], fault: unit}
      - {id: b, cell: [1, 0]}
      - {id: c, cell: [2, 0]}
      - {id: d, cell: [0, 1]}
      - {id: e, cell: [1, 1]}
      - {id: f, cell: [2, 1]}
    """)


def cli(*args: str) -> subprocess.CompletedProcess:
    """``transformars ARGS`` through its entry function in this process (what the console
    script calls): its exit status and what it printed. The help and the imports of a fresh
    process are checked with real processes below."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's --help and usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return subprocess.CompletedProcess(["transformars", *args], code, out.getvalue(),
                                       err.getvalue())


def cli_process(*args: str) -> subprocess.CompletedProcess:
    """``python -m transformars.cli ARGS`` as a process of its own."""
    return subprocess.run([sys.executable, "-m", "transformars.cli", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def swarm_file(tmp_path: Path) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(SWARM)
    return p


def test_cm_json_reports_the_whole_assembly_and_its_pieces(swarm_file):
    r = cli("cm", str(swarm_file), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["cm"] == pytest.approx(3.4264, abs=1e-4)
    assert doc["subassemblies"] == [{"units": list("abcdef"), "cm": doc["cm"]}]


def test_cm_of_a_healthy_assembly_is_reported_too(tmp_path):
    healthy = tmp_path / "healthy.yaml"
    healthy.write_text(SWARM.replace(", fault: unit", ""))
    doc = json.loads(cli("cm", str(healthy), "--json").stdout)
    assert doc["cm"] == pytest.approx(5.4120, abs=1e-4)


def test_target_json_moves_the_dead_unit_off_its_corner_only_if_it_helps(swarm_file):
    r = cli("target", str(swarm_file), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc) >= {"cm", "cells"}
    assert sorted(map(tuple, doc["cells"].values())) == sorted(
        (i, j) for i in range(3) for j in range(2))
    assert doc["cm"] >= 3.4264 - 1e-4  # never worse than staying
    again = json.loads(cli("target", str(swarm_file), "--json").stdout)
    assert again == doc


def test_swarm_file_error_exits_2_with_file_line_and_field(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(SWARM.replace("{id: c, cell: [2, 0]}", "{id: c, cell: [2, zero]}"))
    r = cli("cm", str(p))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert f"{p}:6" in r.stderr and "units[2].cell" in r.stderr


def test_missing_file_is_a_clear_error(tmp_path):
    r = cli("cm", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "nope.yaml" in r.stderr


@pytest.mark.integration
def test_help_lists_every_option():
    r = cli_process("--help")
    assert r.returncode == 0 and "cm" in r.stdout and "target" in r.stdout
    r = cli_process("target", "--help")
    assert "--json" in r.stdout and "--spec" in r.stdout


@pytest.mark.integration
def test_cm_does_not_import_the_radio_or_plot_stacks(swarm_file):
    code = ("import sys; from transformars.cli import main; "
            f"main(['cm', {str(swarm_file)!r}, '--json']); "
            "print([m for m in ('zenoh', 'cflib', 'pymavlink', 'matplotlib', 'ruckig') "
            "if m in sys.modules])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"
