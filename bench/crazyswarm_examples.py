"""Run Crazyswarm2's examples with ``transformars run`` and print how they flew.

For each example (tests/data/crazyswarm2_examples) and backend (the SITL in lock-step; cflib
against the emulated Crazyflies at ``--speed``): exit status, wall time, and the largest
error of every check of tests/crazyswarm_judge.py (what the script commands: hovers, go-to
targets, trajectories, landings), m.

CLI: ``python bench/crazyswarm_examples.py [--backends sim cflib] [--speed X]
[--examples NAME ...]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
TESTS = os.path.join(os.path.dirname(HERE), "tests")
sys.path.insert(0, TESTS)

import crazyswarm_judge as J  # noqa: E402 - the tests' judge, one home

CONFIG = {"sim": os.path.join(TESTS, "data", "crazyflies_pair.yaml"),
          "cflib": os.path.join(TESTS, "data", "crazyflies_pair_udp.yaml")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", nargs="+", default=["sim", "cflib"], choices=("sim", "cflib"))
    ap.add_argument("--speed", type=float, default=2.0, help="cflib: SITL speed (default 2)")
    ap.add_argument("--examples", nargs="+", default=list(J.EXAMPLES))
    args = ap.parse_args()
    print(f"{'example':16s} {'backend':7s} {'rc':>3s} {'wall s':>7s} {'worst error m':>14s}")
    worst_all = 0.0
    for backend in args.backends:
        for ex in args.examples:
            with tempfile.TemporaryDirectory() as d:
                log = os.path.join(d, "LOG.csv")
                extra = ["--lockstep"] if backend == "sim" else [
                    "--backend", "cflib", "--speed", "1" if ex == "cmd_full_state"
                    else repr(args.speed)]
                cmd = [sys.executable, "-m", "transformars.cli", "run",
                       os.path.join(J.DATA, f"{ex}.py"), "--crazyflies", CONFIG[backend],
                       "--log", log, *extra]
                w = time.perf_counter()
                proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
                wall = time.perf_counter() - w
                errs = J.judge(log, J.checks_for(ex), tol_m=-1.0,
                               jitter_s=0.0 if backend == "sim" else 0.1)
                worst = max((float(e.rsplit(":", 1)[1].split()[0]) for e in errs
                             if "m off" in e), default=0.0)
                worst_all = max(worst_all, worst)
                print(f"{ex:16s} {backend:7s} {proc.returncode:3d} {wall:7.2f} {worst:14.4f}")
    print(f"worst error over every check: {worst_all:.4f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
