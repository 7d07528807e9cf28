"""Missions as plain data: the swarm file's ``mission`` section and ``fly --inject`` faults.

A mission is what the assembly flies once the swarm file's own faults are reconfigured:
``{hover: s}`` hovers that long; ``{waypoints: [[x, y, z], ...], speed: m/s, hover: s}`` flies
the waypoints as one rigid body (the waypoint is where the assembly's centre goes: the mean of
its cell centres, at hover height), then hovers. ``faults`` lists faults to inject in
simulation at a mission time (seconds from the take-off command). ``transformars fly SWARM
--inject "t=12,unit=u4,fault=unit"`` adds one; rotor faults are written ``fault=0+1``.

Everything here is pure: :func:`mission_from_swarm` and :func:`parse_inject` turn the swarm
file's plain data and the command-line text into frozen :class:`Mission` and
:class:`FaultSpec` values; bad text raises :class:`transformars.errors.SwarmFileError` naming
the field (the CLI exits with status 2).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

from transformars.errors import SwarmFileError

__all__ = [
    "FaultSpec",
    "Mission",
    "mission_from_swarm",
    "parse_inject",
    "with_injected",
    "DEFAULT_HOVER_S",
]

DEFAULT_HOVER_S = 5.0
"""Hover of the default mission of a swarm file without one (``fly`` with ``--inject``), s."""


@dataclass(frozen=True)
class FaultSpec:
    """One fault to inject at a mission time.

    Attributes
    ----------
    t : float
        Mission time, s from the take-off command (>= 0).
    unit : str
        Unit id.
    fault : str or tuple of int
        ``"unit"`` (the whole unit fails) or the indices of the rotors that fail.
    source : str
        ``"swarm file"`` or ``"--inject"`` (who asked for it; the swarm file's faults are
        injected by the SITL itself, the others by the flight side).
    """

    t: float
    unit: str
    fault: str | tuple[int, ...]
    source: str = "swarm file"

    def describe(self) -> str:
        """``u4: whole unit`` or ``u4: rotors 0, 1``."""
        if self.fault == "unit":
            return f"{self.unit}: whole unit"
        rot = tuple(self.fault)
        return f"{self.unit}: rotor{'s' if len(rot) > 1 else ''} {', '.join(map(str, rot))}"

    def to_dict(self) -> dict:
        """Plain JSON."""
        return {"t": self.t, "unit": self.unit,
                "fault": self.fault if self.fault == "unit" else list(self.fault),
                "source": self.source}


@dataclass(frozen=True)
class Mission:
    """What the assembly flies after the initial reconfiguration.

    Attributes
    ----------
    hover_s : float
        Hover after the last waypoint (or the whole mission without waypoints), s.
    waypoints : tuple of (x, y, z)
        Where the assembly's centre goes, m, world frame.
    speed : float or None
        Cruise speed cap per axis, m/s (None without waypoints).
    faults : tuple of FaultSpec
        Faults to inject, by mission time.
    """

    hover_s: float = DEFAULT_HOVER_S
    waypoints: tuple[tuple[float, float, float], ...] = ()
    speed: float | None = None
    faults: tuple[FaultSpec, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict:
        """Plain JSON."""
        return {"hover": self.hover_s, "waypoints": [list(w) for w in self.waypoints],
                "speed": self.speed, "faults": [f.to_dict() for f in self.faults]}


def mission_from_swarm(swarm: object) -> Mission | None:
    """The mission of a loaded swarm file (``Swarm.mission``), or None when it has none."""
    ms = getattr(swarm, "mission", None)
    if not ms:
        return None
    faults = tuple(
        FaultSpec(float(f["t"]), str(f["unit"]),
                  "unit" if f["fault"] == "unit" else tuple(int(r) for r in f["fault"]))
        for f in ms.get("faults") or ())
    return Mission(
        hover_s=float(ms.get("hover") or 0.0),
        waypoints=tuple(tuple(float(v) for v in w) for w in ms.get("waypoints") or ()),
        speed=None if ms.get("speed") is None else float(ms["speed"]),
        faults=tuple(sorted(faults, key=lambda f: f.t)),
    )


def _bad(field_name: str, message: str) -> SwarmFileError:
    return SwarmFileError("--inject", None, field_name, message)


def parse_inject(text: str, unit_ids: Sequence[str], n_rotors: int) -> FaultSpec:
    """Parse one ``--inject`` value: ``t=12,unit=u4,fault=unit`` or ``...,fault=0+1``.

    Parameters
    ----------
    text : str
        Comma-separated ``key=value`` pairs: ``t`` (mission s, >= 0), ``unit`` (an id),
        ``fault`` (``unit`` or rotor indices joined by ``+``).
    unit_ids : sequence of str
        The swarm's ids.
    n_rotors : int
        Rotors of the unit type.

    Returns
    -------
    FaultSpec

    Raises
    ------
    SwarmFileError
        Naming the key that is missing or wrong.

    Examples
    --------
    >>> parse_inject("t=12,unit=u4,fault=0+1", ["u4"], 4)
    FaultSpec(t=12.0, unit='u4', fault=(0, 1), source='--inject')
    """
    pairs: dict[str, str] = {}
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise _bad("inject", f"{part!r} is not key=value (expected t=S,unit=ID,fault=...)")
        k, v = (s.strip() for s in part.split("=", 1))
        if k not in ("t", "unit", "fault"):
            raise _bad(k, f"unknown key {k!r} (valid keys: t, unit, fault)")
        if k in pairs:
            raise _bad(k, f"{k} given twice")
        pairs[k] = v
    for k in ("t", "unit", "fault"):
        if k not in pairs:
            raise _bad(k, f"missing {k} (expected t=S,unit=ID,fault=unit|R+R...)")
    try:
        t = float(pairs["t"])
    except ValueError:
        raise _bad("t", f"must be a number of seconds, got {pairs['t']!r}") from None
    if not t >= 0 or t == float("inf"):
        raise _bad("t", f"must be a finite time >= 0 s, got {pairs['t']!r}")
    unit = pairs["unit"]
    if unit not in set(unit_ids):
        raise _bad("unit", f"unknown unit {unit!r} (units: {', '.join(unit_ids)})")
    fv = pairs["fault"]
    if fv == "unit":
        fault: str | tuple[int, ...] = "unit"
    else:
        try:
            rotors = [int(r) for r in fv.split("+")]
        except ValueError:
            raise _bad("fault", f"must be 'unit' or rotor indices joined by '+', got {fv!r}"
                       ) from None
        if len(set(rotors)) != len(rotors):
            raise _bad("fault", f"a rotor is listed twice in {fv!r}")
        bad = [r for r in rotors if not 0 <= r < n_rotors]
        if bad:
            raise _bad("fault", f"rotor index {bad[0]} is out of range (rotors 0..{n_rotors - 1})")
        fault = tuple(sorted(rotors))
    return FaultSpec(t, unit, fault, "--inject")


def with_injected(mission: Mission | None, injected: Iterable[FaultSpec]) -> Mission | None:
    """The mission with the ``--inject`` faults added (a default hover mission when the swarm
    file has none but faults are injected); None when there is neither."""
    extra = tuple(injected)
    if mission is None:
        if not extra:
            return None
        last = max(f.t for f in extra)
        mission = Mission(hover_s=max(DEFAULT_HOVER_S, last + DEFAULT_HOVER_S))
    return replace(mission, faults=tuple(sorted(mission.faults + extra, key=lambda f: f.t)))
