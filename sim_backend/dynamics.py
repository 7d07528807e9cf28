"""The one interface between the world's step and a body-dynamics model.

:func:`sim_backend.world.step` works out, for every body, what its units' firmware wants
(:class:`BodyTargets`: the tracked setpoint and the body's measured state) and hands it to the
model the configuration names (:data:`PHYSICS`); the model returns the bodies' new motion
(:class:`BodyMotion`). Neither the server, the bridges nor the flight side know which model
flies: they see the same world.

Two models implement it:

- :func:`sim_backend.dynamics_point.advance`: a point mass with a yaw angle, whose
  airworthiness is the rule "CM > 0" (fast; for very large swarms).
- :func:`sim_backend.dynamics_rigid.advance`: a 6-DoF rigid body per docked piece, rotor by
  rotor, flown by a geometric SE(3) controller and a control allocation
  (:mod:`sim_backend.control`); a piece whose rotors cannot give its hover wrench falls because
  of the physics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sim_backend.world_state import PHYSICS  # the model names, ``point`` the default

if TYPE_CHECKING:  # only the annotations need the world's state
    from sim_backend.world_state import World

__all__ = ["PHYSICS", "BodyTargets", "BodyMotion", "Dynamics", "yaw_rotation"]



@dataclass(frozen=True)
class BodyTargets:
    """What every body is asked to do, and what its sensors say (B bodies).

    Attributes
    ----------
    pos, vel, acc : ndarray (B, 3)
        Setpoint of the body's centre of mass: m, m/s, m/s^2 (mean of its active units').
    yaw_err : ndarray (B,)
        Wrapped yaw setpoint minus the body's yaw, rad.
    meas_pos, meas_vel : ndarray (B, 3)
        Measured centre-of-mass position m and velocity m/s (noise included).
    powered : ndarray (B,) bool
        At least one unit of the body runs its motors.
    unit_active : ndarray (n,) bool
        The unit's motors run (flying mode, not emergency-stopped).
    """

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw_err: np.ndarray
    meas_pos: np.ndarray
    meas_vel: np.ndarray
    powered: np.ndarray
    unit_active: np.ndarray


@dataclass(frozen=True)
class BodyMotion:
    """The bodies' motion after one step, as a model computed it.

    Attributes
    ----------
    pos, vel : ndarray (B, 3)
        Centre of mass, m and m/s (before the ground contact, which the world applies).
    rot : ndarray (B, 3, 3)
        Attitude, body to world.
    omega : ndarray (B, 3)
        Angular velocity in the body frame, rad/s.
    motor : ndarray (n, n_rotors)
        Rotor thrust state (before the efficiency), N.
    cmd : ndarray (n, n_rotors)
        Rotor thrust commands the controller allocated, N.
    flying : ndarray (B,) bool
        The body is controlled (the point model: powered and CM > 0; the rigid model:
        powered); a body that is not falls.
    wind : ndarray (3,)
        Gust part of the wind after the step, m/s.
    att_integral : ndarray (B, 3)
        The controller's attitude-error integral after the step, rad s (0: none).
    """

    pos: np.ndarray
    vel: np.ndarray
    rot: np.ndarray
    omega: np.ndarray
    motor: np.ndarray
    cmd: np.ndarray
    flying: np.ndarray
    wind: np.ndarray
    att_integral: np.ndarray


Dynamics = Callable[["World", BodyTargets, float], BodyMotion]
"""``advance(world, targets, h) -> BodyMotion``: one step of ``h`` s, pure."""


def yaw_rotation(yaw: np.ndarray) -> np.ndarray:
    """Rotations about z by ``yaw`` (rad), shape (B, 3, 3)."""
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R
