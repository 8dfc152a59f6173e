"""Nearest-neighbour indexes over a fixed set of rows: exact blocks, or an inverted file.

:class:`ExactIndex` compares every query with every row, in blocks small enough to stay in
cache. :class:`IVFIndex` clusters the rows into about ``sqrt(M)`` cells (k-majority /
k-means, seeded) and compares each query with the rows of its ``n_probe`` nearest cells only;
it works for binary and float rows alike and is reproducible from ``seed``. FLANN's LSH was
measured on ORB data and was only 2x faster than brute force at 95% recall (its hash tables
are drawn from the C library's ``rand()``, which cannot be seeded from Python), so it is not
used.

Both return :class:`~topomap.kernels.nn.Best` (first and second nearest distances, nearest
row) and per-group minima (the nearest row of each group, e.g. each map region).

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

from topomap.kernels.kmeans import kmeans
from topomap.kernels.nn import BLOCK, Best, Rows, assign, distances, group_update, prep_queries

__all__ = ["SEARCHES", "ExactIndex", "IVFIndex", "make_index"]

SEARCHES = ("exact", "approx")


class ExactIndex:
    """Brute-force nearest neighbours, in blocks small enough to stay in cache."""

    def __init__(self, data: np.ndarray, binary: bool) -> None:
        self.rows = Rows(data, binary)
        self.binary = binary

    def _blocks(self, n_queries: int) -> Iterator[tuple[slice, int, int]]:
        """(query slice, first row, end row) of every block."""
        n = self.rows.n
        # binary: 64 queries x 4096 rows measured fastest (uint64 temporaries stay in L2);
        # float: bigger query blocks keep the BLAS product efficient
        chunk = min(4096, max(n, 1))
        qb = max(16, BLOCK // chunk) if self.binary else 512
        for s in range(0, n, chunk):
            for a in range(0, n_queries, qb):
                yield slice(a, min(n_queries, a + qb)), s, min(n, s + chunk)

    def search(self, q: np.ndarray, two: bool) -> Best:
        best = Best.empty(len(q))
        for sl, s, e in self._blocks(len(q)):
            best.update(sl, distances(q[sl], self.rows, s, e), np.arange(s, e), two)
        return best

    def group_minima(self, q: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
        """(n, n_groups) nearest distance of each query within each group of rows."""
        out = np.full((len(q), n_groups), np.inf, np.float32)
        for sl, s, e in self._blocks(len(q)):
            group_update(out, sl, distances(q[sl], self.rows, s, e), groups[s:e])
        return out


class IVFIndex:
    """Inverted file: rows grouped in ~sqrt(M) cells; a query scans its ``n_probe`` nearest.

    Cells come from k-majority (binary) / k-means (float) on a sample, so they follow the
    data; everything is seeded, so the same data and seed give the same answers.
    """

    def __init__(self, data: np.ndarray, binary: bool, n_probe: int, seed: int) -> None:
        self.binary = binary
        self.n_probe = n_probe
        m = len(data)
        n_cells = max(1, round(float(np.sqrt(m))))
        rng = np.random.default_rng(seed)
        # 32 samples per cell are plenty for coarse cells and keep training ~1 s at M = 600k
        sample = data[np.sort(rng.choice(m, min(m, 32 * n_cells), replace=False))]
        centres = kmeans(sample, n_cells, binary, rng, n_iter=5, plusplus=True)
        self.centres = Rows(centres, binary)
        labels = assign(prep_queries(data, binary), self.centres)
        self.order = np.argsort(labels, kind="stable")
        self.starts = np.searchsorted(labels[self.order], np.arange(len(centres) + 1))
        self.rows = Rows(data, binary).take(self.order)

    def _probed(self, q: np.ndarray) -> Iterator[tuple[np.ndarray, int, int]]:
        """(queries, first row, end row) of every probed cell: one dense block each."""
        if len(q) == 0:
            return
        n_cells = self.centres.n
        dc = np.empty((len(q), n_cells), np.float64)
        qb = max(16, BLOCK // max(n_cells, 1))
        for a in range(0, len(q), qb):
            dc[a : a + qb] = distances(q[a : a + qb], self.centres)
        p = min(self.n_probe, n_cells)
        probes = np.argpartition(dc, p - 1, axis=1)[:, :p] if p < n_cells else None
        if probes is None:
            probes = np.broadcast_to(np.arange(n_cells), (len(q), n_cells))
        cell = probes.ravel()
        qid = np.repeat(np.arange(len(q)), probes.shape[1])
        o = np.argsort(cell, kind="stable")
        cell, qid = cell[o], qid[o]
        bounds = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1], True])
        for g0, g1 in itertools.pairwise(bounds):
            c = cell[g0]
            s, e = int(self.starts[c]), int(self.starts[c + 1])
            if s < e:
                yield qid[g0:g1], s, e

    def search(self, q: np.ndarray, two: bool) -> Best:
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
