"""The flight controller of every rigid body: geometric SE(3) tracking and control allocation.

Pure, vectorized over bodies (B) and over rotors (N, every rotor of every unit).

:func:`se3_wrench` is the geometric tracking controller on SE(3) of Lee, Leok and McClamroch
("Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010): the wanted force
``F = M (-kx e_x - kv e_v + g e3 + a_d)`` (its tilt bounded), the desired attitude ``R_d`` whose
third axis is ``F / |F|`` and whose first axis points along the yaw setpoint, the thrust
``T = F . R e3`` and the torque ``tau = J (-kR e_R - kW e_W) + W x J W`` with
``e_R = vee(R_d^T R - R^T R_d) / 2`` and ``e_W = W`` (the desired angular rate and its
derivative, small on the smooth 7th-order setpoints, are left out). The gains are
natural frequencies and damping ratios, scaled by the body's mass and inertia, so one set
serves a single unit and a 10x10 assembly.

:func:`allocate` turns the wanted wrench ``u = [T, tau_x, tau_y, tau_z]`` into rotor
thrust commands ``0 <= f <= f_max`` over the rotors a body believes work, with priorities:
thrust and roll/pitch torque first (a redistributed pseudo-inverse: the minimum-norm solution,
saturated rotors fixed at their bound and the rest re-solved, a few rounds), yaw last (added
along the direction of the null space of the first three rows, as far as the bounds allow).
A wrench outside what the rotors can give comes out as the nearest the rounds find, never
more: a body whose hover wrench is outside its zonotope (CM <= 0) cannot hold its attitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AttitudeGains", "cross_rows", "norm_rows", "se3_wrench", "physical_columns",
           "gram_inverse", "allocate", "vee_error"]

_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class AttitudeGains:
    """Gains of the SE(3) controller.

    Attributes
    ----------
    kp : float
        Position gain kx / M, 1/s^2.
    kd : float
        Velocity gain kv / M, 1/s.
    att_freq : float
        Natural frequency of the attitude loop, rad/s (kR = J att_freq^2).
    att_damping : float
        Damping ratio of the attitude loop (kW = 2 J att_damping att_freq).
    max_tilt : float
        Largest tilt of the wanted force from the vertical, rad.
    att_integral_time : float
        Integral time of the attitude loop, s (an integral of ``e_R`` with the gain
        ``J att_freq^2 / att_integral_time``, as the firmware's attitude PID has one): it
        drives a rotor whose thrust does not come to full command.
    att_integral_limit : float
        Bound of each component of that integral, rad s (anti-windup).
    """

    kp: float = 25.0
    kd: float = 10.0
    att_freq: float = 20.0
    att_damping: float = 0.9
    max_tilt: float = 0.35
    att_integral_time: float = 0.5
    att_integral_limit: float = 0.2


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (B, 3) arrays (np.cross is slow on short rows)."""
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def norm_rows(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of every row of ``x`` (B, k): what ``np.linalg.norm(x, axis=1)``
    computes, the same operations, without its argument handling (a tenth of the cost on
    a few rows)."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def vee_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """Attitude error ``e_R = vee(R_d^T R - R^T R_d) / 2``, shape (B, 3)."""
    E = np.einsum("bji,bjk->bik", Rd, R)  # Rd^T R
    out = np.empty((len(E), 3))
    out[:, 0] = E[:, 2, 1] - E[:, 1, 2]
    out[:, 1] = E[:, 0, 2] - E[:, 2, 0]
    out[:, 2] = E[:, 1, 0] - E[:, 0, 1]
    return 0.5 * out


def se3_wrench(
    R: np.ndarray, omega: np.ndarray, J: np.ndarray, mass: np.ndarray,
    pos: np.ndarray, vel: np.ndarray, pos_d: np.ndarray, vel_d: np.ndarray,
    acc_d: np.ndarray, yaw_d: np.ndarray, gravity: float, gains: AttitudeGains,
    integral: np.ndarray, h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wanted thrust and torque of every body (Lee, Leok, McClamroch 2010).

    Parameters
    ----------
    R : ndarray (B, 3, 3)
        Measured attitude, body to world.
    omega : ndarray (B, 3)
        Measured angular velocity, body frame, rad/s.
    J : ndarray (B, 3, 3)
        Inertia about the centre of mass, body frame, kg m^2.
    mass : ndarray (B,)
        kg.
    pos, vel : ndarray (B, 3)
        Measured position m and velocity m/s.
    pos_d, vel_d, acc_d : ndarray (B, 3)
        Setpoint, m, m/s, m/s^2.
    yaw_d : ndarray (B,)
        Yaw setpoint, rad.
    gravity : float
        m/s^2.
    gains : AttitudeGains
    integral : ndarray (B, 3)
        Integral of the attitude error so far, rad s.
    h : float
        Control period, s.

    Returns
    -------
    thrust : ndarray (B,)
        N along the body's z axis.
    torque : ndarray (B, 3)
        N m, body frame.
    integral : ndarray (B, 3)
        The integral after this period.
    """
    g = gains
    F = mass[:, None] * (g.kp * (pos_d - pos) + g.kd * (vel_d - vel) + acc_d + gravity * _E3)
    # keep the wanted force upward and within max_tilt of the vertical
    fz = np.maximum(F[:, 2], 0.05 * mass * gravity)
    fh = np.hypot(F[:, 0], F[:, 1])
    lim = np.tan(g.max_tilt) * fz
    k = np.where(fh > lim, lim / np.maximum(fh, 1e-12), 1.0)
    F[:, 0] *= k
    F[:, 1] *= k
    F[:, 2] = fz
    b3 = F / norm_rows(F)[:, None]
    b1c = np.zeros((len(F), 3))
    b1c[:, 0] = np.cos(yaw_d)
    b1c[:, 1] = np.sin(yaw_d)
    b2 = cross_rows(b3, b1c)
    b2 /= np.maximum(norm_rows(b2), 1e-12)[:, None]
    b1 = cross_rows(b2, b3)
    Rd = np.empty((len(F), 3, 3))  # columns b1, b2, b3
    Rd[:, :, 0], Rd[:, :, 1], Rd[:, :, 2] = b1, b2, b3
    thrust = np.einsum("bi,bi->b", F, R[:, :, 2])
    eR = vee_error(R, Rd)
    Jw = np.einsum("bij,bj->bi", J, omega)
    integral = np.clip(integral + eR * h, -g.att_integral_limit, g.att_integral_limit)
    ang = -(g.att_freq**2) * (eR + integral / g.att_integral_time) \
        - 2.0 * g.att_damping * g.att_freq * omega
    torque = np.einsum("bij,bj->bi", J, ang) + cross_rows(omega, Jw)
    return thrust, torque, integral


def physical_columns(B_paper: np.ndarray) -> np.ndarray:
    """Rotor wrench columns in the body frame from the project's allocation matrix.

    :func:`transformars.cm.allocation_matrix` follows the paper's rows ``[1, -y, x, s k_u]``;
    a thrust ``f`` along body z at ``(x, y)`` gives the torque ``(x, y, 0) x (0, 0, f) =
    (y f, -x f, 0)`` about the centre of mass, so the roll and pitch rows change sign (the
    zonotope, hence the CM, is the same up to that reflection).

    Parameters
    ----------
    B_paper : ndarray (4, N)

    Returns
    -------
    ndarray (N, 4)
        ``[1, y, -x, s k_u]`` per rotor.
    """
    return (B_paper * np.array([1.0, -1.0, -1.0, 1.0])[:, None]).T


def _gram(cols: np.ndarray, rb: np.ndarray, n_bodies: int, rows: int) -> np.ndarray:
    """Per-body sum of outer products of the first ``rows`` entries of ``cols``, (B, r, r)."""
    c = cols[:, :rows]
    outer = (c[:, :, None] * c[:, None, :]).reshape(len(c), rows * rows)
    idx = (rb[:, None] * (rows * rows) + np.arange(rows * rows)[None, :]).ravel()
    G = np.bincount(idx, weights=outer.ravel(), minlength=n_bodies * rows * rows)
    return G.reshape(n_bodies, rows, rows)


def _body_sum(x: np.ndarray, rb: np.ndarray, n_bodies: int) -> np.ndarray:
    """Per-body sums of the rows of x (N, C), shape (B, C)."""
    C = x.shape[1]
    idx = (rb[:, None] * C + np.arange(C)[None, :]).ravel()
    return np.bincount(idx, weights=x.ravel(), minlength=n_bodies * C).reshape(n_bodies, C)


def _rpi(wrench: np.ndarray, cols: np.ndarray, rb: np.ndarray, nb: int, f_max: float,
         rounds: int) -> tuple[np.ndarray, np.ndarray]:
    """Redistributed pseudo-inverse over thrust, roll and pitch: (commands (N,), free (N,))."""
    usable = np.any(cols != 0.0, axis=1)
    free = usable.copy()
    fixed = np.zeros(len(cols))
    f = fixed
    eye = np.eye(3)
    for _ in range(rounds):
        cf = cols * free[:, None]
        G = _gram(cf, rb, nb, 3)
        G += (1e-9 * (np.trace(G, axis1=1, axis2=2) + 1e-12))[:, None, None] * eye
        done = _body_sum(cols[:, :3] * fixed[:, None], rb, nb)
        lam = np.linalg.solve(G, (wrench[:, :3] - done)[:, :, None])[:, :, 0]
        f = np.where(free, np.einsum("ni,ni->n", cf[:, :3], lam[rb]), fixed)
        over, under = free & (f > f_max), free & (f < 0.0)
        if not (over.any() or under.any()):
            break
        fixed = np.where(over, f_max, np.where(under, 0.0, fixed))
        free = free & ~over & ~under
    return np.clip(f, 0.0, f_max) * usable, free


def _miss(wrench: np.ndarray, cols: np.ndarray, f: np.ndarray, rb: np.ndarray,
          nb: int) -> np.ndarray:
    """Per-body error in thrust, roll and pitch torque of the commands ``f``, shape (B,)."""
    got = _body_sum(cols[:, :3] * f[:, None], rb, nb)
    return np.abs(got - wrench[:, :3]).sum(axis=1)


TILT_WEIGHT = 100.0
"""Weight of the roll and pitch torque rows against the thrust row (per N m against per N) in
the bounded least squares of a body whose wrench the pseudo-inverse rounds cannot give."""


def gram_inverse(cols: np.ndarray, rb: np.ndarray, n_bodies: int) -> np.ndarray:
    """Inverse of each body's ``C C^T`` over its rotor columns (lightly regularized), (B, 4, 4).

    The minimum-norm command of a wrench ``u`` is then ``f_k = c_k . (G_b^-1 u_b)``; it depends
    only on the columns, so a caller may keep it while they do not change.
    """
    G = _gram(cols, rb, n_bodies, 4)
    G += (1e-9 * (np.trace(G, axis1=1, axis2=2) + 1e-12))[:, None, None] * np.eye(4)
    return np.linalg.inv(G)


def allocate(wrench: np.ndarray, cols: np.ndarray, rb: np.ndarray, f_max: float,
             rounds: int = 4, gram_inv: np.ndarray | None = None) -> np.ndarray:
    """Rotor thrust commands for the wanted wrench of every body, tilt and thrust first.

    With ``gram_inv`` (:func:`gram_inverse` of the same columns) the minimum-norm command is
    tried first, and the bodies whose command it leaves within ``[0, f_max]`` keep it (the
    wrench exactly, yaw included); the others, and every body without ``gram_inv``, go through
    the priorities below.

    Parameters
    ----------
    wrench : ndarray (B, 4)
        Wanted ``[T N, tau_x, tau_y, tau_z N m]`` of every body (body frame).
    cols : ndarray (N, 4)
        Each rotor's wrench per newton of command, as the controller believes it (efficiency
        included; all zero for a rotor it knows failed or whose motors are off).
    rb : ndarray (N,) int
        Body of each rotor.
    f_max : float
        Largest command, N.
    rounds : int
        Redistribution rounds.

    Returns
    -------
    ndarray (N,)
        Commands in ``[0, f_max]`` (0 for rotors with a zero column).

    Notes
    -----
    The priorities: a redistributed pseudo-inverse over thrust, roll and pitch, then yaw.
    A body whose thrust, roll and pitch the redistribution rounds miss (near or past the edge
    of what its rotors can give) is solved exactly as a bounded least squares
    (``scipy.optimize.lsq_linear``, BVLS) over its rotors, the roll and pitch rows weighted
    :data:`TILT_WEIGHT` times the thrust row: feasible wrenches come out exact, infeasible
    ones keep the body level before they keep its thrust.
    """
    nb = len(wrench)
    if gram_inv is not None:
        f = np.einsum("ni,ni->n", cols, np.einsum("bij,bj->bi", gram_inv, wrench)[rb])
        out = (f < 0.0) | (f > f_max)
        if not out.any():
            return f
        bad = np.bincount(rb, weights=out, minlength=nb) > 0
        sel = bad[rb]
        remap = np.full(nb, -1)
        remap[bad] = np.arange(int(bad.sum()))
        f = f.copy()
        f[sel] = _prioritized(wrench[bad], cols[sel], remap[rb[sel]], f_max, rounds)
        return f
    return _prioritized(wrench, cols, rb, f_max, rounds)


def _prioritized(wrench: np.ndarray, cols: np.ndarray, rb: np.ndarray, f_max: float,
                 rounds: int) -> np.ndarray:
    """:func:`allocate` with its priorities (thrust, roll and pitch; then yaw)."""
    nb = len(wrench)
    usable = np.any(cols != 0.0, axis=1)
    f, free = _rpi(wrench, cols, rb, nb, f_max, rounds)
    tol = 1e-6 * (np.abs(wrench[:, :3]).sum(axis=1) + 1e-9)
    bad = np.nonzero(_miss(wrench, cols, f, rb, nb) > tol)[0]
    if len(bad):
        wts = np.array([1.0, TILT_WEIGHT, TILT_WEIGHT])
        f = f.copy()
        for b in bad:
            idx = np.nonzero((rb == b) & usable)[0]
            if len(idx) == 0:
                continue
            A = cols[idx, :3].T * wts[:, None]
            # imported here: scipy.optimize costs a SITL start about 0.5 s of CPU, and only
            # a saturated rigid body gets this far
            from scipy.optimize import lsq_linear

            res = lsq_linear(A, wrench[b, :3] * wts, bounds=(0.0, f_max), method="bvls")
            f[idx] = np.clip(res.x, 0.0, f_max)
        free = usable & (f > 1e-9) & (f < f_max - 1e-9)
    # yaw last: move along the yaw column's component in the null space of the first three
    # rows of the rotors still free, as far as the bounds allow
    eye = np.eye(3)
    cf = cols * free[:, None]
    G = _gram(cf, rb, nb, 3)
    G += (1e-9 * (np.trace(G, axis1=1, axis2=2) + 1e-12))[:, None, None] * eye
    cross = _body_sum(cf[:, :3] * cf[:, 3:4], rb, nb)
    mu = np.linalg.solve(G, cross[:, :, None])[:, :, 0]
    d = (cf[:, 3] - np.einsum("ni,ni->n", cf[:, :3], mu[rb])) * free
    gain = np.bincount(rb, weights=cols[:, 3] * d, minlength=nb)  # yaw torque per unit step
    yaw_now = np.bincount(rb, weights=cols[:, 3] * f, minlength=nb)
    want = np.where(gain > 1e-12, (wrench[:, 3] - yaw_now) / np.maximum(gain, 1e-12), 0.0)
    # largest |alpha| in the wanted direction that keeps every free rotor within bounds
    s = np.sign(want)[rb] * d
    room = np.where(s > 1e-15, (f_max - f) / np.where(s > 1e-15, s, 1.0),
                    np.where(s < -1e-15, f / np.where(s < -1e-15, -s, 1.0), np.inf))
    lim = np.full(nb, np.inf)
    np.minimum.at(lim, rb, room)
    alpha = np.sign(want) * np.minimum(np.abs(want), lim)
    return np.clip(f + alpha[rb] * d, 0.0, f_max) * usable
