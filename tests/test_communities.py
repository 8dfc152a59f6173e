"""Louvain backends: conformance, agreement in modularity, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from topomap.communities import BACKENDS, detect_communities, modularity, renumber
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
    from topomap.errors import InputError

    g = WeightedGraph(2, np.array([[0, 1]]), np.array([1.0]))
    with pytest.raises(InputError):
        detect_communities(g, resolution=0)
