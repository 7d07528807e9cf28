"""The dry run of trajectories started together: how close the robots would come (pure).

Independent vehicles may fly close (Crazyflies do in labs), so a near miss is reported, never
refused: :func:`closest_approach` gives the closest pair and when, and the Crazyswarm layer
logs a warning before a broadcast ``startTrajectory`` whose robots would come closer than the
unit type's spacing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from trajectories.pieces import PiecewisePolynomial

__all__ = ["Approach", "closest_approach"]


@dataclasses.dataclass(frozen=True)
class Approach:
    """The closest approach of two robots.

    Attributes
    ----------
    units : tuple of str
    distance : float
        Horizontal distance of their centres, m.
    t : float
        Time from the start, s.
    """

    units: tuple[str, str]
    distance: float
    t: float


def closest_approach(trajectories: Mapping[str, PiecewisePolynomial],
                     offsets: Mapping[str, np.ndarray], *, time_scale: float = 1.0,
                     rate_hz: float = 50.0) -> Approach | None:
    """The closest horizontal approach of any two robots flying their trajectories at once.

    Parameters
    ----------
    trajectories : mapping of unit to PiecewisePolynomial
    offsets : mapping of unit to ndarray, shape (3,)
        Added to each trajectory's positions, m (a relative start: the current setpoint
        minus the trajectory's first position; zeros for an absolute one).
    time_scale : float
        > 1 flies slower (the same path, so the same distances; times scale).
    rate_hz : float
        Samples per second of trajectory time.

    Returns
    -------
    Approach or None
        None for fewer than two robots.
    """
    units = sorted(trajectories)
    if len(units) < 2:
        return None
    end = max(trajectories[u].duration for u in units)
    ts = np.linspace(0.0, end, max(2, int(np.ceil(end * rate_hz)) + 1))
    xy = np.stack([trajectories[u].evaluate(ts)[:, :2] + np.asarray(offsets[u])[:2]
                   for u in units])  # (units, samples, 2); a finished one holds its end
    best: Approach | None = None
    for a in range(len(units)):
        for b in range(a + 1, len(units)):
            d = np.linalg.norm(xy[a] - xy[b], axis=1)
            k = int(np.argmin(d))
            if best is None or d[k] < best.distance:
                best = Approach((units[a], units[b]), float(d[k]), float(ts[k] * time_scale))
    return best
