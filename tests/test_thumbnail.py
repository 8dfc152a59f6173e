"""Thumbnail signature: the quantised SAD matrix against brute-force float SAD.

``sad_similarity`` rounds both operands to one power-of-two grid of 256 levels and sums uint8
absolute differences in OpenCV; every entry must stay within one grid step ``h`` of the exact
``-mean |a - b|`` (``h < (max - min) / 127``; ``<= 1/16`` for patch-normalised values).
"""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import InputError
from topomap.signatures.thumbnail import (
    patch_normalise,
    power_of_two_grid,
    sad_similarity,
    thumbnail,
)


def brute_sad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact -mean |a - b| in float64, no cleverness."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.array([-np.abs(row - b).mean(axis=1) for row in a]).reshape(len(a), len(b))


def step_bound(*xs: np.ndarray) -> float:
    """The documented worst-case error: (max - min) / 127 over both operands."""
    lo = min(float(np.min(x)) for x in xs)
    hi = max(float(np.max(x)) for x in xs)
    return (hi - lo) / 127.0


def normalised_thumbnails(rng: np.random.Generator, n: int, w: int = 64, h: int = 32):
    """(n, h * w) patch-normalised random images, like ``thumbnail`` makes."""
    imgs = rng.integers(0, 256, (n, h, w)).astype(np.float32)
    return np.array([patch_normalise(i, 8).ravel() for i in imgs])


# -- exactness within the bound ------------------------------------------------------------


@pytest.mark.parametrize("na, nb", [(1, 1), (5, 3), (3, 13), (17, 9), (8, 8)])
def test_within_one_step_of_brute_force(rng, na, nb):
    a = rng.standard_normal((na, 2048)).astype(np.float32) * 2
    b = rng.standard_normal((nb, 2048)).astype(np.float32) * 2
    err = np.abs(sad_similarity(a, b) - brute_sad(a, b))
    assert err.max() <= step_bound(a, b)
    # the rounding errors of 2048 pixels cancel: typically far below the worst case
    assert err.max() < step_bound(a, b) / 10


def test_patch_normalised_error_at_most_one_sixteenth(rng):
    a, b = normalised_thumbnails(rng, 6), normalised_thumbnails(rng, 7)
    assert max(np.abs(a).max(), np.abs(b).max()) <= np.sqrt(63) + 1e-5  # why 1/16 holds
    assert np.abs(sad_similarity(a, b) - brute_sad(a, b)).max() <= 1 / 16


