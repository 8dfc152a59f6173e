"""Louvain backends: conformance, agreement in modularity, determinism."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from topomap.communities import (
    BACKENDS,
    DENSE_MAX_NODES,
    dense_louvain,
    detect_communities,
    modularity,
    renumber,
)
from topomap.errors import InputError
from topomap.similarity import WeightedGraph, dense_graph


def _planted(rng, sizes=(20, 25, 15), p_in=0.8, p_out=0.35):
    labels = np.repeat(np.arange(len(sizes)), sizes)
    n = len(labels)
    same = labels[:, None] == labels[None, :]
    s = np.where(same, p_in, p_out) + rng.normal(0, 0.05, (n, n))
    s = np.clip((s + s.T) / 2, 0.3, 1.0)
    return dense_graph(s), labels


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_backend_conformance(backend, rng):
    g, truth = _planted(rng)
    c = detect_communities(g, backend=backend, seed=3)
    assert c.labels.shape == (g.n_nodes,) and c.labels.dtype == np.int64
    assert c.labels[0] == 0 and np.array_equal(c.labels, renumber(c.labels))
    assert np.array_equal(c.labels, truth), "a clearly planted partition must be found"
    assert np.isclose(c.modularity, modularity(g, c.labels))
    again = detect_communities(g, backend=backend, seed=3)
    assert np.array_equal(c.labels, again.labels), "same graph + seed -> same partition"


def test_backends_agree_on_modularity(rng):
    g, _ = _planted(rng, sizes=(30, 30, 30, 30), p_in=0.6, p_out=0.45)
    q = {b: detect_communities(g, backend=b, seed=0).modularity for b in BACKENDS}
    best = max(q.values())
    for b, v in q.items():
        assert v >= 0.99 * best, f"{b}: modularity {v:.4f} vs best {best:.4f}"


def test_no_edges_and_empty():
    g = WeightedGraph(3, np.zeros((0, 2), np.int64), np.zeros(0))
    assert detect_communities(g).labels.tolist() == [0, 1, 2]
    e = WeightedGraph(0, np.zeros((0, 2), np.int64), np.zeros(0))
    assert detect_communities(e).labels.size == 0


def test_resolution_changes_granularity(rng):
    g, _ = _planted(rng, sizes=(20, 20, 20, 20), p_in=0.7, p_out=0.5)
    coarse = detect_communities(g, resolution=0.5).labels.max()
    fine = detect_communities(g, resolution=2.0).labels.max()
    assert fine >= coarse


def test_bad_resolution():
    g = WeightedGraph(2, np.array([[0, 1]]), np.array([1.0]))
    with pytest.raises(InputError):
        detect_communities(g, resolution=0)


# ---------------------------------------------------------------- the NumPy dense backend


def _two_cliques(weak: float = 0.1) -> WeightedGraph:
    e = np.array([[0, 1], [0, 2], [1, 2], [2, 3], [3, 4], [3, 5], [4, 5]])
    return WeightedGraph(6, e, np.array([1, 1, 1, weak, 1, 1, 1.0]))


def test_dense_two_cliques_exact():
    g = _two_cliques()
    levels = dense_louvain(g, resolution=1.0, seed=0)
    assert [lv.tolist() for lv in levels] == [[0, 0, 0, 1, 1, 1]]
    c = detect_communities(g, backend="dense")
    # Q = 2 * (3 / 6.1 - (6.1 / 12.2) ** 2) exactly for this split
    assert c.labels.tolist() == [0, 0, 0, 1, 1, 1] and c.n_levels == 1
    assert np.isclose(c.modularity, 2 * (3 / 6.1 - 0.25))


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_dense_deterministic(rng, seed):
    g, _ = _planted(rng, sizes=(30, 30, 30, 30), p_in=0.6, p_out=0.45)
    a = dense_louvain(g, resolution=1.0, seed=seed)
    b = dense_louvain(g, resolution=1.0, seed=seed)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_dense_levels_nest_and_improve(rng):
    # a weak planted structure: several levels, each a coarsening of the one before, each of
    # higher modularity (the aggregation keeps the internal weights as self-loops)
    g, _ = _planted(rng, sizes=tuple(rng.integers(8, 40, 15)), p_in=0.5, p_out=0.42)
    levels = dense_louvain(g, resolution=1.0, seed=0)
    assert len(levels) >= 2
    q = [modularity(g, lv) for lv in levels]
    assert all(q1 > q0 for q0, q1 in itertools.pairwise(q))
    for fine, coarse in itertools.pairwise(levels):
        # every fine community lies inside one coarse community
        pairs = np.unique(np.stack([fine, coarse], axis=1), axis=0)
        assert len(np.unique(pairs[:, 0])) == len(pairs)


@pytest.mark.parametrize(
    ("sizes", "p_in", "p_out"),
    [((50,) * 10, 0.55, 0.45), ((20, 60, 35, 45, 25, 70, 40, 30), 0.5, 0.44)],
)
def test_dense_modularity_matches_igraph(rng, sizes, p_in, p_out):
    g, _ = _planted(rng, sizes=sizes, p_in=p_in, p_out=p_out)
    for seed in range(3):
        q_ig = detect_communities(g, backend="igraph", seed=seed).modularity
        q_dense = detect_communities(g, backend="dense", seed=seed).modularity
        assert abs(q_dense - q_ig) <= 0.01 * q_ig, (seed, q_dense, q_ig)


def test_dense_sparse_graph_and_isolated_node(rng):
    # not every community is a neighbour (the masked path); node 60 has no edge
    truth = np.repeat(np.arange(3), 20)
    p = np.where(truth[:, None] == truth[None, :], 0.5, 0.01)
    i, j = np.nonzero(np.triu(rng.random((60, 60)) < p, 1))
    g = WeightedGraph(61, np.stack([i, j], axis=1), rng.uniform(0.5, 1.0, len(i)))
    c = detect_communities(g, backend="dense", seed=0)
    assert np.array_equal(c.labels[:60], truth) and c.labels[60] == 3


def test_dense_refuses_huge_graphs():
    g = WeightedGraph(DENSE_MAX_NODES + 1, np.array([[0, 1]]), np.array([1.0]))
    with pytest.raises(InputError, match="dense backend"):
        detect_communities(g, backend="dense")


def test_igraph_construction_paths_agree():
    from topomap.communities import to_igraph

    s = np.random.default_rng(0).uniform(0.3, 1.0, (7, 7))
    complete = dense_graph((s + s.T) / 2)  # Graph.Full path
    partial = WeightedGraph(7, complete.edges[::2], complete.weights[::2])  # edge-list path
    for g in (complete, partial):
        ig_graph = to_igraph(g)
        assert ig_graph.get_edgelist() == [tuple(e) for e in g.edges.tolist()]
        assert np.array_equal(ig_graph.es["weight"], g.weights)
