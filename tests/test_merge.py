"""merge_pieces and back_merge (METHODS.md §6–§7): exact cases, properties, errors."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import InputError
from topomap.evaluation.simulated import (
    oversegment_by_heading,
    perturb_communities,
    regions_from_communities,
)
from topomap.merge import (
    ROBUST_CONTACT,
    ROBUST_DEFAULTS,
    ROBUST_SHARE,
    back_merge,
    merge_pieces,
    split_regions,
)
from topomap.temporal import temporal_split


def _pieces_from_paths(*paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate (n_k, 2) paths into (pieces, positions (N, 3))."""
    pos = np.vstack([np.column_stack([p, np.zeros(len(p))]) for p in paths])
    pieces = np.repeat(np.arange(len(paths)), [len(p) for p in paths])
    return pieces, pos


def _line(x0: float, y0: float, x1: float, y1: float, step: float = 0.1) -> np.ndarray:
    n = round(np.hypot(x1 - x0, y1 - y0) / step) + 1
    return np.column_stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)])


# ---------------------------------------------------------------------------- paper / distance


def _three_clusters() -> tuple[np.ndarray, np.ndarray]:
    # Nine single-frame pieces: three tight clusters (0.2 m spacing) 10 m apart, on a line.
    xs = [0.0, 0.2, 0.4, 10.4, 10.6, 10.8, 20.8, 21.0, 21.2]
    return _pieces_from_paths(*[np.array([[x, 0.0]]) for x in xs])


def test_paper_inconsistency_cut_hand_checked() -> None:
    pieces, pos = _three_clusters()
    res = merge_pieces(pieces, pos, method="paper")
    assert res.groups.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert res.linkage_matrix.shape == (8, 4)
    assert res.inconsistency.shape == (8, 4)
    np.testing.assert_allclose(res.centroids[:, 0], [0, 0.2, 0.4, 10.4, 10.6, 10.8, 20.8, 21, 21.2])
    # Depth 2: the first 10 m link sees {10, 0.2, 0.2} -> c = 2/sqrt(3); the top link sees
    # {10, 10, 0.2} -> c = 1/sqrt(3); within-cluster links have zero spread -> c = 0.
    c = res.inconsistency[:, 3]
    np.testing.assert_allclose(c[:6], 0.0, atol=1e-12)
    np.testing.assert_allclose(c[6:], [2 / np.sqrt(3), 1 / np.sqrt(3)], rtol=1e-6)
    # The top link alone is below 0.78, but a group needs its whole subtree below the cut.
    assert merge_pieces(pieces, pos, method="paper", threshold=1.2).groups.tolist() == [0] * 9
    assert merge_pieces(pieces, pos, method="paper", threshold=0.5).n_groups == 3


def test_distance_cut_in_metres() -> None:
    pieces, pos = _three_clusters()
    assert merge_pieces(pieces, pos, method="distance", distance=1.0).n_groups == 3
    assert merge_pieces(pieces, pos, method="distance", distance=0.1).n_groups == 9
    assert merge_pieces(pieces, pos, method="distance", distance=10.5).n_groups == 1


def test_centroids_are_piece_means_and_2d_positions_are_planar() -> None:
    pieces = np.array([0, 0, 1, 1, 1])
    pos2 = np.array([[0, 0], [2, 0], [5, 5], [6, 5], [7, 5]], dtype=float)
    res = merge_pieces(pieces, pos2, method="paper")
    np.testing.assert_allclose(res.centroids, [[1, 0, 0], [6, 5, 0]])


@pytest.mark.parametrize("method", ["robust", "paper", "distance"])
@pytest.mark.parametrize("n_frames", [0, 1, 5])
def test_fewer_than_two_pieces(method: str, n_frames: int) -> None:
    pieces = np.zeros(n_frames, dtype=np.int64)
    pos = np.column_stack([np.arange(n_frames), np.zeros((n_frames, 2))]).astype(float)
    kw = {"distance": 1.0} if method == "distance" else {}
    res = merge_pieces(pieces, pos, method=method, **kw)
    assert res.groups.tolist() == ([0] if n_frames else [])
    assert res.linkage_matrix.shape == (0, 4)


# ---------------------------------------------------------------------------------- robust


def test_robust_retrace_dissimilarity_exact() -> None:
    # a: 4 m along b at 0.3 m lateral offset -> median offset 0.3, allowed min(4/3, 1) = 1.
    pieces, pos = _pieces_from_paths(_line(0, 0.3, 4, 0.3), _line(0, 0, 8, 0))
    res = merge_pieces(pieces, pos)
    np.testing.assert_allclose(res.extents, [4.0, 8.0])
    np.testing.assert_allclose(res.dissimilarity[0, 1], 0.3, atol=1e-9)
    assert res.dissimilarity[0, 1] == res.dissimilarity[1, 0]
    assert res.groups.tolist() == [0, 0]


def test_robust_touching_at_an_end_is_not_a_link_crossing_is() -> None:
    corridor = _line(-5, 0, 5, 0)
    # A room path leaving the corridor: median distance = half its length = 1.5 > 1.
    touch_p, touch_x = _pieces_from_paths(_line(0, 0, 0, 3), corridor)
    assert merge_pieces(touch_p, touch_x).groups.tolist() == [0, 1]
    # Offsets beyond max_offset are not measured (inf); lift the cap to see the value.
    retrace_only = merge_pieces(touch_p, touch_x, centroid_fraction=0.0)
    assert retrace_only.dissimilarity[0, 1] == np.inf
    res = merge_pieces(touch_p, touch_x, max_offset=5.0)
    np.testing.assert_allclose(res.dissimilarity[0, 1], 1.5 / 1.0, atol=1e-9)
    assert res.groups.tolist() == [0, 1]
    # A path crossing the corridor at its middle: median |y| = 0.75 <= 1 (same room).
    cross_p, cross_x = _pieces_from_paths(_line(0, -1.5, 0, 1.5), corridor)
    assert merge_pieces(cross_p, cross_x).groups.tolist() == [0, 0]


