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

from flight.transport import UnitState

__all__ = ["LOG_HEADER", "StateRecorder", "read_log", "write_outputs", "verdict_line"]

LOG_HEADER = ("t", "unit", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
"""Columns of LOG.csv."""


class StateRecorder:
    """Keeps the states handed to it (thread-safe); call it as a state listener."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._rows: list[tuple] = []
        self._last_t: dict[str, float] = {}

    def __call__(self, state: UnitState) -> None:
        """Record one state (a repeat of the unit's last measurement time is skipped)."""
        p, v = state.position, state.velocity
        row = (float(state.t), state.unit, float(p[0]), float(p[1]), float(p[2]),
               float(v[0]), float(v[1]), float(v[2]), float(state.roll), float(state.pitch),
               float(state.yaw))
        with self._lock:
            if self._last_t.get(state.unit) == row[0]:
                return
            self._last_t[state.unit] = row[0]
            self._rows.append(row)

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
        rows = self.rows()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(LOG_HEADER)
            for r in rows:
                w.writerow([f"{r[0]:.4f}", r[1], *(f"{x:.5f}" for x in r[2:])])
        return len(rows)


def read_log(path: str | os.PathLike) -> list[dict]:
    """Rows of a LOG.csv as dicts (floats for every column but ``unit``)."""
    with open(path, newline="") as fh:
        out = []
        for row in csv.DictReader(fh):
            out.append({k: (v if k == "unit" else float(v)) for k, v in row.items()})
        return out


def write_outputs(report: Any, *, report_path: str | None = None,
                  recorder: StateRecorder | None = None, log_path: str | None = None) -> None:
    """Write ``report.to_dict()`` as REPORT.json to ``report_path`` and the recorder's states
    as LOG.csv to ``log_path``, each when given (a flight or mission report)."""
    if report_path:
        with open(report_path, "w") as fh:
            json.dump(report.to_dict(), fh, indent=2)
            fh.write("\n")
    if recorder is not None and log_path:
        recorder.write_csv(log_path)


def verdict_line(report: Any) -> str:
    """``OK: ...`` or ``FAILED: ...`` with the reason, target error (m), largest tracking error
    (m), flight time (transport s) and wall time (s) of a flight or mission report."""
    err = "n/a" if report.target_error is None else f"{report.target_error:.4f} m"
    return (f"{'OK' if report.ok else 'FAILED'}: {report.reason}; target error {err}, max "
            f"tracking error {report.max_tracking_error:.3f} m, flight {report.duration:.1f} s "
            f"in {report.wall_time:.1f} s wall")
