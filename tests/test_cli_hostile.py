"""The command line's own inputs (issue 18): numeric options checked, output paths checked
before work starts, a closed pipe ends quietly, an internal error is one line and exit 3."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from transformars.cli import main

HEART = str(Path(__file__).parent.parent / "swarm_configs" / "heart_11.yaml")
SMALL = str(Path(__file__).parent.parent / "swarm_configs" / "3x2_fault_pos3.yaml")


@pytest.mark.parametrize("argv", [
    ["plan", SMALL, "--c1", "nan"], ["plan", SMALL, "--c2", "inf"],
    ["plan", SMALL, "--min-cm", "-1"],
    ["trajectories", SMALL, "--out", "x", "--dwell", "-1"],
    ["trajectories", SMALL, "--out", "x", "--dwell", "nan"],
    ["trajectories", SMALL, "--out", "x", "--contact-factor", "0"],
    ["trajectories", SMALL, "--out", "x", "--contact-factor", "nan"],
    ["validate", SMALL, "--rate", "0"], ["validate", SMALL, "--rate", "nan"],
    ["validate", SMALL, "--rate", "-5"], ["validate", SMALL, "--memory-bytes", "0"],
    ["sim", SMALL, "--dt", "0"], ["sim", SMALL, "--state-rate", "nan"],
    ["sim", SMALL, "--latency", "inf"], ["sim", SMALL, "--duration", "-1"],
])
def test_a_numeric_option_out_of_range_is_a_usage_error(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument" in err and "Traceback" not in err


def test_output_paths_are_checked_before_any_work(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert main(["plan", SMALL, "--json", str(tmp_path)]) == 2
    assert "--json: is a directory" in capsys.readouterr().err
    assert main(["plan", SMALL, "--json", str(tmp_path / "no" / "p.json")]) == 2
    assert main(["trajectories", SMALL, "--out", str(tmp_path / "file")]) == 2
    assert "--out: exists and is not a folder" in capsys.readouterr().err
    assert main(["validate", SMALL, "--plot", str(tmp_path)]) == 2


def test_target_spec_free_is_held_to_the_free_limit(tmp_path, capsys):
    rows = "".join(f"  - {{id: u{k}, cell: [{k % 10}, {k // 10}]}}\n" for k in range(31))
    (tmp_path / "s.yaml").write_text("unit_type: mars_quad\nunits:\n" + rows)
    assert main(["target", str(tmp_path / "s.yaml"), "--spec", "free"]) == 2
    assert "--spec: target free" in capsys.readouterr().err


@pytest.mark.integration
def test_a_closed_pipe_ends_quietly():
    # `transformars plan heart | head -c 10`: the reader goes away after a few bytes
    p = subprocess.Popen([sys.executable, "-m", "transformars.cli", "plan", HEART],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(10)
    p.stdout.close()
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert p.returncode in (0, 141)


def test_an_internal_error_is_one_line_a_traceback_file_and_exit_3(tmp_path, monkeypatch,
                                                                   capsys):
    import transformars.cli_cm as cli_cm

    def boom(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(cli_cm, "run", boom)
    monkeypatch.setenv("TRANSFORMARS_CRASH_DIR", str(tmp_path))
    assert main(["cm", SMALL]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error in 'transformars cm' on " + SMALL in err
    files = list(tmp_path.glob("transformars-cm-*.txt"))
    assert len(files) == 1 and str(files[0]) in err
    assert "ZeroDivisionError: a bug" in files[0].read_text()


@pytest.mark.parametrize("opt", [["--tracking-bound", "nan"], ["--tracking-bound", "0"],
                                 ["--speed", "-1"], ["--connect-timeout", "inf"],
                                 ["--sim-noise", "-0.1"], ["--sim-latency", "nan"],
                                 ["--seed", "-3"]])
def test_fly_refuses_an_option_out_of_range_before_flying(opt, capsys):
    assert main(["fly", SMALL, "--quiet", *opt]) == 2
    assert f"{opt[0]}: must" in capsys.readouterr().err


def test_fly_refuses_a_report_path_that_is_a_folder_before_flying(tmp_path, capsys):
    assert main(["fly", SMALL, "--quiet", "--report", str(tmp_path)]) == 2
    assert "--report: is a directory" in capsys.readouterr().err


@pytest.mark.parametrize("argv, option", [
    (["sim", SMALL, "--connect", "bogus://x"], "--connect"),
    (["sim", SMALL, "--listen", "tcp/"], "--listen"),
    (["sim", SMALL, "--zenoh-config", "/nonexistent.json5"], "--zenoh-config"),
    (["fly", SMALL, "--quiet", "--connect", "bogus://"], "--connect"),
    (["fly", SMALL, "--quiet", "--zenoh-config", "/nonexistent.json5"], "--zenoh-config"),
])
def test_a_malformed_endpoint_or_missing_zenoh_config_is_bad_input(argv, option, capsys):
    assert main(argv) == 2
    assert f": {option}: " in capsys.readouterr().err
