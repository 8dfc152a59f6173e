"""Louvain community detection (METHODS.md §4; Blondel et al. 2008) with pluggable backends.

Every backend returns the dendrogram level of highest modularity, labels renumbered in order
of first frame, and the modularity measured by one function (Newman's weighted
modularity at the same resolution) so backends can be compared on the same graph.

Determinism: node ids are frame indices and every backend gets ``seed``. python-louvain is
reported not to be reproducible even with a seed; its randomness is node-order shuffling
driven by ``random_state``, and with Python's insertion-ordered dicts and a graph built in
frame order, the same graph + seed gives the same partition here (tested). igraph's C code
draws from igraph's global RNG, which we swap for a seeded ``random.Random`` for the call.
The NumPy ``dense`` backend draws its node orders from ``np.random.default_rng(seed)``.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sp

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


# the registered callables are the backends themselves (Registry[T] holds callables giving T)
BACKENDS: Registry[list[np.ndarray]] = Registry("community_backends")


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


def _is_complete(graph: WeightedGraph) -> bool:
    """Whether ``graph`` holds every pair i < j once, in row-major (``np.triu_indices``) order."""
    n, e = graph.n_nodes, graph.edges
    if len(e) != n * (n - 1) // 2 or len(e) == 0:
        return False
    i, j = e[:, 0], e[:, 1]
    return bool(np.all(i < j) and np.all(np.diff(i * n + j) > 0))


def _igraph(graph: WeightedGraph):
    import igraph as ig

    # building from Python lists dominated the backend on dense graphs (3000 frames: ~3 s of
    # edges.tolist() + ~1 s of Graph(); multilevel itself ~4 s); a complete graph in
    # triu order is exactly Graph.Full's edge order, made in C
    if _is_complete(graph):
        g = ig.Graph.Full(graph.n_nodes)
    else:
        i, j = graph.edges[:, 0].tolist(), graph.edges[:, 1].tolist()
        g = ig.Graph(n=graph.n_nodes, edges=list(zip(i, j, strict=True)), directed=False)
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
    return _modularity(graph, np.asarray(labels), resolution, _strength(graph))


def _strength(graph: WeightedGraph) -> np.ndarray:
    """(N,) weighted degree of every node (computed once for all dendrogram levels)."""
    n, i, j, w = graph.n_nodes, graph.edges[:, 0], graph.edges[:, 1], graph.weights
    return np.bincount(i, w, n) + np.bincount(j, w, n)


def _modularity(
    graph: WeightedGraph, labels: np.ndarray, resolution: float, strength: np.ndarray
) -> float:
    # straight from the edge arrays: rebuilding an igraph per dendrogram level cost seconds
    # on dense graphs (4.5 M edges at 3000 frames); same formula as igraph's
    i, j, w = graph.edges[:, 0], graph.edges[:, 1], graph.weights
    m = w.sum()
    inside = w[labels[i] == labels[j]].sum()
    _, comm = np.unique(labels, return_inverse=True)
    degree = np.bincount(comm.ravel(), strength)
    return float(inside / m - resolution * np.sum((degree / (2 * m)) ** 2))


@BACKENDS.register("igraph")
def igraph_multilevel(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """igraph's C multilevel Louvain (what the reference implementation called)."""
    g = _igraph(graph)
    with _SeededIgraphRNG(seed):
        levels = g.community_multilevel(weights="weight", return_levels=True, resolution=resolution)
    return [np.asarray(lv.membership, dtype=np.int64) for lv in levels]


#: The ``dense`` backend refuses larger graphs: its N x N float64 matrix needs 8 N^2 bytes
#: (20000 nodes: 3.2 GB). Use a kNN graph and the ``igraph`` backend for longer sequences.
DENSE_MAX_NODES = 20_000


def _dense_adjacency(graph: WeightedGraph) -> np.ndarray:
    """Symmetric (N, N) float64 adjacency; a self-loop (i, i) of weight w gives A[i, i] = 2 w."""
    n = graph.n_nodes
    if n > DENSE_MAX_NODES:
        raise InputError(
            None,
            f"the dense backend holds an N x N matrix; {n} nodes > {DENSE_MAX_NODES} "
            f"({8 * n * n / 1e9:.1f} GB): use a kNN graph and the igraph backend",
        )
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    w = np.asarray(graph.weights, dtype=np.float64)
    # bincount sums parallel edges, as igraph's modularity does
    flat = np.bincount(np.concatenate([i * n + j, j * n + i]), np.concatenate([w, w]), n * n)
    return flat.reshape(n, n)


