"""SITL steps per second for 10, 100 and 1000 units (goal: 1000 units at 100 Hz faster than
real time on one core).

Two layouts per size: one docked body (a near-square block) and every unit its own body (a
sparse grid, so collision checks see every pair candidate). The units are flying a go-to while
measured. Prints the pure ``world.step`` rate, the full ``Sim.advance`` rate (firmware,
scheduler, state snapshots included) and the real-time factor at the step (dt = 0.01 s, 100 Hz,
by default), from wall time and from this process's CPU time (one core's worth when the
machine is shared).

    python bench/sim_steps.py [--steps N] [--physics point|rigid] [--dt S]

``--physics rigid`` (default dt 0.002 s, 500 Hz) measures the rigid-body model (goals: 100 units
at least 2x real time, 1000 units at least 0.5x).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sim_backend import world as W
from sim_backend.sim import Sim
from transformars.model import MARS_QUAD, Swarm, Unit


def swarm(n: int, sparse: bool) -> Swarm:
    side = int(math.ceil(math.sqrt(n)))
    gap = 2 if sparse else 1
    units = tuple(Unit(id=f"u{k}", cell=((k % side) * gap, (k // side) * gap)) for k in range(n))
    return Swarm(name="bench", unit_type=MARS_QUAD, units=units)


def flying_sim(n: int, sparse: bool, config: W.WorldConfig) -> Sim:
    sim = Sim(swarm(n, sparse), config)
    for u in sim.ids:
        sim.arm(u)
        sim.takeoff(u, 1.0, 1.0)
    sim.run_until(1.5)
    for u in sim.ids:
        sim.go_to(u, (2.0, 1.0, 0.5), 0.0, 30.0, relative=True)
    return sim


def rate(fn, steps: int) -> tuple[float, float]:
    """Steps per wall second and per CPU second of this process (the CPU figure is what one
    core gives when the machine is shared)."""
    fn(5)  # warm up
    t, c = time.perf_counter(), time.process_time()
    fn(steps)
    return steps / (time.perf_counter() - t), steps / max(time.process_time() - c, 1e-9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--physics", choices=("point", "rigid"), default="point")
    ap.add_argument("--dt", type=float, default=None,
                    help="integration step, s (default 0.01 point, 0.002 rigid: 500 Hz)")
    args = ap.parse_args()
    dt = args.dt if args.dt is not None else (0.01 if args.physics == "point" else 0.002)
    hz = f"x real time @{1 / dt:.0f} Hz"
    print(f"physics {args.physics}")
    print(f"{'units':>6} {'layout':>8} {'bodies':>6} {'world.step/s':>13} {'Sim.advance/s':>14} "
          f"{hz:>20} {'(CPU time)':>10}")
    for n in (10, 100, 1000):
        for sparse in (False, True):
            sim = flying_sim(n, sparse, W.WorldConfig(physics=args.physics, dt=dt))
            holder = {"w": sim.world}

            def pure(k, holder=holder):
                w = holder["w"]
                for _ in range(k):
                    w, _ = W.step(w)
                holder["w"] = w

            r_pure, _ = rate(pure, args.steps)
            r_sim, c_sim = rate(sim.advance, args.steps)
            assert np.isfinite(sim.positions()).all()
            print(f"{n:>6} {'sparse' if sparse else 'docked':>8} {sim.world.n_bodies:>6} "
                  f"{r_pure:>13.0f} {r_sim:>14.0f} {r_sim * sim.dt:>20.1f} "
                  f"{c_sim * sim.dt:>10.1f}")


if __name__ == "__main__":
    main()
