"""Crazyswarm's ``uav_trajectory``: a piecewise 7th-order polynomial trajectory read from a
uav_trajectories CSV, evaluated with its flat outputs, on the project's own polynomial code
(:class:`trajectories.pieces.PiecewisePolynomial`, :func:`trajectories.csv_format.read_csv`).

::

    traj = Trajectory()
    traj.loadcsv("figure8.csv")      # duration s, then 8 coefficients each of x, y, z, yaw
    e = traj.eval(1.5)               # e.pos m, e.vel m/s, e.acc m/s^2, e.yaw rad, e.omega rad/s
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from trajectories.csv_format import read_csv
from trajectories.pieces import PiecewisePolynomial

__all__ = ["Trajectory", "TrajectoryOutput", "body_rates"]

GRAVITY = 9.81
"""m/s^2, as the Crazyflie firmware's controllers use it."""


@dataclasses.dataclass
class TrajectoryOutput:
    """The flat outputs at one time.

    Attributes
    ----------
    pos : ndarray, shape (3,)
        Position, m.
    vel : ndarray, shape (3,)
        Velocity, m/s.
    acc : ndarray, shape (3,)
        Acceleration, m/s^2.
    omega : ndarray, shape (3,)
        Body angular velocity of a quadrotor flying it, rad/s (:func:`body_rates`).
    yaw : float
        rad.
    """

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    omega: np.ndarray
    yaw: float


def body_rates(acc: np.ndarray, jerk: np.ndarray, yaw: float, yaw_rate: float) -> np.ndarray:
    """Body angular velocity (rad/s) of a quadrotor following a flat output (differential
    flatness: the thrust axis is along ``acc + g e_z``, the heading set by ``yaw``).

    Parameters
    ----------
    acc, jerk : ndarray, shape (3,)
        m/s^2, m/s^3.
    yaw, yaw_rate : float
        rad, rad/s.
    """
    thrust = np.asarray(acc, float) + np.array([0.0, 0.0, GRAVITY])
    norm = float(np.linalg.norm(thrust))
    if norm < 1e-9:  # free fall: no attitude is defined
        return np.zeros(3)
    zb = thrust / norm
    xc = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    yb = np.cross(zb, xc)
    yn = float(np.linalg.norm(yb))
    if yn < 1e-9:  # thrust axis horizontal along the heading
        return np.zeros(3)
    yb /= yn
    xb = np.cross(yb, zb)
    jerk = np.asarray(jerk, float)
    h = (jerk - float(np.dot(zb, jerk)) * zb) / norm
    return np.array([-float(np.dot(h, yb)), float(np.dot(h, xb)), yaw_rate * float(zb[2])])


class Trajectory:
    """A trajectory of polynomial pieces (Crazyswarm's ``uav_trajectory.Trajectory``).

    Attributes
    ----------
    polynomials : PiecewisePolynomial or None
        The pieces (None before :meth:`loadcsv`).
    duration : float or None
        Total duration, s.
    """

    def __init__(self) -> None:
        self.polynomials: PiecewisePolynomial | None = None
        self.duration: float | None = None

    @classmethod
    def from_pieces(cls, traj: PiecewisePolynomial) -> Trajectory:
        """A trajectory of the project's pieces."""
        out = cls()
        out.polynomials = traj
        out.duration = traj.duration
        return out

    @property
    def pieces(self) -> tuple:
        """The pieces (:class:`trajectories.pieces.Piece`), what ``uploadTrajectory`` sends."""
        return self._traj().pieces

    def n_pieces(self) -> int:
        """Number of pieces."""
        return len(self._traj().pieces)

    def loadcsv(self, filename: str | os.PathLike) -> None:
        """Read a uav_trajectories CSV (one header row; per row the duration s, then the 8
        ascending coefficients of x, y, z and yaw).

        Raises
        ------
        ValueError
            For a row without 33 finite numbers, or no row.
        OSError
            When the file cannot be read.
        """
        traj = read_csv(filename)
        self.polynomials = traj
        self.duration = traj.duration

    def eval(self, t: float) -> TrajectoryOutput:
        """The flat outputs at time ``t`` (s; clamped to [0, duration])."""
        traj = self._traj()
        t = min(max(float(t), 0.0), traj.duration)
        p = traj.evaluate(t)
        v = traj.evaluate(t, 1)
        a = traj.evaluate(t, 2)
        j = traj.evaluate(t, 3)
        yaw = float(p[3])
        return TrajectoryOutput(pos=p[:3].copy(), vel=v[:3].copy(), acc=a[:3].copy(),
                                omega=body_rates(a[:3], j[:3], yaw, float(v[3])), yaw=yaw)

    def _traj(self) -> PiecewisePolynomial:
        if self.polynomials is None:
            raise ValueError("the trajectory is empty: call loadcsv first")
        return self.polynomials
