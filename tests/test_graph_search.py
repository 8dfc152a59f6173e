"""The approximate kNN graph (HNSW candidates, exact scores) and the build's graph_search."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from topomap.errors import InputError
from topomap.io.sequences import read_sequence
from topomap.kernels.hnsw import hnsw_neighbours
from topomap.mapping import APPROXIMATE_FROM, MapConfig, build_map_timed, graph_search_for
from topomap.signatures.colour import intersection_similarity
from topomap.similarity import approximate_knn_graph, knn_graph


def _histograms(rng, n, bins=12, places=4):
    """Rows summing to 1, drawn around a few 'places' so neighbours are not all ties."""
    centres = rng.dirichlet(np.ones(bins), places)
    rows = centres[rng.integers(0, places, n)] + 0.3 * rng.dirichlet(np.ones(bins), n)
    return (rows / rows.sum(axis=1, keepdims=True)).astype(np.float32)


def _edge_set(g):
    return set(map(tuple, g.edges.tolist()))


@settings(max_examples=20, deadline=None)
@given(n=st.integers(2, 30), k=st.integers(1, 10), seed=st.integers(0, 1000))
def test_every_frame_a_candidate_gives_the_exact_graph_bit_for_bit(n, k, seed):
    h = _histograms(np.random.default_rng(seed), n)
    exact = knn_graph(h, k, similarity=intersection_similarity)
    approx = approximate_knn_graph(h, k, intersection_similarity, metric="l1", candidates=n)
    assert np.array_equal(approx.edges, exact.edges)
    assert np.array_equal(approx.weights, exact.weights)


def test_searched_candidates_recover_the_exact_graph(rng):
    # 1500 rows, 60 candidates of 1499: the search decides which are scored
    h = _histograms(rng, 1500, bins=24, places=10)
    exact = knn_graph(h, 10, similarity=intersection_similarity)
    approx = approximate_knn_graph(h, 10, intersection_similarity, metric="l1", candidates=60)
    e, a = _edge_set(exact), _edge_set(approx)
    assert len(e & a) / len(e) > 0.99
    # every edge of the approximate graph carries its exact score (the same weight map:
    # the weights' range is set by the extreme edges, which both graphs hold)
    w_exact = dict(zip(map(tuple, exact.edges.tolist()), exact.weights, strict=True))
    common = [(tuple(p), w) for p, w in zip(approx.edges.tolist(), approx.weights, strict=True)]
    shared = [w == w_exact[p] for p, w in common if p in w_exact]
    assert np.mean(shared) > 0.99


def test_approximate_graph_properties(rng):
    h = _histograms(rng, 400)
    g = approximate_knn_graph(h, 7, intersection_similarity, metric="l1", seed=3)
    assert np.all(g.edges[:, 0] < g.edges[:, 1])
    assert len(np.unique(g.edges, axis=0)) == len(g.edges)
    degree = np.bincount(g.edges.ravel(), minlength=400)
    assert degree.min() >= 7  # each frame keeps its 7, the union adds others' choices
    assert np.all((g.weights > 0) & (g.weights <= 1))
    again = approximate_knn_graph(h, 7, intersection_similarity, metric="l1", seed=3)
    assert np.array_equal(g.edges, again.edges) and np.array_equal(g.weights, again.weights)


def test_approximate_graph_edge_cases(rng):
    one = approximate_knn_graph(_histograms(rng, 1), 5, intersection_similarity, metric="l1")
    assert one.edges.shape == (0, 2)
    with pytest.raises(InputError, match="k must be"):
        approximate_knn_graph(_histograms(rng, 5), 0, intersection_similarity, metric="l1")
    with pytest.raises(InputError, match="metric"):
        hnsw_neighbours(_histograms(rng, 5), 2, metric="cosine")


def test_hnsw_neighbours_leave_out_the_row_itself_even_among_duplicates():
    x = np.zeros((50, 4), np.float32)  # every row equal: the row may be missing from its answer
    x[25:] = 1.0
    ids = hnsw_neighbours(x, 5)
    assert ids.shape == (50, 5)
    assert np.all(ids != np.arange(50)[:, None])
    assert np.all((ids < 25) == (np.arange(50) < 25)[:, None])  # the near ones are equal ones


def test_hnsw_neighbours_follow_the_seed_and_find_the_true_nearest(rng):
    x = rng.random((3000, 16)).astype(np.float32)
    a = hnsw_neighbours(x, 10, seed=1)
    assert np.array_equal(a, hnsw_neighbours(x, 10, seed=1))
    # the levels are drawn from the seed: a sparse graph searched narrowly shows it
    rough = [hnsw_neighbours(x, 10, seed=s, links=4, ef_search=10) for s in (1, 2)]
    assert not np.array_equal(*rough)
    d = np.abs(x[:200, None, :] - x[None, :, :]).sum(axis=2)
    d[np.arange(200), np.arange(200)] = np.inf
    true = np.argsort(d, axis=1, kind="stable")[:, :10]
    recall = np.mean([len(set(t) & set(f)) / 10 for t, f in zip(true, a[:200], strict=True)])
    assert recall > 0.95


def test_auto_search_threshold():
    c = MapConfig()
    assert c.graph_search == "auto"
    assert graph_search_for(c, APPROXIMATE_FROM - 1, "l1") == "exact"
    assert graph_search_for(c, APPROXIMATE_FROM, "l1") == "approximate"
    assert graph_search_for(c, 10**6, None) == "exact"
    assert graph_search_for(MapConfig(graph="dense"), 10**6, "l1") == "exact"
    assert graph_search_for(MapConfig(graph_search="exact"), 10**6, "l1") == "exact"
    assert graph_search_for(MapConfig(graph_search="approximate"), 10, "l1") == "approximate"
    with pytest.raises(InputError, match="declares a distance"):
        graph_search_for(MapConfig(graph_search="approximate"), 10, None)
    with pytest.raises(InputError, match="graph_search"):
        MapConfig(graph_search="hnsw")


def test_graph_search_config_round_trip():
    # a map written before the field existed searched exactly; exact is not written
    assert "graph_search" not in MapConfig(graph_search="exact").to_dict()
    assert MapConfig.from_dict(MapConfig(graph_search="exact").to_dict()).graph_search == "exact"
    for search in ("auto", "approximate"):
        d = MapConfig(graph_search=search).to_dict()
        assert d["graph_search"] == search
        assert MapConfig.from_dict(d) == MapConfig(graph_search=search)


def test_build_records_the_search_it_ran(small_world):
    seq = read_sequence(small_world)
    exact = build_map_timed(seq, MapConfig(levels=3), quiet=True)  # 600 frames: auto = exact
    assert "graph_search" not in exact.map.config
    approx = build_map_timed(seq, MapConfig(levels=3, graph_search="approximate"), quiet=True)
    assert approx.map.config["graph_search"] == "approximate"
    assert MapConfig.from_dict(approx.map.config).graph_search == "approximate"
    # at 600 frames the search finds (nearly) every edge, and the map is the exact one's
    assert abs(approx.stats["edges"] - exact.stats["edges"]) <= 0.01 * exact.stats["edges"]
    assert np.mean(approx.map.regions == exact.map.regions) > 0.95
    with pytest.raises(InputError, match="declares a distance"):
        build_map_timed(
            seq,
            MapConfig(levels=3, community_signature="", graph_search="approximate"),
            quiet=True,
        )


def test_knn_path_raises_k_to_span_the_path():
    from topomap.mapping import knn_for

    step = 0.02  # metres per frame
    path = np.c_[np.arange(500) * step, np.zeros(500), np.zeros(500)]
    assert knn_for(MapConfig(), path) == 50  # off by default
    assert knn_for(MapConfig(knn_path=3.0), path) == 150  # ceil(3.0 / 0.02)
    assert knn_for(MapConfig(knn_path=0.5), path) == 50  # never below knn
    assert knn_for(MapConfig(knn_path=3.0), None) == 50  # no poses
    assert knn_for(MapConfig(knn_path=3.0), np.zeros((10, 3))) == 50  # standing still
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="knn_path"):
            MapConfig(knn_path=bad)


def test_knn_path_config_round_trip():
    assert "knn_path" not in MapConfig().to_dict()  # maps without it: k = knn
    d = MapConfig(knn_path=2.78).to_dict()
    assert d["knn_path"] == 2.78 and MapConfig.from_dict(d) == MapConfig(knn_path=2.78)
    del d["knn_path"]
    assert MapConfig.from_dict(d).knn_path == 0.0


def test_knn_path_build_is_the_build_with_that_k(small_world):
    from topomap.mapping import knn_for

    seq = read_sequence(small_world)
    config = MapConfig(levels=3, knn=10, knn_path=2.0)
    k = knn_for(config, seq.positions)
    assert k > 10
    by_path = build_map_timed(seq, config, quiet=True)
    by_k = build_map_timed(seq, MapConfig(levels=3, knn=k), quiet=True)
    assert by_path.stats["edges"] == by_k.stats["edges"]
    np.testing.assert_array_equal(by_path.map.regions, by_k.map.regions)
    assert by_path.map.config["knn"] == 10 and by_path.map.config["knn_path"] == 2.0
