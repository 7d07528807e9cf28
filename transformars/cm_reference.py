"""The straightforward per-triple controllability margin: the baseline and a cross-check.

Every triple of active rotor columns gives a candidate facet normal (the generalised cross
product in R^4); rank-deficient triples are skipped. O(R^3) normals of O(R) work each: use it to
check :func:`transformars.cm.controllability_margin` on small assemblies and as the speed
baseline in ``bench/``.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np

from transformars.cm import allocation_matrix, hover_point, projection_margin
from transformars.grid import Cell
from transformars.model import UnitType

__all__ = ["reference_margin"]


def _cross4(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Generalised cross product of rows of a, b, c (each (m, 4)): orthogonal to all three."""
    m = np.stack([a, b, c], axis=1)  # (m, 3, 4)
    out = np.empty((len(a), 4))
    for k in range(4):
        minor = np.delete(m, k, axis=2)
        out[:, k] = (-1) ** k * np.linalg.det(minor)
    return out


def reference_margin(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, unit_type: UnitType, *,
    chunk: int = 20000,
) -> float:
    """CM by enumerating all column triples (same contract as ``controllability_margin``)."""
    cells = np.asarray(cells, dtype=int).reshape(-1, 2)
    eta = np.asarray(efficiency, dtype=float).reshape(-1)
    B = allocation_matrix(cells, eta, unit_type)
    G = hover_point(len(cells), unit_type)
    F = unit_type.max_rotor_thrust
    A = B[:, eta > 0]
    if A.shape[1] < 4 or np.linalg.matrix_rank(A, tol=1e-9) < 4:
        return projection_margin(B, G, F)
    cols = A.T
    c0 = A.sum(axis=1) * F / 2 - G
    best = np.inf
    triples = combinations(range(len(cols)), 3)
    while True:
        block = np.array(list(_take(triples, chunk)), dtype=int).reshape(-1, 3)
        if len(block) == 0:
            break
        xi = _cross4(cols[block[:, 0]], cols[block[:, 1]], cols[block[:, 2]])
        nrm = np.linalg.norm(xi, axis=1)
        ok = nrm > 1e-9
        xi = xi[ok] / nrm[ok, None]
        if len(xi):
            vals = F / 2 * np.abs(xi @ A).sum(axis=1) - np.abs(xi @ c0)
            best = min(best, float(vals.min()))
    if best > 1e-9:
        return best
    return projection_margin(B, G, F)


def _take(it, n: int) -> list:  # noqa: ANN001 - small private helper
    out = []
    for x in it:
        out.append(x)
        if len(out) == n:
            break
    return out