def test_robust_weighs_path_not_frames() -> None:
    # The same touching path, but the robot dwells 100 frames at the doorway: by frames the
    # median offset would be 0 (a link); by path length it is still 1.5.
    room = np.vstack([np.zeros((100, 2)), _line(0, 0, 0, 3)])
    pieces, pos = _pieces_from_paths(room, _line(-5, 0, 5, 0))
    res = merge_pieces(pieces, pos, max_offset=5.0, centroid_fraction=0.0)
    np.testing.assert_allclose(res.dissimilarity[0, 1], 1.5, atol=1e-9)
    assert res.groups.tolist() == [0, 1]


def test_robust_min_extent_and_max_offset() -> None:
    corridor = _line(0, 0, 20, 0)
    # A 0.4 m piece lying exactly on the corridor: too short to cast a link by default. (The
    # corridor pass there is driven 10 m of path later: path_fraction 0.04 wants >= 0.4 m.)
    short_p, short_x = _pieces_from_paths(_line(5, 0, 5.4, 0), corridor)
    assert merge_pieces(short_p, short_x).groups.tolist() == [0, 1]
    kw = {"min_extent": 0.3, "path_fraction": 0.0}
    assert merge_pieces(short_p, short_x, **kw).groups.tolist() == [0, 0]
    # A stationary piece has no extent at all and never links.
    still_p, still_x = _pieces_from_paths(np.full((30, 2), 5.0) * [1, 0], corridor)
    assert merge_pieces(still_p, still_x, min_extent=0.0).groups.tolist() == [0, 1]
    # A parallel corridor 3 m away: 3 m < 20 m / 3, but beyond max_offset (1 m).
    par_p, par_x = _pieces_from_paths(_line(0, 3, 20, 3), corridor)
    assert merge_pieces(par_p, par_x).groups.tolist() == [0, 1]
    assert merge_pieces(par_p, par_x, max_offset=5.0).groups.tolist() == [0, 0]


def test_robust_does_not_join_a_room_through_its_doorway() -> None:
    # Corridor passed both ways, a room entered and left in the middle. The room's centroid is
    # close to the corridor's; the paper's merge joins them, the robust merge does not.
    out = _line(0, 0, 10, 0)
    back = _line(10, 0.3, 0, 0.3)
    room_in, room_out = _line(5, 0.5, 5, 3.5), _line(5.3, 3.5, 5.3, 0.5)
    pieces, pos = _pieces_from_paths(out, room_in, room_out, back)
    assert merge_pieces(pieces, pos).groups.tolist() == [0, 1, 1, 0]
    assert merge_pieces(pieces, pos, method="distance", distance=3.0).n_groups == 1


def test_robust_joins_the_two_halves_of_a_loop_round_a_room() -> None:
    # Corridor, then a loop round a 3 x 2 m room that Louvain split by heading into two
    # L-shaped halves, then back along the corridor. The halves lie side by side (neither
    # retraces the other) and follow one another in time: the loop link joins them (centroid
    # gap 1.70 m and closure 0 <= 0.6 x extent 3.61 m). The corridor pieces before and after
    # are a room depth away from either half: no link.
    half1 = np.vstack([_line(4, 1, 7, 1), _line(7, 1.1, 7, 3)])
    half2 = np.vstack([_line(7, 3, 4, 3), _line(4, 2.9, 4, 1)])
    corridor_in, corridor_out = _line(0, 0, 4, 0), _line(4, 0.3, 0, 0.3)
    pieces, pos = _pieces_from_paths(corridor_in, half1, half2, corridor_out)
    assert merge_pieces(pieces, pos).groups.tolist() == [0, 1, 1, 0]
    off = merge_pieces(pieces, pos, centroid_fraction=0.0, visit_fraction=0.0)
    assert off.groups.tolist() == [0, 1, 2, 0]
    # the visit link alone joins them too: the corridor is left and re-entered at (4, 0)
    assert merge_pieces(pieces, pos, centroid_fraction=0.0).groups.tolist() == [0, 1, 1, 0]
    # not consecutive in time (a corridor pass in between, reached by odometry jumps): no
    # centroid link, and no excursion link (half1 ends where half2 starts, but by a jump)
    p2, x2 = _pieces_from_paths(half1, corridor_in, half2)
    assert merge_pieces(p2, x2).n_groups == 3


def test_robust_matches_brute_force() -> None:
    # Independent O(N^2) computation of the retrace dissimilarity on random walks.
    from scipy.spatial.distance import cdist, pdist

    rng = np.random.default_rng(5)
    c = np.repeat(rng.integers(0, 5, size=30), rng.integers(2, 40, size=30))
    pos = np.column_stack(
        [np.cumsum(rng.normal(size=(c.size, 2)) * 0.08, axis=0), np.zeros(c.size)]
    )
    p = temporal_split(c)
    n = int(p.max()) + 1
    only_retrace = {"centroid_fraction": 0.0, "excursion_fraction": 0.0, "visit_fraction": 0.0}
    only_retrace |= {"path_fraction": 0.0, "counter_fraction": 0.0}
    res = merge_pieces(p, pos, min_extent=0.0, max_offset=100.0, **only_retrace)
    frames = [pos[p == k] for k in range(n)]
    ext = np.array([pdist(x).max() if len(x) > 1 else 0.0 for x in frames])
    expected = np.full((n, n), np.inf)
    for a in range(n):
        step = np.linalg.norm(np.diff(frames[a], axis=0), axis=1)
        w = np.r_[step, 0] / 2 + np.r_[0, step] / 2
        for b in range(n):
            if a != b and 0 < ext[a] <= ext[b]:
                d = cdist(frames[a], frames[b]).min(axis=1)
                o = np.argsort(d)
                median = d[o][np.searchsorted(np.cumsum(w[o]), w.sum() / 2 * (1 - 1e-12))]
                expected[a, b] = median / (ext[a] / 3)
    expected = np.minimum(expected, expected.T)
    np.fill_diagonal(expected, 0.0)
    np.testing.assert_allclose(res.extents, ext)
    np.testing.assert_allclose(res.dissimilarity, expected)
    links = nx.Graph()
    links.add_nodes_from(range(n))
    links.add_edges_from(zip(*np.nonzero(expected <= 1.0), strict=True))
    for comp in nx.connected_components(links):
        assert np.unique(res.groups[list(comp)]).size == 1
    assert res.n_groups == nx.number_connected_components(links)


