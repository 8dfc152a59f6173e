"""Compiled kernels of the vocabulary tree: the binary descent and the TF-IDF rows (numba).

A vocabulary tree descends 300 ORB descriptors of one image through L = 5 levels of K = 10
centres: 15,000 Hamming distances of 4 ``uint64`` words, a few microseconds of arithmetic.
In NumPy every level costs about ten whole-array calls, and one image per call spends its
time in their overhead. Compiled loops do the arithmetic only. bow_bench (ORB-300, K = 10,
L = 5, 72,676 words), CPU time on one core, the same words and vectors bit for bit
(``benchmarks/bench_vocabulary.py --baseline``, one run on a busy machine):
:meth:`~topomap.vocabulary.VocabularyTree.transform` of one image per call 0.674 ms with the
NumPy descent and TF-IDF, 0.095 ms with these; all 3000 images in one call 0.190 against
0.044 ms an image.

* :func:`descend_binary`: each descriptor's word, ties to the lowest node id (as
  :func:`~topomap.kernels.nn.nearest_slot_binary`, which trains the tree).
* :func:`tfidf_rows`: the L2-normalised TF-IDF rows of images from their descriptors' words,
  with the same float64 operations in the same order as the NumPy form it replaces (kept as
  the reference of ``tests/test_tree_kernels.py``), so the vectors are identical bit for bit.
* :func:`add_postings`: the scores of :class:`~topomap.kernels.inverted.InvertedIndex`, a
  query's posting lists added in order (``np.add.at`` keeps that order too, but took 0.56 ms
  a query on bow_bench against this loop's 0.06 ms).

The functions are compiled on their first call and cached on disk (``cache=True``: numba's
``__pycache__`` next to this file, or its user cache directory when the package is not
writable), so a later process loads them in milliseconds. Importing this module imports
numba (about 0.5 s); :mod:`topomap.vocabulary` imports it on the first descent only.

Examples
--------
>>> import numpy as np
>>> centres = to_words(np.array([[0], [0], [255], [0], [15], [255], [240]], np.uint8))
>>> ids = np.array([[1, 2], [3, 4], [5, 6]], np.int32)  # root 0 -> 1, 2; 1 -> 3, 4; 2 -> 5, 6
>>> x = to_words(np.array([[3], [250], [16]], np.uint8))
>>> out = np.empty(3, np.int64)
>>> descend_binary(x, centres[ids], ids, 2, 3, out)
>>> out.tolist()
[0, 2, 0]
>>> indptr, indices, data = tfidf_rows(np.array([0, 0, 1, 2]), np.array([0, 3, 3, 4]),
...                                    np.ones(3, np.float32))
>>> indptr.tolist(), indices.tolist(), data.round(3).tolist()
([0, 2, 2, 3], [0, 1, 2], [0.894, 0.447, 1.0])
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from topomap.kernels.nn import to_words

__all__ = ["add_postings", "descend_binary", "tfidf_rows", "to_words"]


def _ctpop(typingctx: Any, x: Any) -> Any:
    """The CPU's population count of an unsigned integer (LLVM ``ctpop``)."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.ctpop(args[0])

    return x(x), codegen


_popcount = cast(Callable[[Any], Any], intrinsic(_ctpop))


