"""Zenoh state fan-out on loopback: messages per second and latency (median, 99th percentile).

1. Raw fan-out: a publisher process sends protocol State messages for N units with the SITL's
   QoS (REAL_TIME, express, DROP), at a fixed rate per unit or flat out; a subscriber in this
   process decodes them and measures the one-way latency from the wall time the publisher put
   in each State's ``t`` (same machine, same clock).
2. The real SITL: ``python -m sim_backend`` serving a swarm file at 10x real time; how many
   state batches per wall second reach a subscriber, and the latency of its Clock messages
   (published right after each round of states).

    /work/venv/bin/python bench/sim_fanout.py [--seconds S]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np

from sim_backend import protocol as p
from sim_backend.launch import free_tcp_port, start_server
from sim_backend.probe import Probe
from sim_backend.server import zenoh_config

PUBLISHER = r"""
import sys, time, zenoh
from sim_backend import protocol as p
from sim_backend.server import zenoh_config
port, n, rate, seconds = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
s = zenoh.open(zenoh_config(listen=[f"tcp/127.0.0.1:{port}"]))
pubs = [s.declare_publisher(p.unit_state_key("fan", f"u{k}"), priority=zenoh.Priority.REAL_TIME,
        express=True, congestion_control=zenoh.CongestionControl.DROP) for k in range(n)]
print("READY", flush=True)
sys.stdin.readline()
t_end = time.monotonic() + seconds
period = 1.0 / rate if rate > 0 else 0.0
nxt = time.monotonic()
sent = 0
while time.monotonic() < t_end:
    for k, pub in enumerate(pubs):
        pub.put(p.encode(p.State(f"u{k}", time.time(), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), 1)))
        sent += 1
    if period:
        nxt += period
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
print(sent, flush=True)
time.sleep(0.5)
s.close()
"""


def raw_fanout(n: int, rate: float, seconds: float) -> tuple[int, int, float, float, float]:
    import zenoh

    port = free_tcp_port()
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(port), str(n), str(rate),
                            str(seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert pub.stdout.readline().strip() == "READY"
    lat: list[float] = []
    lock = threading.Lock()

    def cb(sample: object) -> None:
        st = p.decode(sample.payload.to_bytes())
        d = time.time() - st.t
        with lock:
            lat.append(d)

    sess = zenoh.open(zenoh_config(connect=[f"tcp/127.0.0.1:{port}"]))
    sub = sess.declare_subscriber(p.unit_state_key("fan", "*"), cb)
    time.sleep(1.0)  # let the peers meet
    t0 = time.monotonic()
    pub.stdin.write("go\n")
    pub.stdin.flush()
    sent = int(pub.stdout.readline())
    wall = time.monotonic() - t0
    time.sleep(0.3)
    sub.undeclare()
    sess.close()
    pub.wait(timeout=10)
    with lock:
        a = np.array(lat)
    return sent, len(a), len(a) / wall, float(np.median(a)) * 1e3, float(
        np.percentile(a, 99)) * 1e3


def sitl_rate(seconds: float) -> tuple[float, float, float, float]:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    swarm = os.path.join(root, "swarm_configs", "heart_11.yaml")
    sitl = start_server(swarm, ["--speed", "10", "--state-rate", "50"])
    probe = Probe(sitl.endpoint, "heart_11")
    lat: list[float] = []
    import zenoh

    def on_clock(sample: object) -> None:
        c = p.decode(sample.payload.to_bytes())
        lat.append(time.time() - c.wall_time)

    extra = probe.session.declare_subscriber(p.clock_key("heart_11"), on_clock)
    del zenoh
    try:
        probe.wait(lambda c: c.n_batches > 0, what="states")
        n0, t0 = probe.n_batches, time.monotonic()
        lat.clear()
        time.sleep(seconds)
        n1, t1 = probe.n_batches, time.monotonic()
        a = np.array(lat)
        per_s = (n1 - n0) / (t1 - t0)
        return per_s, per_s * 12, float(np.median(a)) * 1e3, float(np.percentile(a, 99)) * 1e3
    finally:
        extra.undeclare()
        probe.close()
        sitl.stop(timeout_s=20.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    print("raw fan-out of State messages (REAL_TIME, express), publisher process -> subscriber")
    print(f"{'units':>6} {'rate/unit':>10} {'sent':>8} {'received':>9} {'msg/s':>9} "
          f"{'p50 ms':>8} {'p99 ms':>8}")
    for n, rate in ((10, 100.0), (100, 100.0), (1000, 10.0), (100, 0.0)):
        sent, got, mps, p50, p99 = raw_fanout(n, rate, args.seconds)
        print(f"{n:>6} {('max' if rate == 0 else f'{rate:g} Hz'):>10} {sent:>8} {got:>9} "
              f"{mps:>9.0f} {p50:>8.2f} {p99:>8.2f}")
    per_s, msgs, p50, p99 = sitl_rate(args.seconds)
    print(f"\nSITL (heart_11, 11 units, --speed 10, 50 states per SITL s): {per_s:.0f} state "
          f"rounds/s reach a subscriber ({msgs:.0f} messages/s: 11 unit states + 1 batch); "
          f"clock latency p50 {p50:.2f} ms, p99 {p99:.2f} ms")


if __name__ == "__main__":
    main()
