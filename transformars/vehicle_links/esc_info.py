"""MAVLink ``ESC_INFO`` (common message 290) for the pymavlink that is installed.

PX4 streams ``ESC_INFO`` when its ESCs report telemetry (DShot / UAVCAN); ``failure_flags``
holds one ``ESC_FAILURE_FLAGS`` bit mask per ESC. The message is work in progress in the
MAVLink common set and some pymavlink releases (2.4.50 among them) do not generate it, so a
connection would hand it back as ``UNKNOWN_290``. :func:`install` registers the message in
pymavlink's MAVLink 2 common dialect (only when that dialect lacks it; a pymavlink that has
it keeps its own), so that both the SITL's endpoints and the flight side's connections
encode and decode it; :func:`send_esc_info` sends one.

Wire layout (MAVLink 2, ``CRC_EXTRA`` 251, 46 bytes), as in the MAVLink XML::

    index u8 (instance), time_usec u64, counter u16, count u8, connection_type u8,
    info u8 (online bit mask), failure_flags u16[4], error_count u32[4], temperature i16[4]

``tests/test_mavlink_faults.py`` checks the layout and ``CRC_EXTRA`` against pymavlink's own
generator run on that XML.
"""

from __future__ import annotations

import os
import struct
import threading
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as _mav  # noqa: E402

__all__ = ["ESC_INFO_ID", "ESC_INFO_CRC_EXTRA", "ESC_INFO_XML", "MAVLink_esc_info_message",
           "install", "send_esc_info", "ESC_CONNECTION_TYPE_DSHOT", "TEMPERATURE_UNKNOWN"]

ESC_INFO_ID = 290
ESC_INFO_CRC_EXTRA = 251
ESC_CONNECTION_TYPE_DSHOT = 5
TEMPERATURE_UNKNOWN = 32767
"""``temperature`` of an ESC that does not report it (INT16_MAX)."""

ESC_INFO_XML = """<?xml version="1.0"?>
<mavlink>
  <version>3</version>
  <messages>
    <message id="290" name="ESC_INFO">
      <description>ESC information for lower rate streaming.</description>
      <field type="uint8_t" name="index" instance="true">Index of the first ESC.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp.</field>
      <field type="uint16_t" name="counter">Counter of data packets received.</field>
      <field type="uint8_t" name="count">Total number of ESCs.</field>
      <field type="uint8_t" name="connection_type">Connection type.</field>
      <field type="uint8_t" name="info" display="bitmask">Online bit mask.</field>
      <field type="uint16_t[4]" name="failure_flags" display="bitmask">Failure flags.</field>
      <field type="uint32_t[4]" name="error_count">Errors since boot.</field>
      <field type="int16_t[4]" name="temperature" units="cdegC">Temperature.</field>
    </message>
  </messages>
</mavlink>
"""
"""The message definition (MAVLink XML), for checking the layout with pymavlink's generator."""


class MAVLink_esc_info_message(_mav.MAVLink_message):  # noqa: N801 - pymavlink's naming
    """ESC information for lower rate streaming (MAVLink common 290)."""

    id = ESC_INFO_ID
    msgname = "ESC_INFO"
    fieldnames = ["index", "time_usec", "counter", "count", "connection_type", "info",
                  "failure_flags", "error_count", "temperature"]
    ordered_fieldnames = ["time_usec", "error_count", "counter", "failure_flags",
                          "temperature", "index", "count", "connection_type", "info"]
    fieldtypes = ["uint8_t", "uint64_t", "uint16_t", "uint8_t", "uint8_t", "uint8_t",
                  "uint16_t", "uint32_t", "int16_t"]
    fielddisplays_by_name: dict[str, str] = {"info": "bitmask", "failure_flags": "bitmask"}
    fieldenums_by_name: dict[str, str] = {"connection_type": "ESC_CONNECTION_TYPE",
                                          "failure_flags": "ESC_FAILURE_FLAGS"}
    fieldunits_by_name: dict[str, str] = {"time_usec": "us", "temperature": "cdegC"}
    native_format = bytearray(b"<QIHHhBBBB")
    orders = [5, 0, 2, 6, 7, 8, 3, 1, 4]
    lengths = [1, 4, 1, 4, 4, 1, 1, 1, 1]
    array_lengths = [0, 4, 0, 4, 4, 0, 0, 0, 0]
    crc_extra = ESC_INFO_CRC_EXTRA
    unpacker = struct.Struct("<Q4IH4H4hBBBB")
    instance_field = "index"
    instance_offset = 42

    def __init__(self, index: int, time_usec: int, counter: int, count: int,
                 connection_type: int, info: int, failure_flags: Sequence[int],
                 error_count: Sequence[int], temperature: Sequence[int]) -> None:
        _mav.MAVLink_message.__init__(self, ESC_INFO_ID, "ESC_INFO")
        self._fieldnames = MAVLink_esc_info_message.fieldnames
        self._instance_field = MAVLink_esc_info_message.instance_field
        self._instance_offset = MAVLink_esc_info_message.instance_offset
        self.index = index
        self.time_usec = time_usec
        self.counter = counter
        self.count = count
        self.connection_type = connection_type
        self.info = info
        self.failure_flags = failure_flags
        self.error_count = error_count
        self.temperature = temperature

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        """The framed message (MAVLink 2)."""
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.time_usec, *self.error_count[:4], self.counter, *self.failure_flags[:4],
            *self.temperature[:4], self.index, self.count, self.connection_type, self.info),
            force_mavlink1=force_mavlink1)


_lock = threading.Lock()


def install() -> type:
    """Register ESC_INFO in pymavlink's MAVLink 2 common dialect if it lacks it (idempotent,
    thread-safe); returns the message class the dialect decodes 290 with."""
    with _lock:
        cls = _mav.mavlink_map.get(ESC_INFO_ID)
        if cls is None:
            _mav.mavlink_map[ESC_INFO_ID] = cls = MAVLink_esc_info_message
            if not hasattr(_mav, "MAVLINK_MSG_ID_ESC_INFO"):
                _mav.MAVLINK_MSG_ID_ESC_INFO = ESC_INFO_ID
        return cls


def send_esc_info(mav: Any, *, index: int, time_usec: int, counter: int, count: int,
                  failure_flags: Sequence[int], info: int | None = None,
                  error_count: Sequence[int] = (0, 0, 0, 0),
                  temperature: Sequence[int] = (TEMPERATURE_UNKNOWN,) * 4,
                  connection_type: int = ESC_CONNECTION_TYPE_DSHOT) -> None:
    """Send one ESC_INFO on the pymavlink ``MAVLink`` object ``mav``.

    Parameters
    ----------
    index : int
        Index of the first ESC in this message (0, 4, 8, ...).
    time_usec : int
        Time since boot, us.
    counter : int
        Message counter (wraps at 65536).
    count : int
        ESCs in all ESC_INFO messages of the vehicle.
    failure_flags : sequence of 4 int
        ``ESC_FAILURE_FLAGS`` bit mask of ESC ``index + i``.
    info : int or None
        Online bit mask (default: every ESC of this message that exists).
    """
    cls = install()
    n = max(0, min(4, int(count) - int(index)))
    online = (1 << n) - 1 if info is None else int(info)
    msg = cls(int(index), int(time_usec), int(counter) & 0xFFFF, int(count),
              int(connection_type), online & 0xFF, [int(f) & 0xFFFF for f in failure_flags],
              [int(e) & 0xFFFFFFFF for e in error_count], [int(t) for t in temperature])
    mav.send(msg)


install()