@njit(cache=True, nogil=True)
def descend_binary(
    x: np.ndarray,
    blocks: np.ndarray,
    ids: np.ndarray,
    n_levels: int,
    first_word: int,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled (tests call it through numba)
    """Words of binary descriptors, written into ``out``.

    Nodes are numbered globally: 0 is the root, the nodes of each level follow those of the
    level above, and a node's id is also its row in ``blocks`` and ``ids`` (for the nodes
    of levels 0 … L - 1, which have children).

    Parameters
    ----------
    x : (n, W) uint64
        Descriptors as words (:func:`~topomap.kernels.nn.to_words`).
    blocks : (n_parents, K, W) uint64
        The centres of every parent's K children, side by side (a padding slot repeats a
        real child).
    ids : (n_parents, K) int32
        Their global ids.
    n_levels : int
        L: every descriptor descends exactly L levels.
    first_word : int
        Global id of word 0 (the first level-L node).
    out : (n,) int64
        Receives ``node - first_word`` of the level-L node reached: at each level the child
        at the smallest Hamming distance, the lowest id among equals.

    Notes
    -----
    Level by level over all rows (the rows of a level are independent, so the CPU overlaps
    their memory reads), with the distance and id packed in one integer key whose minimum
    needs no branch: on bow_bench 0.041 against 0.068 ms an image for a row-by-row descent
    with compare-and-branch over a node-major centre table (one core, a busy machine).
    """
    n, w = x.shape
    k = ids.shape[1]
    node = np.zeros(n, np.int64)
    for _ in range(n_levels):
        for i in range(n):
            nd = node[i]
            best = np.int64(1) << 62
            if w == 4:  # 32-byte rows (ORB), unrolled
                x0, x1, x2, x3 = x[i, 0], x[i, 1], x[i, 2], x[i, 3]
                for j in range(k):
                    d = (
                        _popcount(x0 ^ blocks[nd, j, 0])
                        + _popcount(x1 ^ blocks[nd, j, 1])
                        + _popcount(x2 ^ blocks[nd, j, 2])
                        + _popcount(x3 ^ blocks[nd, j, 3])
                    )
                    best = min(best, (np.int64(d) << 32) | np.int64(ids[nd, j]))
            else:
                for j in range(k):
                    d = np.uint64(0)
                    for t in range(w):
                        d += _popcount(x[i, t] ^ blocks[nd, j, t])
                    best = min(best, (np.int64(d) << 32) | np.int64(ids[nd, j]))
            node[i] = best & 0xFFFFFFFF
    for i in range(n):
        out[i] = node[i] - first_word


@njit(cache=True, nogil=True)
def tfidf_rows(
    words: np.ndarray, offsets: np.ndarray, idf: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """CSR parts of the L2-normalised TF-IDF rows of images given their descriptors' words.

    Row i holds, for each distinct word ``w`` of ``words[offsets[i]:offsets[i + 1]]`` in
    ascending order with a weight ``u = (n_w / n) * idf[w] > 0`` (float64), ``u / ‖u‖₂``
    rounded to float32, the norm summed in float64 in ascending word order.

    Parameters
    ----------
    words : (M,) int64
        Word of every descriptor, ``< len(idf)``.
    offsets : (N + 1,) int64
        Image i owns ``words[offsets[i]:offsets[i + 1]]``.
    idf : (n_words,) float32
        Word weights, ``>= 0``.

    Returns
    -------
    indptr : (N + 1,) int64
    indices : (nnz,) int64
    data : (nnz,) float32
    """
    n_images = len(offsets) - 1
    m = len(words)
    indptr = np.zeros(n_images + 1, np.int64)
    indices = np.empty(m, np.int64)
    weights = np.empty(m, np.float64)
    data = np.empty(m, np.float32)
    pos = 0
    for i in range(n_images):
        a = offsets[i]
        size = offsets[i + 1] - a
        start = pos
        if size > 0:
            s = np.sort(words[a : a + size])
            sq = 0.0
            j = 0
            while j < size:
                word = s[j]
                c = 1
                while j + c < size and s[j + c] == word:
                    c += 1
                u = (c / size) * np.float64(idf[word])
                if u > 0:
                    indices[pos] = word
                    weights[pos] = u
                    sq += u * u
                    pos += 1
                j += c
            norm = np.sqrt(sq)
            for p in range(start, pos):
                data[p] = np.float32(weights[p] / norm)
        indptr[i + 1] = pos
    return indptr, indices[:pos], data[:pos]


@njit(cache=True, nogil=True)
def add_postings(
    q_indptr: np.ndarray,
    q_indices: np.ndarray,
    q_data: np.ndarray,
    indptr: np.ndarray,
    images: np.ndarray,
    weights: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Add every query entry's posting list into its row of scores.

    For query row r, entry (w, v) in stored order, posting p of word w:
    ``out[r, images[p]] += v * weights[p]`` in the dtype of ``out`` (float32 rows: a
    float32 product and a float32 sum, the arithmetic of SciPy's sparse product).

    Parameters
    ----------
    q_indptr, q_indices, q_data : CSR arrays of the (B, n_words) queries
    indptr, images, weights : CSR arrays of the (n_words, N) database by word
    out : (B, N)
        Scores, zero before the call.
    """
    for r in range(len(q_indptr) - 1):
        for e in range(q_indptr[r], q_indptr[r + 1]):
            w = q_indices[e]
            v = q_data[e]
            for p in range(indptr[w], indptr[w + 1]):
                out[r, images[p]] += v * weights[p]
