"""What both MAVLink sides agree on: frames, PX4 modes, and the simulator's small extensions.

Imported by the SITL's MAVLink endpoints (:mod:`sim_backend.mavlink.bridge`) and by the flight
side's backend (:mod:`flight.backends.mavlink_backend`), which also flies real PX4 vehicles, so
it lives in neither; pure Python, no pymavlink or Zenoh import.

Frames
------
The project's world frame is ENU (x east, y north, z up; yaw from +x, counter-clockwise).
MAVLink's local frame is NED (x north, y east, z down; yaw from north, clockwise)::

    x_ned = y_enu     y_ned = x_enu     z_ned = -z_enu
    yaw_ned = pi/2 - yaw_enu  (wrapped to [-pi, pi))

The same swap applies to velocities and accelerations. The map is its own inverse.

PX4 modes
---------
``HEARTBEAT.custom_mode`` of a PX4 vehicle is ``main_mode << 16 | sub_mode << 24``; the modes
used here are :data:`PX4_MODES` (``offboard`` is main mode 6, ``hold`` is AUTO (4) LOITER (3),
``land`` AUTO LAND (6), ``takeoff`` AUTO TAKEOFF (2), ``mission`` AUTO MISSION (4),
``rtl`` AUTO RTL (5), ``position`` POSCTL (3)).

Simulator extensions (not sent by a real vehicle)
--------------------------------------------------
* Docking: ``COMMAND_LONG`` with :data:`CMD_SIM_DOCK` (``MAV_CMD_USER_1`` = 31010),
  ``param1`` = :data:`DOCK` or :data:`UNDOCK`, ``param2..param7`` a bit mask of the partner
  units' indices in swarm-file order, 24 bits per parameter (bit ``k`` of ``param(2 + k // 24)``
  is unit ``k``). A vehicle without docking answers ``MAV_RESULT_UNSUPPORTED``.
* Fault injection: ``COMMAND_LONG`` with :data:`CMD_SIM_FAULT` (``MAV_CMD_USER_2`` = 31011),
  ``param1`` the bit mask of the failing rotors over the unit model's rotor indices (bit
  ``k`` = rotor ``k``; 0 = the whole unit), ``param2`` the SITL time at which to fail, s
  (NaN: now). Acknowledged ACCEPTED once handed to the SITL, DENIED for a bad mask;
  a real vehicle (or endpoints started without injection) answers ``MAV_RESULT_UNSUPPORTED``.
* Body telemetry: ``NAMED_VALUE_INT`` :data:`NV_BODY` (the SITL body id) and :data:`NV_FLAGS`
  (:class:`sim_backend.protocol.StateFlags` bits), ``NAMED_VALUE_FLOAT`` :data:`NV_CM` (the
  body's controllability margin).
* Fault telemetry (:data:`FAULT_TELEMETRY`): besides the simulator's own fault report
  (``sim:fault`` text, ``FAULTY`` flag) the endpoints send what a PX4 vehicle with ESC
  telemetry sends, ``ESC_INFO`` with the failed rotors' ESCs flagged
  (:func:`esc_failure_flags`, rotor ``k`` is ESC ``PX4_QUAD_X_MOTOR_OF_ROTOR[k]``) and
  ``SYS_STATUS`` with the propulsion health bit cleared.
* Events: ``STATUSTEXT`` ``"sim:<kind> <unit,unit,...>: <text>"`` (kind the lower-case name of
  a :class:`sim_backend.protocol.EventKind`), on the endpoint of the first unit involved,
  in MAVLink 2 chunks (``id`` non-zero, ``chunk_seq`` 0, 1, ...) when over 50 bytes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence

import numpy as np

from transformars.rotor_numbering import PX4_QUAD_X_MOTOR_OF_ROTOR

__all__ = [
    "enu_to_ned",
    "ned_to_enu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
    "wrap_pi",
    "PX4_MODES",
    "px4_custom_mode",
    "px4_mode_name",
    "CMD_SIM_DOCK",
    "DOCK",
    "UNDOCK",
    "CMD_SIM_FAULT",
    "rotor_mask",
    "rotors_of_mask",
    "FAULT_TELEMETRY",
    "ESC_FAILURE_GENERIC",
    "esc_failure_flags",
    "rotors_of_esc_flags",
    "parse_fault_text",
    "unit_mask_params",
    "unit_mask_indices",
    "NV_BODY",
    "NV_FLAGS",
    "NV_CM",
    "SIM_TEXT_PREFIX",
    "format_sim_event",
    "parse_sim_event",
    "DEFAULT_BASE_PORT",
    "PX4_PARAMS",
]

DEFAULT_BASE_PORT = 14560
"""UDP port of the first unit's endpoint; unit ``k`` (swarm-file order) listens on base + k."""


