"""The baselines of the paper's comparison, as strategies of the shared engine.

``gandhi2020`` (ref [9], Gandhi et al., RA-L 2020)
    Each faulty unit is carried by a single functional unit attached to it (the pair with the
    best CM among the attached neighbours; a unit is brought when none is attached). The
    method reasons about failed rotors only and takes a whole-unit fault as four failed
    rotors, so it does not check the pair's controllability: a dead unit's pair has a
    negative CM (-4.22 with ``mars_quad``), which verification reports. Blockers wait at
    hand-placed positions, here the nearest free cell of their row outside the target; the
    remaining units are assembled as in TransforMARS.
``huang2025`` (ref [10], Huang et al., ICRA 2025)
    The minimum controllable subassembly is chosen among the units already attached to the
    faulty unit (no unit is brought); blockers that touch each other leave together (a
    disassembly into subassemblies) for the waiting position next to the assembly
    with the highest CM after the move (among the four nearest), and every assembly move is
    the admissible one with the highest CM after it. Supports one faulty unit and a
    full rectangular M x N assembly only; other input raises
    :class:`~transformars.errors.UnsupportedError` naming the limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from transformars.engine import Strategy
from transformars.errors import UnsupportedError
from transformars.grid import Cell

__all__ = ["STRATEGIES", "strategy_for", "check_supported", "is_rectangle"]

STRATEGIES: dict[str, Strategy] = {
    "transformars": Strategy("transformars"),
    "gandhi2020": Strategy("gandhi2020", vmcs="single", enforce_safety=False,
                           clearance="same-row", assembly="conflict-free",
                           fill_objective="max-cm"),
    "huang2025": Strategy("huang2025", vmcs="attached", enforce_safety=True,
                          clearance="outside", assembly="max-cm", fill_objective="max-cm",
                          group_blockers=True),
}
"""The engine strategy of each method."""


def strategy_for(method: str, clearance_rule: str = "relocation") -> Strategy:
    """The strategy of ``method``; the clearance rule applies to TransforMARS only."""
    s = STRATEGIES[method]
    if method == "transformars" and clearance_rule != s.clearance:
        s = replace(s, clearance=clearance_rule)
    return s


def is_rectangle(cells: Sequence[Cell]) -> bool:
    """True when the cells fill their bounding box exactly (an M x N assembly)."""
    if not cells:
        return False
    xs = [c[0] for c in cells]
    ys = [c[1] for c in cells]
    area = (max(xs) - min(xs) + 1) * (max(ys) - min(ys) + 1)
    return area == len(set(cells))


def check_supported(method: str, cells: Sequence[Cell], faulty: Sequence[bool],
                    target: Sequence[Cell]) -> None:
    """Raise UnsupportedError when ``method`` cannot take this input (module docstring)."""
    if method != "huang2025":
        return
    nf = sum(bool(f) for f in faulty)
    if nf > 1:
        raise UnsupportedError(
            f"huang2025 (ref [10]) handles a single faulty unit; this MARS has {nf}")
    if not is_rectangle(list(cells)) or not is_rectangle(list(target)):
        raise UnsupportedError(
            "huang2025 (ref [10]) handles full rectangular M x N assemblies only; this "
            "assembly or its target is not one")
