"""The live view (fly --view, sim --view) in headless Chromium, and the MCAP recording."""

from __future__ import annotations

import base64
import io
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason='the live view needs the view extra: pip install ".[view]"')
pytest.importorskip("mcap", reason='recording needs the view extra: pip install ".[view]"')

from conftest import ROTOR_FAULT_FLIGHT  # noqa: E402

from sim_backend.launch import free_tcp_port  # noqa: E402

pytestmark = pytest.mark.integration  # every test here starts processes

CONFIGS = Path(__file__).resolve().parents[1] / "swarm_configs"
SWARM = CONFIGS / "mission_3x2_rotor_fault.yaml"
HANG_S = 300.0  # hang guard: a lock-step flight of this mission takes about 5-15 s wall
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync")


class _Lines:
    """A child process's stdout lines, read on a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue = queue.Queue()
        self.all: list[str] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            self.q.put(line)
        self.q.put(None)

    def wait_for(self, prefix: str, timeout: float = HANG_S) -> str:
        while True:
            line = self.q.get(timeout=timeout)
            if line is None:
                raise AssertionError(f"no line starting {prefix!r}: {''.join(self.all)}")
            self.all.append(line)
            if line.startswith(prefix):
                return line.strip()
            if line.startswith(("FAILED", "error:")):
                raise AssertionError(f"waiting for {prefix!r}: {''.join(self.all)}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _bluish(png: bytes) -> int:
    """Pixels of the units' blues (boxes and rotors); the page's white, greys and text are not."""
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    r, b = a[..., 0], a[..., 2]
    return int(np.sum((b - r > 40) & (b > 120)))


class _Chromium:
    """Headless Chromium driven over its DevTools protocol (websockets, a viser dependency)."""

    def __init__(self, profile: Path) -> None:
        from websockets.sync.client import connect

        self.proc = subprocess.Popen(
            [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--window-size=1024,768",
             "--remote-debugging-port=0", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = profile / "DevToolsActivePort"
        _wait(lambda: port_file.exists() and port_file.read_text().strip(), "Chromium")
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as r:
            page = next(t for t in json.load(r) if t["type"] == "page")
        self.ws = connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=30)
        self.n = 0

    def call(self, method: str, **params) -> dict:
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=HANG_S))
            if msg.get("id") == self.n:
                return msg.get("result", {})

    def text(self) -> str:
        r = self.call("Runtime.evaluate", expression="document.body ? document.body.innerText"
                      " : ''")
        return r.get("result", {}).get("value", "")

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        self.ws.close()
        self.proc.terminate()
        self.proc.wait(timeout=30)


def _wait(cond, what: str, timeout: float = HANG_S) -> object:
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get "
                    "install chromium); the live view's browser test is skipped")
def test_fly_view_in_headless_chromium_shows_the_units(tmp_path):
    pytest.importorskip("websockets")
    proc = subprocess.Popen(
        [sys.executable, "-m", "transformars.cli", "fly", str(SWARM), "--lockstep", "--quiet",
         "--view", "--view-hold", str(HANG_S)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    browser = None
    shot = tmp_path / "view.png"
    try:
        out = _Lines(proc)
        url = out.wait_for("VIEW ").split()[1]
        assert url.startswith("http://127.0.0.1:")
        # the lock-step flight ends in a known state: the page then shows the landed units
        # (the browser starts after the flight: its software WebGL would take the CPU from it)
        verdict = out.wait_for("OK: ")
        flight_s = float(re.search(r"flight (\d+\.\d) s", verdict).group(1))
        out.wait_for("the view stays open")
        browser = _Chromium(tmp_path / "chromium-profile")
        browser.call("Page.navigate", url=url)
        # the panel shows the simulated clock and the events the SITL published
        text = _wait(lambda: (lambda t: t if "landed" in t else "")(browser.text()),
                     "the clock and the events in the page")
        clock = re.search(r"SITL clock t = (\d+\.\d\d) s", " ".join(text.split()))
        assert clock, text
        # the last state the SITL published: the end of the flight (0.1 s: the verdict's
        # rounding; the SITL stops with the last tick)
        assert abs(float(clock.group(1)) - flight_s) <= 0.1, (clock.group(0), verdict)
        assert "lock-step" in text
        # six units of four rotors in blue, seen from above at an angle: thousands of pixels
        # once the scene has faded in (a blank or failed page has none, and no unit is drawn
        # before its first state arrived)
        png = _wait(lambda: (lambda b: b if _bluish(b) > 2000 else None)(browser.screenshot()),
                    "the units in the screenshot")
        shot.write_bytes(png)
    finally:
        if browser is not None:
            browser.close()
        _stop(proc)
    if os.environ.get("TRANSFORMARS_KEEP_SCREENSHOT"):
        shutil.copy(shot, os.environ["TRANSFORMARS_KEEP_SCREENSHOT"])


def test_sim_view_serves_its_page(tmp_path):
    port = free_tcp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_backend", str(SWARM), "--listen",
         f"tcp/127.0.0.1:{port}", "--view", "--duration", str(HANG_S)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=tmp_path)
    try:
        out = _Lines(proc)
        url = out.wait_for("VIEW ").split()[1]
        out.wait_for("READY transformars-sim")
        with urllib.request.urlopen(url, timeout=30) as resp:
            page = resp.read().decode()
        assert resp.status == 200 and "<html" in page.lower()
    finally:
        _stop(proc)


@ROTOR_FAULT_FLIGHT
def test_fly_record_writes_an_mcap_with_states_setpoints_events_and_cms(rotor_fault_flight):
    from mcap.reader import make_reader

    # `fly mission_3x2_rotor_fault.yaml --lockstep --quiet --record flight.mcap` (with --log
    # and --report, which tests/test_replay.py reads)
    rec = rotor_fault_flight.record
    r = rotor_fault_flight.proc
    assert r.returncode == 0, r.stderr
    topics: dict[str, list] = {}
    with open(rec, "rb") as fh:
        reader = make_reader(fh)
        schemas = {c.topic: reader.get_summary().schemas[c.schema_id].name
                   for c in reader.get_summary().channels.values()}
        for _, ch, msg in reader.iter_messages():
            topics.setdefault(ch.topic, []).append((msg.log_time, json.loads(msg.data)))
    assert set(topics) == {"/states", "/setpoints", "/events", "/cm", "/scene"}
    assert schemas["/scene"] == "foxglove.SceneUpdate"
    states = topics["/states"]
    # the SITL publishes 50 states per SITL second; the mission flies about 64 s
    assert len(states) > 50 * 30
    times = [t for t, _ in states]
    assert times == sorted(times)  # log time is the SITL clock
    assert {u["unit"] for u in states[0][1]["units"]} == {f"u{k}" for k in range(1, 7)}
    # the flight side's trajectories, mirrored: setpoints in the air
    assert any(max((p[2] for p in d["setpoints"].values()), default=0) > 0.5
               for _, d in topics["/setpoints"])
    faults = [d for _, d in topics["/events"] if d["kind"] == "fault"]
    assert any(d["units"] == ["u1"] and d["failed_rotors"] == [0] for d in faults)
    assert {"dock", "undock"} <= {d["kind"] for _, d in topics["/events"]}
    cms = [d["min_faulty_cm"] for _, d in topics["/cm"] if d["min_faulty_cm"] is not None]
    assert cms and min(cms) > 0
    scene = topics["/scene"][-1][1]["entities"][0]
    assert len(scene["cubes"]) == 6
