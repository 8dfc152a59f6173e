"""Similarity matrices and graphs over L2-normalised signatures (METHODS.md §3).

Balaska Eq. 4: S = 1 - 0.5 * ||u - v||_2 = 1 - 0.5 * sqrt(2 - 2 <u, v>) on unit vectors,
in [1 - sqrt(2)/2, 1] ~ [0.293, 1]. Inner products come from one sparse matrix product
(an inverted index in effect), never N^2 Python calls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from topomap.errors import InputError
from topomap.kernels.nn import top_k_mask

#: The smallest S (orthogonal unit vectors, or an empty signature against anything).
S_MIN = 1.0 - np.sqrt(2.0) / 2.0


def distance_to_similarity(dot: np.ndarray) -> np.ndarray:
    """S = 1 - 0.5 sqrt(2 - 2 dot), for inner products ``dot`` of unit vectors.

    Examples
    --------
    >>> distance_to_similarity(np.array([1.0, 0.0])).round(3).tolist()
    [1.0, 0.293]
    """
    d2 = np.clip(2.0 - 2.0 * dot, 0.0, 4.0)
    return (1.0 - 0.5 * np.sqrt(d2)).astype(dot.dtype if dot.dtype.kind == "f" else np.float64)


def _window_matrix(n: int, frames: int) -> sp.csr_matrix:
    """Banded (n, n) 0/1 matrix: row i sums frames max(0, i - w) .. min(n - 1, i + w)."""
    offsets = range(-min(frames, n - 1), min(frames, n - 1) + 1)
    return sp.diags([np.ones(n - abs(d)) for d in offsets], list(offsets), (n, n), format="csr")


def temporal_context(
    vectors: sp.csr_matrix | np.ndarray, frames: int, *, normalise: bool = True
) -> sp.csr_matrix | np.ndarray:
    """Each frame's signature summed over the ``frames`` frames either side, L2-normalised.

    Two views of one room taken a few metres apart share few visual words (on the default
    synthetic world the mean TF-IDF dot product of frames 50 apart in one place is at the
    between-place level), so Louvain on single frames groups door views and shared textures
    rather than rooms. A short window of consecutive frames sees more of the place and its
    summed signature overlaps with every other window in it. Not in the paper (``frames=0``).
    Empty rows stay empty; windows are cut at the sequence ends.

    Parameters
    ----------
    vectors : (N, W) sparse or dense
        Frame signatures in sequence order (e.g. TF-IDF BoW).
    frames : int
        Half-width w of the window [i - w, i + w]; 0 returns ``vectors`` unchanged.
    normalise : bool, default True
        L2-normalise the sums (what Balaska's S needs). False: the window *mean*, for
        signatures with their own normalisation (histograms stay histograms).

    Returns
    -------
    (N, W) float, same kind as ``vectors`` (CSR for sparse input).

    Examples
    --------
    >>> v = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    >>> temporal_context(v, 1).round(3).tolist()
    [[0.707, 0.707], [0.447, 0.894], [0.0, 1.0]]
    """
    _check_vectors(vectors, "vectors")
    _check_window(frames)
    if frames == 0 or vectors.shape[0] < 2:
        return vectors
    window = _window_matrix(vectors.shape[0], frames)
    summed = window @ vectors
    if not normalise:
        counts = np.asarray(window.sum(axis=1)).ravel()
        mean = sp.diags(1.0 / counts) @ summed
        return sp.csr_matrix(mean) if sp.issparse(mean) else np.asarray(mean, dtype=np.float64)
    if sp.issparse(summed):
        summed = sp.csr_matrix(summed)
        norm = np.sqrt(np.asarray(summed.multiply(summed).sum(axis=1)).ravel())
        scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
        return sp.csr_matrix(sp.diags(scale) @ summed).astype(vectors.dtype)
    summed = np.asarray(summed)
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.divide(summed, norm, out=np.zeros_like(summed), where=norm > 0).astype(
        vectors.dtype, copy=False
    )


def _gram(a: sp.csr_matrix | np.ndarray, b: sp.csr_matrix | np.ndarray) -> np.ndarray:
    out = a @ b.T
    if sp.issparse(out):
        out = out.toarray()
    return np.asarray(out, dtype=np.float32)


def _check_window(frames: int) -> None:
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 0:
        raise InputError(None, f"context must be a whole number of frames >= 0, got {frames!r}")


def _check_vectors(vectors: sp.csr_matrix | np.ndarray, what: str) -> None:
    if vectors.ndim != 2:
        raise InputError(None, f"{what} must be a 2-D (N, W) matrix, got shape {vectors.shape}")


def similarity_matrix(
    vectors: sp.csr_matrix | np.ndarray, others: sp.csr_matrix | np.ndarray | None = None
) -> np.ndarray:
    """Dense Balaska similarity between rows of ``vectors`` (and ``others``).

    Parameters
    ----------
    vectors : (N, W) sparse or dense, L2-normalised rows (zero rows allowed: empty images)
    others : (M, W) or None
        When given, the result is (N, M); otherwise (N, N) with diagonal 1 for non-empty rows.

    Returns
    -------
    (N, N) or (N, M) float32

    Examples
    --------
    >>> v = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    >>> similarity_matrix(v).round(3)
    array([[1.   , 0.293, 1.   ],
           [0.293, 1.   , 0.293],
           [1.   , 0.293, 1.   ]], dtype=float32)
    """
    _check_vectors(vectors, "vectors")
    b = vectors if others is None else others
    _check_vectors(b, "others")
    if b.shape[1] != vectors.shape[1]:
        raise InputError(None, f"signature widths differ: {vectors.shape[1]} vs {b.shape[1]}")
    return distance_to_similarity(_gram(vectors, b))


def window_sums(a: np.ndarray, frames: int, axis: int) -> np.ndarray:
    """Sums of ``a`` over [i - frames, i + frames] along ``axis`` (cut at the ends).

    Shifted adds, 2·frames passes: for the short windows used (a few frames) 3-7x faster
    than a cumulative sum and its differences, and without their round-off.
    """
    n = a.shape[axis]
    out = a.copy()

    def cut(lo: int, hi: int) -> tuple[slice, ...]:
        return (slice(None),) * axis + (slice(lo, hi),)

    for d in range(1, min(frames, n - 1) + 1):
        out[cut(0, n - d)] += a[cut(d, n)]
        out[cut(d, n)] += a[cut(0, n - d)]
    return out


def context_similarity_matrix(vectors: sp.csr_matrix | np.ndarray, frames: int) -> np.ndarray:
    """``similarity_matrix(temporal_context(vectors, frames))``, from the frames' Gram matrix.

    The windows' inner products are window sums of the frames' inner products,
    <sum_a u_a, sum_b u_b> = sum_ab <u_a, u_b>, so one sparse product of the (sparse) frame
    vectors and two running sums replace the product of the much denser window vectors
    (3000 frames, 13-frame windows: 0.6 s instead of 3.6 s). Same values to float rounding.

    Parameters
    ----------
    vectors : (N, W) sparse or dense
        Frame signatures in sequence order.
    frames : int
        Half-width of the window (as :func:`temporal_context`).

    Returns
    -------
    (N, N) float32

    Examples
    --------
    >>> v = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    >>> bool(np.allclose(context_similarity_matrix(v, 1),
    ...                  similarity_matrix(temporal_context(v, 1)), atol=1e-6))
    True
    """
    _check_vectors(vectors, "vectors")
    _check_window(frames)
    if frames == 0 or vectors.shape[0] < 2:
        return similarity_matrix(vectors)
    gram = vectors @ vectors.T
    gram = gram.toarray() if sp.issparse(gram) else np.asarray(gram)
    gram = window_sums(window_sums(gram.astype(np.float64), frames, 0), frames, 1)
    norm = np.sqrt(np.clip(np.diagonal(gram), 0.0, None))
    scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    dot = gram * scale[:, None]
    dot *= scale[None, :]
    return distance_to_similarity(dot.astype(np.float32))


@dataclass(frozen=True)
class WeightedGraph:
    """An undirected weighted graph without self-loops, as edge arrays.

    Attributes
    ----------
    n_nodes : int
    edges : (E, 2) int64, ``edges[:, 0] < edges[:, 1]``, sorted
    weights : (E,) float64, > 0

    Examples
    --------
    >>> g = WeightedGraph(3, np.array([[0, 1], [1, 2]]), np.array([0.5, 2.0]))
    >>> g.to_sparse().toarray()
    array([[0. , 0.5, 0. ],
           [0.5, 0. , 2. ],
           [0. , 2. , 0. ]])
    >>> sorted(g.to_networkx().edges(data="weight"))
    [(0, 1, 0.5), (1, 2, 2.0)]
    """

    n_nodes: int
    edges: np.ndarray
    weights: np.ndarray

    def to_networkx(self):  # -> nx.Graph (networkx imported lazily: it is slow to import)
        import networkx as nx

        g = nx.Graph()
        g.add_nodes_from(range(self.n_nodes))
        g.add_weighted_edges_from(
            zip(
                self.edges[:, 0].tolist(),
                self.edges[:, 1].tolist(),
                self.weights.tolist(),
                strict=True,
            )
        )
        return g

    def to_sparse(self) -> sp.csr_matrix:
        """Symmetric (N, N) adjacency matrix."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        a = sp.coo_matrix(
            (np.concatenate([self.weights, self.weights]), (np.r_[i, j], np.r_[j, i])),
            shape=(self.n_nodes, self.n_nodes),
        )
        return a.tocsr()


