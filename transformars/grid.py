"""4-connected grid helpers: subassemblies (paper eq. 3) and grid symmetries."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

__all__ = ["Cell", "NEIGHBOURS", "neighbours", "components", "is_connected", "GRID_SYMMETRIES"]

Cell = tuple[int, int]

NEIGHBOURS: tuple[Cell, ...] = ((1, 0), (-1, 0), (0, 1), (0, -1))
"""The four grid moves, in the fixed order used for deterministic tie-breaking."""


def neighbours(cell: Cell) -> list[Cell]:
    """The four 4-adjacent cells of ``cell``."""
    i, j = cell
    return [(i + di, j + dj) for di, dj in NEIGHBOURS]


def components(cells: Sequence[Cell]) -> list[list[int]]:
    """Connected components of the grid graph induced by ``cells`` (paper eq. 3b).

    Parameters
    ----------
    cells : sequence of (int, int)
        Occupied cells; must be distinct.

    Returns
    -------
    list of list of int
        Indices into ``cells``, each component sorted, components ordered by their
        smallest index (deterministic).
    """
    index = {tuple(c): k for k, c in enumerate(cells)}
    seen: set[int] = set()
    out: list[list[int]] = []
    for start in range(len(cells)):
        if start in seen:
            continue
        comp = [start]
        seen.add(start)
        stack = [start]
        while stack:
            k = stack.pop()
            for nb in neighbours(tuple(cells[k])):
                m = index.get(nb)
                if m is not None and m not in seen:
                    seen.add(m)
                    comp.append(m)
                    stack.append(m)
        out.append(sorted(comp))
    return out


def is_connected(cells: Iterable[Cell]) -> bool:
    """True when the cells form one 4-connected assembly (an empty set is not)."""
    cells = list(cells)
    return len(cells) > 0 and len(components(cells)) == 1


def _rot90(c: Cell) -> Cell:
    return (-c[1], c[0])


GRID_SYMMETRIES: tuple[tuple[str, int, bool], ...] = tuple(
    (f"rot{90 * r}{'_mirror' if m else ''}", r, m) for m in (False, True) for r in range(4)
)
"""The eight symmetries of the square grid as (name, quarter turns, mirror in x first)."""


def transform_cell(cell: Cell, quarter_turns: int, mirror: bool) -> Cell:
    """Apply a grid symmetry: optional mirror ``(i, j) -> (-i, j)``, then rotations."""
    c = (-cell[0], cell[1]) if mirror else (cell[0], cell[1])
    for _ in range(quarter_turns % 4):
        c = _rot90(c)
    return c


__all__.append("transform_cell")
