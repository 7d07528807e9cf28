"""ruckig profiles as exact pieces, the 1 mm refit, and the separated routes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectories.pieces import PiecewisePolynomial
from trajectories.profiles import (
    Limits,
    brake_to_rest,
    fit_pieces,
    max_deviation,
    rest_to_rest,
    ruckig_trajectory,
)
from trajectories.routes import route, segment_distance

LIM = Limits(0.5, 1.0, 2.0)


def ruckig_gap(pieces, start, goal, lim):
    """Largest distance between the pieces and ruckig's own at_time, m."""
    tr = ruckig_trajectory(start, goal, lim)
    pp = PiecewisePolynomial(pieces)
    assert pp.duration == pytest.approx(tr.duration, abs=1e-12)
    ts = np.linspace(0, tr.duration, 300)
    ours = pp.evaluate(ts)[:, :3]
    theirs = np.array([tr.at_time(t)[0] for t in ts])
    return float(np.max(np.linalg.norm(ours - theirs, axis=1)))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=3, max_size=3),
       st.lists(st.floats(-2, 2), min_size=3, max_size=3),
       st.floats(0.1, 2.0), st.floats(0.2, 3.0), st.floats(0.5, 5.0))
def test_pieces_are_the_ruckig_profile(start, goal, v, a, j):
    lim = Limits(v, a, j)
    pieces = rest_to_rest(start, goal, lim)
    if np.max(np.abs(np.subtract(goal, start))) < 1e-12:
        assert pieces == ()
        return
    assert ruckig_gap(pieces, start, goal, lim) < 1e-9
    pp = PiecewisePolynomial(pieces)
    assert np.abs(pp.joints()).max() < 1e-9
    np.testing.assert_allclose(pp.evaluate(pp.duration)[:3], goal, atol=1e-9)
    # phase synchronisation: all axes start and end together, on the straight segment
    ts = np.linspace(0, pp.duration, 50)
    p = pp.evaluate(ts)[:, :3] - np.asarray(start)
    d = np.asarray(goal) - np.asarray(start)
    cross = np.linalg.norm(np.cross(p, d / np.linalg.norm(d)), axis=1)
    assert cross.max() < 1e-9
    for deriv, bound in ((1, v), (2, a), (3, j)):
        assert np.abs(pp.evaluate(ts, deriv)[:, :3]).max() <= bound * (1 + 1e-9)


def test_refit_merges_slow_legs_within_a_millimetre_and_the_limits():
    start, goal = [0, 0, 1], [0.07, 0.0, 1]
    slow = LIM.scaled(0.5)
    exact = rest_to_rest(start, goal, slow)
    fitted = fit_pieces(exact, LIM)
    assert len(fitted) < len(exact)
    assert ruckig_gap(fitted, start, goal, slow) <= 1e-3
    assert max_deviation(exact, fitted) <= 1e-3
    pp = PiecewisePolynomial(fitted)
    ts = np.linspace(0, pp.duration, 400)
    for deriv, bound in ((1, 0.5), (2, 1.0), (3, 2.0)):
        assert np.abs(pp.evaluate(ts, deriv)[:, :3]).max() <= bound
    # continuity with what comes before and after (rest)
    for d in range(3):
        assert np.abs(pp.evaluate(0.0, d)[:3] - PiecewisePolynomial(exact).evaluate(0.0, d)[:3]
                      ).max() < 1e-9
        assert np.abs(pp.evaluate(pp.duration, d)[:3]
                      - PiecewisePolynomial(exact).evaluate(pp.duration, d)[:3]).max() < 1e-9


def test_refit_keeps_pieces_that_would_break_the_jerk_limit():
    exact = rest_to_rest([0, 0, 1], [1.0, 0, 1], LIM)
    assert len(fit_pieces(exact, LIM)) == len(exact)


W, C = 0.53, 0.05


def test_route_along_a_wall_keeps_a_clearance_and_contacts_only_at_the_ends():
    wall = [(i, 0) for i in range(5)]
    path = [(0, 1), (1, 1), (2, 1), (3, 1), (4, 1)]
    legs = route(path, [(0, 0)], wall, W, C)
    assert legs[0].contact and legs[-1].contact
    assert not any(leg.contact for leg in legs[1:-1])
    centres = np.array(wall, float) * W
    for leg in legs[1:-1]:
        assert segment_distance(leg.start, leg.end, centres) >= W + C
    np.testing.assert_allclose(legs[0].start, [0, W])
    np.testing.assert_allclose(legs[-1].end, [4 * W, W])
    # the detach backs off the wall, perpendicular to it
    d = legs[0].end - legs[0].start
    assert d[0] == 0 and d[1] > 0


def test_route_through_a_gap_is_one_slow_axis_aligned_contact_pass():
    obstacles = [(0, 1), (2, 1), (1, -2)]
    legs = route([(1, -1), (1, 0), (1, 1), (1, 2), (1, 3)], [(0, 0)], obstacles, W, C)
    gap = [leg for leg in legs if leg.contact and leg.length > 0.5]
    assert len(gap) == 1
    d = gap[0].end - gap[0].start
    assert d[0] == 0  # along one axis, through the cell centres
    np.testing.assert_allclose(gap[0].start, [W, 0.0])
    np.testing.assert_allclose(gap[0].end, [W, 2 * W])