def dense_graph(similarity: np.ndarray) -> WeightedGraph:
    """The complete weighted graph of a similarity matrix (paper parity), no self-loops.

    Examples
    --------
    >>> g = dense_graph(np.array([[1.0, 0.5, 0.4], [0.5, 1.0, 0.9], [0.4, 0.9, 1.0]]))
    >>> g.edges.tolist(), g.weights.tolist()
    ([[0, 1], [0, 2], [1, 2]], [0.5, 0.4, 0.9])
    """
    n = similarity.shape[0]
    if similarity.shape != (n, n):
        raise InputError(None, f"a similarity matrix must be square, got {similarity.shape}")
    i, j = np.triu_indices(n, k=1)
    w = np.asarray(similarity[i, j], dtype=np.float64)
    if not np.all(np.isfinite(w)):
        raise InputError(None, "similarity matrix has NaN or infinite entries")
    keep = w > 0
    return WeightedGraph(n, np.stack([i[keep], j[keep]], axis=1).astype(np.int64), w[keep])


def context_norms(vectors: sp.csr_matrix | np.ndarray, frames: int) -> np.ndarray:
    """(N,) float64 L2 norms of the summed windows of :func:`temporal_context` (before it
    normalises them): with :func:`window_sums` of the frames' inner products, the windows'
    cosines without the denser window vectors.

    Examples
    --------
    >>> context_norms(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]]), 1).round(3).tolist()
    [1.414, 2.236, 2.0]
    """
    csr = sp.csr_matrix(vectors, dtype=np.float64)
    if frames > 0 and csr.shape[0] > 1:
        csr = sp.csr_matrix(_window_matrix(csr.shape[0], frames) @ csr)
    return np.sqrt(np.asarray(csr.multiply(csr).sum(axis=1)).ravel())


