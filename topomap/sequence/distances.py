"""Frame-to-frame distances for sequence matching (METHODS.md §10g).

The landmark paper scores two bag-of-words histograms by histogram intersection normalised by
the *database* histogram (Eq. 1) and turns that similarity into a distance with a Gaussian,
diff = exp(-k sim^2), k = 40 (Eq. 2): because similarities of neighbouring frames only peak
around 0.2, a linear map would leave too little contrast at the low end. diff is 1 for
unrelated frames (sim = 0) and falls towards 0 as sim grows (0.20 at sim = 0.2, 0.0016 at
sim = 0.4).

Every matrix here follows METHODS.md §11: rows = database (stored / template) frames,
columns = query frames.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial.distance import cdist

from topomap.errors import InputError

#: The paper's Gaussian-kernel constant (Eq. 2).
DEFAULT_K = 40.0


def _dense_2d(x: np.ndarray | sp.spmatrix, what: str) -> np.ndarray:
    if not isinstance(x, np.ndarray) and sp.issparse(x):
        x = x.toarray()
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2:
        raise InputError(None, f"{what} must be a (N, W) matrix, got shape {x.shape}")
    if np.any(x < 0) or not np.all(np.isfinite(x)):
        raise InputError(None, f"{what} must be finite, non-negative histograms")
    return x


def histogram_intersection(
    database: np.ndarray | sp.spmatrix,
    queries: np.ndarray | sp.spmatrix,
    *,
    block: int = 256,
) -> np.ndarray:
    """Histogram-intersection similarity sim(s_q, s_d) = Σ min(s_q, s_d) / Σ s_d (Eq. 1).

    Parameters
    ----------
    database : (Nd, W) or (W,) array or sparse matrix
        Non-negative histograms s_d (the normaliser).
    queries : (Nq, W) or (W,)
        Non-negative histograms s_q.
    block : int
        Database rows per step.

    Returns
    -------
    (Nd, Nq) float64
        Rows = database, columns = queries. In [0, 1] when queries and database are
        normalised alike; an empty database histogram scores 0.

    Examples
    --------
    >>> histogram_intersection(np.array([[1.0, 1.0], [2.0, 0.0]]), np.array([1.0, 0.0]))
    array([[0.5],
           [0.5]])
    """
    d = _dense_2d(database, "database histograms")
    q = _dense_2d(queries, "query histograms")
    if d.shape[1] != q.shape[1]:
        raise InputError(None, f"histogram widths differ: {d.shape[1]} vs {q.shape[1]}")
    # Σ min(a, b) = (Σ a + Σ b - Σ |a - b|) / 2: the L1 distance runs in compiled code
    # (scipy) with no (Nd, Nq, W) temporary
    l1 = np.empty((len(d), len(q)), dtype=np.float64)
    for s in range(0, len(d), block):
        l1[s : s + block] = cdist(d[s : s + block], q, metric="cityblock")
    out = 0.5 * (d.sum(axis=1)[:, None] + q.sum(axis=1)[None, :] - l1)
    np.maximum(out, 0.0, out=out)  # rounding can leave -1e-17 for disjoint histograms
    total = d.sum(axis=1, keepdims=True)
    return np.divide(out, total, out=np.zeros_like(out), where=total > 0)


def intersection_difference(similarity: np.ndarray, k: float = DEFAULT_K) -> np.ndarray:
    """The paper's distance diff = exp(-k · sim²) (Eq. 2), elementwise.

    High similarity gives a small difference: 1 at sim = 0, exp(-k) at sim = 1.

    Examples
    --------
    >>> intersection_difference(np.array([0.0, 0.2, 1.0])).round(4).tolist()
    [1.0, 0.2019, 0.0]
    """
    s = np.asarray(similarity, dtype=np.float64)
    return np.exp(-k * s * s)


def similarity_to_difference(
    similarity: np.ndarray, *, kind: str = "negate", offset: float | None = None
) -> np.ndarray:
    """Difference matrix (lower = more alike) from any signature similarity (higher = alike).

    Parameters
    ----------
    similarity : (Nd, Nq) array
        A signature's ``similarity(database, queries)``.
    kind : {"negate", "gaussian"}
        ``negate``: ``offset - S``, same ranking. ``gaussian``: Eq. 2 with k = 40, for
        similarities in [0, 1] such as histogram intersection.
    offset : float or None
        For ``negate``: None uses ``max(S)``, making D >= 0 (enough for SeqSLAM, whose
        contrast enhancement removes any offset). DTW sums differences over paths of
        different lengths, so differences computed in several pieces (one per template)
        need a fixed offset on a common scale: e.g. 0 for negative SAD (D = SAD), 1 for
        cosine.

    Returns
    -------
    (Nd, Nq) float32

    Examples
    --------
    >>> similarity_to_difference(np.array([[1.0, 0.5]])).tolist()
    [[0.0, 0.5]]
    >>> similarity_to_difference(np.array([[-0.25, -1.0]]), offset=0.0).tolist()
    [[0.25, 1.0]]
    """
    s = np.asarray(similarity, dtype=np.float32)
    if s.ndim != 2:
        raise InputError(None, f"similarity must be a 2-D matrix, got shape {s.shape}")
    if kind == "negate":
        if offset is None:
            offset = float(np.max(s)) if s.size else 0.0
        return (np.float32(offset) - s).astype(np.float32)
    if kind == "gaussian":
        return intersection_difference(s).astype(np.float32)
    raise InputError(None, f"unknown difference kind {kind!r} (negate, gaussian)")


def signature_difference(
    similarity: Callable[[np.ndarray, np.ndarray], np.ndarray],
    database: np.ndarray | sp.spmatrix,
    queries: np.ndarray | sp.spmatrix,
    *,
    kind: str = "negate",
    offset: float | None = None,
) -> np.ndarray:
    """(Nd, Nq) float32 difference matrix from a similarity function such as
    ``Signature.similarity`` (see :func:`similarity_to_difference`).

    Examples
    --------
    >>> from topomap.signatures.thumbnail import sad_similarity
    >>> signature_difference(sad_similarity, np.zeros((2, 4)), np.ones((1, 4))).tolist()
    [[0.0], [0.0]]
    """
    return similarity_to_difference(similarity(database, queries), kind=kind, offset=offset)