def _move_nodes(
    a: np.ndarray, two_m: float, resolution: float, rng: np.random.Generator
) -> np.ndarray | None:
    """Louvain's local moving phase on adjacency ``a``: (n,) labels 0.., or None if no move.

    Nodes are visited in one random order per level (as igraph does), each moved to the
    neighbouring community of largest gain, in passes until a pass moves nothing.
    """
    n = a.shape[0]
    k = a.sum(axis=1)  # degree, a self-loop counted twice (it is 2 w on the diagonal)
    if np.any(np.diagonal(a)):
        # k_i,in excludes i's own self-loop
        a = a.copy()
        np.fill_diagonal(a, 0.0)
    comm = np.arange(n)
    tot = k.copy()  # total degree per community
    scale = resolution / two_m
    order = rng.permutation(n).tolist()
    moved = False
    while True:
        n_moves = 0
        n_comm = len(tot)
        for i in order:
            c = comm[i]
            ki = k[i]
            # weight from i to every community: one O(n) pass over its dense row
            k_in = np.bincount(comm, weights=a[i], minlength=n_comm)
            tot[c] -= ki
            # modularity gain of joining each community (times m), i taken out of its own;
            # Blondel et al.'s formula with the resolution on the null-model term
            gain = k_in - tot * (ki * scale)
            stay = gain[c]
            best = int(gain.argmax())
            if k_in[best] <= 0:
                # only neighbouring communities are candidates (masked only when it matters:
                # in a complete graph every community is a neighbour)
                gain[k_in <= 0] = -np.inf
                best = int(gain.argmax())
            # a relative margin: float noise must not move a node back and forth forever
            if best != c and gain[best] > stay + 1e-10 * ki:
                comm[i] = best
                tot[best] += ki
                n_moves += 1
            else:
                tot[c] += ki
        if n_moves == 0:
            break
        moved = True
        # communities emptied in this pass are dropped so later passes scan fewer
        _, comm = np.unique(comm, return_inverse=True)
        tot = np.bincount(comm, k, comm.max() + 1)
    return comm if moved else None


@BACKENDS.register("dense")
def dense_louvain(graph: WeightedGraph, *, resolution: float, seed: int) -> list[np.ndarray]:
    """Blondel et al.'s multilevel Louvain in NumPy on the dense adjacency matrix.

    Made for the complete similarity graph of dense mode (METHODS.md §3), where building an
    igraph of N (N - 1) / 2 edges costs as much as igraph's Louvain: at 3000 frames this
    backend is 5-10x faster than ``igraph`` (graph construction included) at the same
    modularity (within 0.1% on the synthetic world, +0.5% on the real ``bow_bench`` frames;
    ``benchmarks/bench_louvain.py``). Each node costs O(N) whatever its degree, so on sparse
    (kNN) graphs ``igraph`` is the faster choice; memory is O(N^2): graphs above
    :data:`DENSE_MAX_NODES` nodes are refused.

    Each level: the local moving phase (per node, its weight to every community from one
    ``np.bincount`` over its matrix row; the gain k_i,C - resolution * Sigma_C k_i / 2m; a
    random node order from ``np.random.default_rng(seed)``; passes until no node moves),
    then aggregation A' = P^T A P of the communities into nodes (internal weight on the
    diagonal). Stops when a level moves nothing. Deterministic for a seed.

    Parameters
    ----------
    graph : WeightedGraph
        At most :data:`DENSE_MAX_NODES` nodes.
    resolution : float
    seed : int

    Returns
    -------
    list of (N,) int64
        The dendrogram levels, finest first, as labels of the original nodes.

    Raises
    ------
    InputError
        If the graph has more than :data:`DENSE_MAX_NODES` nodes.

    Examples
    --------
    >>> e = np.array([[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [3, 5], [2, 3]])
    >>> g = WeightedGraph(6, e, np.array([1, 1, 1, 1, 1, 1, 0.1]))
    >>> [lv.tolist() for lv in dense_louvain(g, resolution=1.0, seed=0)]
    [[0, 0, 0, 1, 1, 1]]
    """
    a = _dense_adjacency(graph)
    two_m = float(a.sum())
    if two_m <= 0:
        return []
    rng = np.random.default_rng(seed)
    node = np.arange(graph.n_nodes)
    levels: list[np.ndarray] = []
    while len(a) > 1:
        comm = _move_nodes(a, two_m, resolution, rng)
        if comm is None:
            break
        node = comm[node]
        levels.append(node.astype(np.int64))
        n_comm = int(comm.max()) + 1
        p = sp.csr_matrix(
            (np.ones(len(comm)), (comm, np.arange(len(comm)))), shape=(n_comm, len(comm))
        )
        a = np.asarray(p @ (p @ a).T)  # P^T A P in the docstring's notation (P = p.T)
        a = 0.5 * (a + a.T)  # exactly symmetric despite the two summation orders
    return levels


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
        A name in :data:`BACKENDS`: ``igraph`` (default, fast C), ``dense`` (NumPy on the
        dense matrix; fastest on complete graphs), ``python-louvain``, ``networkx``,
        ``leiden``.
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
    strength = _strength(graph)
    scored = [
        (_modularity(graph, np.asarray(lv), resolution, strength), i) for i, lv in enumerate(levels)
    ]
    # highest modularity; on a tie the coarser (later) level
    best_q, best_i = max(scored, key=lambda t: (round(t[0], 12), t[1]))
    return Communities(renumber(levels[best_i]), best_q, len(levels), backend)


