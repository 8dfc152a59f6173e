"""Nearest-neighbour indexes over a fixed set of rows: exact, or an inverted file.

:class:`ExactIndex` compares every query with every row. :class:`IVFIndex` clusters the rows
into about ``sqrt(M)`` cells (k-majority / k-means, seeded) and compares each query with the
rows of its ``n_probe`` nearest cells only (ties to the lower cell); it works for binary and
float rows alike and is reproducible from ``seed``. Both break ties between rows towards the
lowest row index.

Binary rows are searched by faiss (:mod:`topomap.kernels.hamming`), float rows by the NumPy
kernels of :mod:`topomap.kernels.nn`, which beat faiss there: 300 SIFT queries against
155,566 rows of 128 float32, CPU ms on one core (``benchmarks/bench_realtime.py --kernels``),
exact 207 (BLAS blocks) against faiss's 1553, inverted file with 16 of 394 cells probed 44
against 66. The per-group minima of the inverted file (the region ratio test with
approximate search, which faiss has no form of) use the NumPy kernels for binary rows too.
FLANN's LSH was measured on ORB data and was only 2x faster than brute force at 95% recall
(its hash tables are drawn from the C library's ``rand()``, which cannot be seeded from
Python), so it is not used. faiss's binary HNSW graph (M = 32, efSearch 16) searched the
142k words of a 1600-frame map 1.5x faster than the inverted file at the same agreement with
exact search (96.5 % of query descriptors), but takes 8-10 s to build, at every map load,
against the inverted file's 1 s.

Both return :class:`~topomap.kernels.nn.Best` (first and second nearest distances, nearest
row; squared L2 distances less ``|q|^2``, as :func:`~topomap.kernels.nn.distances`) and
per-group minima (the nearest row of each group, e.g. each map region).

Examples
--------
>>> import numpy as np
>>> x = np.random.default_rng(0).integers(0, 256, (500, 32), dtype=np.uint8)
>>> q = prep_queries(x[:5], True)
>>> ExactIndex(x, True).search(q, two=False).i1.tolist()
[0, 1, 2, 3, 4]
>>> IVFIndex(x, True, n_probe=4, seed=0).search(q, two=False).i1.tolist()
[0, 1, 2, 3, 4]
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np

from topomap.kernels.hamming import FlatHamming, IVFHamming
from topomap.kernels.kmeans import kmeans
from topomap.kernels.nn import (
    BLOCK,
    Best,
    Rows,
    assign,
    distances,
    group_update,
    prep_queries,
    to_words,
)

__all__ = ["SEARCHES", "ExactIndex", "IVFIndex", "cell_distances", "make_index", "probed_cells"]

SEARCHES = ("exact", "approx")


def _bytes(q: np.ndarray) -> np.ndarray:
    """Prepared binary queries (uint64 words) as the packed bytes faiss takes."""
    return np.ascontiguousarray(q).view(np.uint8)


def _best(d: np.ndarray, i: np.ndarray, two: bool) -> Best:
    """Best from the (n, 1 or 2) smallest (distance, id) pairs of every query."""
    d2 = d[:, 1].copy() if two else np.full(len(d), np.inf)
    return Best(d[:, 0].copy(), i[:, 0].copy(), d2)


def _group_bounds(groups: np.ndarray, n_groups: int) -> np.ndarray:
    """Row ranges of groups 0 .. n_groups-1 from a non-decreasing group of every row."""
    return np.searchsorted(groups, np.arange(n_groups + 1))


def cell_distances(q: np.ndarray, centres: Rows) -> np.ndarray:
    """(n, cells) float64 distances of prepared queries to the cell centres, in blocks.

    As :func:`~topomap.kernels.nn.distances` (Hamming, or squared L2 up to a per-query
    constant), blocks of queries keeping every temporary near ``BLOCK`` elements.

    Examples
    --------
    >>> from topomap.kernels.nn import prep_queries
    >>> c = np.array([[0.0, 0.0], [3.0, 4.0]], np.float32)
    >>> q = prep_queries(np.array([[3.0, 4.0]], np.float32), False)
    >>> d = cell_distances(q, Rows(c, False))
    >>> int(d.argmin(axis=1)[0]), d.shape
    (1, (1, 2))
    """
    n_cells = centres.n
    dc = np.empty((len(q), n_cells), np.float64)
    qb = max(16, BLOCK // max(n_cells, 1))
    for a in range(0, len(q), qb):
        dc[a : a + qb] = distances(q[a : a + qb], centres)
    return dc


def probed_cells(probes: np.ndarray, starts: np.ndarray) -> Iterator[tuple[np.ndarray, int, int]]:
    """(queries, first row, end row) of every probed, non-empty cell, in cell order.

    ``probes`` (n, p): the cells each query searches; ``starts`` (cells + 1,): where each
    cell's rows begin in the cell-by-cell row order. Each cell's queries come as one block,
    so a cell's rows are compared with all its queries at once.

    Examples
    --------
    >>> probes = np.array([[2, 0], [0, 1]])
    >>> [(qs.tolist(), s, e) for qs, s, e in probed_cells(probes, np.array([0, 3, 3, 5]))]
    [([0, 1], 0, 3), ([0], 3, 5)]
    """
    cell = probes.ravel()
    qid = np.repeat(np.arange(len(probes)), probes.shape[1])
    o = np.argsort(cell, kind="stable")
    cell, qid = cell[o], qid[o]
    bounds = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1], True])
    for g0, g1 in itertools.pairwise(bounds):
        c = cell[g0]
        s, e = int(starts[c]), int(starts[c + 1])
        if s < e:
            yield qid[g0:g1], s, e


class ExactIndex:
    """Brute-force nearest neighbours: faiss for binary rows, NumPy blocks for float rows."""

    def __init__(self, data: np.ndarray, binary: bool) -> None:
        self.binary = binary
        if binary:
            # rows padded to whole uint64 words, as prep_queries pads the queries
            self.flat = FlatHamming(to_words(data).view(np.uint8))
            self.n = self.flat.n
        else:
            self.rows = Rows(data, binary)
            self.n = self.rows.n

    def _blocks(self, n_queries: int) -> Iterator[tuple[slice, int, int]]:
        """(query slice, first row, end row) of every block of float rows."""
        n = self.rows.n
        # bigger query blocks keep the BLAS product efficient
        chunk = min(4096, max(n, 1))
        for s in range(0, n, chunk):
            for a in range(0, n_queries, 512):
                yield slice(a, min(n_queries, a + 512)), s, min(n, s + chunk)

    def search(self, q: np.ndarray, two: bool) -> Best:
        if self.binary:
            return _best(*self.flat.knn(_bytes(q), 2 if two else 1), two)
        best = Best.empty(len(q))
        for sl, s, e in self._blocks(len(q)):
            best.update(sl, distances(q[sl], self.rows, s, e), np.arange(s, e), two)
        return best

    def group_minima(self, q: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
        """(n, n_groups) nearest distance of each query within each group of rows.

        ``groups`` (one per row) must be non-decreasing: rows are stored sorted by region.
        """
        if self.binary:
            return self.flat.group_minima(_bytes(q), _group_bounds(groups, n_groups))
        out = np.full((len(q), n_groups), np.inf, np.float32)
        for sl, s, e in self._blocks(len(q)):
            group_update(out, sl, distances(q[sl], self.rows, s, e), groups[s:e])
        return out


class IVFIndex:
    """Inverted file: rows grouped in ~sqrt(M) cells; a query scans its ``n_probe`` nearest.

    Cells come from k-majority (binary) / k-means (float) on a sample, so they follow the
    data; everything is seeded, so the same data and seed give the same answers. ``n_cells``
    (default ``round(sqrt(M))``) sets their number.
    """

    def __init__(
        self, data: np.ndarray, binary: bool, n_probe: int, seed: int, n_cells: int | None = None
    ) -> None:
        self.binary = binary
        self.n_probe = n_probe
        m = len(data)
        n_cells = max(1, min(m, n_cells or round(float(np.sqrt(m)))))
        rng = np.random.default_rng(seed)
        # 32 samples per cell are plenty for coarse cells and keep training ~1 s at M = 600k
        sample = data[np.sort(rng.choice(m, min(m, 32 * n_cells), replace=False))]
        centres = kmeans(sample, n_cells, binary, rng, n_iter=5, plusplus=True)
        self.centres = Rows(centres, binary)
        labels = assign(prep_queries(data, binary), self.centres)
        self.order = np.argsort(labels, kind="stable")
        self.starts = np.searchsorted(labels[self.order], np.arange(len(centres) + 1))
        self.hamming: IVFHamming | None = None
        if binary:
            words = to_words(data)
            self.hamming = IVFHamming(
                words.view(np.uint8), to_words(centres).view(np.uint8), labels
            )
            # the rows, cell by cell, for the per-group minima (built on their first use)
            self._cell_words: np.ndarray | None = words[self.order]
            self._rows: Rows | None = None
        else:
            self._rows = Rows(data, binary).take(self.order)

    @property
    def rows(self) -> Rows:
        """The rows, cell by cell, as the NumPy kernels take them."""
        if self._rows is None:
            assert self._cell_words is not None
            self._rows = Rows(self._cell_words.view(np.uint8), True)
            self._cell_words = None
        return self._rows

    def _probes(self, q: np.ndarray) -> np.ndarray:
        """(n, min(n_probe, cells)) the nearest cells of every query, ties to the lower cell."""
        if self.hamming is not None:
            return self.hamming.probes(_bytes(q), self.n_probe)
        n_cells = self.centres.n
        p = min(self.n_probe, n_cells)
        if p == n_cells:
            return np.broadcast_to(np.arange(n_cells), (len(q), n_cells))
        return np.argsort(cell_distances(q, self.centres), axis=1, kind="stable")[:, :p]

    def _probed(self, q: np.ndarray) -> Iterator[tuple[np.ndarray, int, int]]:
        """(queries, first row, end row) of every probed cell: one dense block each."""
        if len(q) == 0:
            return
        yield from probed_cells(self._probes(q), self.starts)

    def search(self, q: np.ndarray, two: bool) -> Best:
        if self.hamming is not None:
            d, i = self.hamming.knn(_bytes(q), 2 if two else 1, self.n_probe)
            return _best(d, i, two)
        best = Best.empty(len(q))
        for sel, s, e in self._probed(q):
            best.update(sel, distances(q[sel], self.rows, s, e), self.order[s:e], two)
        return best

    def group_minima(self, q: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
        """(n, n_groups) nearest distance of each query within each group (probed cells)."""
        out = np.full((len(q), n_groups), np.inf, np.float32)
        for sel, s, e in self._probed(q):
            # a cell keeps the original row order, so its groups are non-decreasing too
            group_update(out, sel, distances(q[sel], self.rows, s, e), groups[self.order[s:e]])
        return out


def make_index(
    data: np.ndarray, binary: bool, search: str, n_probe: int, seed: int
) -> ExactIndex | IVFIndex:
    if search == "exact":
        return ExactIndex(data, binary)
    return IVFIndex(data, binary, n_probe, seed)