def test_robust_big_input_uses_exact_extent() -> None:
    # More than 1024 frames in one piece: the hull shortcut must give the exact diameter.
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(size=(3000, 2)) * 0.05, axis=0)
    pieces, pos = _pieces_from_paths(path, path[:50] + 0.01)
    from scipy.spatial.distance import pdist

    res = merge_pieces(pieces, pos)
    assert res.extents[0] == pytest.approx(pdist(path).max())
    assert res.extents[1] == pytest.approx(pdist(path[:50]).max())


# ------------------------------------------------------------------------------- back-merge


def test_back_merge_exact() -> None:
    communities = np.array([0, 0, 1, 1, 0, 2, 2])
    pieces = temporal_split(communities)
    assert pieces.tolist() == [0, 0, 1, 1, 2, 3, 3]
    # Piece 0 and 2 share community 0; pieces 1 and 3 share group 1 -> two regions.
    assert back_merge(communities, pieces, np.array([0, 1, 2, 1])).tolist() == [0, 0, 1, 1, 0, 1, 1]
    # All pieces in separate groups: regions are the communities, renumbered by first frame.
    c2 = np.array([5, 5, 3, 3, 5, 9, 9])
    assert back_merge(c2, pieces, np.arange(4)).tolist() == [0, 0, 1, 1, 0, 2, 2]


def _reference_regions(communities: np.ndarray, pieces: np.ndarray, groups: np.ndarray) -> list:
    """Independent join: networkx components over pieces, as frame partitions."""
    g = nx.Graph()
    n_pieces = int(pieces.max()) + 1
    g.add_nodes_from(range(n_pieces))
    comm = {int(k): int(communities[pieces == k][0]) for k in range(n_pieces)}
    for a in range(n_pieces):
        for b in range(a + 1, n_pieces):
            if groups[a] == groups[b] or comm[a] == comm[b]:
                g.add_edge(a, b)
    region_of_piece = {}
    for r, comp in enumerate(nx.connected_components(g)):
        for k in comp:
            region_of_piece[k] = r
    return [region_of_piece[int(k)] for k in pieces]


@settings(max_examples=150, deadline=None)
@given(
    communities=st.lists(st.integers(0, 5), min_size=1, max_size=60),
    seed=st.integers(0, 2**32 - 1),
    n_groups=st.integers(1, 8),
)
def test_back_merge_is_the_join_of_both_relations(
    communities: list[int], seed: int, n_groups: int
) -> None:
    c = np.array(communities)
    pieces = temporal_split(c)
    groups = np.random.default_rng(seed).integers(0, n_groups, size=int(pieces.max()) + 1)
    regions = back_merge(c, pieces, groups)
    ref = np.array(_reference_regions(c, pieces, groups))
    # Same partition (ids may differ), and ours is numbered by first frame.
    assert np.array_equal(regions[:, None] == regions[None, :], ref[:, None] == ref[None, :])
    _, first = np.unique(regions, return_index=True)
    assert np.all(np.diff(first) > 0) and regions[0] == 0


def test_pipeline_is_deterministic_and_pure() -> None:
    rng = np.random.default_rng(3)
    c = np.repeat(rng.integers(0, 4, size=40), rng.integers(3, 15, size=40))
    pos = np.column_stack([np.cumsum(rng.normal(size=(c.size, 2)) * 0.1, axis=0), np.zeros(c.size)])
    c0, pos0 = c.copy(), pos.copy()
    pieces = temporal_split(c)
    p0 = pieces.copy()
    for method, kw in [("robust", {}), ("paper", {}), ("distance", {"distance": 1.0})]:
        a = merge_pieces(pieces, pos, method=method, **kw)
        b = merge_pieces(pieces, pos, method=method, **kw)
        np.testing.assert_array_equal(a.groups, b.groups)
        np.testing.assert_array_equal(a.linkage_matrix, b.linkage_matrix)
        g0 = a.groups.copy()
        r1 = back_merge(c, pieces, a.groups)
        np.testing.assert_array_equal(r1, back_merge(c, pieces, a.groups))
        np.testing.assert_array_equal(a.groups, g0)
        # Groups are numbered by first piece.
        _, first = np.unique(a.groups, return_index=True)
        assert np.all(np.diff(first) > 0)
    np.testing.assert_array_equal(c, c0)
    np.testing.assert_array_equal(pos, pos0)
    np.testing.assert_array_equal(pieces, p0)


# ---------------------------------------------------------------------------------- errors


