"""Rate-limited complaints: what the endpoints log about bad input, bounded (issue 18).

A flood of malformed messages must not turn into a flood of log lines (or of MALFORMED
events): every complaint is counted, but at most ``burst`` are let through per ``period_s``
and per kind; the next one let through says how many were suppressed meanwhile.

>>> lim = Complaints(burst=2, period_s=1.0)
>>> [lim.allow("malformed", now=0.0) for _ in range(4)]
[0, 0, None, None]
>>> lim.allow("malformed", now=1.5)
2
"""

from __future__ import annotations

import time

__all__ = ["Complaints"]


class Complaints:
    """Per-kind token bucket for log lines and events.

    Parameters
    ----------
    burst : int
        Complaints of one kind let through per period.
    period_s : float
        The period, s (monotonic clock).
    """

    def __init__(self, burst: int = 5, period_s: float = 1.0) -> None:
        self.burst, self.period_s = int(burst), float(period_s)
        self._window: dict[str, tuple[float, int, int]] = {}  # kind -> (start, let, held)
        self.suppressed = 0

    def allow(self, kind: str, now: float | None = None) -> int | None:
        """None to stay quiet, else the number suppressed since the last one let through."""
        t = time.monotonic() if now is None else now
        start, let, held = self._window.get(kind, (t, 0, 0))
        if t - start >= self.period_s:
            start, let = t, 0
        if let < self.burst:
            self._window[kind] = (start, let + 1, 0)
            return held
        self._window[kind] = (start, let, held + 1)
        self.suppressed += 1
        return None
