"""MAVLink setpoint rate sustained for 9 and 50 units (issue 6).

Three processes on loopback, as in a real deployment: the SITL (``python -m sim_backend``),
its MAVLink endpoints (``python -m sim_backend.mavlink --stats``) and this process with the
pymavlink transport. The units take off, then every unit holds in offboard while the
transport's one streaming thread sends SET_POSITION_TARGET_LOCAL_NED to all of them for
``--window`` s. Printed per run: the rate the streaming thread sustained per unit (Hz), the
total messages per second and the fraction the endpoints received and flew. First, the time
from freezing the endpoints process (SIGSTOP) to the transport's ``link_lost`` event.

    /work/venv/bin/python bench/mavlink_rate.py [--units 9 50] [--rates 50 100] [--window 5]
        [--loss-trials 3]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

from sim_backend.launch import free_udp_ports, start_endpoints, start_server
from sim_backend.ready import SitlKind


def grid_swarm(n: int, path: str) -> None:
    """Write an n-unit MARS-quad grid swarm file (rows of 10)."""
    cols = min(n, 10)
    lines = [f"name: mav_bench_{n}", "unit_type: mars_quad", "origin: [0.0, 0.0, 0.0]",
             "units:"]
    for k in range(n):
        lines.append(f"  - {{id: u{k + 1}, cell: [{k % cols}, {k // cols}], fault: none}}")
    lines += ["target: same_shape", "flight: {altitude: 0.5}"]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def run(n: int, rate: float, window: float) -> dict:
    """One measurement; returns the figures."""
    from flight.backends.mavlink_backend import create_transport
    from transformars.swarmfile import load_swarm

    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, f"grid{n}.yaml")
    grid_swarm(n, path)
    sitl = start_server(path)
    bridge = None
    try:
        base = free_udp_ports(n)
        bridge = start_endpoints(SitlKind.MAVLINK, path, sitl.endpoint, base, ["--stats"])
        swarm = load_swarm(path)
        tr = create_transport(swarm, base_port=base, setpoint_hz=rate)
        w0 = time.perf_counter()
        tr.connect(timeout_s=30)
        connect_s = time.perf_counter() - w0
        ids = list(tr.unit_ids)
        tr.arm(ids)
        tr.takeoff(ids, 0.5, 1.0)
        tr.wait_until(tr.time() + 1.5)
        tr.stop(ids)  # offboard hold: every unit streamed from now on
        tr.wait_until(tr.time() + 0.5)
        s0, k0, t0 = sum(tr.setpoints_sent().values()), tr.stream_ticks, time.perf_counter()
        tr.wait_until(tr.time() + window)
        s1, k1, t1 = sum(tr.setpoints_sent().values()), tr.stream_ticks, time.perf_counter()
        lost = tr.lost_units()
        try:
            tr.land(ids, 0.0, 1.0)  # streaming stops here
            landing = "ok"
        except Exception as exc:  # noqa: BLE001 - reported, the SITL lands them on its own
            landing = f"refused: {exc}"
        total_sent = sum(tr.setpoints_sent().values())
        tr.close()
        bridge.stop(timeout_s=10.0)
        stats = json.loads(bridge.output_lines()[-1])
        got = sum(s["setpoints"] for s in stats.values())
        flown = sum(s["setpoints_flown"] for s in stats.values())
        per_unit = (s1 - s0) / (t1 - t0) / n
        return {
            "units": n, "target_hz": rate, "connect_s": round(connect_s, 3),
            "stream_hz_per_unit": round(per_unit, 1),
            "ticks_hz": round((k1 - k0) / (t1 - t0), 1),
            "messages_per_s": round((s1 - s0) / (t1 - t0), 0),
            "received_fraction": round(got / max(total_sent, 1), 4),
            "flown_fraction": round(flown / max(total_sent, 1), 4),
            "lost_units": list(lost), "landing": landing,
        }
    finally:
        for p in (bridge, sitl):
            if p is not None:
                p.stop(timeout_s=10.0)


def link_loss_latency(n: int = 9, trials: int = 3) -> list[float]:
    """Wall seconds from freezing the endpoints process (SIGSTOP: every vehicle silent) to
    the transport's ``link_lost`` event, per trial."""
    import signal

    from flight.backends.mavlink_backend import create_transport
    from flight.transport import EventKind
    from transformars.swarmfile import load_swarm

    tmp = tempfile.mkdtemp()
    path = os.path.join(tmp, f"grid{n}.yaml")
    grid_swarm(n, path)
    out = []
    for _ in range(trials):
        sitl = start_server(path)
        bridge = None
        try:
            base = free_udp_ports(n)
            bridge = start_endpoints(SitlKind.MAVLINK, path, sitl.endpoint, base)
            tr = create_transport(load_swarm(path), base_port=base)
            tr.connect(timeout_s=30)
            tr.wait_until(tr.time() + 1.0)
            tr.poll_events()
            w0 = time.perf_counter()
            bridge.proc.send_signal(signal.SIGSTOP)
            seen = None
            while seen is None and time.perf_counter() - w0 < 5.0:
                if any(e.kind is EventKind.LINK_LOST for e in tr.poll_events()):
                    seen = time.perf_counter() - w0
                time.sleep(0.005)
            out.append(float("nan") if seen is None else seen)
            bridge.proc.send_signal(signal.SIGCONT)
            tr.close()
        finally:
            for p in (bridge, sitl):
                if p is not None:
                    if p.alive():
                        p.proc.send_signal(signal.SIGCONT)
                    p.stop(timeout_s=10.0)
    return out


def main() -> None:
    """Parse the options and print one line per run."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--units", type=int, nargs="+", default=[9, 50])
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0])
    ap.add_argument("--window", type=float, default=5.0)
    ap.add_argument("--loss-trials", type=int, default=3,
                    help="link-loss detection trials (0: skip)")
    a = ap.parse_args()
    print(f"# {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}")
    if a.loss_trials:
        lat = link_loss_latency(9, a.loss_trials)
        print(f"link loss (endpoints frozen with SIGSTOP) reported after "
              f"{', '.join(f'{x:.3f}' for x in lat)} s of wall clock (link timeout 0.5 s)",
              flush=True)
    for n in a.units:
        for r in a.rates:
            res = run(n, r, a.window)
            print(f"{n:3d} units at {r:5.1f} Hz: streamed {res['stream_hz_per_unit']:6.1f} Hz "
                  f"per unit ({res['messages_per_s']:.0f} setpoints/s, stream loop "
                  f"{res['ticks_hz']:.1f} Hz), endpoints received "
                  f"{100 * res['received_fraction']:.1f} % and flew "
                  f"{100 * res['flown_fraction']:.1f} %; connect {res['connect_s']:.2f} s; "
                  f"lost units: {res['lost_units'] or 'none'}; landing {res['landing']}",
                  flush=True)


if __name__ == "__main__":
    main()