def knn_graph(
    vectors: sp.csr_matrix | np.ndarray,
    k: int = 20,
    *,
    block: int = 1024,
    similarity: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    context: int = 0,
) -> WeightedGraph:
    """Sparse graph: each frame keeps its ``k`` most similar frames, symmetrised (union).

    Memory is O(N k + block N): the N x N matrix is never held, so long sequences fit.
    Edge weight = Balaska similarity S, or ``similarity(a, b)`` (any signature's score,
    made positive by :func:`positive_weights`). Ties are broken by frame index.

    Parameters
    ----------
    vectors : (N, W) sparse or dense
        L2-normalised signatures (the Balaska S) or any rows ``similarity`` accepts.
    k : int, default 20
    block : int, default 1024
        Rows of the similarity computed at a time.
    similarity : callable or None
        ``similarity(a, b)`` -> (len(a), len(b)) scores; None: Balaska S of the rows.
    context : int, default 0
        S between the frames' :func:`temporal_context` windows of this half-width, computed
        as :func:`context_similarity_matrix` does (window sums of the frames' inner products,
        block by block), not from the denser window vectors. Only with ``similarity=None``.

    Examples
    --------
    >>> v = np.eye(4)[[0, 0, 1, 1]]
    >>> knn_graph(v, k=1).edges.tolist()
    [[0, 1], [2, 3]]
    """
    _check_vectors(vectors, "vectors")
    _check_window(context)
    if context and similarity is not None:
        raise InputError(None, "context is for the Balaska S; a custom similarity gets its own")
    n = vectors.shape[0]
    if k < 1:
        raise InputError(None, f"k must be >= 1, got {k}")
    k = min(k, n - 1)
    if k <= 0:
        return WeightedGraph(n, np.zeros((0, 2), np.int64), np.zeros(0))
    rows, cols, vals = [], [], []
    csr = (
        sp.csr_matrix(vectors)
        if isinstance(vectors, np.ndarray) or not sp.issparse(vectors)
        else vectors.tocsr()
    )
    if context:
        norm = context_norms(csr, context)
        scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    for start in range(0, n, block):
        stop = min(start + block, n)
        if similarity is not None:
            s = np.array(similarity(vectors[start:stop], vectors), dtype=np.float32)
        elif context:
            # the block's windows reach `context` rows beyond it (cut at the sequence ends)
            lo, hi = max(0, start - context), min(n, stop + context)
            gram = window_sums(_gram(csr[lo:hi], csr).astype(np.float64), context, 1)
            gram = window_sums(gram, context, 0)[start - lo : stop - lo]
            gram *= scale[start:stop, None]
            gram *= scale[None, :]
            s = distance_to_similarity(gram.astype(np.float32))
        else:
            s = distance_to_similarity(_gram(csr[start:stop], csr))
        s[np.arange(stop - start), np.arange(start, stop)] = -np.inf  # no self-loops
        r, c = np.nonzero(top_k_mask(s, k))
        rows.append(r + start)
        cols.append(c)
        vals.append(s[r, c])
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals).astype(np.float64)
    return _union_graph(n, r, c, w, positive=similarity is not None)


