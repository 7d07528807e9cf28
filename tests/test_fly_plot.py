"""``fly --plot``: the CM over mission time, then the position and attitude of every unit
(the paper's Fig. 3(b)), drawn from a report and the LOG.csv rows. No process started."""

from __future__ import annotations

import numpy as np
import pytest

from flight.recovery import FaultRecord
from flight.report import FlightReport, Outcome, plot_cm

pytest.importorskip("matplotlib")


def _report(t_takeoff: float) -> FlightReport:
    return FlightReport(
        ok=True, outcome=Outcome.COMPLETED, reason="flown", events=(), final={}, target={},
        landing_target={}, target_error=0.0, max_tracking_error=0.01, duration=10.0,
        wall_time=1.0, cm_trace=tuple((t, 2.0 - 0.1 * t) for t in np.arange(0.0, 10.0, 0.5)),
        recoveries=((4.0, 7.0),), t_takeoff=t_takeoff,
        faults=(FaultRecord("u2", (0,), t_takeoff + 3.5, t_takeoff + 3.6, 3.5, "mission"),))


def _rows(t_takeoff: float) -> list[tuple]:
    """Two units docked (same motion, 0.53 m apart) and one that moves and tilts."""
    rows = []
    for t in np.arange(0.0, 10.0, 0.1):
        tt = t_takeoff + t
        z = min(1.0, t / 3.0)
        rows.append((tt, "u1", 0.0, 0.0, z, 0, 0, 0, 0.0, 0.0, 0.0))
        rows.append((tt, "u2", 0.53, 0.0, z, 0, 0, 0, 0.0, 0.0, 0.0))
        x = 1.06 + 0.3 * max(0.0, t - 4.0)
        rows.append((tt, "u3", x, 0.0, z, 0.3, 0, 0, 0.05 * np.sin(t), 0.1 * np.cos(t), 0.01))
    return rows


def _image(path):
    import matplotlib.image

    return matplotlib.image.imread(str(path))


def test_the_plot_draws_the_cm_then_position_and_attitude_of_every_unit(tmp_path):
    with_states, cm_only = tmp_path / "fly.png", tmp_path / "cm.png"
    plot_cm(_report(12.0), str(with_states), title="t", rows=_rows(12.0))
    plot_cm(_report(12.0), str(cm_only), title="t")
    full, cm = _image(with_states), _image(cm_only)
    # six panels (CM; x, y, z; roll and pitch; yaw) at 2.2 in each, 120 dpi; the CM alone is
    # the one 4 in panel it always was
    assert full.shape[0] == round(6 * 2.2 * 120) and cm.shape[0] == round(4 * 120)
    # every panel holds drawn lines: in each sixth of the height some pixels are coloured
    # (not grey-levels: the units' line colours)
    rgb = full[..., :3]
    coloured = (rgb.max(axis=2) - rgb.min(axis=2)) > 0.2
    sixth = full.shape[0] // 6
    for k in range(6):
        assert coloured[k * sixth:(k + 1) * sixth].sum() > 200, f"panel {k + 1} is empty"
