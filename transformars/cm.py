"""The controllability margin (CM, paper eqs. 1, 2 and 4), exact and fast.

The feasible control set of an assembly is the zonotope
``Omega = {B f : 0 <= f_k <= f_max}`` in R^4 (thrust, roll, pitch and yaw torque). The CM is
the signed Euclidean distance from the hover point ``G = [n m g, 0, 0, 0]`` to the boundary of
Omega: positive inside, minus the distance from G to Omega outside.

Inside, the CM is the minimum over the facet normals ``xi`` of

    h(xi) = f_max/2 * sum_k |xi . b_k| - |xi . (B f_c - G)|,    f_c = f_max/2,

and ``h`` is an upper bound on the signed distance for *any* unit direction ``xi``, so a
superset of the facet normals gives the exact value (Du et al., JGCD 2015).

The grid makes that superset small. A rotor column is ``eta_k [1, -y_k, x_k, s_k k_u]``; a
normal ``xi`` orthogonal to three columns is ``xi . b = n . p - tau_s`` for a line normal ``n``
in the plane and one offset per spin ``s``: the rotor points of each spin lie on one of two
parallel lines. A rank-3 triple either has three non-collinear points of one spin (then
``n = 0``: the two "yaw" normals) or two points of one spin (which fix the direction of ``n``
and ``tau_s``) and one of the other (which fixes ``tau_{-s}``). So the candidates are, for every
direction through two same-spin rotors, every line of that direction holding two or more rotors
of one spin, paired with every rotor of the other spin. For a direction, the sums over rotors
are evaluated for all candidates at once from sorted projections and prefix sums, so a 10x10
assembly (400 rotors) needs a few million O(1) evaluations instead of 10^7 triples of O(400).

Failed rotors only remove columns and efficiencies only scale them, so the candidates of the
healthy geometry serve every fault pattern of it (see :func:`candidate_normals`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from transformars.grid import Cell, components
from transformars.model import UnitType

__all__ = [
    "rotor_geometry",
    "allocation_matrix",
    "hover_point",
    "controllability_margin",
    "margin_and_normal",
    "facet_minimum",
    "projection_margin",
    "candidate_normals",
    "margins_for_normals",
    "subassembly_margins",
    "system_margin",
]

_TOL = 1e-9


def rotor_geometry(cells: np.ndarray | Sequence[Cell], unit_type: UnitType) -> tuple[
    np.ndarray, np.ndarray
]:
    """Rotor positions relative to the assembly's centre of mass, and their spins.

    Parameters
    ----------
    cells : array_like, shape (n, 2)
        Integer grid cells of the units.
    unit_type : UnitType

    Returns
    -------
    points : ndarray, shape (n * n_rotors, 2)
        Rotor positions, m, unit-major order (unit 0's rotors first).
    spins : ndarray, shape (n * n_rotors,)
        +1 or -1.
    """
    c = np.asarray(cells, dtype=float).reshape(-1, 2) * unit_type.spacing
    c = c - c.mean(axis=0)
    pts = (c[:, None, :] + unit_type.rotor_offsets()[None, :, :]).reshape(-1, 2)
    spins = np.tile(np.asarray(unit_type.rotor_spins, dtype=float), len(c))
    return pts, spins


def allocation_matrix(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, unit_type: UnitType
) -> np.ndarray:
    """Control allocation matrix B, shape (4, n * n_rotors); column k maps rotor thrust, N.

    Rows: thrust (N), roll torque, pitch torque, yaw torque (N m).
    """
    pts, spins = rotor_geometry(cells, unit_type)
    eta = np.asarray(efficiency, dtype=float).reshape(-1)
    cols = np.stack(
        [np.ones(len(pts)), -pts[:, 1], pts[:, 0], spins * unit_type.yaw_torque_coeff]
    )
    return cols * eta[None, :]


def hover_point(n_units: int, unit_type: UnitType) -> np.ndarray:
    """G = [n m g, 0, 0, 0], the control that holds n units in hover."""
    return np.array([n_units * unit_type.weight, 0.0, 0.0, 0.0])


def projection_margin(B: np.ndarray, G: np.ndarray, f_max: float) -> float:
    """Minus the Euclidean distance from G to Omega (0 when G is in Omega).

    Solved as the bounded least-squares problem ``min ||B f - G||, 0 <= f <= f_max``.
    """
    active = np.any(np.abs(B) > 0, axis=0)
    if not active.any():
        return -float(np.linalg.norm(G))
    # imported here: scipy.optimize costs every process that imports this module (the SITL's
    # included) about 0.5 s of CPU, and only a hover point outside Omega gets this far
    from scipy.optimize import lsq_linear

    res = lsq_linear(B[:, active], G, bounds=(0.0, f_max), method="bvls", tol=1e-12)
    dist = float(np.linalg.norm(B[:, active] @ res.x - G))
    return -dist if dist > 1e-9 else 0.0


def _line_normals(points: np.ndarray, spins: np.ndarray) -> np.ndarray:
    """Unit normals of every direction through two rotors of the same spin, shape (D, 2)."""
    angles = []
    for s in (1.0, -1.0):
        p = points[spins == s]
        if len(p) < 2:
            continue
        iu, ju = np.triu_indices(len(p), k=1)
        d = p[ju] - p[iu]
        angles.append(np.mod(np.arctan2(d[:, 1], d[:, 0]), np.pi))
    if not angles:
        return np.zeros((0, 2))
    a = np.unique(np.round(np.concatenate(angles), 10))
    return np.stack([-np.sin(a), np.cos(a)], axis=1)


def _spin_sums(t: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Sorted projections and, at each of them, sum eta|t - tau| and sum eta (t - tau).

    ``t`` has shape (D, N) (one row per direction), ``eta`` shape (N,). Returns ``ts``, ``S``,
    ``L`` and ``start`` (True where a run of two or more equal projections starts), all (D, N).
    """
    order = np.argsort(t, axis=1, kind="stable")
    ts = np.take_along_axis(t, order, axis=1)
    es = eta[order]
    ce = np.cumsum(es, axis=1)
    cet = np.cumsum(es * ts, axis=1)
    te = ce[:, -1:]
    tet = cet[:, -1:]
    S = ts * (2.0 * ce - te) - 2.0 * cet + tet
    L = tet - ts * te
    eq_next = np.zeros_like(ts, dtype=bool)
    eq_next[:, :-1] = np.diff(ts, axis=1) < _TOL
    eq_prev = np.zeros_like(eq_next)
    eq_prev[:, 1:] = eq_next[:, :-1]
    return ts, S, L, eq_next & ~eq_prev


def _xi(n: np.ndarray, tau_plus: float, tau_minus: float, k: float) -> np.ndarray:
    """Unit normal with ``xi . col = n . p - tau_s`` for rotors of spin s."""
    xi = np.array([-0.5 * (tau_plus + tau_minus), -n[1], n[0], -(tau_plus - tau_minus) / (2 * k)])
    return xi / np.linalg.norm(xi)


def facet_minimum(
    points: np.ndarray, spins: np.ndarray, eta: np.ndarray, unit_type: UnitType, weight: float
) -> tuple[float, np.ndarray]:
    """min over the grid's candidate normals of h(xi), and the minimising unit normal.

    Parameters
    ----------
    points, spins : ndarray
        From :func:`rotor_geometry` (all rotors, failed ones included).
    eta : ndarray, shape (R,)
        Rotor efficiencies (0 = failed).
    unit_type : UnitType
    weight : float
        Total weight n m g of the assembly, N.

    Returns
    -------
    (float, ndarray of shape (4,))
        The minimum of h, which equals the CM whenever it is positive and Omega is
        full-dimensional, and the normal attaining it.
    """
    F2 = 0.5 * unit_type.max_rotor_thrust
    k = unit_type.yaw_torque_coeff
    best, best_xi = np.inf, np.array([1.0, 0.0, 0.0, 0.0])
    # The two yaw normals (n = 0): xi = (-s k, 0, 0, 1).
    B = np.stack([np.ones(len(points)), -points[:, 1], points[:, 0], spins * k]) * eta
    Fc = B.sum(axis=1) * F2 - np.array([weight, 0.0, 0.0, 0.0])
    for s in (1.0, -1.0):
        xi = np.array([-s * k, 0.0, 0.0, 1.0]) / np.hypot(k, 1.0)
        v = F2 * np.abs(xi @ B).sum() - abs(xi @ Fc)
        if v < best:
            best, best_xi = float(v), xi
    normals = _line_normals(points, spins)
    plus, minus = spins == 1.0, spins == -1.0
    if len(normals) == 0 or not plus.any() or not minus.any():
        return best, best_xi
    T = normals @ points.T  # (D, R)
    sides = [_spin_sums(T[:, plus], eta[plus]), _spin_sums(T[:, minus], eta[minus])]
    c2 = 1.0 / (4.0 * k * k)
    for line_side, other_side, sign in ((0, 1, 1.0), (1, 0, -1.0)):
        ts_l, S_l, L_l, start = sides[line_side]
        ts_o, S_o, L_o, _ = sides[other_side]
        # the other side's terms per direction, once: F2*S and F2*L + W/2*tau
        a_o = F2 * S_o
        b_o = F2 * L_o + 0.5 * weight * ts_o
        d_idx, j_idx = np.nonzero(start)
        # Process the (line, other rotor) grid in chunks to bound memory.
        chunk = max(1, 2_000_000 // ts_o.shape[1])
        for a in range(0, len(d_idx), chunk):
            dd, jj = d_idx[a : a + chunk], j_idx[a : a + chunk]
            tau_l = ts_l[dd, jj][:, None]
            tau_o = ts_o[dd]
            num = b_o[dd]
            num += (F2 * L_l[dd, jj] + 0.5 * weight * ts_l[dd, jj])[:, None]
            np.abs(num, out=num)
            np.subtract(a_o[dd], num, out=num)
            num += (F2 * S_l[dd, jj])[:, None]
            # |xi| of the candidate: (tau_+ + tau_-)^2 / 4 + 1 + (tau_+ - tau_-)^2 / (4 k^2)
            u = tau_o + tau_l
            v = tau_o - tau_l
            u *= u
            u *= 0.25
            v *= v
            v *= c2
            u += v
            u += 1.0
            np.sqrt(u, out=u)
            num /= u
            flat = int(np.argmin(num))
            v_min = float(num.flat[flat])
            if v_min < best:
                r, c = divmod(flat, num.shape[1])
                tl, to = float(tau_l[r, 0]), float(tau_o[r, c])
                tp, tm = (tl, to) if sign > 0 else (to, tl)
                best, best_xi = v_min, _xi(normals[dd[r]], tp, tm, k)
    return best, best_xi


def margin_and_normal(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, unit_type: UnitType
) -> tuple[float, np.ndarray]:
    """The CM and the unit normal of the binding facet (or of a separating direction).

    Same contract as :func:`controllability_margin`; the normal ``xi`` satisfies
    ``h(xi) >= CM`` with equality when the CM is positive.
    """
    cells = np.asarray(cells, dtype=int).reshape(-1, 2)
    eta = np.asarray(efficiency, dtype=float).reshape(-1)
    if len(cells) == 0:
        raise ValueError("an assembly needs at least one unit")
    if len(eta) != len(cells) * unit_type.n_rotors:
        raise ValueError(
            f"efficiency has {len(eta)} entries, expected {len(cells)} x {unit_type.n_rotors}"
        )
    B = allocation_matrix(cells, eta, unit_type)
    G = hover_point(len(cells), unit_type)
    active = B[:, eta > 0]
    if active.shape[1] < 4 or np.linalg.matrix_rank(active, tol=1e-9) < 4:
        # Omega is flat: G is at best on its boundary; a normal of the flat separates.
        if active.shape[1]:
            xi = np.linalg.svd(active)[0][:, -1]
        else:
            xi = np.array([1.0, 0.0, 0.0, 0.0])
        return projection_margin(B, G, unit_type.max_rotor_thrust), xi
    points, spins = rotor_geometry(cells, unit_type)
    m, xi = facet_minimum(points, spins, eta, unit_type, len(cells) * unit_type.weight)
    if m > _TOL:
        return m, xi
    return projection_margin(B, G, unit_type.max_rotor_thrust), xi


def controllability_margin(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, unit_type: UnitType
) -> float:
    """Controllability margin of one rigid assembly (paper eqs. 1-2).

    Parameters
    ----------
    cells : array_like, shape (n, 2)
        Grid cells of the units (normally one 4-connected piece).
    efficiency : array_like, shape (n, n_rotors)
        Effective rotor efficiencies, 0 for a failed rotor.
    unit_type : UnitType

    Returns
    -------
    float
        Signed distance from the hover point to the boundary of the feasible control set, in
        the mixed units of u = [T (N), tau (N m)]: positive when the assembly can hover and
        reject disturbances, minus the distance to the set otherwise.

    Examples
    --------
    >>> from transformars.model import MARS_QUAD
    >>> round(controllability_margin([(0, 0)], [[1, 1, 1, 1]], MARS_QUAD), 4)
    0.5854
    """
    return margin_and_normal(cells, efficiency, unit_type)[0]


def candidate_normals(cells: np.ndarray | Sequence[Cell], unit_type: UnitType) -> np.ndarray:
    """Explicit unit candidate normals of a shape, shape (K, 4), duplicates removed.

    A superset of the facet normals of ``Omega`` for every fault pattern of the shape (failed
    rotors remove columns, efficiencies scale them). Meant for shapes of up to a few hundred
    rotors; use with :func:`margins_for_normals`.
    """
    points, spins = rotor_geometry(cells, unit_type)
    k = unit_type.yaw_torque_coeff
    out = [np.array([[-k, 0, 0, 1.0], [k, 0, 0, 1.0]]) / np.hypot(k, 1.0)]
    normals = _line_normals(points, spins)
    plus, minus = spins == 1.0, spins == -1.0
    if len(normals) and plus.any() and minus.any():
        T = normals @ points.T
        ts_p, *_, start_p = _spin_sums(T[:, plus], np.ones(plus.sum()))
        ts_m, *_, start_m = _spin_sums(T[:, minus], np.ones(minus.sum()))
        for ts_l, start, ts_o, line_is_plus in (
            (ts_p, start_p, ts_m, True),
            (ts_m, start_m, ts_p, False),
        ):
            d_idx, j_idx = np.nonzero(start)
            if len(d_idx) == 0:
                continue
            tau_l = np.repeat(ts_l[d_idx, j_idx], ts_o.shape[1])
            tau_o = ts_o[d_idx].reshape(-1)
            dirs = np.repeat(normals[d_idx], ts_o.shape[1], axis=0)
            tp, tm = (tau_l, tau_o) if line_is_plus else (tau_o, tau_l)
            # xi . col = n.p - tau_s  ->  xi = (-(tp+tm)/2, -n_y, n_x, -(tp-tm)/(2k))
            xi = np.stack([-0.5 * (tp + tm), -dirs[:, 1], dirs[:, 0], -(tp - tm) / (2 * k)], 1)
            out.append(xi / np.linalg.norm(xi, axis=1, keepdims=True))
    xi = np.concatenate(out)
    # fix the sign (first non-zero entry positive) and drop duplicates
    lead = np.where(np.abs(xi[:, 0]) > 1e-12, xi[:, 0], np.where(np.abs(xi[:, 1]) > 1e-12,
                                                                  xi[:, 1], xi[:, 2]))
    xi = xi * np.where(lead < 0, -1.0, 1.0)[:, None]
    _, keep = np.unique(np.round(xi, 9), axis=0, return_index=True)
    return xi[np.sort(keep)]


def margins_for_normals(
    normals: np.ndarray, cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray,
    unit_type: UnitType,
) -> np.ndarray:
    """h(xi) of every normal for one fault pattern, shape (K,); its minimum bounds the CM."""
    B = allocation_matrix(cells, efficiency, unit_type)
    n = len(np.asarray(cells).reshape(-1, 2))
    F2 = 0.5 * unit_type.max_rotor_thrust
    P = normals @ B
    return F2 * np.abs(P).sum(axis=1) - np.abs(F2 * P.sum(axis=1) - normals[:, 0] * n
                                               * unit_type.weight)


def subassembly_margins(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, faulty: Sequence[bool],
    unit_type: UnitType, *, faulty_only: bool = True,
) -> list[tuple[list[int], float | None]]:
    """CM of each 4-connected subassembly (paper eq. 3).

    Returns a list of (unit indices, CM) in the order of :func:`transformars.grid.components`;
    with ``faulty_only`` the CM of a piece without a faulty unit is None (not computed).
    """
    cells = np.asarray(cells, dtype=int).reshape(-1, 2)
    eff = np.asarray(efficiency, dtype=float).reshape(len(cells), -1)
    out: list[tuple[list[int], float | None]] = []
    for comp in components([tuple(c) for c in cells]):
        if faulty_only and not any(faulty[i] for i in comp):
            out.append((comp, None))
        else:
            out.append((comp, controllability_margin(cells[comp], eff[comp], unit_type)))
    return out


def system_margin(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, faulty: Sequence[bool],
    unit_type: UnitType,
) -> float | None:
    """System CM of a possibly split MARS (paper eq. 4).

    The minimum CM over the subassemblies that hold a faulty unit; None when no unit is faulty.
    """
    pieces = subassembly_margins(cells, efficiency, faulty, unit_type)
    vals = [m for _, m in pieces if m is not None]
    return min(vals) if vals else None
