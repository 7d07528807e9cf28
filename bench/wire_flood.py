"""A garbage flood against the real-time SITL: does it keep its clock and its heartbeat?

Starts ``python -m sim_backend`` at speed 1 on loopback, sends RATE garbage messages a second
for SECONDS (random bytes, NaN setpoints, wrong lengths, oversized messages, on the unit
command keys, the broadcast key, the heartbeat and tick keys), and prints the SITL clock's
rate over the flood (1.0 = real time), the largest gap between SITL heartbeats, the messages
counted malformed and the size of the SITL's log.

Run: ``python bench/wire_flood.py [--rate 10000] [--seconds 5]``
"""

from __future__ import annotations

import argparse
import os
import random
import struct
import tempfile
import threading
import time

from sim_backend import protocol as p
from sim_backend.probe import Probe, free_port, start_server, stop_server

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x3_fault_pos8_unit.yaml")
NAME = "3x3_fault_pos8_unit"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=10_000.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args()
    port = free_port()
    log = tempfile.NamedTemporaryFile(suffix=".log", delete=False)
    proc = start_server(SWARM, port, "--log", log.name)
    c, noise = Probe(port, NAME), Probe(port, NAME)
    gaps: list[float] = []
    stop = threading.Event()

    def watch() -> None:
        last = None
        while not stop.is_set():
            hb = c.heartbeat
            if hb is not None and (last is None or hb.wall_time != last[0]):
                now = time.monotonic()
                if last is not None:
                    gaps.append(now - last[1])
                last = (hb.wall_time, now)
            time.sleep(0.005)

    try:
        c.wait(lambda c: c.clock is not None and c.heartbeat is not None, what="the SITL")
        w = threading.Thread(target=watch, daemon=True)
        w.start()
        rng = random.Random(1)
        head = p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, int(p.MsgType.SETPOINT), 1)
        nan_sp = head + struct.pack("<10f", *([float("nan")] * 10))
        keys = [p.unit_cmd_key(NAME, f"u{k}") for k in range(1, 10)] + [
            p.all_cmd_key(NAME), p.flight_heartbeat_key(NAME), p.sim_tick_key(NAME)]
        t0_sim, t0 = c.clock.t, time.monotonic()
        sent = 0
        while time.monotonic() - t0 < a.seconds:
            due = int((time.monotonic() - t0) * a.rate)
            while sent < due:
                k = sent % 4
                data = (rng.randbytes(rng.randrange(0, 200)), nan_sp, nan_sp[:17],
                        rng.randbytes(70_000) if sent % 1000 == 3 else b"TM\x01")[k]
                noise.put(keys[sent % len(keys)], data)
                sent += 1
            time.sleep(0.001)
        wall = time.monotonic() - t0
        sim_rate = (c.clock.t - t0_sim) / wall
        time.sleep(1.0)
        stop.set()
        malformed = c.heartbeat.malformed
    finally:
        noise.close()
        c.close()
        stop_server(proc)
    size = os.path.getsize(log.name)
    os.unlink(log.name)
    print(f"flood: {sent} messages in {wall:.2f} s ({sent / wall:.0f}/s)")
    print(f"SITL clock rate over the flood: {sim_rate:.2f}x real time")
    print(f"largest SITL heartbeat gap: {max(gaps) if gaps else float('nan'):.3f} s")
    print(f"counted malformed: {malformed}; SITL log: {size / 1024:.1f} KiB")


if __name__ == "__main__":
    main()