def wrap_pi(a: float) -> float:
    """Angle ``a`` (rad) wrapped to [-pi, pi)."""
    return (float(a) + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """A position, velocity or acceleration (..., 3) from ENU to NED (m, m/s, m/s^2)."""
    a = np.asarray(v, dtype=float)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def ned_to_enu(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """A position, velocity or acceleration (..., 3) from NED to ENU (the same swap)."""
    return enu_to_ned(v)


def yaw_enu_to_ned(yaw: float) -> float:
    """Yaw (rad) from ENU (from +x east, counter-clockwise) to NED (from north, clockwise)."""
    return wrap_pi(math.pi / 2.0 - float(yaw))


def yaw_ned_to_enu(yaw: float) -> float:
    """Yaw (rad) from NED to ENU (the same reflection)."""
    return wrap_pi(math.pi / 2.0 - float(yaw))


PX4_MODES: dict[str, tuple[int, int]] = {
    "manual": (1, 0),
    "altitude": (2, 0),
    "position": (3, 0),
    "takeoff": (4, 2),
    "hold": (4, 3),
    "land": (4, 6),
    "mission": (4, 4),
    "rtl": (4, 5),
    "offboard": (6, 0),
}
"""PX4 mode name -> (main mode, sub mode)."""


def px4_custom_mode(name: str) -> int:
    """``HEARTBEAT.custom_mode`` of a PX4 mode name (KeyError for an unknown name)."""
    main, sub = PX4_MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    """The PX4 mode name of ``custom_mode`` (``"mode <main>.<sub>"`` if not in PX4_MODES)."""
    main, sub = (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if m == main and s == sub:
            return name
    return f"mode {main}.{sub}"


CMD_SIM_DOCK = 31010
"""``MAV_CMD_USER_1``: the simulator's dock / undock command (see the module docstring)."""
DOCK = 1
UNDOCK = 2
_MASK_BITS = 24  # integers up to 2**24 are exact in a float32 parameter


def unit_mask_params(indices: Sequence[int]) -> tuple[float, float, float, float, float, float]:
    """``param2..param7`` of a dock command for unit indices (0 .. 143)."""
    words = [0] * 6
    for k in indices:
        k = int(k)
        if not 0 <= k < 6 * _MASK_BITS:
            raise ValueError(f"unit index {k} outside 0..{6 * _MASK_BITS - 1}")
        words[k // _MASK_BITS] |= 1 << (k % _MASK_BITS)
    return tuple(float(w) for w in words)  # type: ignore[return-value]


def unit_mask_indices(params: Sequence[float]) -> list[int]:
    """Unit indices of ``param2..param7`` (inverse of :func:`unit_mask_params`)."""
    out = []
    for w, p in enumerate(params[:6]):
        if not math.isfinite(p) or p < 0:
            continue
        bits = int(round(p))
        for b in range(_MASK_BITS):
            if bits >> b & 1:
                out.append(w * _MASK_BITS + b)
    return out


CMD_SIM_FAULT = 31011
"""``MAV_CMD_USER_2``: the simulator's fault injection (see the module docstring)."""


def rotor_mask(rotors: Iterable[int], n_rotors: int = 4) -> int:
    """``param1`` of :data:`CMD_SIM_FAULT`: bit ``k`` set for each rotor ``k`` (ValueError for
    an index outside ``0..n_rotors - 1``)."""
    mask = 0
    for k in rotors:
        k = int(k)
        if not 0 <= k < n_rotors:
            raise ValueError(f"rotor {k} outside 0..{n_rotors - 1}")
        mask |= 1 << k
    return mask


def rotors_of_mask(mask: int) -> tuple[int, ...]:
    """The rotor indices of a bit mask (inverse of :func:`rotor_mask`)."""
    return tuple(k for k in range(max(int(mask), 0).bit_length()) if int(mask) >> k & 1)


FAULT_TELEMETRY = ("both", "sim", "esc")
"""How the endpoints report a fault: ``sim`` the simulator's messages only (``sim:fault``
STATUSTEXT, ``FAULTY`` flag), ``esc`` only what a PX4 vehicle sends (ESC_INFO, SYS_STATUS),
``both`` (default) everything."""

ESC_FAILURE_GENERIC = 64
"""``ESC_FAILURE_FLAGS``: generic ESC failure (the flag the endpoints set)."""


def esc_failure_flags(failed_rotors: Iterable[int],
                      numbering: Sequence[int] = PX4_QUAD_X_MOTOR_OF_ROTOR,
                      flag: int = ESC_FAILURE_GENERIC) -> tuple[int, ...]:
    """``ESC_INFO.failure_flags`` of a unit whose model rotors ``failed_rotors`` failed.

    Rotor ``k``'s ESC is number ``numbering[k]`` (1-based), at array index ``number - 1``.
    Returns one entry per ESC (``len(numbering)``), ``flag`` for a failed one, else 0.
    """
    out = [0] * len(numbering)
    for k in failed_rotors:
        k = int(k)
        if not 0 <= k < len(numbering):
            raise ValueError(f"rotor {k} outside 0..{len(numbering) - 1}")
        out[int(numbering[k]) - 1] = int(flag)
    return tuple(out)


def rotors_of_esc_flags(index: int, count: int, failure_flags: Sequence[int],
                        numbering: Sequence[int] = PX4_QUAD_X_MOTOR_OF_ROTOR) -> set[int]:
    """Model rotors whose ESC reports a failure in one ESC_INFO (``index``: its first ESC,
    ``count``: the vehicle's ESCs). Any non-zero ``failure_flags`` entry is a failure; ESCs
    beyond ``count`` or without a rotor in ``numbering`` are ignored."""
    out = set()
    for i, f in enumerate(failure_flags):
        esc = int(index) + i
        if esc >= int(count) or not int(f):
            continue
        number = esc + 1
        if number in numbering:
            out.add(list(numbering).index(number))
    return out


_WHOLE = re.compile(r"\bwhole unit failed\b")
_ROTORS = re.compile(r"\brotors?\s+(\d+(?:\s*,\s*\d+)*)\s+failed\b")


def parse_fault_text(text: str, n_rotors: int = 4) -> str | tuple[int, ...] | None:
    """The fault of a SITL fault event's text: ``"unit"`` (``"u4: whole unit failed; ..."``),
    the rotor indices (``"u4: rotors 0, 1 failed; ..."``), or None when the text names no
    rotor fault (``"u4: link cut by fault injection"``) or a rotor the unit does not have."""
    if _WHOLE.search(text):
        return "unit"
    m = _ROTORS.search(text)
    if m is None:
        return None
    rotors = tuple(sorted({int(x) for x in re.findall(r"\d+", m.group(1))}))
    if not rotors or rotors[-1] >= n_rotors:
        return None
    return rotors


NV_BODY = "body"
NV_FLAGS = "flags"
NV_CM = "cm"
SIM_TEXT_PREFIX = "sim:"


def format_sim_event(kind: str, units: Sequence[str], text: str) -> str:
    """The STATUSTEXT of a SITL event (sent in 50-byte MAVLink 2 chunks when longer)."""
    return f"{SIM_TEXT_PREFIX}{kind} {','.join(units)}: {text}"


def parse_sim_event(text: str) -> tuple[str, tuple[str, ...], str] | None:
    """(kind, units, text) of a STATUSTEXT made by :func:`format_sim_event`, else None."""
    if not text.startswith(SIM_TEXT_PREFIX):
        return None
    head, _, rest = text[len(SIM_TEXT_PREFIX):].partition(": ")
    kind, _, units = head.partition(" ")
    if not kind:
        return None
    return kind, tuple(u for u in units.split(",") if u), rest


PX4_PARAMS: dict[str, float] = {
    "MPC_TKO_SPEED": 1.5,  # take-off climb speed, m/s
    "MPC_LAND_SPEED": 0.7,  # landing descent speed, m/s
    "MIS_TAKEOFF_ALT": 2.5,  # take-off height when NAV_TAKEOFF gives none, m
    "COM_OF_LOSS_T": 1.0,  # offboard setpoint loss timeout, s
    "COM_OBL_RC_ACT": 0.0,  # offboard loss action: 0 hold (then land), 4 land
    "COM_DL_LOSS_T": 3.0,  # ground-station heartbeat loss timeout, s (then land)
    "COM_DISARM_LAND": 1.0,  # auto-disarm after landing, s
    "SIM_FS_HOLD_T": 1.0,  # hold time of the offboard-loss fail-safe before landing, s
    "MPC_XY_CRUISE": 1.0,  # mission and return speed, m/s (PX4: 5; a lab-sized default)
    "RTL_RETURN_ALT": 1.0,  # return altitude above home, m (PX4: 60; a lab-sized default)
}
"""The parameters an endpoint serves (PARAM_SET / PARAM_REQUEST_*), with their defaults."""
