"""What a Crazyflie and its ground station agree on, beyond cflib's own protocol code.

Imported by the SITL's emulated firmware (:mod:`sim_backend.crtp.firmware`) and by the flight
side's backends (:mod:`flight.backends.cflib_backend`, which also flies real Crazyflies, and
the SITL backend, which reports its vehicles as Crazyflies), so it lives in neither. Values are
those of bitcraze/crazyflie-firmware (``mem.c``, ``motors.c``, ``supervisor.h``, ``pm.h``).
"""

from __future__ import annotations

import enum

__all__ = ["TRAJECTORY_MEMORY_BYTES", "PIECE_BYTES", "MOTOR_LOG_VARIABLES", "MOTOR_FULL_SCALE",
           "SupervisorInfo", "PmState", "NOMINAL_VBAT_V", "PM_BAT_LOW_VOLTAGE_V",
           "PM_BAT_LOW_TIMEOUT_S"]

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


class PmState(enum.IntEnum):
    """The power manager's state, the ``pm.state`` log variable (``pm.h``; Crazyswarm2's
    ``Status.PM_STATE_*``)."""

    BATTERY = 0
    CHARGING = 1
    CHARGED = 2
    LOW_POWER = 3
    SHUTDOWN = 4


NOMINAL_VBAT_V = 4.1
"""Battery voltage of a charged single-cell Crazyflie battery at rest, V: what the emulated
Crazyflies report by default, and the SITL's vehicles (the SITL models no battery)."""

PM_BAT_LOW_VOLTAGE_V = 3.2
"""``PM_BAT_LOW_VOLTAGE``: below it for :data:`PM_BAT_LOW_TIMEOUT_S`, ``pm.state`` is
LOW_POWER."""

PM_BAT_LOW_TIMEOUT_S = 5.0
"""``PM_BAT_LOW_TIMEOUT``, s."""
