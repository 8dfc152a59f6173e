"""Hamming nearest neighbours of packed-bit rows through faiss, ties to the lowest row id.

faiss's binary k-NN (``hammings_knn_hc`` for a flat scan, ``IndexBinaryIVF`` for an inverted
file) returns the k smallest distances, but which of several rows at the same distance it
keeps depends on its scan order. :func:`smallest_pairs` makes the answer independent of that
order: it asks for a few more neighbours than wanted, and again with more for the queries
whose last neighbour is still tied with the k-th. A k-NN answer whose last distance is larger
than the k-th holds every row at a distance up to the k-th, so its k smallest (distance, row
id) pairs are the true ones: the same rule as the NumPy kernels of :mod:`topomap.kernels.nn`
(lowest row among ties), whatever faiss does internally.

One frame's 300 ORB descriptors against the 141,833 words of a 1600-frame map, CPU ms on one
core (``benchmarks/bench_realtime.py --kernels``): flat scan 78 against 177 for the NumPy
blocks of :mod:`topomap.kernels.nn` (2.3x); inverted file, 16 of 377 cells probed, 6.2
against 32.0 (5.2x: the NumPy form pays for every probed cell in Python).

Examples
--------
>>> import numpy as np
>>> rows = np.array([[0b0000_0011], [0b0000_0000], [0b0000_0101]], np.uint8)
>>> flat = FlatHamming(rows)
>>> d, i = flat.knn(np.array([[0b0000_0001]], np.uint8), 3)  # all three at distance 1
>>> d.tolist(), i.tolist()
([[1.0, 1.0, 1.0]], [[0, 1, 2]])
>>> flat.group_minima(np.array([[0b0000_0111]], np.uint8), [0, 1, 3]).tolist()
[[1.0, 1.0]]
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import ModuleType
from typing import Any

import numpy as np

from topomap.errors import InputError
from topomap.kernels.nn import to_words

__all__ = ["FlatHamming", "IVFHamming", "load_faiss", "serial", "smallest_pairs"]

# neighbours asked for beyond the k wanted: at most ~0.3 % of ORB queries against the words
# of a 1600-frame map have more than 3 rows tied at their nearest distance, and only those
# are searched again
EXTRA = 3

Search = Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray]]


def load_faiss() -> ModuleType:
    """The ``faiss`` module, or an :class:`~topomap.errors.InputError` saying how to install it.

    Examples
    --------
    >>> load_faiss().__name__
    'faiss'
    """
    try:
        import faiss
    except ImportError as exc:
        raise InputError(
            None,
            "binary nearest-neighbour search (localization, ORB maps) needs the faiss-cpu "
            f"package, a dependency of topomap: pip install faiss-cpu ({exc})",
        ) from None
    return faiss


def smallest_pairs(
    search: Search, n_queries: int, k: int, n_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest (distance, row id) pairs of every query, from any correct k-NN search.

    Parameters
    ----------
    search : callable
        ``search(queries, kk)`` -> (distances, ids), each (len(queries), kk): the ``kk``
        nearest rows of the queries of index array ``queries`` in any order among ties; id -1
        (any distance) marks an empty slot, when fewer rows are searched than ``kk``.
    n_queries, k : int
    n_rows : int
        Rows a query can reach at most (no more neighbours are asked for).

    Returns
    -------
    distances : (n_queries, k) float64
        Ascending; ``inf`` in empty slots.
    ids : (n_queries, k) int64
        Ascending among equal distances; -1 in empty slots.

    Examples
    --------
    >>> import numpy as np
    >>> d = np.array([3, 1, 1, 1, 1, 1, 2])  # one query's distances to 7 rows
    >>> def scan_backwards(queries, kk):  # a k-NN that keeps the last rows met among ties
    ...     order = np.lexsort((-np.arange(7), d))[:kk]
    ...     return np.tile(d[order], (len(queries), 1)), np.tile(order, (len(queries), 1))
    >>> dist, ids = smallest_pairs(scan_backwards, 1, 2, 7)
    >>> dist.tolist(), ids.tolist()
    ([[1.0, 1.0]], [[1, 2]])
    """
    out_d = np.full((n_queries, k), np.inf)
    out_i = np.full((n_queries, k), -1, np.int64)
    todo = np.arange(n_queries)
    scale = n_rows + 1
    empty = np.iinfo(np.int64).max
    kk = max(k, min(k + EXTRA, n_rows))
    while todo.size:
        d, i = search(todo, kk)
        i = np.asarray(i, np.int64)
        found = i >= 0
        # (distance, id) as one sortable integer; empty slots last
        key = np.where(found, np.where(found, d, 0).astype(np.int64) * scale + i, empty)
        key.sort(axis=1)
        top = key[:, :k]
        # ties may go on past the last slot when every slot is filled and the last is as near
        # as the k-th
        tied = found.all(axis=1) & (key[:, -1] // scale == top[:, -1] // scale)
        done = ~tied if kk < n_rows else np.ones(len(todo), bool)
        top = top[done]
        ok = top != empty
        out_d[todo[done]] = np.where(ok, top // scale, np.inf)
        out_i[todo[done]] = np.where(ok, top % scale, -1)
        todo = todo[~done]
        kk = min(4 * kk, n_rows)
    return out_d, out_i


@contextmanager
def serial(faiss: ModuleType) -> Iterator[None]:
    """faiss's OpenMP loops on the calling thread only, for the ``with`` block.

    A localized frame is ~300 queries: on the shared 2-core machine of the benchmarks, two
    OpenMP threads made BoW voting 1.6x slower in wall time at 2.2x the CPU time (threads
    waiting for a busy core), and a robot's other processes need the cores too. OpenMP keeps
    this setting per thread, so other threads' searches are not affected.

    Examples
    --------
    >>> faiss = load_faiss()
    >>> before = faiss.omp_get_max_threads()
    >>> with serial(faiss):
    ...     faiss.omp_get_max_threads()
    1
    >>> faiss.omp_get_max_threads() == before
    True
    """
    before = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(1)
    try:
        yield
    finally:
        faiss.omp_set_num_threads(before)


def _codes(x: np.ndarray) -> np.ndarray:
    """Packed bits as contiguous uint8 rows, zero-padded to whole 8-byte words (distances
    unchanged; some faiss kernels take only such widths)."""
    return to_words(np.asarray(x, dtype=np.uint8)).view(np.uint8)


class FlatHamming:
    """Exact Hamming k-NN over fixed packed-bit rows (a faiss flat scan).

    Parameters
    ----------
    rows : (M, B) uint8
        Packed bits, B bytes per row (copied; queries are B bytes wide too).
    """

    def __init__(self, rows: np.ndarray) -> None:
        self._faiss = load_faiss()
        self.codes = _codes(rows).copy()
        self.n = len(self.codes)

    def _scan(self, q: np.ndarray, rows: np.ndarray, kk: int) -> tuple[np.ndarray, np.ndarray]:
        if len(rows) == 0 or len(q) == 0:
            return np.full((len(q), kk), 0, np.int32), np.full((len(q), kk), -1, np.int64)
        d, i = self._faiss.knn_hamming(q, rows, kk)
        return d, i

    def knn(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(distances, ids) of the ``k`` nearest rows of every query, ties to the lower id."""
        q = _codes(q)

        def search(sel: np.ndarray, kk: int) -> tuple[np.ndarray, np.ndarray]:
            return self._scan(_codes(q[sel]), self.codes, kk)

        with serial(self._faiss):
            return smallest_pairs(search, len(q), k, self.n)

    def group_minima(self, q: np.ndarray, bounds: Sequence[int] | np.ndarray) -> np.ndarray:
        """(n, len(bounds) - 1) float32: nearest distance in each row range [b_g, b_g+1)."""
        q = _codes(q)
        b = np.asarray(bounds, np.int64)
        out = np.full((len(q), len(b) - 1), np.inf, np.float32)
        with serial(self._faiss):
            for g in range(len(b) - 1):
                if b[g + 1] > b[g] and len(q):
                    d, _ = self._faiss.knn_hamming(q, self.codes[b[g] : b[g + 1]], 1)
                    out[:, g] = d[:, 0]
        return out


class IVFHamming:
    """Hamming k-NN within the ``n_probe`` nearest cells of an inverted file (faiss).

    The cells are given (centres and the cell of every row), so they can come from a seeded
    clustering; the probed cells are the ``n_probe`` nearest centres, ties to the lower centre
    index, and the neighbours the nearest probed rows, ties to the lower row index.

    Parameters
    ----------
    rows : (M, B) uint8
        Packed bits (copied into faiss's lists).
    centres : (C, B) uint8
    cells : (M,) int
        Cell (index into ``centres``) of every row.

    Examples
    --------
    >>> import numpy as np
    >>> rows = np.array([[0], [1], [255], [254]], np.uint8)
    >>> ivf = IVFHamming(rows, np.array([[0], [255]], np.uint8), np.array([0, 0, 1, 1]))
    >>> ivf.knn(np.array([[3], [252]], np.uint8), 1, n_probe=1)[1].tolist()
    [[1], [3]]
    """

    def __init__(self, rows: np.ndarray, centres: np.ndarray, cells: np.ndarray) -> None:
        self._faiss = faiss = load_faiss()
        codes, self._centres = _codes(rows), _codes(centres)
        bits = 8 * codes.shape[1]
        self.n, self.n_cells = len(codes), len(self._centres)
        self._quantizer: Any = faiss.IndexBinaryFlat(bits)
        self._quantizer.add(self._centres)
        self._ivf: Any = faiss.IndexBinaryIVF(self._quantizer, bits, self.n_cells)
        self._ivf.is_trained = True
        ids = np.arange(self.n, dtype=np.int64)
        cells = np.ascontiguousarray(cells, dtype=np.int64)
        # rows join their cells in id order; the arrays stay referenced during the call
        self._ivf.add_core(
            self.n, faiss.swig_ptr(codes), faiss.swig_ptr(ids), faiss.swig_ptr(cells)
        )

    def probes(self, q: np.ndarray, n_probe: int) -> np.ndarray:
        """(n, min(n_probe, C)) int64: the nearest cells of every query, ties to the lower."""
        q = _codes(q)
        c = self.n_cells
        p = min(n_probe, c)
        d = np.empty((len(q), c), np.int32)
        if len(q):
            f = self._faiss
            with serial(f):
                f.hammings(
                    f.swig_ptr(q), f.swig_ptr(self._centres), len(q), c, q.shape[1], f.swig_ptr(d)
                )
        # all distances to the few centres (0.14 ms for 282 x 377), then the p smallest
        # (distance, cell) keys: 2.7x faster than faiss's heap search of the quantizer, and
        # int32 keys (when they fit) partition 1.5x faster than int64
        fits = (8 * q.shape[1] + 1) * c < np.iinfo(np.int32).max
        kind = np.int32 if fits else np.int64
        key = d.astype(kind) * kind(c) + np.arange(c, dtype=kind)
        if p < c:
            key = np.partition(key, p - 1, axis=1)[:, :p]
        return (key % c).astype(np.int64)

    def knn(self, q: np.ndarray, k: int, n_probe: int) -> tuple[np.ndarray, np.ndarray]:
        """(distances, ids) of the ``k`` nearest rows in each query's probed cells."""
        q = _codes(q)
        probes = self.probes(q, n_probe)
        self._ivf.nprobe = probes.shape[1]

        def search(sel: np.ndarray, kk: int) -> tuple[np.ndarray, np.ndarray]:
            # the centre distances are not used by the scan (faiss < 1.12 needs them given)
            unused = np.zeros((len(sel), probes.shape[1]), np.int32)
            d, i = self._ivf.search_preassigned(_codes(q[sel]), kk, probes[sel], unused)
            return d, i

        with serial(self._faiss):
            return smallest_pairs(search, len(q), k, self.n)
