"""Piecewise polynomials, the CSV and Poly4D encoders and the upload split."""

import numpy as np
import pytest
from cflib.crazyflie.mem.trajectory_memory import Poly4D

from trajectories.csv_format import read_csv, write_csv
from trajectories.pieces import Piece, PiecewisePolynomial, hold_piece
from trajectories.poly4d import PIECE_BYTES, pack_poly4d, unpack_poly4d
from trajectories.profiles import Limits, rest_to_rest
from trajectories.uploads import pieces_per_half, split_uploads

RNG = np.random.default_rng(7)


def random_traj(n=5):
    return PiecewisePolynomial(tuple(
        Piece(float(RNG.uniform(0.2, 2.0)), RNG.normal(size=(4, 8)) * 0.1) for _ in range(n)))


def test_evaluate_matches_numpy_polynomials_and_holds_outside():
    tr = random_traj()
    starts = np.concatenate([[0], np.cumsum([p.duration for p in tr.pieces])])
    for k, p in enumerate(tr.pieces):
        tau = np.linspace(0, p.duration, 7)[1:-1]
        for d in range(4):
            want = np.stack([np.polynomial.polynomial.polyval(
                tau, np.polynomial.polynomial.polyder(p.coeffs[a], d) if d else p.coeffs[a])
                for a in range(4)], axis=1)
            np.testing.assert_allclose(tr.evaluate(starts[k] + tau, d), want, atol=1e-12)
    end = tr.evaluate(tr.duration)
    np.testing.assert_allclose(tr.evaluate(tr.duration + 5.0), end)
    np.testing.assert_allclose(tr.evaluate(-1.0), tr.evaluate(0.0))
    assert np.all(tr.evaluate(tr.duration + 1.0, 1) == 0)
    assert tr.evaluate(0.3).shape == (4,) and tr.evaluate([0.1, 0.2]).shape == (2, 4)


def test_slice_is_exact_and_local_time_starts_at_zero():
    tr = random_traj()
    t0, t1 = 0.37 * tr.duration, 0.81 * tr.duration
    s = tr.slice(t0, t1)
    assert s.duration == pytest.approx(t1 - t0)
    ts = np.linspace(t0, t1, 50)
    np.testing.assert_allclose(s.evaluate(ts - t0), tr.evaluate(ts), atol=1e-10)
    # a slice on the joints keeps exactly those pieces
    j = tr.start_times
    s2 = tr.slice(j[1], j[3] + 1e-12)
    assert len(s2.pieces) == 2


def test_sample_includes_the_end():
    tr = random_traj(2)
    t, p = tr.sample(10.0)
    assert t[0] == 0 and t[-1] == pytest.approx(tr.duration) and p.shape == (len(t), 4)


def test_piece_rejects_bad_shapes_and_durations():
    with pytest.raises(ValueError):
        Piece(1.0, np.zeros((3, 8)))
    with pytest.raises(ValueError):
        Piece(0.0, np.zeros((4, 8)))
    with pytest.raises(ValueError):
        PiecewisePolynomial(())


def test_csv_round_trip_and_33_columns(tmp_path):
    tr = random_traj()
    f = tmp_path / "u1.csv"
    write_csv(f, tr)
    lines = f.read_text().splitlines()
    assert len(lines) == 1 + len(tr.pieces)
    assert all(len(ln.split(",")) == 33 for ln in lines)
    back = read_csv(f)
    np.testing.assert_array_equal(back.coeff_array, tr.coeff_array)
    np.testing.assert_array_equal(back.durations, tr.durations)


def test_a_one_piece_csv_with_any_header_reads(tmp_path):
    f = tmp_path / "one.csv"
    row = [2.0, 1.0, 0.5] + [0] * 6 + [2.0] + [0] * 7 + [1.0] + [0] * 7 + [0] * 8
    f.write_text("Duration,x^0,x^1,...\n" + ",".join(map(str, row)) + "\n")
    tr = read_csv(f)
    assert len(tr.pieces) == 1 and tr.duration == 2.0
    np.testing.assert_allclose(tr.evaluate(2.0), [2.0, 2.0, 1.0, 0.0])
    bad = tmp_path / "bad.csv"
    bad.write_text("h\n1,2,3\n")
    with pytest.raises(ValueError, match="33 columns"):
        read_csv(bad)


def test_poly4d_bytes_are_cflibs():
    tr = random_traj(3)
    ours = pack_poly4d(tr.pieces)
    theirs = bytearray()
    for p in tr.pieces:
        theirs += Poly4D(p.duration, *(Poly4D.Poly(list(map(float, p.coeffs[a])))
                                       for a in range(4))).pack()
    assert len(ours) == 3 * PIECE_BYTES
    assert ours == bytes(theirs)
    back = unpack_poly4d(ours)
    for a, b in zip(back, tr.pieces):
        np.testing.assert_allclose(a.coeffs, b.coeffs, rtol=1e-6, atol=1e-7)
        assert a.duration == pytest.approx(b.duration, rel=1e-6)
    with pytest.raises(ValueError):
        unpack_poly4d(b"\x00" * 100)


def test_uploads_fit_their_half_alternate_and_cut_at_rest():
    lim = Limits(0.5, 1.0, 2.0)
    pieces = []
    pos = np.array([0.0, 0.0, 1.0])
    for k in range(6):  # six rest-to-rest legs of 7 pieces
        goal = pos + np.array([0.6 if k % 2 == 0 else 0.0, 0.0 if k % 2 == 0 else 0.6, 0])
        pieces += rest_to_rest(pos, goal, lim)
        pos = goal
    head = hold_piece([0, 0, 1, 0], 2.0)
    tr = PiecewisePolynomial((head, *pieces, hold_piece([*pos, 0], 1.0)))
    t0, t1 = 2.0, 2.0 + sum(p.duration for p in pieces)
    ups = split_uploads(tr, t0, t1)
    cap = pieces_per_half()
    assert cap == 15
    assert sum(len(u.pieces) for u in ups) == len(pieces)
    assert all(len(u.pieces) <= cap and u.n_bytes == PIECE_BYTES * len(u.pieces) for u in ups)
    assert [u.byte_offset for u in ups] == [(k % 2) * 2048 for k in range(len(ups))]
    assert ups[0].start_time == pytest.approx(t0)
    for a, b in zip(ups, ups[1:]):
        assert b.start_time == pytest.approx(a.end_time)
        assert np.abs(PiecewisePolynomial(a.pieces).evaluate(a.duration, 1)).max() < 1e-9
    with pytest.raises(ValueError):
        split_uploads(tr, t0, t1, memory_bytes=200)
