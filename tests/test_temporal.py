"""temporal_split (METHODS.md §5): exact cases, edge cases, properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from topomap.errors import InputError
from topomap.temporal import temporal_split


def test_paper_example() -> None:
    # Balaska §3.1.3: V_x = [I_i, I_i+k] and [I_i+k+l, ...] around V_y becomes two pieces.
    c = np.array([0, 0, 1, 1, 0, 0, 2, 0])
    assert temporal_split(c).tolist() == [0, 0, 1, 1, 2, 2, 3, 4]


def test_tolerance_bridges_short_interruptions_only() -> None:
    c = np.array([0, 0, 1, 1, 0, 0, 2, 0])
    # The single frame of community 2 no longer splits community 0; the two frames of 1 do.
    assert temporal_split(c, tolerance=1).tolist() == [0, 0, 1, 1, 2, 2, 3, 2]
    # With 2 both are bridged: community 0 is one piece, interrupted twice; 1 and 2 keep theirs.
    assert temporal_split(c, tolerance=2).tolist() == [0, 0, 1, 1, 0, 0, 2, 0]


def test_ids_need_not_be_contiguous_and_input_is_untouched() -> None:
    c = np.array([7, 7, -3, 7, 42, 42], dtype=np.int32)
    before = c.copy()
    out = temporal_split(c)
    assert out.tolist() == [0, 0, 1, 2, 3, 3]
    assert out.dtype == np.int64
    np.testing.assert_array_equal(c, before)


def test_empty_and_single_frame() -> None:
    assert temporal_split(np.array([], dtype=np.int64)).shape == (0,)
    assert temporal_split(np.array([], dtype=np.int64)).dtype == np.int64
    assert temporal_split(np.array([5])).tolist() == [0]
    assert temporal_split(np.array([5]), tolerance=3).tolist() == [0]


@pytest.mark.parametrize(
    ("communities", "tolerance", "match"),
    [
        (np.zeros((2, 2), dtype=int), 0, "1-D"),
        (np.array([0.0, 1.5]), 0, "integer"),
        (np.array([0, 1]), -1, ">= 0"),
        (np.array([0, 1]), 1.5, "integer"),
    ],
)
def test_bad_input(communities: np.ndarray, tolerance: int, match: str) -> None:
    with pytest.raises(InputError, match=match):
        temporal_split(communities, tolerance=tolerance)


labels = arrays(np.int64, st.integers(0, 60), elements=st.integers(0, 4))


@settings(max_examples=200, deadline=None)
@given(c=labels, tolerance=st.integers(0, 4))
def test_partition_properties(c: np.ndarray, tolerance: int) -> None:
    p = temporal_split(c, tolerance=tolerance)
    assert p.shape == c.shape
    if c.size == 0:
        return
    n_pieces = int(p.max()) + 1
    # Ids 0..P-1, numbered by first frame.
    _, first = np.unique(p, return_index=True)
    assert np.array_equal(np.unique(p), np.arange(n_pieces))
    assert np.all(np.diff(first) > 0)
    for k in range(n_pieces):
        idx = np.flatnonzero(p == k)
        # Within one community, gaps of at most `tolerance` frames.
        assert np.unique(c[idx]).size == 1
        assert np.all(np.diff(idx) <= tolerance + 1)
    # Maximal: two pieces of one community are separated by more than `tolerance` frames.
    for comm in np.unique(c):
        idx = np.flatnonzero(c == comm)
        breaks = np.diff(idx) > tolerance + 1
        assert np.unique(p[idx]).size == 1 + breaks.sum()


@settings(max_examples=100, deadline=None)
@given(c=labels)
def test_tolerance_zero_is_runs_of_equal_labels(c: np.ndarray) -> None:
    # The reference code's rule (split where consecutive indices differ by more than 1) is the
    # same as cutting wherever the label changes between neighbouring frames.
    p = temporal_split(c)
    if c.size:
        expected = np.cumsum(np.r_[True, c[1:] != c[:-1]]) - 1
        np.testing.assert_array_equal(p, expected)


@settings(max_examples=100, deadline=None)
@given(c=labels, t=st.integers(0, 3))
def test_more_tolerance_never_more_pieces(c: np.ndarray, t: int) -> None:
    if c.size == 0:
        return
    fewer = temporal_split(c, tolerance=t + 1)
    more = temporal_split(c, tolerance=t)
    assert fewer.max() <= more.max()
    # Coarsening: every piece at tolerance t lies inside one piece at tolerance t + 1.
    for k in range(int(more.max()) + 1):
        assert np.unique(fewer[more == k]).size == 1