def test_route_of_a_two_unit_group_accounts_for_every_member():
    # group (0,1)-(1,1) on top of a row; the partner unit must also keep its distance
    row = [(0, 0), (1, 0), (2, 0), (3, 0)]
    legs = route([(0, 1), (0, 2), (1, 2), (2, 2)], [(0, 0), (1, 0)], row, W, C)
    centres = np.array(row, float) * W
    for leg in legs:
        if leg.contact:
            continue
        for off in ((0, 0), (W, 0)):
            o = np.array(off)
            assert segment_distance(leg.start + o, leg.end + o, centres) >= W + C


def test_route_shifts_stay_inside_the_geofence():
    wall = [(i, 0) for i in range(5)]
    path = [(0, 1), (1, 1), (2, 1), (3, 1), (4, 1)]
    # a fence right above the path's centres: the clearance shift (+y) is not allowed
    legs = route(path, [(0, 0)], wall, W, C, bounds=((-1.0, -1.0), (3.0, W + 1e-9)))
    for leg in legs:
        assert leg.start[1] <= W + 1e-9 and leg.end[1] <= W + 1e-9
    assert all(leg.contact for leg in legs)  # it must graze the wall, and says so


# ---------------------------------------------------------------------------- the braking stop

A_MAX, J_MAX = 2.0, 5.0
# ruckig solves its profiles in float64 to well under 1e-9 of the limits; 1e-6 relative
# leaves room for the cubic coefficients rebuilt from its samples
REL = 1e-6


def _check_stop(p, v, a, pieces):
    pp = PiecewisePolynomial(pieces)
    start = pp.evaluate(0.0, 0)[:3], pp.evaluate(0.0, 1)[:3], pp.evaluate(0.0, 2)[:3]
    for got, want in zip(start, (p, v, a)):  # continuous with the moving setpoint
        assert np.allclose(got, want, atol=1e-9)
    T = pp.duration
    assert np.linalg.norm(pp.evaluate(T, 1)[:3]) < 1e-6  # ends at rest
    assert np.linalg.norm(pp.evaluate(T, 2)[:3]) < 1e-6
    for piece in pieces:  # cubics: constant jerk, acceleration linear (extremes at the ends)
        c = piece.coeffs
        assert not np.any(c[:3, 4:])
        assert np.linalg.norm(6.0 * c[:3, 3]) <= J_MAX * (1 + REL)
        for tau in (0.0, piece.duration):
            assert np.linalg.norm(piece.evaluate(tau, 2)[:3]) <= A_MAX * (1 + REL)
    return pp


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-2, 2), min_size=3, max_size=3),
       st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.floats(0.0, 1.0))
def test_a_stop_brakes_within_the_limits_and_ends_at_rest(v, a_dir, a_frac):
    v = np.array(v)
    a = np.array(a_dir)
    n = np.linalg.norm(a)
    a = a / n * a_frac * A_MAX / 2 if n > 1e-9 else np.zeros(3)  # at most half the limit
    p = np.array([0.5, -1.0, 1.0])
    pieces = brake_to_rest(p, v, a, A_MAX, J_MAX, yaw=0.4)
    if np.linalg.norm(v) < 1e-6 and np.linalg.norm(a) < 1e-6:
        assert pieces == ()
        return
    pp = _check_stop(p, v, a, pieces)
    assert np.allclose(pp.evaluate(pp.duration / 2)[3], 0.4)  # yaw held


@pytest.mark.parametrize("speed", [0.1, 0.3, 0.8, 2.0])
def test_a_straight_stop_is_time_optimal_and_stays_on_its_line(speed):
    d = np.array([3.0, -4.0, 0.0]) / 5.0
    v, a = speed * d, 0.5 * A_MAX * d  # accelerating along a straight leg
    pieces = brake_to_rest([0, 0, 1], v, a, A_MAX, J_MAX)
    pp = _check_stop(np.array([0, 0, 1.0]), v, a, pieces)
    ts = np.linspace(0.0, pp.duration, 200)
    off = pp.evaluate(ts)[:, :3] - np.array([0, 0, 1.0])
    assert np.max(np.abs(off @ np.array([4.0, 3.0, 0.0]) / 5.0)) < 1e-9  # on the line
    # from rest acceleration, the time-optimal stop at the jerk limit: 2 sqrt(v / j) below
    # the speed a^2 / j where the acceleration limit is reached
    rest = brake_to_rest([0, 0, 1], v, np.zeros(3), A_MAX, J_MAX)
    T = PiecewisePolynomial(rest).duration
    if speed < A_MAX**2 / J_MAX:
        assert T == pytest.approx(2 * np.sqrt(speed / J_MAX), rel=1e-9)
    else:
        assert T == pytest.approx(speed / A_MAX + A_MAX / J_MAX, rel=1e-9)


def test_a_setpoint_at_rest_needs_no_stop_and_bad_limits_are_refused():
    assert brake_to_rest([0, 0, 1], [0, 0, 0], [0, 0, 0], A_MAX, J_MAX) == ()
    with pytest.raises(ValueError, match="max_jerk"):
        brake_to_rest([0, 0, 1], [1, 0, 0], [0, 0, 0], A_MAX, 0.0)
