"""Recording the measured states of a flight (LOG.csv), and writing a flight's outputs.

A :class:`StateRecorder` is a transport state listener that keeps every state it is handed
(the SITL publishes 50 Hz of SITL time by default) and writes them as CSV with the header
``t,unit,x,y,z,vx,vy,vz,roll,pitch,yaw``: ``t`` in transport-clock seconds, positions in m
(world frame), velocities in m/s, attitude in rad (roll and pitch 0 where the vehicle does not
report them, as the point-mass SITL). :func:`write_outputs` writes REPORT.json and LOG.csv of a
finished flight, :func:`verdict_line` is the last line ``fly`` prints.
"""

from __future__ import annotations

import csv
import json
import os
import threading
from typing import Any

import numpy as np

from flight.transport import UnitState

__all__ = ["LOG_HEADER", "StateRecorder", "read_log", "write_outputs", "verdict_line"]

LOG_HEADER = ("t", "unit", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
"""Columns of LOG.csv."""
_HEADER_LINE = ",".join(LOG_HEADER) + "\r\n"


_ROW = "{:.4f},{},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f}\r\n"
"""One LOG.csv line (what ``csv.writer`` writes for the row's formatted fields)."""


def _csv_field(text: str) -> str:
    """``text`` as ``csv.writer`` writes a field (quoted only when it must be)."""
    if any(c in text for c in ',"\r\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def _format_row(r: tuple) -> str:
    # one format call per row: LOG.csv gets a row per unit per state (50 Hz), formatted
    # field by field through csv.writer this cost a tenth of a lock-step flight's CPU
    return _ROW.format(r[0], _csv_field(r[1]), *r[2:])


class StateRecorder:
    """Keeps the states handed to it (thread-safe); call it as a state listener.

    Parameters
    ----------
    stream_to : str or os.PathLike, optional
        LOG.csv to append every row to as it arrives, flushed once the rows of a measurement
        time are in (when the first row of a later time comes), so that a killed process
        (``kill -9``) leaves a parseable log of the flight so far (but for its last state
        batch); :meth:`write_csv` at the end rewrites it sorted.
    """

    def __init__(self, stream_to: str | os.PathLike | None = None) -> None:
        self._lock = threading.Lock()
        self._rows: list[tuple] = []
        self._lines: list[str] = []  # streaming: each row's formatted line, for write_csv
        self._last_t: dict[str, float] = {}
        self._written_t = float("nan")  # time of the rows written since the last flush
        self._fh = None
        if stream_to is not None:
            self._fh = open(stream_to, "w", newline="")  # noqa: SIM115 - closed by close()
            self._fh.write(_HEADER_LINE)
            self._fh.flush()

    def close(self) -> None:
        """Close the streamed log (idempotent)."""
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def __call__(self, state: UnitState) -> None:
        """Record one state (a repeat of the unit's last measurement time is skipped)."""
        x, y, z = np.asarray(state.position, dtype=float).tolist()
        vx, vy, vz = np.asarray(state.velocity, dtype=float).tolist()
        row = (float(state.t), state.unit, x, y, z, vx, vy, vz, float(state.roll),
               float(state.pitch), float(state.yaw))
        with self._lock:
            if self._last_t.get(state.unit) == row[0]:
                return
            self._last_t[state.unit] = row[0]
            self._rows.append(row)
            if self._fh is not None:
                line = _format_row(row)
                self._lines.append(line)
                if row[0] != self._written_t:  # a flush (a write call) per time, not per row
                    self._fh.flush()
                    self._written_t = row[0]
                self._fh.write(line)

    def __len__(self) -> int:
        with self._lock:
            return len(self._rows)

    def rows(self) -> list[tuple]:
        """The recorded rows ``(t, unit, x, y, z, vx, vy, vz, roll, pitch, yaw)`` sorted by time
        then unit."""
        with self._lock:
            rows = list(self._rows)
        rows.sort(key=lambda r: (r[0], r[1]))
        return rows

    def write_csv(self, path: str | os.PathLike) -> int:
        """Write LOG.csv; returns the number of rows written."""
        self.close()
        with self._lock:
            rows = list(self._rows)
            lines = list(self._lines)
        if len(lines) != len(rows):  # not streamed: format them now
            lines = [_format_row(r) for r in rows]
        order = sorted(range(len(rows)), key=lambda i: (rows[i][0], rows[i][1]))
        tmp = f"{os.fspath(path)}.tmp"
        with open(tmp, "w", newline="") as fh:
            fh.write(_HEADER_LINE)
            fh.writelines(lines[i] for i in order)
        os.replace(tmp, path)
        return len(rows)


def read_log(path: str | os.PathLike) -> list[dict]:
    """Rows of a LOG.csv as dicts (floats for every column but ``unit``); a last row cut
    short (a process killed while writing it) is left out."""
    with open(path, newline="") as fh:
        out = []
        for row in csv.DictReader(fh):
            if any(v is None or v == "" for v in row.values()):
                continue  # cut short
            try:
                out.append({k: (v if k == "unit" else float(v)) for k, v in row.items()})
            except ValueError:
                continue  # cut short inside a number
        return out


def write_outputs(report: Any, *, report_path: str | None = None,
                  recorder: StateRecorder | None = None, log_path: str | None = None) -> None:
    """Write ``report.to_dict()`` as REPORT.json to ``report_path`` and the recorder's states
    as LOG.csv to ``log_path``, each when given (a :class:`flight.report.FlightReport`)."""
    if report_path:
        with open(report_path, "w") as fh:
            json.dump(report.to_dict(), fh, indent=2)
            fh.write("\n")
    if recorder is not None and log_path:
        recorder.write_csv(log_path)


def verdict_line(report: Any) -> str:
    """``OK: ...`` or ``FAILED: ...`` with the reason, target error (m), largest tracking error
    (m), flight time (transport s) and wall time (s) of a :class:`flight.report.FlightReport`."""
    err = "n/a" if report.target_error is None else f"{report.target_error:.4f} m"
    return (f"{'OK' if report.ok else 'FAILED'}: {report.reason}; target error {err}, max "
            f"tracking error {report.max_tracking_error:.3f} m, flight {report.duration:.1f} s "
            f"in {report.wall_time:.1f} s wall")
