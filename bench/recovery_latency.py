"""Time from a fault to the first recovery move, planning and generation included.

Two figures for the 11-unit heart (issue 7's goal: under 0.5 s):

1. In process, no SITL: the wall time of the re-plan from the hovering heart (optimal target,
   plan, PLAN.json, in-air trajectories, dry run) after a whole-unit fault, best and median
   of ``--repeat`` runs, cold (first call) and warm.
2. End to end, per backend of ``--backends`` (default ``sim``): the heart hovering in the
   real SITL (its own process) at ``--speed`` (1 = real time, so SITL seconds are wall
   seconds; MAVLink always 1), a whole unit failed at mission time 5 s: the report's
   detection latency, the time from the fault to the start of the first recovery move (SITL
   time), and the compute wall time in between. ``sim`` learns of the fault from the SITL's
   event; ``cflib`` and ``mavlink`` only from telemetry (the Crazyflie's motor log, the
   MAVLink ESC report), whose onset comes after the fault: the figures are given from the
   true fault time (5 s) too.

Run: ``python bench/recovery_latency.py [--speed 1] [--repeat 5] [--no-sitl]
[--backends sim cflib mavlink]``
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

HEART = """unit_type: mars_quad
name: heart_hover_bench
units:
  - {id: u1, cell: [1, 3]}
  - {id: u2, cell: [3, 3]}
  - {id: u3, cell: [0, 2]}
  - {id: u4, cell: [1, 2]}
  - {id: u5, cell: [2, 2]}
  - {id: u6, cell: [3, 2], fault: [0]}
  - {id: u7, cell: [4, 2]}
  - {id: u8, cell: [1, 1]}
  - {id: u9, cell: [2, 1]}
  - {id: u10, cell: [3, 1]}
  - {id: u11, cell: [2, 0]}
flight: {geofence: [[-3, -3, 0], [6, 5.5, 3]]}
mission: {hover: 2, faults: [{t: 5, unit: u4, fault: unit}]}
"""


def in_process(repeat: int) -> None:
    from flight.recovery import FleetState, plan_recovery, warm_up
    from trajectories.validate import validate
    from transformars.swarmfile import loads_swarm

    w = time.perf_counter()
    warm_up()
    print(f"imports of the planning stack: {time.perf_counter() - w:.3f} s (done before "
          "the flight by the flight driver)")

    sw = loads_swarm(HEART)
    faults = {u.id: u.fault for u in sw.units}
    faults["u4"] = "unit"
    st = FleetState({u.id: u.cell for u in sw.units}, faults, (0.0, 0.0, 0.0), 1.0)
    rows = []
    for _ in range(repeat):
        w = time.perf_counter()
        rp = plan_recovery(sw, st, concurrent=True)
        v = time.perf_counter()
        validate(rp.tset, rp.plan_doc)  # the driver's dry run before the set is sent
        val_s = time.perf_counter() - v
        rows.append((time.perf_counter() - w, rp.plan_s, rp.generate_s, val_s))
    tot = [r[0] for r in rows]
    print(f"heart re-plan after a whole-unit fault ({len(rp.plan.steps)} steps), in process:")
    print(f"  cold {tot[0]:.3f} s (plan {rows[0][1]:.3f}, generate {rows[0][2]:.3f}, "
          f"validate {rows[0][3]:.3f})")
    warm = tot[1:] or tot
    print(f"  warm best {min(warm):.3f} s, median {statistics.median(warm):.3f} s over "
          f"{len(warm)} runs")


FAULT_T = 5.0
"""Mission time of the heart's fault, s."""


def end_to_end(speed: float, backend: str = "sim") -> None:
    from flight.pipeline import fly_file

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as fh:
        fh.write(HEART)
        path = fh.name
    if backend == "mavlink":
        speed = 1.0
    _, rep = fly_file(path, speed=speed, backend=backend, vehicle_faults=backend != "sim")
    d = rep.to_dict()
    print(f"heart hovering in the SITL ({backend}) at speed {speed:g}: ok {d['ok']} "
          f"({d['reason']})")
    for f in d["faults"]:
        late = f["mission_t"] - FAULT_T  # telemetry onset after the true fault
        det, move = f["detection_latency_s"], f["first_move_latency_s"]
        print(f"  fault {f['unit']} ({f['fault']}, signature {f['signature']}): detected "
              f"{det:.3f} s after its onset ({late + det:.3f} s after the fault), first "
              f"recovery move {move:.3f} s after the onset ({late + move:.3f} s after the "
              f"fault), SITL"
              f" time; compute {f['compute_wall_s']:.3f} s wall (plan {f['plan_s']:.3f}, "
              f"generate {f['generate_s']:.3f}, validate {f['validate_s']:.3f}); "
              f"{f['steps']} steps flown in {f['flight_time_s']:.1f} s, min CM "
              f"{f['measured_min_cm']:.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-sitl", action="store_true")
    ap.add_argument("--backends", nargs="+", default=["sim"],
                    choices=("sim", "cflib", "mavlink"))
    a = ap.parse_args()
    in_process(a.repeat)
    if not a.no_sitl:
        for b in a.backends:
            end_to_end(a.speed, b)


if __name__ == "__main__":
    main()
