"""The horizontal geofence seen from the planning grid (:class:`GridFence`).

Its own module because both the planner (:mod:`transformars.planner`, which keeps every visited
cell inside) and the independent check (:mod:`transformars.verify`, which checks that it did)
need it, and the check must not import the planner. ``transformars.planner.GridFence`` is the
same class.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from transformars.grid import Cell
from transformars.model import FlightParams, Swarm

__all__ = ["GridFence"]


@dataclass(frozen=True)
class GridFence:
    """A horizontal geofence seen from the grid.

    Cell ``(i, j)`` has its centre at ``origin + (i * spacing, j * spacing)``. A unit may
    visit a cell whose centre lies at least ``margin`` inside the fence on both axes.

    Attributes
    ----------
    lo, hi : (float, float)
        Corners ``(xmin, ymin)`` and ``(xmax, ymax)`` of the fence, m.
    origin : (float, float)
        World position of cell (0, 0), m.
    spacing : float
        Grid spacing w, m.
    margin : float
        Distance a visited cell centre keeps from the fence, m.
    """

    lo: tuple[float, float]
    hi: tuple[float, float]
    origin: tuple[float, float] = (0.0, 0.0)
    spacing: float = 1.0
    margin: float = 0.0

    @classmethod
    def from_flight(cls, flight: FlightParams, origin: Sequence[float],
                    spacing: float) -> GridFence | None:
        """The fence of a flight section (None when it has none).

        The margin is half a spacing plus ``flight.clearance``.
        """
        if flight.geofence is None:
            return None
        lo, hi = flight.geofence
        return cls((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])),
                   (float(origin[0]), float(origin[1])), float(spacing),
                   0.5 * float(spacing) + float(flight.clearance))

    @classmethod
    def for_swarm(cls, swarm: Swarm) -> GridFence | None:
        """The fence of a swarm file's flight section, on its grid (None without one)."""
        return cls.from_flight(swarm.flight, swarm.origin, swarm.unit_type.spacing)

    def centre(self, cell: Cell) -> tuple[float, float]:
        """World position of a cell's centre, m."""
        return (self.origin[0] + cell[0] * self.spacing,
                self.origin[1] + cell[1] * self.spacing)

    def contains(self, cell: Cell, margin: float | None = None) -> bool:
        """Whether the cell's centre lies ``margin`` (default :attr:`margin`) inside, m."""
        m = self.margin if margin is None else float(margin)
        x, y = self.centre(cell)
        eps = 1e-9
        return (self.lo[0] + m - eps <= x <= self.hi[0] - m + eps
                and self.lo[1] + m - eps <= y <= self.hi[1] - m + eps)

    def box(self) -> tuple[int, int, int, int]:
        """``(i_min, i_max, j_min, j_max)`` of the cells :meth:`contains` accepts."""
        w, m, eps = self.spacing, self.margin, 1e-9
        out = []
        for a in range(2):
            out.append(math.ceil((self.lo[a] + m - self.origin[a]) / w - eps))
            out.append(math.floor((self.hi[a] - m - self.origin[a]) / w + eps))
        return out[0], out[1], out[2], out[3]

    def describe(self) -> str:
        """The fence in words, for messages."""
        return (f"the geofence x {self.lo[0]:g}..{self.hi[0]:g} m, y {self.lo[1]:g}.."
                f"{self.hi[1]:g} m (cells keep {self.margin:.3f} m inside)")
