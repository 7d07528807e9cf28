"""Fly one scenario through the three backends from the command line and print the figures.

Runs, one after the other, the real command lines (subprocesses):

* ``transformars fly SWARM --backend sim``                  (embedded SITL over Zenoh)
* ``transformars sim SWARM_UDP --crtp --crtp-base-port B`` and
  ``transformars fly SWARM_UDP --backend cflib --no-sim``   (cflib over udp://)
* ``transformars sim SWARM --mavlink --mavlink-base-port B`` and
  ``transformars fly SWARM_MAV --backend mavlink --no-sim`` (pymavlink over UDP)

(``--embedded``: ``fly SWARM --backend cflib|mavlink`` alone, which starts the SITL and its
endpoints itself), then prints per run the exit status, target error, largest tracking error,
flight and wall time, and the largest pairwise distance between the runs' final positions.
Exit 0 when every run is ok and the runs agree within ``--tolerance`` (2 cm).

CLI: ``python bench/backends_e2e.py [SWARM] [--embedded] [--crtp-latency S]
[--mavlink-loss P] [--mavlink-latency S] [--tolerance M]``
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from sim_backend.launch import ChildProcess, start_child  # noqa: E402
from sim_backend.ready import SitlKind  # noqa: E402


def _cmd() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "transformars")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "transformars.cli"]


def _with_uris(src: str, fmt: str, base: int, dst: str) -> str:
    import yaml

    with open(src) as fh:
        doc = yaml.safe_load(fh)
    for k, u in enumerate(doc["units"]):
        u["uri"] = fmt.format(base + k)
    with open(dst, "w") as fh:
        yaml.safe_dump(doc, fh, sort_keys=False)
    return dst


def _server(args: list[str], ready: tuple[SitlKind, ...]) -> ChildProcess:
    """``transformars sim ARGS`` as a child process, once it printed the ``ready`` lines."""
    return start_child([*_cmd(), "sim", *args], ready, timeout_s=90.0)


def _fly(swarm: str, backend: str, report: str, *extra: str) -> dict:
    w = time.perf_counter()
    r = subprocess.run([*_cmd(), "fly", swarm, "--backend", backend, "--report", report,
                        "--quiet", *extra], capture_output=True, text=True)
    wall = time.perf_counter() - w
    try:
        with open(report) as fh:
            rep = json.load(fh)
    except OSError:
        rep = {"ok": False, "reason": (r.stderr or r.stdout).strip()[-300:], "final": {}}
    rep.update(_exit=r.returncode, _wall=wall)
    return rep


def main() -> int:
    """Fly the three runs; the exit status says whether they agree."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?",
                    default=os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml"))
    ap.add_argument("--embedded", action="store_true",
                    help="let fly start the SITL and endpoints itself")
    ap.add_argument("--crtp-latency", type=float, default=0.0)
    ap.add_argument("--mavlink-loss", type=float, default=0.0)
    ap.add_argument("--mavlink-latency", type=float, default=0.0)
    ap.add_argument("--tolerance", type=float, default=0.02)
    a = ap.parse_args()

    import numpy as np

    from sim_backend.launch import free_tcp_port, free_udp_ports
    from transformars.swarmfile import load_swarm

    n = len(load_swarm(a.swarm).units)
    tmp = tempfile.mkdtemp(prefix="backends_e2e_")
    runs = {"sim": _fly(a.swarm, "sim", os.path.join(tmp, "sim.json"))}
    if a.embedded:
        runs["cflib"] = _fly(a.swarm, "cflib", os.path.join(tmp, "cflib.json"))
        runs["mavlink"] = _fly(a.swarm, "mavlink", os.path.join(tmp, "mavlink.json"))
    else:
        base = free_udp_ports(n, broadcast=True)
        udp = _with_uris(a.swarm, "udp://127.0.0.1:{}", base, os.path.join(tmp, "udp.yaml"))
        srv = _server([udp, "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--crtp",
                       "--crtp-base-port", str(base), "--crtp-latency", str(a.crtp_latency)],
                      (SitlKind.SERVER, SitlKind.CRTP))
        try:
            runs["cflib"] = _fly(udp, "cflib", os.path.join(tmp, "cflib.json"), "--no-sim")
        finally:
            srv.stop(timeout_s=20.0)
        base = free_udp_ports(n)
        mav = _with_uris(a.swarm, "udpout:127.0.0.1:{}", base, os.path.join(tmp, "mav.yaml"))
        srv = _server([a.swarm, "--listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--mavlink",
                       "--mavlink-base-port", str(base), "--mavlink-loss", str(a.mavlink_loss),
                       "--mavlink-latency", str(a.mavlink_latency)],
                      (SitlKind.SERVER, SitlKind.MAVLINK))
        try:
            runs["mavlink"] = _fly(mav, "mavlink", os.path.join(tmp, "mavlink.json"),
                                   "--no-sim")
        finally:
            srv.stop(timeout_s=20.0)

    print("| backend | exit | ok | target error m | max tracking error m | flight s | wall s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, r in runs.items():
        te = r.get("target_error")
        print(f"| {name} | {r['_exit']} | {r.get('ok')} | "
              f"{'-' if te is None else f'{te:.4f}'} | "
              f"{r.get('max_tracking_error', float('nan')):.3f} | "
              f"{r.get('duration', float('nan')):.1f} | {r['_wall']:.1f} |")
        bad = [e for e in r.get("events", ()) if e["kind"] not in ("dock", "undock", "landed")]
        for e in bad[:5]:
            print(f"    {e['kind']}: {e['detail']}")
        if not r.get("ok"):
            print(f"    {r.get('reason')}")
    ok = all(r.get("ok") for r in runs.values())
    for x, y in itertools.combinations(runs, 2):
        fx, fy = runs[x]["final"], runs[y]["final"]
        if not fx or set(fx) != set(fy):
            ok = False
            continue
        d = max(float(np.linalg.norm(np.subtract(fx[u], fy[u]))) for u in fx)
        print(f"largest distance between the final positions, {x} / {y}: {d:.6f} m")
        ok = ok and d <= a.tolerance
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
