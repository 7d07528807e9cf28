"""The knobs of the flight driver (:mod:`flight.driver`), in one frozen value.

Transport-clock seconds unless said; every field has the default ``transformars fly`` uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from flight.detection import DetectionParams

__all__ = ["DriverParams"]


@dataclass(frozen=True)
class DriverParams:
    """Knobs of one flight.

    Attributes
    ----------
    recover : bool
        The policy on a fault in flight: hold, re-plan and fly the recovery (default), or
        (False, ``--no-recover``) hold and land.
    tracking_bound_m : float
        Largest distance between a unit's measured and planned positions before the
        fail-safe, m.
    target_tolerance_m : float
        Largest distance of a landed unit from where the last plan puts it for the flight to
        count as a success, m.
    tick_s : float
        Period of the watch loop, s.
    start_lead_s : float
        How far ahead of its start an upload's start command is sent, s.
    air_start_lead_s : float
        Lead of the clock of a set flown from the air (mission legs, recoveries), s.
    hold_s : float
        Hover time of the fail-safe before it lands, s.
    takeoff_speed_mps, land_speed_mps : float
        Vertical speeds used for take-off and landing durations, m/s.
    ground_tolerance_m : float
        A trajectory point within this height of the ground is "on the ground", m.
    start_tolerance_m : float
        Largest horizontal distance between a unit and its trajectory's start at pre-flight, m.
    contact_timeout_s : float
        Time allowed for a dock or an undock to show, s (faster than real time on a loaded
        machine the flight side's clock may run ahead of a lagging SITL).
    settle_timeout_s : float
        Time allowed for every unit to touch down after a landing command, s.
    halves : int
        Parts of the trajectory memory (2: double buffering).
    preload_timeout_s : float
        Wall time allowed for the uploads before the take-off (transports with
        ``slow_uploads``), s.
    upload_timeout_s : float
        The same for a set in the air, wall s; then the fail-safe.
    settle_s : float
        Longest hold after the stop command before re-planning, s (the hold ends earlier
        once every unit is slower than ``settle_speed_mps``).
    settle_speed_mps : float
        m/s.
    snap_tolerance_m : float
        A body farther than this from grid cells is moved onto them before re-planning, m.
    snap_speed_mps : float
        Speed of that move, m/s.
    dock_delay_s : float
        Docks of a set flown from the air are commanded this long after the arrival, s.
    min_cm : float or None
        Safety margin of the re-plans (None: the swarm file's ``planner.min_cm``).
    concurrent : bool
        Fly non-conflicting steps of a recovery at the same time (the generator's concurrent
        mode, CM re-verified for every combination of pieces): 20-50 % shorter recoveries.
    detect_tracking : bool
        Take a unit that cannot hold its setpoint (while most of the fleet holds theirs) as a
        whole-unit fault (:class:`flight.detection.TrackingWatch`).
    detection : DetectionParams
        Thresholds of that signature.
    """

    recover: bool = True
    tracking_bound_m: float = 0.25
    target_tolerance_m: float = 0.02
    tick_s: float = 0.1
    start_lead_s: float = 0.5
    air_start_lead_s: float = 0.1
    hold_s: float = 1.0
    takeoff_speed_mps: float = 0.3
    land_speed_mps: float = 0.3
    ground_tolerance_m: float = 0.05
    start_tolerance_m: float = 0.10
    contact_timeout_s: float = 4.0
    settle_timeout_s: float = 30.0
    halves: int = 2
    preload_timeout_s: float = 120.0
    upload_timeout_s: float = 10.0
    settle_s: float = 1.0
    settle_speed_mps: float = 0.03
    snap_tolerance_m: float = 0.03
    snap_speed_mps: float = 0.15
    dock_delay_s: float = 0.3
    min_cm: float | None = None
    concurrent: bool = True
    detect_tracking: bool = True
    detection: DetectionParams = field(default_factory=DetectionParams)
