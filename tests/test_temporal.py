"""temporal_split (METHODS.md §5) and refine_boundaries: exact cases, edge cases, properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from topomap.errors import InputError
from topomap.temporal import delay_switches, refine_boundaries, temporal_split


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


# ------------------------------------------------------------------ refine_boundaries


def _in_and_out() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corridor x < 5, door at x = 5, room beyond; driven in and back out in 0.5 m steps."""
    x = np.r_[np.linspace(0, 10, 21), np.linspace(10, 0, 21)]
    positions = np.column_stack([x, np.r_[np.zeros(21), np.full(21, 0.2)]])
    return x, positions, (x >= 5).astype(np.int64)


def test_refine_moves_early_switches_to_the_door() -> None:
    x, positions, truth = _in_and_out()
    # Louvain switched 1 m early both ways (room seen from x = 4, corridor seen from x = 6)
    louvain = np.r_[x[:21] >= 4, x[21:] > 6].astype(np.int64)
    refined = refine_boundaries(louvain, positions, distance=1.0)
    assert (louvain != truth).sum() == 5
    # frames at 4 and 4.5 going in and 5.5, 6 coming out are unsettled; each takes the nearest
    # settled frame (x <= 3.5 -> corridor, x >= 6.5 -> room): only the frames at the door
    # itself (x = 5, equidistant) may stay on either side
    wrong = refined != truth
    assert wrong.sum() <= 1 and np.all(np.abs(x[wrong] - 5.0) < 1e-9)


def test_refine_distance_zero_and_no_switch_are_identity() -> None:
    _, positions, truth = _in_and_out()
    np.testing.assert_array_equal(refine_boundaries(truth, positions, distance=0.0), truth)
    same = np.zeros(42, dtype=np.int64)
    np.testing.assert_array_equal(refine_boundaries(same, positions), same)
    # everything within the zone of some switch: nothing settled, nothing changes
    alternating = np.arange(42) % 2
    np.testing.assert_array_equal(refine_boundaries(alternating, positions), alternating)


@pytest.mark.parametrize(
    ("stage", "metres"), [(refine_boundaries, "distance"), (delay_switches, "lead")]
)
@pytest.mark.parametrize(
    ("communities", "positions", "value", "match"),
    [
        (np.zeros(3, int), np.zeros((4, 2)), 1.0, "positions must be"),
        (np.zeros(3, int), np.zeros((3, 4)), 1.0, "positions must be"),
        (np.zeros(3), np.zeros((3, 2)), 1.0, "integer"),
        (np.zeros(3, int), np.array([[0, 0], [np.nan, 0], [1, 0]]), 1.0, "NaN"),
        (np.zeros(3, int), np.array([[0, 0], [np.inf, 0], [1, 0]]), 1.0, "NaN"),
        (np.zeros(3, int), np.zeros((3, 2)), -0.5, "{metres}"),
        (np.zeros(3, int), np.zeros((3, 2)), float("nan"), "{metres}"),
    ],
)
def test_switch_stages_refuse_bad_input(
    stage, metres, communities, positions, value, match
) -> None:
    with pytest.raises(InputError, match=match.format(metres=metres)):
        stage(communities, positions, **{metres: value})