def test_bad_positions() -> None:
    pieces = np.array([0, 0, 1])
    good = np.zeros((3, 3))
    with pytest.raises(InputError, match="odometry merge needs poses"):
        merge_pieces(pieces, None)  # type: ignore[arg-type]
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(InputError, match="finite: frame 1"):
        merge_pieces(pieces, bad)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        merge_pieces(pieces, np.zeros((4, 3)))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        merge_pieces(pieces, np.zeros((3, 4)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "ward"}, "method must be"),
        ({"linkage": "nearest"}, "linkage must be"),
        ({"method": "distance"}, "needs distance"),
        ({"method": "paper", "threshold": float("nan")}, "threshold"),
        ({"method": "paper", "depth": 0}, "depth"),
        ({"radius": 2.0}, "unknown robust parameter"),
        ({"method": "paper", "min_extent": 1.0}, "method='robust' only"),
        ({"min_extent": -1.0}, ">= 0"),
        ({"offset_fraction": 0.0}, "> 0"),
        ({"similarity": np.ones((2, 2))}, "similarity must be"),
        ({"linkage": "ward"}, "Euclidean"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        merge_pieces(np.array([0, 0, 1]), np.zeros((3, 3)), **kwargs)


def test_bad_pieces_and_back_merge_inputs() -> None:
    with pytest.raises(InputError, match="without gaps"):
        merge_pieces(np.array([0, 2]), np.zeros((2, 3)))
    with pytest.raises(InputError, match="integer"):
        merge_pieces(np.array([0.0, 1.0]), np.zeros((2, 3)))
    c = np.array([0, 0, 1])
    with pytest.raises(InputError, match="spans communities"):
        back_merge(c, np.array([0, 0, 0]), np.array([0]))
    with pytest.raises(InputError, match="entries"):
        back_merge(c, np.array([0, 1]), np.array([0, 0]))
    with pytest.raises(InputError, match="groups has 1 entries"):
        back_merge(c, np.array([0, 0, 1]), np.array([0]))
    assert back_merge(np.array([], int), np.array([], int), np.array([], int)).shape == (0,)


def test_similarity_is_accepted() -> None:
    pieces, pos = _three_clusters()
    s = np.full((9, 9), 0.5)
    np.testing.assert_array_equal(
        merge_pieces(pieces, pos, similarity=s).groups, merge_pieces(pieces, pos).groups
    )


def test_robust_defaults_are_documented_values() -> None:
    assert ROBUST_DEFAULTS == {
        "offset_fraction": 1 / 3,
        "max_offset": 1.0,
        "min_extent": 0.5,
        "centroid_fraction": 0.6,
        "excursion_fraction": 0.25,
        "path_fraction": 0.04,
        "counter_fraction": 0.1,
        "counter_drift": 0.01,
        "visit_fraction": 0.35,
        "visit_depth": 1.0,
    }


def _room_trip(x: float, y: float) -> np.ndarray:
    """Down through a door at (x, y) into a 2 m deep room, round it and back out."""
    return np.vstack(
        [
            _line(x, y - 0.1, x, y - 2),
            _line(x + 0.1, y - 2, x + 2, y - 2),
            _line(x + 2, y - 1.9, x + 0.3, y - 0.1),
        ]
    )


def test_excursion_link_joins_a_corridor_split_at_a_door() -> None:
    # west corridor -> room round trip -> east corridor: the halves only touch at the door
    west, east = _line(0, 1, 5, 1), _line(5.3, 1, 10, 1)
    pieces, pos = _pieces_from_paths(west, _room_trip(5.0, 0.9), east)
    res = merge_pieces(pieces, pos)
    # gap |end(west) - start(east)| = 0.3 m; the room's depth from the gap's midpoint is its
    # far corner (7.0, -1.1) seen from (5.15, 1.0): allowed = min(0.25 * depth, 1 m)
    depth = np.hypot(7.0 - 5.15, -1.1 - 1.0)
    np.testing.assert_allclose(res.dissimilarity[0, 2], 0.3 / min(0.25 * depth, 1.0), atol=1e-9)
    assert res.groups.tolist() == [0, 1, 0]
    assert merge_pieces(pieces, pos, excursion_fraction=0.0).groups.tolist() == [0, 1, 2]


def test_excursion_link_ignores_a_shallow_doorway_piece() -> None:
    # corridor -> 1 m doorway piece -> room: the doorway is no excursion (depth ~ gap)
    pieces, pos = _pieces_from_paths(_line(0, 1, 5, 1), _line(5, 0.9, 5, 0), _line(5, -0.1, 5, -4))
    res = merge_pieces(pieces, pos, centroid_fraction=0.0)
    assert res.dissimilarity[0, 2] > 1
    assert res.groups.tolist() == [0, 1, 2]


# ------------------------------------------------------------------ evaluation helpers


def test_oversegment_by_heading() -> None:
    labels = ["A", "A", "A", "B", "B", "A"]
    h = np.array([0.0, np.pi, 0.1, 0.0, np.pi, 3.0])
    # Two sectors from pi/2: "facing -x" vs "facing +x"; all visits of a (room, sector) share
    # one community, numbered by first frame.
    assert oversegment_by_heading(labels, h).tolist() == [0, 1, 0, 2, 3, 1]
    assert oversegment_by_heading(labels, h, n_bins=1).tolist() == [0, 0, 0, 1, 1, 0]
    # Hysteresis keeps the sector while the heading wobbles just past its edge.
    wobble = np.array([1.4, 1.6, 1.5, 1.65, 1.2, 2.5])
    plain = oversegment_by_heading(["A"] * 6, wobble)
    assert plain.tolist() == [0, 1, 0, 1, 0, 1]
    assert oversegment_by_heading(["A"] * 6, wobble, hysteresis=0.2).tolist() == [0] * 5 + [1]
    with pytest.raises(InputError, match="hysteresis"):
        oversegment_by_heading(["A"], np.zeros(1), hysteresis=2.0)
    with pytest.raises(InputError, match=r"\(N,\)"):
        oversegment_by_heading(["A", "B"], np.zeros(3))


def test_perturb_communities() -> None:
    c = np.repeat(np.arange(5), 40)
    c0 = c.copy()
    rnd = perturb_communities(c, fraction=0.1, seed=0)
    assert (rnd != c).sum() == 20
    np.testing.assert_array_equal(c, c0)
    np.testing.assert_array_equal(rnd, perturb_communities(c, fraction=0.1, seed=0))
    runs = perturb_communities(c, fraction=0.1, mode="runs", run_length=(5, 5), seed=1)
    changed = runs != c
    assert changed.sum() >= 20
    # Changed frames come in runs (a run may partly keep its labels only where it overlaps
    # the original community, which cannot happen here since a run takes another one).
    assert set(np.unique(runs)) <= set(np.unique(c))
    assert perturb_communities(c, fraction=0.0, seed=0).tolist() == c.tolist()


# ------------------------------------------------------------------ back-merge share


def test_back_merge_share_zero_is_the_union() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.integers(0, 4, 60)
        p = temporal_split(c)
        g = rng.integers(0, 5, int(p.max()) + 1)
        np.testing.assert_array_equal(back_merge(c, p, g, share=0.0), back_merge(c, p, g))


def test_back_merge_share_drops_stray_bridges() -> None:
    # Room A = community 0 / group 0; room B = community 1 / group 1; one stray frame of
    # community 0 sits in room B (piece 2, grouped with B). The union joins A and B. With
    # share 0.3 the stray overlap is 1/5 of community 0 and 1/4 of group 1, so that edge goes;
    # the stray piece follows its group into B.
    c = np.array([0, 0, 0, 0, 1, 1, 0, 1])
    p = np.array([0, 0, 0, 0, 1, 1, 2, 3])
    g = np.array([0, 1, 1, 1])
    assert back_merge(c, p, g).tolist() == [0] * 8
    assert back_merge(c, p, g, share=0.3).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    # A piece that no merge linked (its own group) still joins its community.
    assert back_merge(c, p, np.array([0, 1, 2, 1]), share=0.3).tolist() == [0] * 4 + [1] * 2 + [
        0,
        1,
    ]
    with pytest.raises(InputError, match="share"):
        back_merge(c, p, g, share=1.5)


def assert_groups_whole(regions: np.ndarray, pieces: np.ndarray, groups: np.ndarray) -> None:
    """Every group of pieces lies in one region."""
    for k in np.unique(groups):
        assert np.unique(regions[np.isin(pieces, np.flatnonzero(groups == k))]).size == 1


def assert_refines(coarse: np.ndarray, fine: np.ndarray) -> None:
    """``fine`` (numbered 0..) splits regions of ``coarse`` but never joins two."""
    pairs = set(zip(coarse.tolist(), fine.tolist(), strict=True))
    assert len(pairs) == fine.max() + 1


@settings(max_examples=100, deadline=None)
@given(
    c=st.lists(st.integers(0, 3), min_size=1, max_size=40),
    seed=st.integers(0, 1000),
    share=st.floats(0.0, 1.0),
)
def test_back_merge_share_properties(c: list[int], seed: int, share: float) -> None:
    comm = np.array(c)
    p = temporal_split(comm)
    g = np.random.default_rng(seed).integers(0, 4, int(p.max()) + 1)
    r = back_merge(comm, p, g, share=share)
    union = back_merge(comm, p, g)
    # Same group => same region, always; regions refine the paper's union.
    assert_groups_whole(r, p, g)
    assert_refines(union, r)
    # tying groups to their largest community only refines "any" in turn
    largest = back_merge(comm, p, g, share=share, ties="largest")
    assert_groups_whole(largest, p, g)
    assert_refines(r, largest)
    # "overlap" lies between the two: it refines "any" and "largest" refines it
    x = np.random.default_rng(seed).normal(0.0, 3.0, (comm.size, 2))
    over = back_merge(comm, p, g, share=share, ties="overlap", positions=x)
    assert_groups_whole(over, p, g)
    assert_refines(r, over)
    assert_refines(over, largest)
    # every bridge is made at along 0: "any" again
    assert back_merge(comm, p, g, share=share, ties="overlap", positions=x, along=0.0).tolist() == (
        r.tolist()
    )


def test_back_merge_largest_ties_keep_a_split_room_out_of_the_corridor() -> None:
    # corridor = community 0 / group 0 (10 frames); room = group 1, its first 3 frames in the
    # corridor's community, 5 in the offices' community 1; another office = group 2 (4 frames,
    # community 1). "any": the room ties to both communities and joins everything; "largest":
    # the room ties to community 1 only, and the corridor stays alone.
    c = np.repeat([0, 0, 1, 1], [10, 3, 5, 4])
    p = np.repeat([0, 1, 2, 3], [10, 3, 5, 4])
    g = np.array([0, 1, 1, 2])
    assert back_merge(c, p, g, share=0.25).tolist() == [0] * 22
    assert back_merge(c, p, g, share=0.25, ties="largest").tolist() == [0] * 10 + [1] * 12
    # share 0 is the union whatever the ties
    assert back_merge(c, p, g, ties="largest").tolist() == [0] * 22
    with pytest.raises(InputError, match="ties"):
        back_merge(c, p, g, share=0.25, ties="most")


def _corridor_room_offices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corridor (x 0-9, group 0), a room off it (group 1, 3 frames in the corridor's
    community 0, then 5 in the offices' community 1) and an office (group 2, community 1)."""
    c = np.repeat([0, 0, 1, 1], [10, 3, 5, 4])
    p = np.repeat([0, 1, 2, 3], [10, 3, 5, 4])
    return c, p, np.array([0, 1, 1, 2])


def test_back_merge_overlap_ties_keep_a_room_that_meets_the_corridor_at_its_door_apart() -> None:
    c, p, g = _corridor_room_offices()
    # the room and the office lie beside each other above the corridor, 1 m steps
    xs = np.r_[np.arange(10.0), np.full(8, 4.0), np.full(4, 5.5)]
    x = np.column_stack([xs, np.r_[np.zeros(10), 1.5 + np.arange(8.0), 2.0 + np.arange(4.0)]])
    assert back_merge(c, p, g, share=0.25, ties="overlap", positions=x).tolist() == (
        [0] * 10 + [1] * 12
    )
    # the same bridge where the room's path runs back along the corridor: both sides are one
    # corridor driven both ways, and the bridge is made
    xs = np.r_[np.arange(10.0), np.arange(9.0, 1.0, -1.0), np.arange(4.0)]
    along = np.column_stack([xs, np.r_[np.zeros(10), np.full(8, 0.3), np.full(4, 0.6)]])
    assert back_merge(c, p, g, share=0.25, ties="overlap", positions=along).tolist() == [0] * 22
    assert (
        back_merge(c, p, g, share=0.25, ties="overlap", positions=x, along=0.0).tolist() == [0] * 22
    )


def test_back_merge_overlap_ties_need_positions_only_for_a_bridge() -> None:
    c, p, g = _corridor_room_offices()
    with pytest.raises(InputError, match="needs positions"):
        back_merge(c, p, g, share=0.25, ties="overlap")
    # every piece its own group: no group spans communities, nothing to measure
    alone = np.arange(4)
    assert back_merge(c, p, alone, share=0.25, ties="overlap").tolist() == (
        back_merge(c, p, alone, share=0.25).tolist()
    )
    x = np.zeros((c.size, 2))
    for bad in ({"along": 1.5}, {"along": float("nan")}, {"contact": 0.0}):
        with pytest.raises(InputError, match=r"along|contact"):
            back_merge(c, p, g, share=0.25, ties="overlap", positions=x, **bad)
    with pytest.raises(InputError, match="positions"):
        back_merge(c, p, g, share=0.25, ties="overlap", positions=np.zeros((3, 2)))


# ------------------------------------------------------------- path gap (odometry drift)


def _drifted_revisit(trip: float) -> tuple[np.ndarray, np.ndarray]:
    """A 2 m room piece, a trip of ``trip`` metres elsewhere (one piece, a loop that retraces
    nothing), then a corridor pass whose odometry has drifted onto the room's path (0.2 m)."""
    room = _line(0, 0, 2, 0)
    side = trip / 4
    away = np.vstack(
        [
            _line(2, 3, 2 + side, 3),
            _line(2 + side, 3, 2 + side, 3 + side),
            _line(2 + side, 3 + side, 2, 3 + side),
            _line(2, 3 + side, 2, 3),
        ]
    )
    return _pieces_from_paths(room, away, _line(3, 0.2, -3, 0.2))


def test_path_fraction_ignores_passes_far_apart_along_the_path() -> None:
    # After a 60 m trip the pass lies > 50 m of path from the room (2 m < 0.04 x 60 m).
    pieces, pos = _drifted_revisit(60.0)
    assert merge_pieces(pieces, pos).groups.tolist() == [0, 1, 2]
    linked = merge_pieces(pieces, pos, path_fraction=0.0)
    assert linked.groups.tolist() == [0, 1, 0]
    np.testing.assert_allclose(linked.dissimilarity[0, 2], 0.2 / (2 / 3), atol=1e-9)
    # After a 30 m trip it is within 2 / 0.04 = 50 m: linked.
    pieces, pos = _drifted_revisit(30.0)
    assert merge_pieces(pieces, pos).groups.tolist() == [0, 1, 0]


# ---------------------------------------------------------------------- counter-pass link


def _corridor_both_ways(lateral: float, length: float = 30.0, same_way: bool = False):
    out = _line(0, 0, length, 0)
    back = _line(0, lateral, length, lateral) if same_way else _line(length, lateral, 0, lateral)
    # a 5 m turn-around loop at the far end keeps the two passes apart in time only
    turn = np.vstack(
        [
            _line(length, 0.1, length + 2, 0.1),
            _line(length + 2, lateral - 0.1, length, lateral - 0.1),
        ]
    )
    return _pieces_from_paths(out, turn, back)


def test_counter_pass_joins_a_corridor_driven_both_ways_beyond_max_offset() -> None:
    # 30 m passes 1.5 m apart: the retrace allowance is min(10, 1) = 1 m; the counter-pass
    # allowance min(10, max(1, 0.1 x 30)) = 3 m and the motion is antiparallel.
    pieces, pos = _corridor_both_ways(1.5)
    res = merge_pieces(pieces, pos, visit_fraction=0.0, excursion_fraction=0.0)
    assert res.groups[0] == res.groups[2]
    np.testing.assert_allclose(res.dissimilarity[0, 2], 1.5 / 3.0, atol=1e-9)
    off = merge_pieces(pieces, pos, counter_fraction=0.0, visit_fraction=0.0)
    assert off.groups[0] != off.groups[2] and off.dissimilarity[0, 2] > 1


def test_counter_pass_needs_opposite_directions_and_length() -> None:
    # Two parallel paths driven the same way 1.5 m apart (two rooms side by side, two lanes):
    # no counter-pass link. A 6 m pass has counter allowance max(1, 0.6) = 1 m: none either.
    pieces, pos = _corridor_both_ways(1.5, same_way=True)
    res = merge_pieces(pieces, pos, visit_fraction=0.0, excursion_fraction=0.0)
    assert res.groups[0] != res.groups[2]
    pieces, pos = _corridor_both_ways(1.5, length=6.0)
    res = merge_pieces(pieces, pos, visit_fraction=0.0, excursion_fraction=0.0)
    assert res.groups[0] != res.groups[2]


def test_counter_drift_widens_the_allowance_with_the_path_between_the_passes() -> None:
    # A 10 m corridor piece, a 100 m trip elsewhere, the corridor driven back 1.5 m off (the
    # odometry drifted over the trip). counter_fraction alone allows max(1, 0.1 x 10) = 1 m;
    # counter_drift 0.02 of the ~110 m driven between the passes allows 2.2 m (at most 10/3).
    out = _line(0, 0, 10, 0)
    trip = np.vstack([_line(10, 5, 35, 5), _line(35, 5, 35, 30), _line(35, 30, 10, 30),
                      _line(10, 30, 10, 5)])  # fmt: skip
    back = _line(10, 1.5, 0, 1.5)
    pieces, pos = _pieces_from_paths(out, trip, back)
    off = {"visit_fraction": 0.0, "excursion_fraction": 0.0, "centroid_fraction": 0.0}
    assert merge_pieces(pieces, pos, counter_drift=0.0, **off).groups.tolist() == [0, 1, 2]
    res = merge_pieces(pieces, pos, counter_drift=0.02, **off)
    assert res.groups.tolist() == [0, 1, 0]
    assert 1.5 / (10 / 3) <= res.dissimilarity[0, 2] <= 1.0
    # the same passes one after the other (no trip): 1 m allowance, no link
    pieces, pos = _pieces_from_paths(out, _line(10, 0.1, 10, 1.4), back)
    assert merge_pieces(pieces, pos, counter_drift=0.02, **off).groups[2] != 0


# ----------------------------------------------------------------------------- visit link


def _room_loop_quarters(x0: float, y0: float, w: float = 3.0, h: float = 4.0) -> list:
    """Through a door at (x0, y0) 1.5 m north into a room, a loop round it (w x h), back out:
    four pieces, one per side, as Louvain splits a loop by heading."""
    return [
        _line(x0, y0, x0, y0 + 1.5 + h),
        _line(x0 + 0.1, y0 + 1.5 + h, x0 + w, y0 + 1.5 + h),
        _line(x0 + w, y0 + 1.4 + h, x0 + w, y0 + 1.5),
        np.vstack(
            [
                _line(x0 + w - 0.1, y0 + 1.5, x0 + 0.2, y0 + 1.5),
                _line(x0 + 0.2, y0 + 1.4, x0 + 0.2, y0),
            ]
        ),
    ]


def test_visit_link_joins_the_sides_of_a_room_loop() -> None:
    # corridor -> 4 sides of a loop (4 pieces, as Louvain splits by heading) -> corridor.
    # The sides neither retrace one another nor close a loop pairwise; the visit (leaving
    # the corridor at (5, 0.5) and coming back there) holds all four.
    sides = _room_loop_quarters(5.0, 0.6)
    pieces, pos = _pieces_from_paths(_line(0, 0.5, 5, 0.5), *sides, _line(5.1, 0.5, 10, 0.5))
    base = {"centroid_fraction": 0.0, "excursion_fraction": 0.0}
    res = merge_pieces(pieces, pos, **base)
    assert res.groups.tolist() == [0, 1, 1, 1, 1, 2]
    off = merge_pieces(pieces, pos, visit_fraction=0.0, **base)
    assert off.groups.tolist() == [0, 1, 2, 3, 1, 4]  # only the way in and out retrace


def test_visit_link_keeps_a_room_behind_a_room_apart() -> None:
    # corridor -> room A (two pieces) -> room B behind A (two pieces, entered and left at
    # A's far wall) -> back through A -> corridor. B's visit is the innermost closed loop: its
    # pieces join; A's visit holds B's, so it is not innermost and links nothing.
    a_in = _line(5, 0.6, 5, 3.0)
    b = _room_loop_quarters(5.0, 3.1, w=2.0, h=2.0)
    a_out = _line(5.2, 3.0, 5.2, 0.6)
    pieces, pos = _pieces_from_paths(
        _line(0, 0.5, 5, 0.5),
        a_in,
        np.vstack(b[:2]),
        np.vstack(b[2:]),
        a_out,
        _line(5.3, 0.5, 10, 0.5),
    )
    res = merge_pieces(pieces, pos, centroid_fraction=0.0, excursion_fraction=0.0)
    g = res.groups.tolist()
    assert g[2] == g[3]  # B's two halves
    assert g[1] != g[2] and g[4] != g[3]  # A never joins B


def test_visit_link_ignores_shallow_loops_and_stray_frames() -> None:
    # The visit's depth is its far corner (8, 6.1) from the door (5.075, 0.55), 6.27 m: with
    # visit_depth above that it is no visit.
    sides = _room_loop_quarters(5.0, 0.6)
    paths = [_line(0, 0.5, 5, 0.5), *sides, _line(5.1, 0.5, 10, 0.5)]
    pieces, pos = _pieces_from_paths(*paths)
    base = {"centroid_fraction": 0.0, "excursion_fraction": 0.0}
    assert merge_pieces(pieces, pos, visit_depth=6.4, **base).n_groups == 5
    assert merge_pieces(pieces, pos, visit_depth=6.2, **base).n_groups == 3
    # A single stray frame (another community) inside the visit neither bounds nor joins it.
    top = sides[1]
    paths = [paths[0], sides[0], top[:10], top[10:11], top[11:], *sides[2:], paths[-1]]
    pieces, pos = _pieces_from_paths(*paths)
    g = merge_pieces(pieces, pos, **base).groups
    assert np.unique(g[[1, 2, 4, 5, 6]]).size == 1  # the loop, around the stray frame
    assert g[3] not in (g[0], g[1])  # the stray frame casts no link and joins nothing


def _visit_through(wander: bool) -> tuple[np.ndarray, np.ndarray]:
    """Corridor, a closed visit of three pieces through a door at (5, 0.5), corridor. The visit
    is a tour (14.8 m of path, diameter 5.9 m) or a wander (22.4 m, more than pi x 5.9 m)."""
    a = _line(5, 0.6, 5, 5)
    if wander:
        b = np.vstack([_line(5.1, 5, 9, 5), _line(9, 4.9, 9, 1), _line(8.9, 1, 7.5, 1),
                       _line(7.5, 1.1, 7.5, 4), _line(7.6, 4, 8.2, 4)])  # fmt: skip
        c = np.vstack([_line(8.2, 3.9, 8.2, 3.0), _line(8.1, 3.0, 5.3, 0.6)])
    else:
        b = np.vstack([_line(5.1, 5, 9, 5), _line(9, 4.9, 9, 3.0)])
        c = _line(8.9, 3.0, 5.3, 0.6)
    return _pieces_from_paths(_line(0, 0.5, 5, 0.5), a, b, c, _line(5.4, 0.5, 10, 0.5))


def test_visit_link_needs_a_tour_not_a_wander() -> None:
    # A convex loop is at most pi times its diameter long: the tour joins its three pieces,
    # the wander (longer than that: several places) joins nothing the other links do not.
    base = {"centroid_fraction": 0.0, "excursion_fraction": 0.0}
    pieces, pos = _visit_through(wander=False)
    assert merge_pieces(pieces, pos, **base).groups.tolist() == [0, 1, 1, 1, 2]
    assert merge_pieces(pieces, pos, visit_fraction=0.0, **base).n_groups == 5
    pieces, pos = _visit_through(wander=True)
    np.testing.assert_array_equal(
        merge_pieces(pieces, pos, **base).groups,
        merge_pieces(pieces, pos, visit_fraction=0.0, **base).groups,
    )


# -------------------------------------------------------------------------- region split


def test_split_regions_exact() -> None:
    # Two rooms 6 m apart share a community (one region); a corridor piece between is another
    # region. The rooms touch neither each other nor in time: two regions.
    x = np.r_[np.linspace(0, 2, 5), np.linspace(2, 8, 13), np.linspace(8, 10, 5)]
    pos = np.column_stack([x, np.zeros(x.size)])
    pieces = np.repeat([0, 1, 2], [5, 13, 5])
    regions = np.repeat([0, 1, 0], [5, 13, 5])
    out = split_regions(regions, pieces, np.arange(3), pos)
    assert out.tolist() == np.repeat([0, 1, 2], [5, 13, 5]).tolist()
    # Following each other in time keeps parts together, whatever the distance (a jump).
    pieces2 = np.repeat([0, 1], [5, 5])
    pos2 = np.column_stack([np.r_[np.zeros(5), np.full(5, 9.0)], np.zeros(10)])
    assert split_regions(np.zeros(10, int), pieces2, np.arange(2), pos2).tolist() == [0] * 10
    # Within contact in space (a revisit) keeps them together too.
    pieces3 = np.repeat([0, 1, 2], [5, 5, 5])
    pos3 = np.column_stack([np.r_[np.zeros(5), np.full(5, 9.0), np.full(5, 0.8)], np.zeros(15)])
    r3 = split_regions(np.repeat([0, 1, 0], 5), pieces3, np.arange(3), pos3)
    assert r3.tolist() == np.repeat([0, 1, 0], 5).tolist()
    assert (
        split_regions(np.repeat([0, 1, 0], 5), pieces3, np.arange(3), pos3, contact=0.5).max() == 2
    )
    # contact 0: unchanged (renumbered by first frame)
    assert split_regions(regions, pieces, np.arange(3), pos, contact=0.0).tolist() == (
        regions.tolist()
    )


def test_split_regions_bad_input() -> None:
    pieces, pos = np.repeat([0, 1], 3), np.zeros((6, 2))
    with pytest.raises(InputError, match="spans regions"):
        split_regions(np.array([0, 0, 1, 1, 1, 1]), pieces, np.arange(2), pos)
    with pytest.raises(InputError, match="contact"):
        split_regions(np.zeros(6, int), pieces, np.arange(2), pos, contact=-1.0)
    with pytest.raises(InputError, match="entries"):
        split_regions(np.zeros(5, int), pieces, np.arange(2), pos)
    with pytest.raises(InputError, match="positions"):
        split_regions(np.zeros(6, int), pieces, np.arange(2), np.zeros((5, 2)))


@settings(max_examples=60, deadline=None)
@given(
    c=st.lists(st.integers(0, 4), min_size=2, max_size=80),
    seed=st.integers(0, 1000),
    contact=st.floats(0.0, 3.0),
)
def test_split_regions_properties(c: list[int], seed: int, contact: float) -> None:
    comm = np.array(c)
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(size=(comm.size, 2)) * 0.4, axis=0)
    p = temporal_split(comm)
    g = merge_pieces(p, pos).groups
    r = back_merge(comm, p, g, share=0.3)
    out = split_regions(r, p, g, pos, contact=contact)
    # a refinement of the input that never splits a group, numbered by first frame
    assert_refines(r, out)
    assert_groups_whole(out, p, g)
    _, first = np.unique(out, return_index=True)
    assert np.all(np.diff(first) > 0)
    # more contact never splits more (contact 0 is no split at all); splitting again changes
    # nothing
    if contact > 0:
        assert split_regions(r, p, g, pos, contact=contact + 1.0).max() <= out.max()
    np.testing.assert_array_equal(split_regions(out, p, g, pos, contact=contact), out)


# -------------------------------------------------------------- the stages in one call


def test_regions_from_communities_is_the_composition() -> None:
    rng = np.random.default_rng(7)
    c = np.repeat(rng.integers(0, 5, size=40), rng.integers(3, 20, size=40))
    pos = np.cumsum(rng.normal(size=(c.size, 2)) * 0.15, axis=0)
    res = regions_from_communities(c, pos)
    p = temporal_split(c)
    g = merge_pieces(p, pos).groups
    expected = split_regions(
        back_merge(c, p, g, share=ROBUST_SHARE), p, g, pos, contact=ROBUST_CONTACT
    )
    np.testing.assert_array_equal(res.pieces, p)
    np.testing.assert_array_equal(res.merge.groups, g)
    np.testing.assert_array_equal(res.regions, expected)
    assert res.n_regions == int(expected.max()) + 1
    # the paper: union back-merge, no split
    paper = regions_from_communities(c, pos, method="paper")
    gp = merge_pieces(p, pos, method="paper").groups
    np.testing.assert_array_equal(paper.regions, back_merge(c, p, gp))
    with pytest.raises(InputError, match="method"):
        regions_from_communities(c, pos, method="nope")
    with pytest.raises(InputError, match="contact"):
        regions_from_communities(c, pos, contact=float("nan"))
    with pytest.raises(InputError, match="robust"):
        regions_from_communities(c, pos, method="paper", path_fraction=0.1)