def _union_graph(
    n: int, r: np.ndarray, c: np.ndarray, w: np.ndarray, *, positive: bool
) -> WeightedGraph:
    """The undirected graph of directed edges r -> c of weight w (the first of each pair
    in the given order kept), weights through :func:`positive_weights` when ``positive``."""
    lo_, hi_ = np.minimum(r, c), np.maximum(r, c)
    key = lo_ * n + hi_
    key, first = np.unique(key, return_index=True)
    edges = np.stack([key // n, key % n], axis=1).astype(np.int64)
    w = w[first]
    if positive:
        w = positive_weights(w)
    return WeightedGraph(n, edges, w)


#: Nearest rows by distance scored per frame by the approximate kNN graph, as a multiple of
#: its k (the kernel's own k best among them are kept; see :func:`approximate_knn_graph`).
CANDIDATES = 2


def approximate_knn_graph(
    vectors: np.ndarray,
    k: int,
    similarity: Callable[[np.ndarray, np.ndarray], np.ndarray],
    *,
    metric: str,
    candidates: int = 0,
    seed: int = 0,
) -> WeightedGraph:
    """:func:`knn_graph` with a signature's ``similarity`` from candidates found by HNSW.

    For signatures whose similarity falls as a distance between their rows grows (histogram
    intersection of L1-normalised rows is 1 - L1 / 2): each frame's ``candidates`` nearest
    rows by ``metric``, found approximately by :func:`topomap.kernels.hnsw.hnsw_neighbours`
    in about O(N log N) instead of the O(N^2) of scoring every pair, are scored with
    ``similarity`` itself, and its ``k`` best kept (ties to the lower frame index), then
    symmetrised and weighted as :func:`knn_graph` does. So an edge's weight is the exact
    score, and where the candidates hold a frame's true k nearest its neighbours are the
    exact graph's; when every frame is a candidate of every other (N <= ``candidates`` + 1)
    the graph is :func:`knn_graph`'s, bit for bit.

    Parameters
    ----------
    vectors : (N, D) dense
        Signature rows (after any temporal context).
    k : int
    similarity : callable
        ``similarity(a, b)`` -> (len(a), len(b)) scores, higher = more similar; each entry
        depends on its two rows only.
    metric : {"l1", "l2"}
        The distance whose nearest rows are the most similar.
    candidates : int, default 0
        Rows scored per frame; 0: :data:`CANDIDATES` x ``k``. At least ``k``.
    seed : int, default 0
        Seeds the search graph.

    Returns
    -------
    WeightedGraph

    Examples
    --------
    >>> from topomap.signatures.colour import intersection_similarity
    >>> h = np.random.default_rng(0).dirichlet(np.ones(6), 40).astype(np.float32)
    >>> a = approximate_knn_graph(h, 3, intersection_similarity, metric="l1")
    >>> e = knn_graph(h, 3, similarity=intersection_similarity)
    >>> bool(np.array_equal(a.edges, e.edges) and np.array_equal(a.weights, e.weights))
    True
    """
    n = vectors.shape[0]
    ids, scores = approximate_knn_lists(
        vectors, k, similarity, metric=metric, candidates=candidates, seed=seed
    )
    found = ids >= 0  # each row's kept frames in frame order: knn_graph's edge order
    r = np.nonzero(found)[0]
    return _union_graph(n, r, ids[found], scores[found].astype(np.float64), positive=True)


def approximate_knn_lists(
    vectors: np.ndarray,
    k: int,
    similarity: Callable[[np.ndarray, np.ndarray], np.ndarray],
    *,
    metric: str,
    candidates: int = 0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's ``k`` neighbours of :func:`approximate_knn_graph`, before symmetrising.

    Returns
    -------
    ids : (N, min(k, N - 1)) int64
        Frame indices in increasing order; -1 at the end of a row the search found fewer for.
    scores : (N, min(k, N - 1)) float32
        ``similarity`` of each frame and its neighbour; -inf where ``ids`` is -1.

    Examples
    --------
    >>> from topomap.signatures.colour import intersection_similarity
    >>> h = np.array([[1.0, 0.0], [0.9, 0.1], [0.0, 1.0]], np.float32)
    >>> ids, s = approximate_knn_lists(h, 1, intersection_similarity, metric="l1")
    >>> ids.tolist(), s.astype(float).round(2).tolist()
    ([[1], [0], [1]], [[0.9], [0.9], [0.1]])
    """
    from topomap.kernels.hnsw import hnsw_neighbours

    _check_vectors(vectors, "vectors")
    if sp.issparse(vectors):
        raise InputError(None, "the approximate kNN graph needs dense signature rows")
    n = vectors.shape[0]
    if k < 1:
        raise InputError(None, f"k must be >= 1, got {k}")
    k = min(k, n - 1)
    if k <= 0:
        return np.zeros((n, 0), np.int64), np.zeros((n, 0), np.float32)
    kc = max(k, candidates or CANDIDATES * k)
    if kc >= n - 1:  # every other frame is a candidate: score them all, no search
        ids = np.tile(np.arange(n), (n, 1))
        ids = ids[ids != np.arange(n)[:, None]].reshape(n, n - 1)
    else:
        ids = np.sort(hnsw_neighbours(vectors, kc, metric=metric, seed=seed), axis=1)
    # empty slots (-1) sort first; each row's candidates in frame order, so that ties in
    # top_k_mask go to the lower frame index as in knn_graph
    scores = np.full(ids.shape, -np.inf, dtype=np.float32)
    for i in range(n):
        row = ids[i]
        ok = row >= 0
        scores[i, ok] = np.asarray(similarity(vectors[i : i + 1], vectors[row[ok]]))[0]
    keep = top_k_mask(scores, k) & (ids >= 0)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :k]  # kept slots first, in order
    kept = np.take_along_axis(keep, order, axis=1)
    out_ids = np.where(kept, np.take_along_axis(ids, order, axis=1), -1)
    out_scores = np.where(kept, np.take_along_axis(scores, order, axis=1), -np.inf)
    return out_ids, out_scores.astype(np.float32)


def positive_weights(scores: np.ndarray) -> np.ndarray:
    """Scores of any signature mapped affinely onto (0, 1] for graph weights.

    Louvain needs positive weights; signatures such as SAD thumbnails score in negative
    ranges. The map keeps the order of the scores: lowest -> 1e-3, highest -> 1.

    Examples
    --------
    >>> positive_weights(np.array([-3.0, -1.0, 1.0])).round(3).tolist()
    [0.001, 0.5, 1.0]
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.size == 0:
        return scores
    lo, hi = float(np.min(scores)), float(np.max(scores))
    if not np.isfinite(lo) or not np.isfinite(hi):
        raise InputError(None, "signature similarities have NaN or infinite values")
    if hi - lo < 1e-12:
        return np.ones_like(scores)
    return 1e-3 + (1 - 1e-3) * (scores - lo) / (hi - lo)
