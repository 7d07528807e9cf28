"""Figure-8: take off, fly a figure-8 from a CSV (relative to the hover point), land.

Every unit gets the same trajectory and starts it ``relative``, so a docked assembly flies the
figure rigidly. The CSV (uav_trajectories format, 33 columns) ships beside this script; it is
made by :func:`figure8_trajectory` (``--write-csv`` writes it again)::

    python flight/scripts/figure8.py swarm_configs/heart_11.yaml --speed 5
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HEIGHT_M = 1.0
TAKEOFF_DURATION_S = 3.0
LAND_DURATION_S = 3.0
TRAJECTORY_ID = 0
CSV_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "figure8.csv")
DEFAULT_SWARM = os.path.join(os.path.dirname(__file__), "..", "..", "swarm_configs",
                             "3x2_fault_pos3.yaml")


def _curve(t: np.ndarray, width_m: float, duration_s: float) -> np.ndarray:
    """Figure-8 offsets (x, y) at times t, with a 7th-order smooth start and stop."""
    u = np.clip(t / duration_s, 0.0, 1.0)
    s = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    return np.stack([0.5 * width_m * np.sin(2 * np.pi * s),
                     0.25 * width_m * np.sin(4 * np.pi * s)], axis=-1)


def figure8_trajectory(width_m: float = 1.0, duration_s: float = 16.0,
                       n_pieces: int = 16) -> object:
    """A figure-8 of ``width_m`` (m, along x; half as tall along y) in ``duration_s`` (s),
    starting and ending at rest at the origin, as ``n_pieces`` 7th-order pieces.

    Each piece is the 7th-order Hermite interpolant of the curve's position, velocity,
    acceleration and jerk at its ends (central differences), so the joints are C3.
    """
    from math import factorial

    from trajectories.pieces import Piece, PiecewisePolynomial

    knots = np.linspace(0.0, duration_s, n_pieces + 1)
    h = 1e-3 * duration_s / n_pieces

    def derivs(t: float) -> np.ndarray:  # (4 derivatives, 2 axes)
        ts = t + h * np.arange(-3, 4)
        f = _curve(ts, width_m, duration_s)
        d0 = f[3]
        d1 = (f[4] - f[2]) / (2 * h)
        d2 = (f[4] - 2 * f[3] + f[2]) / h**2
        d3 = (f[5] - 2 * f[4] + 2 * f[2] - f[1]) / (2 * h**3)
        return np.stack([d0, d1, d2, d3])

    pieces = []
    for a, b in zip(knots[:-1], knots[1:]):
        T = b - a
        A = np.zeros((8, 8))
        for d in range(4):
            for k in range(d, 8):
                c = factorial(k) / factorial(k - d)
                A[d, k] = c * (0.0 ** (k - d) if k > d else 1.0)
                A[4 + d, k] = c * T ** (k - d)
        rhs = np.concatenate([derivs(a), derivs(b)])  # (8, 2)
        rhs[[0, 4]] = _curve(np.array([a, b]), width_m, duration_s)  # exact positions
        coeffs = np.zeros((4, 8))
        coeffs[:2] = np.linalg.solve(A, rhs).T
        pieces.append(Piece(T, coeffs))
    return PiecewisePolynomial(tuple(pieces))


def main(argv: list[str] | None = None) -> int:
    """Fly the figure-8; returns 0 when every unit landed back within 5 cm of its start."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("swarm", nargs="?", default=DEFAULT_SWARM, help="swarm file")
    ap.add_argument("--speed", type=float, default=1.0, help="SITL speed (SITL s / wall s)")
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--csv", default=CSV_PATH, help="trajectory CSV (33 columns)")
    ap.add_argument("--write-csv", action="store_true", help="regenerate the CSV and exit")
    args = ap.parse_args(argv)

    from trajectories.csv_format import read_csv, write_csv

    if args.write_csv:
        write_csv(args.csv, figure8_trajectory())
        print(f"wrote {args.csv}")
        return 0

    from flight.api import Swarm

    traj = read_csv(args.csv)
    with Swarm.from_file(args.swarm, backend="sim", speed=args.speed,
                         lockstep=args.lockstep) as swarm:
        start = swarm.positions()
        swarm.all.upload_trajectory(TRAJECTORY_ID, traj)
        swarm.all.takeoff(HEIGHT_M, TAKEOFF_DURATION_S)
        swarm.time.sleep(TAKEOFF_DURATION_S + 1.0)
        swarm.all.start_trajectory(TRAJECTORY_ID, relative=True,
                                   start_time=swarm.time.time() + 0.2)
        swarm.time.sleep(traj.duration + 1.2)
        swarm.all.land(0.0, LAND_DURATION_S)
        swarm.time.sleep(LAND_DURATION_S + 1.0)
        end = swarm.positions()
        worst = max(float(np.linalg.norm(end[u] - start[u])) for u in start)
        bad = [e for e in swarm.events() if e.kind.value in ("crash", "collision", "geofence")]
    print(f"figure-8 of {traj.duration:.1f} s flown; worst return error {worst:.3f} m; "
          f"{len(bad)} bad events")
    return 0 if worst < 0.05 and not bad else 1


if __name__ == "__main__":
    sys.exit(main())
