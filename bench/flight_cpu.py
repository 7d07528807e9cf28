"""CPU per lock-step SITL flight through the CLI (the embedded SITL process and the flight side
together).

Flies each swarm file with ``transformars fly FILE --lockstep --physics P`` in a temporary
directory, one flight at a time, and prints per flight the SITL time flown (the last row of
LOG.csv), the wall time and the CPU time (user + sys of the children, which includes the
embedded SITL, from ``resource.getrusage(RUSAGE_CHILDREN)``)::

    python bench/flight_cpu.py [--flights heart_11:point heart_11:rigid ...] [--keep DIR]

A flight is ``NAME:PHYSICS`` with NAME a file in swarm_configs/ (without .yaml) or a path.
``--keep DIR`` copies each flight's LOG.csv and REPORT.json to DIR/NAME_PHYSICS/.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT = ("mission_heart_waypoints:point", "mission_heart_waypoints:rigid",
           "heart_11:point", "heart_11:rigid", "mission_3x3_hover:point")


def swarm_path(name: str) -> str:
    if os.path.exists(name):
        return os.path.abspath(name)
    return os.path.join(ROOT, "swarm_configs", f"{name}.yaml")


def last_time(log_csv: str) -> float:
    """The SITL time of LOG.csv's last row (s)."""
    with open(log_csv, "rb") as f:
        f.seek(0, os.SEEK_END)
        f.seek(max(0, f.tell() - 4096))
        last = f.read().splitlines()[-1]
    return float(last.split(b",")[0])


def fly(name: str, physics: str, extra: list[str], keep: str | None) -> tuple[float, float, float,
                                                                              str]:
    """One flight: (SITL s, wall s, CPU s, the CLI's last line)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["transformars", "fly", swarm_path(name), "--lockstep", "--physics", physics,
               *extra, "--report", "REPORT.json", "--log", "LOG.csv", "--quiet"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        w = time.perf_counter()
        out = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        wall = time.perf_counter() - w
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        log = os.path.join(tmp, "LOG.csv")
        sitl = last_time(log) if os.path.exists(log) else float("nan")
        if keep is not None:
            dst = os.path.join(keep, f"{os.path.basename(name)}_{physics}")
            os.makedirs(dst, exist_ok=True)
            for f in ("LOG.csv", "REPORT.json"):
                if os.path.exists(os.path.join(tmp, f)):
                    shutil.copy(os.path.join(tmp, f), dst)
        lines = (out.stdout + out.stderr).strip().splitlines()
        return sitl, wall, cpu, lines[-1] if lines else f"exit {out.returncode}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", nargs="*", default=list(DEFAULT))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--sim-noise", default="0.002")
    ap.add_argument("--sim-latency", default="0.01")
    ap.add_argument("--keep", default=None, help="copy LOG.csv and REPORT.json under this folder")
    args = ap.parse_args()
    extra = ["--sim-noise", args.sim_noise, "--sim-latency", args.sim_latency,
             "--seed", str(args.seed)]
    print(f"{'flight':<34} {'SITL s':>7} {'wall s':>7} {'CPU s':>7} {'CPU/SITL s':>10}")
    for spec in args.flights:
        name, _, physics = spec.partition(":")
        sitl, wall, cpu, last = fly(name, physics or "point", extra, args.keep)
        print(f"{spec:<34} {sitl:7.1f} {wall:7.1f} {cpu:7.1f} {cpu / sitl:10.3f}  {last[:60]}",
              flush=True)


if __name__ == "__main__":
    main()
