"""Blocked distances and nearest neighbours for binary (Hamming) and float (L2) rows.

Hamming distances use ``np.bitwise_count`` on ``uint64`` words laid out column-wise
(:class:`Rows`); squared L2 uses ``|b|^2 - 2ab`` with a float32 BLAS product. Measured on ORB
and random 128-D data, one core (``benchmarks/bench_localize.py``), they beat
``cv2.BFMatcher``: ~4-6 vs ~5-8 ns per Hamming distance, ~4-5 vs ~30 ns per L2 distance; they
also find the second neighbour for free and have no 2^18-row limit. The localization indexes
search binary rows through faiss instead (:mod:`topomap.kernels.hamming`, 2.5 ns per Hamming
distance in the same benchmark); these kernels serve float rows, k-means and the inverted
file's per-group minima.

:func:`nearest_slot_binary` and :func:`nearest_slot_float` find each row's nearest of K
candidate centres of its own (a vocabulary tree node's children) with exact distances and
ties to the lowest slot; a tree trains (:func:`topomap.kernels.kmeans.sorted_kmeans`) and
descends with them, so both break ties the same way.

Examples
--------
>>> import numpy as np
>>> x = np.array([[0b0000_0000], [0b0000_0111], [0b1111_1111]], np.uint8)
>>> rows = Rows(x, binary=True)
>>> distances(prep_queries(np.array([[0b0000_0011]], np.uint8), True), rows).tolist()
[[2, 1, 6]]
>>> assign(prep_queries(x[::-1], True), rows).tolist()
[2, 1, 0]
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from topomap.errors import InputError

__all__ = [
    "BLOCK",
    "Best",
    "Rows",
    "assign",
    "distances",
    "group_update",
    "hamming_rows",
    "in_threads",
    "nearest_slot_binary",
    "nearest_slot_float",
    "popsum",
    "prep_queries",
    "slot_chunk",
    "slot_key_dtype",
    "sqdist_rows",
    "to_words",
    "top_k_mask",
]

_T = TypeVar("_T")
# Elements of one distance block (rows x columns): ~2 MB of uint64 temporaries, inside L2.
BLOCK = 1 << 18
# Rows per block of the nearest-slot kernels. Measured on bow_bench (ORB, K = 10): 1024-4096
# are within 15% of each other; 2048 keeps the (K, n, 4) uint64 block (~1.3 MB) in L2 cache.
_BINARY_CHUNK = 2048
# Float blocks are (K, n, D) float32: size n so one block is about 2 MB.
_FLOAT_BLOCK_BYTES = 1 << 21


def to_words(x: np.ndarray) -> np.ndarray:
    """Packed-bit uint8 rows (n, D) -> (n, ceil(D / 8)) uint64, zero-padded.

    Zero padding keeps Hamming distances unchanged, so AKAZE's 61-byte rows work too.
    """
    n, d = x.shape
    w = -(-d // 8)
    if d == 8 * w:
        return np.ascontiguousarray(x).view(np.uint64)
    padded = np.zeros((n, 8 * w), np.uint8)
    padded[:, :d] = x
    return padded.view(np.uint64)


class Rows:
    """Rows searched by distance: binary as column-major uint64 words, float as float32.

    Column layout (``cols[j]`` holds word j of every row) makes each XOR + popcount a
    contiguous pass; float rows keep their squared norms for the ``|b|^2 - 2ab`` trick.
    """

    def __init__(self, data: np.ndarray, binary: bool) -> None:
        self.binary = binary
        if binary:
            self.cols = np.ascontiguousarray(to_words(data).T)
            self.n = self.cols.shape[1]
        else:
            self.x = np.ascontiguousarray(data, dtype=np.float32)
            self.sq = np.einsum("ij,ij->i", self.x, self.x)
            self.n = len(self.x)

    def take(self, index: np.ndarray | slice) -> Rows:
        out = Rows.__new__(Rows)
        out.binary = self.binary
        if self.binary:
            out.cols = np.ascontiguousarray(self.cols[:, index])
            out.n = out.cols.shape[1]
        else:
            out.x = self.x[index]
            out.sq = self.sq[index]
            out.n = len(out.x)
        return out


def prep_queries(q: np.ndarray, binary: bool) -> np.ndarray:
    """Queries in the form the distance kernels take: uint64 words or float32 rows."""
    return to_words(q) if binary else np.ascontiguousarray(q, dtype=np.float32)


def distances(q: np.ndarray, rows: Rows, start: int = 0, stop: int | None = None) -> np.ndarray:
    """(n, stop - start) distances from prepared queries to rows[start:stop].

    Hamming: int32 bit counts. L2: squared distance minus ``|q|^2`` (a per-query constant,
    which leaves nearest neighbours and their order unchanged; added back by the caller).
    """
    stop = rows.n if stop is None else stop
    if rows.binary:
        cols = rows.cols
        acc = np.bitwise_count(q[:, 0, None] ^ cols[0, None, start:stop]).astype(np.int32)
        for j in range(1, q.shape[1]):
            acc += np.bitwise_count(q[:, j, None] ^ cols[j, None, start:stop])
        return acc
    x = rows.x[start:stop]
    # one or a few queries (k-means++ steps): OpenBLAS's threaded GEMM with M = 1 costs
    # milliseconds on a busy machine, the matrix-vector form microseconds
    prod = (x @ q.T).T if len(q) <= 4 else q @ x.T
    return rows.sq[None, start:stop] - 2.0 * prod


@dataclass
class Best:
    """Running best (and second best) distances of a set of queries."""

    d1: np.ndarray
    i1: np.ndarray
    d2: np.ndarray

    @classmethod
    def empty(cls, n: int) -> Best:
        return cls(np.full(n, np.inf), np.full(n, -1, np.int64), np.full(n, np.inf))

    def update(self, sel: np.ndarray | slice, d: np.ndarray, ids: np.ndarray, two: bool) -> None:
        """Merge a block ``d`` (queries ``sel`` x rows ``ids``, ids increasing) into the best."""
        r = np.arange(d.shape[0])
        a = d.argmin(axis=1)  # first minimum = lowest row id among ties
        m1 = d[r, a].astype(np.float64)
        b1, bi, b2 = self.d1[sel], self.i1[sel], self.d2[sel]
        cand = ids[a]
        # (distance, row) order: ties go to the lowest row, whatever order blocks come in
        better = (m1 < b1) | ((m1 == b1) & (cand < bi))
        if two:
            if d.shape[1] > 1:
                d = d.copy()
                d[r, a] = np.iinfo(d.dtype).max if d.dtype.kind == "i" else np.inf
                m2 = d.min(axis=1).astype(np.float64)
            else:
                m2 = np.full(len(m1), np.inf)
            self.d2[sel] = np.where(better, np.minimum(b1, m2), np.minimum(m1, b2))
        self.d1[sel] = np.where(better, m1, b1)
        self.i1[sel] = np.where(better, cand, bi)


def group_update(
    out: np.ndarray, sel: np.ndarray | slice, d: np.ndarray, groups: np.ndarray
) -> None:
    """out[sel, g] = min(out[sel, g], min of the block's columns in group g).

    ``groups`` (one per column) must be non-decreasing: rows are stored sorted by region.
    """
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    gid = groups[starts]
    m = np.minimum.reduceat(d, starts, axis=1)
    if isinstance(sel, slice):
        out[sel, gid] = np.minimum(out[sel, gid], m)
    else:
        ix = np.ix_(sel, gid)
        out[ix] = np.minimum(out[ix], m)


def assign(q: np.ndarray, rows: Rows) -> np.ndarray:
    """Index of the nearest row for each prepared query (lowest index on ties)."""
    out = np.empty(len(q), np.int64)
    qb = max(16, BLOCK // max(rows.n, 1))
    for a in range(0, len(q), qb):
        out[a : a + qb] = distances(q[a : a + qb], rows).argmin(axis=1)
    return out


def popsum(pc: np.ndarray) -> np.ndarray:
    """Sum of per-uint64 popcounts (uint8) over the last axis: uint16 for 4 words, else uint32."""
    if pc.shape[-1] == 4 and pc.flags.c_contiguous:
        # 32-byte descriptors (ORB): add the four counts as two uint16 lanes, which is 2-3x
        # faster than a reduction over an axis of length 4. Each count is <= 64, so the byte
        # sums are <= 128 and never carry into the next byte.
        v = pc.view(np.uint16)
        t = v[..., 0] + v[..., 1]
        return (t & 0xFF) + (t >> 8)
    return pc.sum(axis=-1, dtype=np.uint32)


def hamming_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distances of two (n, W) uint64 arrays, as float64."""
    return popsum(np.bitwise_count(a ^ b)).astype(np.float64)


def sqdist_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise squared L2 distances of two (n, D) float32 arrays, as float64."""
    d = a - b
    return np.einsum("nd,nd->n", d, d).astype(np.float64)


def in_threads(
    fn: Callable[[int, int], _T], spans: Iterable[tuple[int, int]], workers: int
) -> list[_T]:
    """``[fn(a, b) for a, b in spans]`` in up to ``workers`` threads (numpy frees the GIL).

    Parameters
    ----------
    fn : callable (a, b) -> T
        Work on one span, e.g. rows ``a:b``; spans must not depend on each other.
    spans : iterable of (int, int)
    workers : int
        Threads at most; 1 (or a single span) runs in the calling thread.

    Returns
    -------
    list of T
        In the order of ``spans``, whatever the scheduling.

    Examples
    --------
    >>> in_threads(lambda a, b: b - a, [(0, 3), (3, 10)], 2)
    [3, 7]
    """
    spans = list(spans)
    if workers <= 1 or len(spans) <= 1:
        return [fn(a, b) for a, b in spans]
    with ThreadPoolExecutor(max_workers=min(workers, len(spans))) as pool:
        return list(pool.map(lambda ab: fn(*ab), spans))


def slot_key_dtype(width: int, n_ids: int) -> tuple[type[np.unsignedinteger], int]:
    """Key dtype and shift of :func:`nearest_slot_binary` for ids < ``n_ids``.

    Keys are ``distance << shift | id`` with Hamming distances of ``8 * width``-bit rows.

    Parameters
    ----------
    width : int
        Bytes per row.
    n_ids : int
        Ids are in ``[0, n_ids)``.

    Returns
    -------
    (dtype, shift)
        ``np.uint32`` when the keys fit in 32 bits, else ``np.uint64``; the bits of an id.

    Raises
    ------
    InputError
        When the keys do not fit in 64 bits.

    Examples
    --------
    >>> slot_key_dtype(32, 10)
    (<class 'numpy.uint32'>, 4)
    """
    shift = max(1, (n_ids - 1).bit_length())
    bits = (8 * width).bit_length() + shift
    if bits > 64:
        raise InputError(None, f"too many nodes ({n_ids}) for a {width}-byte descriptor tree")
    return (np.uint32 if bits <= 32 else np.uint64), shift


def slot_chunk(binary: bool, k: int, width: int) -> int:
    """Rows per block for the nearest-slot kernels, K = ``k`` slots of ``width`` values.

    Blocks keep the (K, n, .) temporaries of :func:`nearest_slot_binary` or
    :func:`nearest_slot_float` at about 2 MB; the results do not depend on the block size.

    Examples
    --------
    >>> slot_chunk(True, 10, 32), slot_chunk(False, 10, 128)
    (2048, 409)
    """
    return _BINARY_CHUNK if binary else max(16, _FLOAT_BLOCK_BYTES // (4 * k * width))


def nearest_slot_binary(
    x: np.ndarray, node: np.ndarray, blocks: np.ndarray, ids: np.ndarray, shift: int
) -> np.ndarray:
    """``ids`` of the nearest of the K centres ``blocks[:, node[i]]`` for every row ``i``.

    Distance and id are packed in one key (``dist << shift | id``), so a single vectorised
    minimum over the K rows gives the answer with ties going to the smallest id (an argmin
    over a short last axis is ~5x slower in NumPy, and returning ids saves a table lookup).

    Parameters
    ----------
    x : (n, W) uint64
        Rows as words (:func:`to_words`).
    node : (n,) int
        The set of K centres of each row: a column of ``blocks``.
    blocks : (K, P, W) uint64
        K centres for each of P sets (a vocabulary tree: a parent's children).
    ids : (K, 1) or (K, n) unsigned, of the dtype of :func:`slot_key_dtype`
        What to return for each centre: the slot numbers, or per row the centres' own ids.
    shift : int
        Of :func:`slot_key_dtype`.

    Returns
    -------
    (n,) ids

    Examples
    --------
    >>> import numpy as np
    >>> blocks = to_words(np.array([[0], [0b1111], [0b0011]], np.uint8)).reshape(3, 1, 1)
    >>> dtype, shift = slot_key_dtype(8, 3)
    >>> ids = np.arange(3, dtype=dtype)[:, None]
    >>> x = to_words(np.array([[0b0111], [0b0001]], np.uint8))
    >>> nearest_slot_binary(x, np.zeros(2, np.intp), blocks, ids, shift).tolist()
    [1, 0]
    """
    if blocks.shape[1] == 1:
        c = np.bitwise_xor(blocks, x[None])  # one set (a tree's root): broadcast, no gather
    else:
        c = blocks.take(node, axis=1)  # the method: np.take's wrapper costs ~1 µs a call
        np.bitwise_xor(c, x, out=c)
    key = popsum(np.bitwise_count(c)).astype(ids.dtype)
    key <<= shift
    key |= ids
    return np.minimum.reduce(key, axis=0) & ((1 << shift) - 1)


def nearest_slot_float(x: np.ndarray, node: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """As :func:`nearest_slot_binary` for float32 rows in L2: the slot (0 … K-1) of each row.

    Squared distances are computed from differences, not ``|c|² - 2x·c``, so near-equal
    distances are not swamped by cancellation (and match a brute-force check exactly).

    Parameters
    ----------
    x : (n, D) float32
    node : (n,) int
        The set of K centres of each row: a column of ``blocks``.
    blocks : (K, P, D) float32

    Returns
    -------
    (n,) intp
        Lowest slot on ties.

    Examples
    --------
    >>> import numpy as np
    >>> blocks = np.array([[[0.0]], [[1.0]], [[5.0]]], np.float32)
    >>> nearest_slot_float(np.array([[0.9], [4.0]], np.float32), np.zeros(2, np.intp),
    ...                    blocks).tolist()
    [1, 2]
    """
    if blocks.shape[1] == 1:
        d = blocks - x[None]
    else:
        d = blocks.take(node, axis=1)
        np.subtract(d, x, out=d)
    return np.einsum("knd,knd->kn", d, d).argmin(axis=0)


def top_k_mask(s: np.ndarray, k: int) -> np.ndarray:
    """(B, N) bool: each row's ``k`` largest entries, ties going to the smaller index.

    The same set as a stable argsort of ``-s`` cut at ``k``, from one partition and a few
    passes instead of a sort (3000 columns: ~6x faster). ``s`` must have no NaN.

    Examples
    --------
    >>> top_k_mask(np.array([[0.1, 0.9, 0.5, 0.9]]), 2).astype(int).tolist()
    [[0, 1, 0, 1]]
    >>> top_k_mask(np.array([[0.5, 0.5, 0.5]]), 2).astype(int).tolist()  # ties: lower index
    [[1, 1, 0]]
    """
    kth = -np.partition(-s, k - 1, axis=1)[:, k - 1 : k]  # the k-th largest value of each row
    better = s > kth
    tie = s == kth
    need = k - better.sum(axis=1, keepdims=True)  # >= 1: the k-th value itself is a tie
    out = better | tie
    # only rows with more ties than places left need the first-ties rule (a cumulative count
    # over every row cost 0.37 of the 0.43 s of this function at 3000 x 3000)
    crowded = np.flatnonzero(tie.sum(axis=1) > need[:, 0])
    if crowded.size:
        t = tie[crowded]
        out[crowded] = better[crowded] | (t & (np.cumsum(t, axis=1) <= need[crowded]))
    return out
