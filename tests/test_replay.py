"""transformars replay: a shipped scenario's plan and a flight log rendered to GIF and HTML."""

from __future__ import annotations

import base64
import io
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from conftest import ROTOR_FAULT_FLIGHT  # noqa: E402
from PIL import Image  # noqa: E402  (matplotlib brings Pillow)

from flight.replay import frame_at, frame_times, load_track, touching_pieces  # noqa: E402
from transformars.cli import main  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "swarm_configs"
SPEED = 8.0  # flight s per video s: 1.25 frames per flight second (33 of the 25 s plan)


@pytest.fixture(scope="module")
def plan_json(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "plan.json"
    assert main(["plan", str(CONFIGS / "3x2_two_faults.yaml"), "--json", str(out)]) == 0
    return out


def _moved_pixels(a: Image.Image, b: Image.Image) -> float:
    """Share of the axes area (below the title lines) whose colour differs."""
    x = np.asarray(a.convert("RGB"), dtype=int)[80:]
    y = np.asarray(b.convert("RGB"), dtype=int)[80:]
    return float(np.mean(np.abs(x - y).sum(axis=-1) > 30))


def test_gif_of_a_shipped_plan(plan_json, tmp_path):
    out = tmp_path / "plan.gif"
    assert main(["replay", str(plan_json), "--out", str(out), "--speed", str(SPEED)]) == 0
    track = load_track(plan_json)
    n = len(frame_times(track, fps=10.0, speed=SPEED))
    # at least fps / speed frames per flight second, the end included
    assert n >= (track.t1 - track.t0) * 10.0 / SPEED
    im = Image.open(out)
    assert im.n_frames == n and n > 30
    assert im.size == (640, 480)
    im.seek(0)
    first = im.convert("RGB")
    im.seek(n - 1)
    last = im.convert("RGB")
    # the units landed at other cells than they took off from: the picture changed, and the
    # data says so too (u3 and the others swap cells in this plan)
    assert _moved_pixels(first, last) > 0.002
    f0, f1 = frame_at(track, track.t0), frame_at(track, track.t1)
    assert np.max(np.linalg.norm(f1.positions - f0.positions, axis=1)) > 0.5
    # the dead units are marked dead for the whole flight; both pieces' CM is shown
    assert f0.faults["u1"] == "unit" and f0.faults["u5"] == "unit"
    assert len(f0.pieces) == 1 and f0.pieces[0].cm > 0


def _html_frames(path: Path) -> list[Image.Image]:
    text = path.read_text()
    body = text[text.index("const frames = ["):]
    frames = re.findall(r'^"data:image/png;base64,([^"]+)"', body, re.M)
    return [Image.open(io.BytesIO(base64.b64decode(f))) for f in frames]


def test_html_of_a_trajectory_folder_is_self_contained(plan_json, tmp_path):
    traj = tmp_path / "traj"
    assert main(["trajectories", str(plan_json), "--out", str(traj)]) == 0
    out = tmp_path / "replay.html"
    assert main(["replay", str(traj), "--out", str(out), "--speed", str(SPEED),
                 "--size", "800x600"]) == 0
    frames = _html_frames(out)
    track = load_track(traj)
    assert len(frames) == len(frame_times(track, fps=10.0, speed=SPEED)) > 30
    assert all(f.size == (800, 600) for f in (frames[0], frames[-1]))
    assert _moved_pixels(frames[0], frames[-1]) > 0.002
    # nothing is fetched from elsewhere: no script or image source outside the page
    assert not re.search(r'src="(https?:)?//', out.read_text())


def test_3d_view_renders(plan_json, tmp_path):
    out = tmp_path / "plan3d.gif"
    assert main(["replay", str(plan_json), "--out", str(out), "--speed", "20", "--3d"]) == 0
    im = Image.open(out)
    assert im.size == (640, 480) and im.n_frames > 3


def test_the_pieces_of_a_step_and_their_cms(plan_json):
    track = load_track(plan_json)
    step = next(p for p in track.phases if p[2].startswith("step 1"))
    t = 0.5 * (step[0] + step[1])
    f = frame_at(track, t)
    # halfway through step 1 its group flies apart: the pieces are the manifest's bodies then,
    # the moving group one of them, each with the CM of its cells under the declared faults
    bodies = next(b for t0, t1, b in track.bodies if t0 <= t < t1)
    order = {u: k for k, u in enumerate(track.ids)}
    assert sorted(p.units for p in f.pieces) == sorted(
        tuple(sorted(b, key=order.get)) for b in bodies)
    moving = tuple(sorted(step[2].split("(")[1].rstrip(")").split(", "), key=order.get))
    assert moving in {p.units for p in f.pieces} and len(f.pieces) >= 2
    assert all(np.isfinite(p.cm) for p in f.pieces)
    assert "step 1 of" in f.label


def test_touching_pieces():
    w = 0.53
    pos = np.array([[0, 0, 1], [w, 0, 1], [w, w + 0.005, 1], [3 * w, 0, 1], [0, 0, 1.2]])
    assert touching_pieces(pos, w) == [[0, 1, 2], [3], [4]]


@pytest.mark.integration
@ROTOR_FAULT_FLIGHT
def test_a_flight_log_with_its_report(tmp_path, rotor_fault_flight):
    """A lock-step flight's LOG.csv and REPORT.json: the rotor fault in flight appears at its
    time, the pieces follow the docking, the page renders."""
    flown = rotor_fault_flight  # `fly mission_3x2_rotor_fault.yaml --lockstep --log --report`
    swarm, log, report = flown.swarm, flown.log, flown.report
    assert flown.proc.returncode == 0, flown.proc.stderr
    track = load_track(log, swarm=swarm, report=report)
    assert frame_at(track, 23.0).faults["u1"] == "none"
    assert frame_at(track, 25.0).faults["u1"] == (0,)
    assert frame_at(track, 25.0).faults["u3"] == "unit"
    # on the ground before take-off: one piece of six
    assert len(frame_at(track, track.t0).pieces) == 1
    out = tmp_path / "log.html"
    assert main(["replay", str(log), "--swarm", str(swarm), "--report", str(report),
                 "--out", str(out), "--speed", "16"]) == 0
    frames = _html_frames(out)
    assert len(frames) == len(frame_times(track, fps=10.0, speed=16.0))
    assert _moved_pixels(frames[0], frames[-1]) > 0.002


def test_errors_are_one_line(tmp_path, capsys, plan_json):
    log = tmp_path / "LOG.csv"
    log.write_text("t,unit,x,y,z,vx,vy,vz\n0,u1,0,0,0,0,0,0\n")
    assert main(["replay", str(log), "--out", str(tmp_path / "x.gif")]) == 2
    assert "--swarm" in capsys.readouterr().err
    assert main(["replay", str(plan_json), "--out", str(tmp_path / "x.avi")]) == 1
    assert ".gif" in capsys.readouterr().err


def test_mp4_needs_ffmpeg_and_says_so(plan_json, tmp_path, capsys):
    import shutil

    out = tmp_path / "plan.mp4"
    status = main(["replay", str(plan_json), "--out", str(out), "--speed", "20"])
    if shutil.which("ffmpeg") is None:
        assert status == 1 and not out.exists()
        assert "needs ffmpeg on the PATH" in capsys.readouterr().err
    else:
        assert status == 0 and out.stat().st_size > 0
