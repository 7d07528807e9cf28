"""ruckig profiles as exact pieces, the 1 mm refit, and the separated routes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajectories.pieces import PiecewisePolynomial
from trajectories.profiles import (
    Limits,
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
