"""How soon the flight side declares the link lost when the SITL dies mid-flight.

The figure tests/test_failsafe.py leaves out (tests assert no wall-clock durations): each trial
starts ``python -m sim_backend SWARM --speed X`` on a free port, runs ``transformars fly SWARM
--connect ENDPOINT`` against it, kills the SITL (SIGKILL) at its first undock event, and reads
the ``silence_s`` of the report's ``link_lost`` event (wall s without a word from the SITL when
the watchdog declared the link lost; its timeout is 0.75 s). Prints one line per trial and the
range.

CLI: ``python bench/failsafe_silence.py [SWARM] [--trials N] [--speed X]``
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def _first_undock(endpoint: str, swarm_key: str, seen: threading.Event) -> object:
    import zenoh

    from flight.backends.zenoh_sim import zenoh_config
    from sim_backend import protocol as P

    session = zenoh.open(zenoh_config(connect=[endpoint]))

    def on_event(sample: object) -> None:
        try:
            msg = P.decode(sample.payload.to_bytes())
        except P.ProtocolError:
            return
        if isinstance(msg, P.Event) and msg.kind == P.EventKind.UNDOCK:
            seen.set()

    session.declare_subscriber(P.events_key(swarm_key), on_event)
    return session


def trial(swarm: str, speed: float) -> float | None:
    """One run; the silence the watchdog measured (s), or None without a link_lost event."""
    from flight.backends.zenoh_sim import start_sitl

    with tempfile.TemporaryDirectory() as tmp, \
            start_sitl(swarm, speed=speed, exit_on_idle_s=None) as sitl:
        report = os.path.join(tmp, "REPORT.json")
        undocked = threading.Event()
        session = _first_undock(sitl.endpoint, sitl.swarm_key, undocked)
        fly = subprocess.Popen([sys.executable, "-m", "transformars.cli", "fly", swarm,
                                "--connect", sitl.endpoint, "--quiet", "--report", report],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            if not undocked.wait(120.0):
                raise RuntimeError("no undock within 120 s")
            sitl.proc.send_signal(signal.SIGKILL)
            fly.wait(60)
        finally:
            if fly.poll() is None:
                fly.kill()
            session.close()
        with open(report) as fh:
            rep = json.load(fh)
    lost = [e for e in rep["events"] if e["kind"] == "link_lost"]
    return float(lost[0]["data"]["silence_s"]) if lost else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?",
                    default=os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml"))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--speed", type=float, default=2.0)
    a = ap.parse_args(argv)
    got = []
    for k in range(a.trials):
        t0 = time.monotonic()
        s = trial(a.swarm, a.speed)
        print(f"trial {k + 1}: link lost after {s if s is None else f'{s:.3f}'} s of silence "
              f"({time.monotonic() - t0:.1f} s wall)")
        if s is not None:
            got.append(s)
    if got:
        print(f"SITL killed mid-flight: lost link declared after {min(got):.2f}-{max(got):.2f} s "
              f"of silence ({len(got)} of {a.trials} trials)")
    return 0 if len(got) == a.trials else 1


if __name__ == "__main__":
    sys.exit(main())
