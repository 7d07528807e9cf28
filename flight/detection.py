"""Fault detection from telemetry signatures, for vehicles that do not announce their faults.

The SITL reports a fault as an event; a real vehicle does not, so the flight side reads it from what
the vehicle streams. Each signature is a small persistence filter over plain samples that turns a
telemetry pattern into a :class:`DetectedFault` (and that into the same ``fault``
:class:`~flight.transport.TransportEvent` the SITL sends):

* **Motor saturation** (:class:`MotorSaturationWatch`): a rotor whose command stays at full
  scale while the unit flies has lost thrust; every rotor saturated is a whole-unit fault
  (Crazyflie: ``motor.m1..m4``).
* **ESC failure** (:class:`EscFailureWatch`): the ESC reports it (MAVLink
  ``ESC_INFO.failure_flags``); immediate.
* **Tracking** (:class:`TrackingWatch`): a unit whose position error stays above a bound
  while most of the fleet holds theirs (when most stray at once the cause is common and
  nothing is attributed: the fail-safe handles it).

Rotor indices are the unit model's (:mod:`transformars.rotor_numbering`); times are seconds on the
transport clock."""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from flight.transport import EventKind, TransportEvent

__all__ = [
    "Signature",
    "DetectionParams",
    "DetectedFault",
    "MotorSaturationWatch",
    "EscFailureWatch",
    "TrackingWatch",
    "attribute_straying",
    "vehicle_declaration",
]


class Signature(enum.Enum):
    """How a fault was detected (values are the names used in reports)."""

    SIMULATOR = "simulator"
    """The SITL's own fault event."""
    MOTOR_SATURATION = "motor_saturation"
    """A rotor's command pinned at full scale while flying."""
    ESC_FAILURE = "esc_failure"
    """The ESC reported a failure."""
    TRACKING = "tracking"
    """The unit could not hold its setpoint."""
    PLAYED = "played"
    """A fault the flight side plays on a healthy vehicle (``--inject`` on Crazyflies)."""


@dataclass(frozen=True)
class DetectionParams:
    """Thresholds of the telemetry signatures.

    Attributes
    ----------
    saturation : float
        Motor command, as a fraction of full scale, at or above which a rotor is saturated.
    saturation_hold_s : float
        How long a rotor must stay saturated before it is a fault, s (filters the short
        saturations of an aggressive manoeuvre).
    tracking_bound_m : float
        Position error above which a unit does not hold its setpoint, m (below the
        driver's fail-safe bound of 0.25 m, so that a straying unit is told apart first).
    tracking_hold_s : float
        How long the error must stay above the bound, s.
    max_straying_fraction : float
        A tracking fault is attributed to units only while fewer than this fraction of the
        tracked units stray at once (and one at least holds).
    """

    saturation: float = 0.97
    saturation_hold_s: float = 0.25
    tracking_bound_m: float = 0.2
    tracking_hold_s: float = 0.5
    max_straying_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.saturation <= 1.0:
            raise ValueError(f"saturation must be in (0, 1], not {self.saturation}")
        for name in ("saturation_hold_s", "tracking_hold_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")
        if self.tracking_bound_m <= 0:
            raise ValueError(f"tracking_bound_m must be > 0, not {self.tracking_bound_m}")
        if not 0.0 < self.max_straying_fraction <= 1.0:
            raise ValueError("max_straying_fraction must be in (0, 1]")


@dataclass(frozen=True)
class DetectedFault:
    """A fault read from telemetry.

    Attributes
    ----------
    unit : str
    fault : str or tuple of int
        ``"unit"`` or the model indices of the newly failed rotors.
    onset_t : float
        When the signature started, s (transport clock): the best estimate of the fault time.
    t : float
        When the signature was confirmed, s.
    signature : Signature
    detail : str
        One sentence for the report.
    """

    unit: str
    fault: object
    onset_t: float
    t: float
    signature: Signature
    detail: str

    def event(self) -> TransportEvent:
        """The ``fault`` transport event (``data``: fault, signature, onset_t)."""
        fault = "unit" if self.fault == "unit" else [int(k) for k in self.fault]
        return TransportEvent(
            EventKind.FAULT, float(self.onset_t), (self.unit,), self.detail,
            {"fault": fault, "signature": self.signature.value,
             "confirmed_t": round(float(self.t), 6)})


def _describe(unit: str, fault: object, what: str) -> str:
    if fault == "unit":
        return f"{unit}: whole unit failed ({what})"
    rot = ", ".join(str(k) for k in fault)
    return f"{unit}: rotor{'s' if len(fault) > 1 else ''} {rot} failed ({what})"