@settings(max_examples=60, deadline=None)
@given(
    na=st.integers(1, 12),
    nb=st.integers(1, 12),
    w=st.integers(1, 40),
    scale=st.sampled_from([1e-3, 1.0, 7.9, 300.0]),
    offset=st.sampled_from([0.0, -5.0, 1000.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_bound_holds_for_any_range(na, nb, w, scale, offset, seed):
    rng = np.random.default_rng(seed)
    a = (rng.standard_normal((na, w)) * scale + offset).astype(np.float32)
    b = (rng.standard_normal((nb, w)) * scale + offset).astype(np.float32)
    err = np.abs(sad_similarity(a, b) - brute_sad(a, b))
    # float32 output: allow its rounding on top of the grid bound
    assert err.max() <= step_bound(a, b) + 1e-6 * (1 + np.abs(brute_sad(a, b)).max())


@settings(max_examples=300, deadline=None)
@given(
    lo=st.floats(-1e6, 1e6, width=32),
    span=st.floats(0, 1e6, width=32),
)
def test_grid_is_the_finest_power_of_two_that_fits(lo, span):
    hi = float(np.float32(lo + span))
    lo = float(np.float32(lo))
    h, o = power_of_two_grid(lo, hi)
    assert np.log2(h) == round(np.log2(h))  # a power of two
    assert 0 <= np.rint(lo / h) - o and np.rint(hi / h) - o <= 255  # every value fits
    if hi > lo:
        assert h < (hi - lo) / 127  # the documented bound
        assert np.rint(hi / (h / 2)) - np.floor(lo / (h / 2)) > 255  # half the step does not


def test_values_on_a_power_of_two_grid_are_exact(rng):
    pixels = rng.integers(0, 256, (9, 300)).astype(np.float32)  # spans 256 levels of step 1
    other = rng.integers(0, 256, (4, 300)).astype(np.float32)
    # exact up to the final float32 rounding
    exact = brute_sad(pixels, other).astype(np.float32)
    np.testing.assert_array_equal(sad_similarity(pixels, other), exact)
    halves = rng.integers(-60, 60, (5, 64)) / 2.0
    exact = brute_sad(halves, halves[::-1]).astype(np.float32)
    np.testing.assert_array_equal(sad_similarity(halves, halves[::-1]), exact)


def test_constant_inputs_and_self_similarity_are_zero():
    z = sad_similarity(np.full((2, 5), 3.25), np.full((3, 5), 3.25))
    assert z.shape == (2, 3) and np.all(z == 0)
    x = np.random.default_rng(0).standard_normal((6, 100))
    assert np.all(np.diag(sad_similarity(x, x)) == 0)


def test_blocking_and_orientation_do_not_change_values(rng):
    a = rng.standard_normal((23, 96)).astype(np.float32)
    b = rng.standard_normal((41, 96)).astype(np.float32)
    ref = sad_similarity(a, b)
    for block in (1, 3, 8, 100):
        np.testing.assert_array_equal(sad_similarity(a, b, block=block), ref)
    # the longer operand goes first to OpenCV: the transpose must agree exactly
    np.testing.assert_array_equal(sad_similarity(b, a), ref.T)


# -- ranking --------------------------------------------------------------------------------


def test_best_match_agrees_with_exact_sad(rng):
    db = normalised_thumbnails(rng, 300)
    # queries: database frames with pixel noise, so each has one clearly best match
    truth = rng.permutation(300)[:80]
    noisy = db[truth] + rng.normal(0, 0.5, (80, db.shape[1])).astype(np.float32)
    s, exact = sad_similarity(db, noisy), brute_sad(db, noisy)
    np.testing.assert_array_equal(np.argmax(s, axis=0), np.argmax(exact, axis=0))
    np.testing.assert_array_equal(np.argmax(s, axis=0), truth)


def test_real_corridor_rankings_agree(shared_data):
    """Real 160 x 120 traverses: per-query best database frame as with exact float SAD."""
    root = shared_data / "corridor"
    ref = np.array([thumbnail(cv2.imread(p)) for p in sorted(glob.glob(str(root / "ref/*.jpg")))])
    qry = np.array([thumbnail(cv2.imread(p)) for p in sorted(glob.glob(str(root / "query/*.jpg")))])
    assert len(ref) == len(qry) == 111
    s, exact = sad_similarity(ref, qry), brute_sad(ref, qry)
    assert np.abs(s - exact).max() <= 1 / 16
    assert np.abs(s - exact).max() < 5e-3  # measured 2.6e-3: rounding errors cancel
    assert np.mean(np.argmax(s, axis=0) == np.argmax(exact, axis=0)) >= 0.98  # measured 1.0


# -- shapes and errors ----------------------------------------------------------------------


def test_shapes_dtype_and_empty():
    s = sad_similarity(np.zeros((3, 10)), np.ones((5, 10)))
    assert s.shape == (3, 5) and s.dtype == np.float32 and np.all(s == -1)
    assert sad_similarity(np.zeros((0, 10)), np.ones((4, 10))).shape == (0, 4)
    assert sad_similarity(np.zeros((2, 10)), np.ones((0, 10))).shape == (2, 0)
    assert sad_similarity([[1, 2]], [[2, 4]]).tolist() == [[-1.5]]  # integer lists too


def test_mismatched_widths_raise_input_error():
    with pytest.raises(InputError, match="sizes differ: 2048 vs 1024"):
        sad_similarity(np.zeros((2, 2048)), np.zeros((2, 1024)))


@pytest.mark.parametrize(
    "a, b, match",
    [
        (np.zeros(4), np.zeros((2, 4)), "2-D"),
        (np.zeros((2, 0)), np.zeros((2, 0)), "no pixels"),
        (np.array([[0.0, np.nan]]), np.zeros((1, 2)), "NaN or inf"),
        (np.zeros((1, 2)), np.array([[np.inf, 0.0]]), "NaN or inf"),
    ],
)
def test_bad_inputs_raise_input_error(a, b, match):
    with pytest.raises(InputError, match=match):
        sad_similarity(a, b)
