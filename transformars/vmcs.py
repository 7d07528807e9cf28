"""Algorithm 1: the virtual minimum controllable subassembly (VMCS) of a faulty unit.

For a faulty unit, ``C_k`` is the set of every rigidly connected assembly of ``k`` normal
units and that faulty unit (every fixed polyomino of ``k + 1`` cells, with the faulty unit on
each of its cells). Starting from ``k = 1``, ``k`` grows until some member of ``C_k`` has a CM
above the margin (``min_cm``, 0 in the paper); the VMCS is the member with the best CM.
The normal units may come from anywhere in the MARS (that is what makes it *virtual*), so
only the shape matters here; :mod:`transformars.planner` decides which units build it.

The shapes are returned relative to the faulty unit, which sits at (0, 0). All members of
``C_k`` above the margin are returned, best CM first (ties in lexicographic order of the
cells), because the planner needs alternatives when the best one cannot be placed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from transformars.cm import controllability_margin
from transformars.errors import InfeasibleError
from transformars.grid import Cell, neighbours
from transformars.model import UnitType

__all__ = ["VmcsShape", "VMCS_MAX_NORMALS", "polyominoes_containing_origin", "vmcs_shapes"]

VMCS_MAX_NORMALS = 6
"""Largest k searched (a VMCS of 7 cells; 5320 candidate placements of the faulty unit)."""


@dataclass(frozen=True)
class VmcsShape:
    """One member of ``C_k``.

    Attributes
    ----------
    cells : tuple of (int, int)
        Cells relative to the faulty unit, which is at (0, 0); sorted.
    cm : float
        CM of the faulty unit with healthy units on the other cells, N / N m.
    """

    cells: tuple[Cell, ...]
    cm: float

    @property
    def k(self) -> int:
        """Number of normal units."""
        return len(self.cells) - 1


@cache
def polyominoes_containing_origin(size: int) -> tuple[tuple[Cell, ...], ...]:
    """Every fixed polyomino of ``size`` cells that contains (0, 0), each sorted.

    Grown cell by cell from (0, 0); each shape appears once (as a sorted tuple of cells).
    """
    if size < 1:
        return ()
    level = {((0, 0),)}
    for _ in range(size - 1):
        nxt: set[tuple[Cell, ...]] = set()
        for shape in level:
            s = set(shape)
            for c in shape:
                for nb in neighbours(c):
                    if nb not in s:
                        nxt.add(tuple(sorted(s | {nb})))
        level = nxt
    return tuple(sorted(level))


@lru_cache(maxsize=256)
def _shapes_cached(
    efficiency: tuple[float, ...], unit_type: UnitType, min_cm: float, max_normals: int
) -> tuple[VmcsShape, ...]:
    healthy = (1.0,) * unit_type.n_rotors
    for k in range(1, max_normals + 1):
        found = []
        for shape in polyominoes_containing_origin(k + 1):
            eff = np.array([efficiency if c == (0, 0) else healthy for c in shape])
            cm = controllability_margin(shape, eff, unit_type)
            if cm > min_cm:
                found.append(VmcsShape(shape, float(cm)))
        if found:
            found.sort(key=lambda v: (-round(v.cm, 9), v.cells))
            return tuple(found)
    return ()


def vmcs_shapes(
    efficiency: Sequence[float], unit_type: UnitType, *, min_cm: float = 0.0,
    max_normals: int = VMCS_MAX_NORMALS,
) -> tuple[VmcsShape, ...]:
    """Algorithm 1: the members of the smallest ``C_k`` whose CM exceeds ``min_cm``.

    Parameters
    ----------
    efficiency : sequence of float
        Effective rotor efficiencies of the faulty unit (0 for a failed rotor).
    unit_type : UnitType
    min_cm : float
        The margin a flying piece with a faulty unit must exceed (0: "CM positive").
    max_normals : int
        Largest k tried.

    Returns
    -------
    tuple of VmcsShape
        Every member of ``C_k`` for the smallest such k, best CM first; the first one is the
        paper's VMCS.

    Raises
    ------
    InfeasibleError
        When no assembly of up to ``max_normals`` normal units makes it controllable.

    Examples
    --------
    >>> from transformars.model import MARS_QUAD
    >>> v = vmcs_shapes([0, 0, 0, 0], MARS_QUAD)[0]
    >>> v.k, round(v.cm, 4)
    (2, 1.3736)
    """
    eff = tuple(float(e) for e in efficiency)
    out = _shapes_cached(eff, unit_type, float(min_cm), int(max_normals))
    if not out:
        raise InfeasibleError(
            f"no assembly of the faulty unit (rotor efficiencies {list(eff)}) with up to "
            f"{max_normals} normal units has a CM above {min_cm}: it cannot be carried"
        )
    return out