class MotorSaturationWatch:
    """Rotors of one unit whose command stays at full scale while it flies.

    Parameters
    ----------
    unit : str
    n_rotors : int
    params : DetectionParams or None
    """

    def __init__(self, unit: str, n_rotors: int, params: DetectionParams | None = None) -> None:
        self.unit = unit
        self.n_rotors = int(n_rotors)
        self.params = params or DetectionParams()
        self._since: list[float | None] = [None] * self.n_rotors
        self.failed: set[int] = set()

    def update(self, t: float, commands: Sequence[float], flying: bool) -> DetectedFault | None:
        """Feed one sample; returns a fault once, when rotors are confirmed saturated.

        Parameters
        ----------
        t : float
            Sample time, s.
        commands : sequence of float
            Command of each model rotor as a fraction of full scale (0..1).
        flying : bool
            Whether the unit is in the air (on the ground nothing is judged).

        Returns
        -------
        DetectedFault or None
            The newly failed rotors, or ``"unit"`` once every rotor failed.
        """
        if len(commands) != self.n_rotors:
            raise ValueError(f"{self.unit}: {len(commands)} motor commands for "
                             f"{self.n_rotors} rotors")
        p = self.params
        new: list[int] = []
        onset = float(t)
        for k, c in enumerate(commands):
            if not flying or float(c) < p.saturation:
                self._since[k] = None
                continue
            if self._since[k] is None:
                self._since[k] = float(t)
            since = self._since[k]
            if k not in self.failed and t - since >= p.saturation_hold_s:
                new.append(k)
                onset = min(onset, since)
        if not new:
            return None
        self.failed.update(new)
        fault: object = "unit" if len(self.failed) == self.n_rotors else tuple(sorted(new))
        what = (f"motor command at full scale for {t - onset:.2f} s"
                if fault != "unit" else "every motor at full scale")
        return DetectedFault(self.unit, fault, onset, float(t), Signature.MOTOR_SATURATION,
                             _describe(self.unit, fault, what))


class EscFailureWatch:
    """Rotors of one unit whose ESC reports a failure (reported once each)."""

    def __init__(self, unit: str, n_rotors: int) -> None:
        self.unit = unit
        self.n_rotors = int(n_rotors)
        self.failed: set[int] = set()

    def update(self, t: float, failed_rotors: Iterable[int], detail: str = "") -> \
            DetectedFault | None:
        """Feed one ESC report: the model indices of the rotors whose ESC reports a failure.

        Returns
        -------
        DetectedFault or None
            The rotors not reported before (``"unit"`` once every rotor failed).
        """
        rotors = {int(k) for k in failed_rotors}
        bad = [k for k in rotors if not 0 <= k < self.n_rotors]
        if bad:
            raise ValueError(f"{self.unit}: rotor {bad[0]} out of range 0..{self.n_rotors - 1}")
        new = sorted(rotors - self.failed)
        if not new:
            return None
        self.failed.update(new)
        fault: object = "unit" if len(self.failed) == self.n_rotors else tuple(new)
        return DetectedFault(self.unit, fault, float(t), float(t), Signature.ESC_FAILURE,
                             _describe(self.unit, fault, detail or "ESC failure report"))


_DECLARED_TO_VEHICLE = frozenset((Signature.MOTOR_SATURATION.value, Signature.ESC_FAILURE.value))


def vehicle_declaration(event: TransportEvent) -> tuple[str, tuple[int, ...] | None] | None:
    """What to tell the vehicle after the ``fault`` event ``event``: the unit and its failed model
    rotors (None: every rotor), or None when there is nothing to tell.

    Only telemetry faults that name rotors (motor saturation, ESC failure) are declared: the
    simulator's own events are its declaration already, a played fault is on a healthy vehicle, and
    a tracking fault names no rotor."""
    data = event.data or {}
    if event.kind is not EventKind.FAULT or data.get("signature") not in _DECLARED_TO_VEHICLE:
        return None
    fault = data.get("fault")
    if not event.units or fault is None:
        return None
    return event.units[0], (None if fault == "unit" else tuple(int(k) for k in fault))


def attribute_straying(errors: Mapping[str, float], bound_m: float,
                       max_fraction: float = 0.5) -> tuple[list[str], bool]:
    """Which units do not hold their setpoints, and whether that is theirs to blame.

    Parameters
    ----------
    errors : dict of str to float
        Position error of every tracked unit, m.
    bound_m : float
        Error above which a unit strays, m.
    max_fraction : float
        Straying is attributed to the units only while they are fewer than this fraction of
        the tracked units and one unit at least holds.

    Returns
    -------
    (straying, attributable) : (list of str, bool)
        The straying units (sorted), and True when they are unit faults; False when too many
        stray at once (a common cause: the fail-safe's business) or none does.
    """
    straying = sorted(u for u, e in errors.items() if float(e) > bound_m)
    n = len(errors)
    ok = bool(straying) and len(straying) < n and len(straying) < max_fraction * n
    return straying, ok


class TrackingWatch:
    """Units that cannot hold their setpoints for ``tracking_hold_s`` while the fleet holds.

    Parameters
    ----------
    params : DetectionParams or None
    """

    def __init__(self, params: DetectionParams | None = None) -> None:
        self.params = params or DetectionParams()
        self._since: dict[str, float] = {}
        self.reported: set[str] = set()

    @property
    def suspected(self) -> frozenset[str]:
        """Units straying now (attributably) but not confirmed yet."""
        return frozenset(self._since) - self.reported

    def update(self, t: float, errors: Mapping[str, float]) -> list[DetectedFault]:
        """Feed the errors of every tracked unit at time ``t`` (s, m); returns the units
        newly confirmed as unable to hold their setpoints (whole-unit faults)."""
        p = self.params
        straying, ok = attribute_straying(errors, p.tracking_bound_m, p.max_straying_fraction)
        if not ok:
            self._since.clear()
            return []
        for u in list(self._since):
            if u not in straying:
                del self._since[u]
        out = []
        for u in straying:
            since = self._since.setdefault(u, float(t))
            if u not in self.reported and t - since >= p.tracking_hold_s:
                self.reported.add(u)
                out.append(DetectedFault(
                    u, "unit", since, float(t), Signature.TRACKING,
                    _describe(u, "unit", f"{float(errors[u]):.3f} m from its setpoint for "
                              f"{t - since:.2f} s, bound {p.tracking_bound_m:g} m")))
        return out