def consensus_communities(
    graph: WeightedGraph,
    *,
    backend: str = "igraph",
    resolution: float = 1.0,
    seed: int = 0,
    runs: int = 8,
    rounds: int = 3,
) -> Communities:
    """Consensus of ``runs`` Louvain partitions (Lancichinetti & Fortunato, 2012).

    Louvain's result depends on the order it visits nodes, so on graphs whose structure is
    weak two seeds can give maps of different quality. Consensus clustering runs it ``runs``
    times; each edge keeps its weight times the share of runs that put its two ends together
    (edges no run kept together are dropped), and the runs repeat on that graph, at most
    ``rounds`` times or until every run agrees on every edge. Pairs of frames that Louvain
    groups only by chance lose their edge; the result no longer depends on one seed.
    ``runs=1`` is a single Louvain run (:func:`detect_communities`).

    Parameters
    ----------
    graph : WeightedGraph
    backend, resolution : see :func:`detect_communities`
    seed : int
        Seeds of the runs are drawn from it (same seed, same partition).
    runs : int, default 8
    rounds : int, default 3

    Returns
    -------
    Communities
        The first run of the last round; ``modularity`` is measured on ``graph``.

    Examples
    --------
    >>> e = np.array([[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [3, 5], [2, 3]])
    >>> g = WeightedGraph(6, e, np.array([1, 1, 1, 1, 1, 1, 0.1]))
    >>> consensus_communities(g, runs=4).labels.tolist()
    [0, 0, 0, 1, 1, 1]
    """
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise InputError(None, f"consensus runs must be an integer >= 1, got {runs!r}")
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 1:
        raise InputError(None, f"consensus rounds must be an integer >= 1, got {rounds!r}")
    if runs == 1 or graph.weights.size == 0:
        return detect_communities(graph, backend=backend, resolution=resolution, seed=seed)
    seeds = np.random.default_rng([seed, 0xC0C0]).integers(0, 2**31 - 1, size=(rounds, runs))
    current = graph
    levels = 0
    for r in range(rounds):
        found = [
            detect_communities(current, backend=backend, resolution=resolution, seed=int(s))
            for s in seeds[r]
        ]
        labels = np.stack([c.labels for c in found])
        levels = found[0].n_levels
        a, b = graph.edges[:, 0], graph.edges[:, 1]
        together = (labels[:, a] == labels[:, b]).mean(axis=0)
        if np.all((together == 0) | (together == 1)):
            break
        keep = together > 0
        current = WeightedGraph(
            graph.n_nodes, graph.edges[keep], graph.weights[keep] * together[keep]
        )
    best = labels[0]
    q = _modularity(graph, best, resolution, _strength(graph))
    return Communities(renumber(best), q, levels, backend)