@st.composite
def walks(draw: st.DrawFn, min_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Communities 0..4 of the frames of a random walk (0.3 m steps) and its positions."""
    c = draw(arrays(np.int64, st.integers(min_frames, 80), elements=st.integers(0, 4)))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    return c, np.cumsum(rng.normal(0, 0.3, (c.size, 2)), axis=0)


def path_length(positions: np.ndarray) -> np.ndarray:
    """Metres driven up to every frame."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))]


@settings(max_examples=60, deadline=None)
@given(walk=walks(2), distance=st.floats(0.0, 3.0))
def test_refine_properties(walk: tuple[np.ndarray, np.ndarray], distance: float) -> None:
    c, positions = walk
    out = refine_boundaries(c, positions, distance=distance, passes=1)
    assert out.shape == c.shape and out.dtype == np.int64
    assert set(out.tolist()) <= set(c.tolist())  # ids come from the input
    # frames farther than `distance` of path from every switch keep their community
    s = path_length(positions)
    sw = np.flatnonzero(c[1:] != c[:-1])
    at = 0.5 * (s[sw] + s[sw + 1])
    settled = np.all(np.abs(s[:, None] - at[None, :]) > distance, axis=1)
    np.testing.assert_array_equal(out[settled], c[settled])
    many = refine_boundaries(c, positions, distance=distance, passes=10)
    assert set(many.tolist()) <= set(c.tolist())


def test_refine_later_passes_absorb_remnants() -> None:
    # Two passes along one corridor (0.2 m apart); on the way back Louvain labelled 4 m as
    # community 1. Pass 1 gives both 1.25 m ends of that run to the parallel settled frames of
    # community 0 and leaves a remnant of about 2 m of 1; the next passes absorb it.
    x = np.r_[np.linspace(0, 10, 101), np.linspace(10, 0, 101)]
    positions = np.column_stack([x, np.r_[np.zeros(101), np.full(101, 0.2)]])
    c = np.zeros(202, dtype=np.int64)
    c[101:][(x[101:] >= 3) & (x[101:] <= 7)] = 1
    once = refine_boundaries(c, positions, distance=1.25, passes=1)
    left = x[once == 1]
    assert 0 < left.size < (c == 1).sum() and left.min() > 3.5 and left.max() < 6.5
    absorbed = refine_boundaries(c, positions, distance=1.25, passes=3)
    np.testing.assert_array_equal(absorbed, np.zeros(202))


def test_delay_moves_early_switches_onto_the_door() -> None:
    x, positions, truth = _in_and_out()
    # Louvain switched 1 m early both ways (room seen from x = 4, corridor from x = 5.5)
    louvain = np.r_[x[:21] >= 4, x[21:] >= 6].astype(np.int64)
    np.testing.assert_array_equal(delay_switches(louvain, positions, lead=1.0), truth)
    # half the lead: the switches move half way
    half = delay_switches(louvain, positions, lead=0.5)
    assert float(x[:21][half[:21] == 1].min()) == 4.5
    assert float(x[21:][half[21:] == 1].min()) == 5.5


def test_delay_keeps_the_community_while_turning_on_the_spot() -> None:
    # the robot stops at x = 2 and turns (no path), Louvain switching while it turns; the turn
    # keeps the community it arrived with, the first frames driven on after it take the new one
    positions = np.column_stack([np.r_[0.0, 1, 2, 2, 2, 2, 3, 4], np.zeros(8)])
    c = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    out = delay_switches(c, positions, lead=0.5)
    np.testing.assert_array_equal(out, [0, 0, 0, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(delay_switches(c, positions, lead=0.0), c)


@settings(max_examples=60, deadline=None)
@given(walk=walks(1), lead=st.floats(0.0, 3.0))
def test_delay_properties(walk: tuple[np.ndarray, np.ndarray], lead: float) -> None:
    c, positions = walk
    out = delay_switches(c, positions, lead=lead)
    assert out.shape == c.shape and out.dtype == np.int64
    # every frame takes the community of a frame at most `lead` metres of path behind it
    s = path_length(positions)
    assert set(out.tolist()) <= set(c.tolist()) and out[0] == c[0]
    # a frame whose last `lead` metres of path lie in one community keeps it
    for t in range(c.size):
        behind = np.flatnonzero((s >= s[t] - lead) & (np.arange(c.size) <= t))
        if np.all(c[behind] == c[t]):
            assert out[t] == c[t]
    # the number of switches never grows
    assert np.count_nonzero(out[1:] != out[:-1]) <= np.count_nonzero(c[1:] != c[:-1])
