"""Approximate nearest neighbours of float rows through faiss's HNSW graph (L1 or L2).

The similarity graph over a long run of frames needs each frame's k nearest others; scoring
every pair is O(N^2) work (45 s at 16,000 frames in ``benchmarks/bench_scale.py``). A
hierarchical navigable small-world graph (Malkov & Yashunin 2018, faiss's
``IndexHNSWFlat``) finds them in about O(N log N): at 16,000 frames of the default
colour-histogram signature it built in 0.7 CPU s and found 99.9 % of the exact 51 nearest
(``M = 32``, ``efSearch = 128``; exact search by faiss's flat L1 scan took 12 CPU s, the
project's histogram-intersection blocks 62 CPU s).

The answer is the same on every run: faiss draws each row's HNSW level from its own
generator, which :func:`hnsw_neighbours` seeds from ``seed``, and rows are added on one
thread (with several, the order in which rows link to each other depends on the scheduler).
The search runs on faiss's threads; each query's search is independent of the others.

Examples
--------
>>> import numpy as np
>>> x = np.array([[0.0], [1.0], [3.0], [7.0]], np.float32)
>>> hnsw_neighbours(x, 2, metric="l1").tolist()
[[1, 2], [0, 2], [1, 0], [2, 1]]
"""

from __future__ import annotations

import numpy as np

from topomap.errors import InputError
from topomap.kernels.hamming import load_faiss, serial

__all__ = ["EF_SEARCH", "HNSW_LINKS", "METRICS", "hnsw_neighbours"]

#: Metrics of :func:`hnsw_neighbours`.
METRICS = ("l1", "l2")
#: Links per row and level (faiss's M; twice as many on the bottom level). 16 links found
#: 98.6 % of the 51 nearest at 16,000 frames with efSearch 64, 32 links 99.9 % for 1.5x the time.
HNSW_LINKS = 32
#: Candidates kept during a search (faiss's efSearch; at least the neighbours asked for).
EF_SEARCH = 128
# candidates kept while linking a new row (faiss's default efConstruction)
_EF_CONSTRUCTION = 40


def hnsw_neighbours(
    x: np.ndarray,
    k: int,
    *,
    metric: str = "l1",
    links: int = HNSW_LINKS,
    ef_search: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Each row's ``k`` approximate nearest other rows, nearest first.

    Parameters
    ----------
    x : (N, D) float
        Rows (converted to float32, as faiss stores them).
    k : int
        Neighbours per row (at most N - 1 are found).
    metric : {"l1", "l2"}
        Distance of the search.
    links : int, default :data:`HNSW_LINKS`
    ef_search : int or None
        Larger finds more of the true neighbours, more slowly; None: :data:`EF_SEARCH`.
    seed : int, default 0
        Seeds the rows' levels in the graph.

    Returns
    -------
    (N, min(k, N - 1)) int64
        Row ids, the row itself left out; -1 in slots the search left empty.

    Examples
    --------
    >>> x = np.random.default_rng(0).random((200, 8)).astype(np.float32)
    >>> ids = hnsw_neighbours(x, 5, seed=1)
    >>> ids.shape, bool(np.all(ids != np.arange(200)[:, None]))
    ((200, 5), True)
    >>> bool(np.array_equal(ids, hnsw_neighbours(x, 5, seed=1)))  # reproducible
    True
    """
    if metric not in METRICS:
        raise InputError(None, f"metric must be one of {METRICS}, got {metric!r}")
    x = np.ascontiguousarray(x, dtype=np.float32)
    if x.ndim != 2:
        raise InputError(None, f"rows must be a 2-D (N, D) matrix, got shape {x.shape}")
    n = len(x)
    k = min(int(k), n - 1)
    if k <= 0:
        return np.zeros((n, 0), np.int64)
    if not np.all(np.isfinite(x)):
        raise InputError(None, "rows have NaN or infinite values")
    faiss = load_faiss()
    kind = faiss.METRIC_L1 if metric == "l1" else faiss.METRIC_L2
    index = faiss.IndexHNSWFlat(x.shape[1], int(links), kind)
    index.hnsw.efConstruction = _EF_CONSTRUCTION
    index.hnsw.rng = faiss.RandomGenerator(int(seed))
    with serial(faiss):  # one thread: the links do not depend on the scheduler
        index.add(x)
    index.hnsw.efSearch = max(int(EF_SEARCH if ef_search is None else ef_search), k + 1)
    _, ids = index.search(x, k + 1)
    ids = np.asarray(ids, np.int64)
    keep = ids != np.arange(n)[:, None]
    # a row missing from its own answer (rows equal to it fill the slots) drops its farthest
    keep[keep.all(axis=1), -1] = False
    return ids[keep].reshape(n, k)
