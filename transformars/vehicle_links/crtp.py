"""What a Crazyflie and its ground station agree on, beyond cflib's own protocol code.

Imported by the SITL's emulated firmware (:mod:`sim_backend.crtp.firmware`) and by the flight
side's cflib backend (:mod:`flight.backends.cflib_backend`), which also flies real Crazyflies,
so it lives in neither. Values are those of bitcraze/crazyflie-firmware (``mem.c``,
``motors.c``, ``supervisor.h``).
"""

from __future__ import annotations

import enum

__all__ = ["TRAJECTORY_MEMORY_BYTES", "PIECE_BYTES", "MOTOR_LOG_VARIABLES", "MOTOR_FULL_SCALE",
           "SupervisorInfo"]

TRAJECTORY_MEMORY_BYTES = 4096
"""Bytes of the high-level commander's trajectory memory (``TRAJECTORY_MEMORY_SIZE``)."""

PIECE_BYTES = 132
"""One uncompressed Poly4D piece in that memory: 33 float32 (duration, 4 x 8 coefficients)."""

MOTOR_LOG_VARIABLES: tuple[str, ...] = ("motor.m1", "motor.m2", "motor.m3", "motor.m4")
"""The motor log: the actual PWM ratio of motors M1..M4 (``motor_ratios``, ``LOG_UINT16``)."""

MOTOR_FULL_SCALE = 0xFFFF
"""Full-scale motor PWM ratio (``UINT16_MAX``)."""


class SupervisorInfo(enum.IntFlag):
    """The bits of the supervisor's ``supervisor.info`` log variable (``supervisor.h``)."""

    CAN_BE_ARMED = 0x0001
    IS_ARMED = 0x0002
    IS_AUTO_ARMED = 0x0004
    CAN_FLY = 0x0008
    IS_FLYING = 0x0010
    IS_TUMBLED = 0x0020
    IS_LOCKED = 0x0040
    IS_CRASHED = 0x0080
    HL_CONTROL_ACTIVE = 0x0100
    HL_TRAJECTORY_FINISHED = 0x0200
    HL_CONTROL_DISABLED = 0x0400
