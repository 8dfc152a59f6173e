"""Louvain community detection (METHODS.md §4; Blondel et al. 2008) with pluggable backends.

Every backend returns the dendrogram level of highest modularity, labels renumbered in order
of first frame, and the modularity measured by one function (Newman's weighted
modularity at the same resolution) so backends can be compared on the same graph.

Determinism: node ids are frame indices and every backend gets ``seed``. python-louvain is
reported not to be reproducible even with a seed; its randomness is node-order shuffling
driven by ``random_state``, and with Python's insertion-ordered dicts and a graph built in
frame order, the same graph + seed gives the same partition here (tested). igraph's C code
draws from igraph's global RNG, which we swap for a seeded ``random.Random`` for the call.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from topomap.errors import InputError
from topomap.registry import Registry
from topomap.similarity import WeightedGraph


@dataclass(frozen=True)
class Communities:
    """A partition of the graph's nodes.

    Attributes
    ----------
    labels : (N,) int64
        Community per frame, numbered 0.. in order of first frame.
    modularity : float
        Newman modularity of ``labels`` at the resolution used (:func:`modularity`).
    n_levels : int
        Levels in the backend's dendrogram (1 for non-hierarchical backends).
    backend : str
    """

    labels: np.ndarray
    modularity: float
    n_levels: int
    backend: str


class CommunityBackend(Protocol):
    """A community detector: ``(graph, resolution, seed) -> list of levels`` (each (N,) labels)."""

    def __call__(
        self, graph: WeightedGraph, *, resolution: float, seed: int
    ) -> list[np.ndarray]: ...


BACKENDS: Registry[CommunityBackend] = Registry("community_backends")


def renumber(labels: np.ndarray) -> np.ndarray:
    """Relabel 0, 1, ... in order of first appearance.

    Examples
    --------
    >>> renumber(np.array([7, 7, 3, 7, 5])).tolist()
    [0, 0, 1, 0, 2]
    """
    labels = np.asarray(labels)
    if labels.size == 0:
        return labels.astype(np.int64)
    _, first, inv = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv.ravel()]


def _igraph(graph: WeightedGraph):
    import igraph as ig

    g = ig.Graph(n=graph.n_nodes, edges=graph.edges.tolist(), directed=False)
    g.es["weight"] = graph.weights.tolist()
    return g


class _SeededIgraphRNG:
    """Context manager: igraph's global RNG replaced by ``random.Random(seed)``."""

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def __enter__(self) -> None:
        import igraph as ig

        ig.set_random_number_generator(random.Random(self.seed))

    def __exit__(self, *exc: object) -> None:
        import igraph as ig

        ig.set_random_number_generator(random)


def modularity(graph: WeightedGraph, labels: np.ndarray, resolution: float = 1.0) -> float:
    """Weighted Newman modularity of ``labels`` on ``graph``.

    Examples
    --------
    >>> g = WeightedGraph(4, np.array([[0, 1], [2, 3]]), np.array([1.0, 1.0]))
    >>> round(modularity(g, np.array([0, 0, 1, 1])), 3)
    0.5
    """
    if graph.weights.size == 0:
        return 0.0
    # straight from the edge arrays: rebuilding an igraph per dendrogram level cost seconds
    # on dense graphs (4.5 M edges at 3000 frames); same formula as igraph's
    labels = np.asarray(labels)
    i, j, w = graph.edges[:, 0], graph.edges[:, 1], graph.weights
    m = w.sum()
    inside = w[labels[i] == labels[j]].sum()
    _, comm = np.unique(labels, return_inverse=True)
    degree = np.bincount(comm[i], w, comm.max() + 1) + np.bincount(comm[j], w, comm.max() + 1)
    return float(inside / m - resolution * np.sum((degree / (2 * m)) ** 2))


@BACKENDS.register("igraph")
def igraph_multilevel(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """igraph's C multilevel Louvain (what the reference implementation called)."""
    g = _igraph(graph)
    with _SeededIgraphRNG(seed):
        levels = g.community_multilevel(weights="weight", return_levels=True, resolution=resolution)
    return [np.asarray(lv.membership, dtype=np.int64) for lv in levels]


@BACKENDS.register("python-louvain")
def python_louvain(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """python-louvain (``community.generate_dendrogram``), the design card's package."""
    import community as community_louvain

    g = graph.to_networkx()
    dendrogram = community_louvain.generate_dendrogram(
        g, weight="weight", resolution=resolution, random_state=seed
    )
    out = []
    for level in range(len(dendrogram)):
        part = community_louvain.partition_at_level(dendrogram, level)
        out.append(np.array([part[i] for i in range(graph.n_nodes)], dtype=np.int64))
    return out


@BACKENDS.register("networkx")
def networkx_louvain(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """networkx's ``louvain_partitions`` (pure Python; slow on dense graphs)."""
    import networkx as nx

    g = graph.to_networkx()
    out = []
    for part in nx.community.louvain_partitions(
        g, weight="weight", resolution=resolution, seed=seed
    ):
        lab = np.empty(graph.n_nodes, dtype=np.int64)
        for c, members in enumerate(part):
            lab[list(members)] = c
        out.append(lab)
    return out


@BACKENDS.register("leiden")
def igraph_leiden(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """Leiden (Traag et al. 2019) on the modularity objective, iterated to convergence."""
    g = _igraph(graph)
    with _SeededIgraphRNG(seed):
        part = g.community_leiden(
            objective_function="modularity",
            weights="weight",
            resolution=resolution,
            n_iterations=-1,
        )
    return [np.asarray(part.membership, dtype=np.int64)]


def detect_communities(
    graph: WeightedGraph, *, backend: str = "igraph", resolution: float = 1.0, seed: int = 0
) -> Communities:
    """Louvain communities of ``graph``: the dendrogram level with the highest modularity.

    Parameters
    ----------
    graph : WeightedGraph
    backend : str
        A name in :data:`BACKENDS`: ``igraph`` (default, fast C), ``python-louvain``,
        ``networkx``, ``leiden``.
    resolution : float
        Modularity resolution gamma (1 = Newman modularity).
    seed : int

    Examples
    --------
    >>> e = np.array([[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [3, 5], [2, 3]])
    >>> g = WeightedGraph(6, e, np.array([1, 1, 1, 1, 1, 1, 0.1]))
    >>> detect_communities(g).labels.tolist()
    [0, 0, 0, 1, 1, 1]
    """
    if resolution <= 0:
        raise InputError(None, f"resolution must be > 0, got {resolution}")
    n = graph.n_nodes
    if n == 0:
        return Communities(np.zeros(0, np.int64), 0.0, 0, backend)
    if graph.weights.size == 0:
        # no edges: every frame is its own community
        return Communities(np.arange(n, dtype=np.int64), 0.0, 1, backend)
    fn: Callable[..., list[np.ndarray]] = BACKENDS.get(backend)
    # a backend that finds no improving move returns no level: every frame stays alone
    levels = fn(graph, resolution=resolution, seed=seed) or [np.arange(n, dtype=np.int64)]
    scored = [(modularity(graph, lv, resolution), i) for i, lv in enumerate(levels)]
    # highest modularity; on a tie the coarser (later) level
    best_q, best_i = max(scored, key=lambda t: (round(t[0], 12), t[1]))
    return Communities(renumber(levels[best_i]), best_q, len(levels), backend)
