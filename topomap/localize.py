"""Localize query frames in the regions of a map (Balaska et al. 2020 §3.2, METHODS.md §8).

Two voting localizers, both array-level (they know nothing about the map file):

- :class:`FeatureVotingLocalizer`: every query descriptor's nearest map descriptor votes for
  the region that descriptor came from ("rigorous" method of the paper).
- :class:`RegionBowLocalizer`: each region gets its own vocabulary of
  ``k_r = round(alpha * N_r)`` words; every query descriptor votes for the region owning its
  nearest word ("efficient" method; ``alpha = 0.3`` by default).

The region with most votes wins; its vote share is the confidence, the second region is
reported as runner-up, and a frame below ``min_confidence`` (or without any vote) is flagged
unknown. Evaluation helpers (:func:`regions_to_places`, :func:`localization_accuracy`) score
predicted regions against ground-truth place labels.

Nearest-neighbour search
------------------------
``search="exact"``: brute force in chunks. Hamming distances use ``np.bitwise_count`` on
``uint64`` words laid out column-wise; squared L2 uses ``|b|^2 - 2ab`` with a float32 BLAS
product. Measured on ORB and random 128-D data, one core (``benchmarks/bench_localize.py``),
they beat ``cv2.BFMatcher``: ~4-6 vs ~5-8 ns per Hamming distance, ~5 vs ~30 ns per L2
distance; they also find the second neighbour for free and have no 2^18-row limit.

``search="approx"``: an inverted file (IVF): the rows are clustered into about ``sqrt(M)``
cells (k-majority / k-means, seeded), and each query is compared with the rows of its
``n_probe`` nearest cells only. It works for binary and float descriptors alike and is fully
reproducible from ``seed``. FLANN's LSH was measured on the same ORB data and was only 2x
faster than brute force at 95% recall (its hash tables are drawn from the C library's
``rand()``, which cannot be seeded from Python), so it is not used.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import sparse

from topomap.errors import InputError
from topomap.progress import progress
from topomap.types import FeatureSet, Sequence, TopoMap

__all__ = [
    "FeatureVotingLocalizer",
    "Localization",
    "LocalizationScore",
    "RegionBowLocalizer",
    "localization_accuracy",
    "regions_to_places",
]

_SEARCHES = ("exact", "approx")
# Elements of one distance block (rows x columns): ~2 MB of uint64 temporaries, inside L2.
_BLOCK = 1 << 18
# Query descriptors searched together by localize_many (bounds memory, amortises overheads).
_BATCH = 8192
# Per-region vocabularies: regions larger than this are first split into cells of about
# this many descriptors, and k-means runs inside each cell (see RegionBowLocalizer).
_CELL = 512


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Localization:
    """Where one query frame is in the map.

    Attributes
    ----------
    region : int
        Region with most votes (lowest id on ties), or -1 when ``unknown``.
    confidence : float
        Vote share of the best region in [0, 1]; 0 when nothing voted. Kept when the frame is
        unknown, so a threshold can be swept afterwards.
    runner_up : int
        Region with the second most votes (-1 when at most one region got votes).
    runner_up_confidence : float
        Its vote share.
    n_votes : int
        Query descriptors that voted (all of them, or those that passed the ratio test).
    unknown : bool
        True when no descriptor voted or ``confidence < min_confidence``.
    """

    region: int
    confidence: float
    runner_up: int
    runner_up_confidence: float
    n_votes: int
    unknown: bool


@dataclass(frozen=True)
class LocalizationScore:
    """Localization accuracy against ground-truth place labels (METHODS.md §8).

    Attributes
    ----------
    per_place : dict str -> float
        % of the query frames of each true place assigned to a region of that place
        (places of the map without query frames are left out).
    overall : float
        % of all query frames assigned correctly (unknown counts as wrong).
    labels : tuple of str
        Row order of ``confusion`` (sorted true and map places).
    confusion : (P, P + 1) int64
        ``confusion[i, j]``: frames of place ``labels[i]`` assigned to a region of place
        ``labels[j]``; the last column counts unknown frames (and regions without a place).
    n_frames : int
    """

    per_place: dict[str, float]
    overall: float
    labels: tuple[str, ...]
    confusion: np.ndarray
    n_frames: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the confusion matrix as nested lists)."""
        return {
            "per_place": dict(self.per_place),
            "overall": self.overall,
            "labels": list(self.labels),
            "columns": [*self.labels, "unknown"],
            "confusion": self.confusion.tolist(),
            "n_frames": self.n_frames,
        }


# ----------------------------------------------------------------------------- distances


def _to_words(x: np.ndarray) -> np.ndarray:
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


class _Rows:
    """Rows searched by distance: binary as column-major uint64 words, float as float32.

    Column layout (``cols[j]`` holds word j of every row) makes each XOR + popcount a
    contiguous pass; float rows keep their squared norms for the ``|b|^2 - 2ab`` trick.
    """

    def __init__(self, data: np.ndarray, binary: bool) -> None:
        self.binary = binary
        if binary:
            self.cols = np.ascontiguousarray(_to_words(data).T)
            self.n = self.cols.shape[1]
        else:
            self.x = np.ascontiguousarray(data, dtype=np.float32)
            self.sq = np.einsum("ij,ij->i", self.x, self.x)
            self.n = len(self.x)

    def take(self, index: np.ndarray | slice) -> _Rows:
        out = _Rows.__new__(_Rows)
        out.binary = self.binary
        if self.binary:
            out.cols = np.ascontiguousarray(self.cols[:, index])
            out.n = out.cols.shape[1]
        else:
            out.x = self.x[index]
            out.sq = self.sq[index]
            out.n = len(out.x)
        return out


def _prep_queries(q: np.ndarray, binary: bool) -> np.ndarray:
    """Queries in the form the distance kernels take: uint64 words or float32 rows."""
    return _to_words(q) if binary else np.ascontiguousarray(q, dtype=np.float32)


def _distances(q: np.ndarray, rows: _Rows, start: int = 0, stop: int | None = None) -> np.ndarray:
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
class _Best:
    """Running best (and second best) distances of a set of queries."""

    d1: np.ndarray
    i1: np.ndarray
    d2: np.ndarray

    @classmethod
    def empty(cls, n: int) -> _Best:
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


def _group_update(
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


class _ExactIndex:
    """Brute-force nearest neighbours, in blocks small enough to stay in cache."""

    def __init__(self, data: np.ndarray, binary: bool) -> None:
        self.rows = _Rows(data, binary)
        self.binary = binary

    def _blocks(self, n_queries: int) -> Iterator[tuple[slice, int, int]]:
        """(query slice, first row, end row) of every block."""
        n = self.rows.n
        # binary: 64 queries x 4096 rows measured fastest (uint64 temporaries stay in L2);
        # float: bigger query blocks keep the BLAS product efficient
        chunk = min(4096, max(n, 1))
        qb = max(16, _BLOCK // chunk) if self.binary else 512
        for s in range(0, n, chunk):
            for a in range(0, n_queries, qb):
                yield slice(a, min(n_queries, a + qb)), s, min(n, s + chunk)

    def search(self, q: np.ndarray, two: bool) -> _Best:
        best = _Best.empty(len(q))
        for sl, s, e in self._blocks(len(q)):
            best.update(sl, _distances(q[sl], self.rows, s, e), np.arange(s, e), two)
        return best

    def group_minima(self, q: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
        """(n, n_groups) nearest distance of each query within each group of rows."""
        out = np.full((len(q), n_groups), np.inf, np.float32)
        for sl, s, e in self._blocks(len(q)):
            _group_update(out, sl, _distances(q[sl], self.rows, s, e), groups[s:e])
        return out


class _IVFIndex:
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
        centres = _kmeans(sample, n_cells, binary, rng, n_iter=5, plusplus=True)
        self.centres = _Rows(centres, binary)
        labels = _assign(_prep_queries(data, binary), self.centres)
        self.order = np.argsort(labels, kind="stable")
        self.starts = np.searchsorted(labels[self.order], np.arange(len(centres) + 1))
        self.rows = _Rows(data, binary).take(self.order)

    def _probed(self, q: np.ndarray) -> Iterator[tuple[np.ndarray, int, int]]:
        """(queries, first row, end row) of every probed cell: one dense block each."""
        if len(q) == 0:
            return
        n_cells = self.centres.n
        dc = np.empty((len(q), n_cells), np.float64)
        qb = max(16, _BLOCK // max(n_cells, 1))
        for a in range(0, len(q), qb):
            dc[a : a + qb] = _distances(q[a : a + qb], self.centres)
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

    def search(self, q: np.ndarray, two: bool) -> _Best:
        best = _Best.empty(len(q))
        for sel, s, e in self._probed(q):
            best.update(sel, _distances(q[sel], self.rows, s, e), self.order[s:e], two)
        return best

    def group_minima(self, q: np.ndarray, groups: np.ndarray, n_groups: int) -> np.ndarray:
        """(n, n_groups) nearest distance of each query within each group (probed cells)."""
        out = np.full((len(q), n_groups), np.inf, np.float32)
        for sel, s, e in self._probed(q):
            # a cell keeps the original row order, so its groups are non-decreasing too
            _group_update(out, sel, _distances(q[sel], self.rows, s, e), groups[self.order[s:e]])
        return out


def _make_index(
    data: np.ndarray, binary: bool, search: str, n_probe: int, seed: int
) -> _ExactIndex | _IVFIndex:
    if search == "exact":
        return _ExactIndex(data, binary)
    return _IVFIndex(data, binary, n_probe, seed)


def _assign(q: np.ndarray, rows: _Rows) -> np.ndarray:
    """Index of the nearest row for each prepared query (lowest index on ties)."""
    out = np.empty(len(q), np.int64)
    qb = max(16, _BLOCK // max(rows.n, 1))
    for a in range(0, len(q), qb):
        out[a : a + qb] = _distances(q[a : a + qb], rows).argmin(axis=1)
    return out


# ----------------------------------------------------------------------------- k-means


def _plusplus(data: np.ndarray, k: int, binary: bool, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding (D^2 sampling in Hamming or L2): indices of k distinct rows."""
    q = _prep_queries(data, binary)
    rows = _Rows(data, binary)
    n = len(data)
    # vocabulary cells are small: one (n, n) matrix of sampling weights (<= 8 MB) turns
    # each of the k sequential steps into a few cheap vector operations
    table = n <= 2 * _CELL

    def weights(index: np.ndarray | slice) -> np.ndarray:
        d = _distances(q[index], rows).astype(np.float64)
        if binary:
            return d * d
        return np.maximum(d + rows.sq[index, None], 0.0)  # squared L2 already is D^2

    w_all = weights(slice(None)) if table else None
    chosen = np.empty(k, np.int64)
    taken = np.zeros(n, bool)
    i = int(rng.integers(n))
    dmin = np.full(n, np.inf)
    cum = np.empty(n)
    for j in range(k):
        chosen[j] = i
        taken[i] = True
        row = w_all[i] if w_all is not None else weights(slice(i, i + 1))[0]
        np.minimum(dmin, row, out=dmin)
        dmin[i] = 0.0  # round-off in the L2 trick must not leave a chosen row drawable
        if j == k - 1:
            break
        np.cumsum(dmin, out=cum)
        total = cum[-1]
        if total > 0:
            # zero-weight rows (chosen, or duplicates of chosen) are never drawn
            i = int(np.searchsorted(cum, rng.random() * total, side="right"))
            i = min(i, n - 1)
            while dmin[i] == 0.0:  # round-off at the top of the cumulative sum
                i -= 1
        else:  # only duplicates of chosen rows are left: any unchosen row
            i = int(rng.choice(np.flatnonzero(~taken)))
    return chosen


def _centre_update(
    data: np.ndarray, labels: np.ndarray, centres: np.ndarray, binary: bool
) -> np.ndarray:
    """New centres: means (float) or bitwise majorities (binary); empty clusters keep theirs."""
    k = len(centres)
    counts = np.bincount(labels, minlength=k)
    present = counts > 0
    # one-hot (k, n) sparse product: ~4x faster than sorting + np.add.reduceat on the bits
    onehot = sparse.csr_matrix(
        (np.ones(len(labels), np.float32), (labels, np.arange(len(labels)))), shape=(k, len(data))
    )
    new = centres.copy()  # empty clusters keep their centre
    if binary:
        ones = np.asarray(onehot @ np.unpackbits(data, axis=1).astype(np.float32))
        # majority as DBoW2: a bit is set when at least half of the members have it
        major = (2 * ones[present] >= counts[present, None]).astype(np.uint8)
        new[present] = np.packbits(major, axis=1)[:, : data.shape[1]]
    else:
        sums = np.asarray(onehot.astype(np.float64) @ data.astype(np.float64))
        new[present] = (sums[present] / counts[present, None]).astype(np.float32)
    return new


def _kmeans(
    data: np.ndarray,
    k: int,
    binary: bool,
    rng: np.random.Generator,
    *,
    n_iter: int,
    plusplus: bool,
) -> np.ndarray:
    """Lloyd iterations (k-means in L2, k-majority in Hamming) from a seeded start.

    Returns (k, D) centres, dtype of ``data``; stops early once assignments are stable.
    """
    n = len(data)
    k = min(k, n)
    if k == n:
        return data.copy()
    if plusplus:
        start = _plusplus(data, k, binary, rng)
    else:
        start = np.sort(rng.choice(n, k, replace=False))
    centres = data[start].copy()
    q = _prep_queries(data, binary)
    labels = None
    for _ in range(n_iter):
        new_labels = _assign(q, _Rows(centres, binary))
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        centres = _centre_update(data, labels, centres, binary)
    return centres


def _split_cells(
    data: np.ndarray, binary: bool, rng: np.random.Generator, target: int
) -> list[np.ndarray]:
    """Partition rows into cells of about ``target`` rows by coarse k-means, recursively.

    Cells larger than ``2 * target`` are split again; a split that fails (duplicates) falls
    back to halving by row order, so the recursion always ends.
    """
    out: list[np.ndarray] = []
    stack = [np.arange(len(data))]
    while stack:
        idx = stack.pop()
        if len(idx) <= 2 * target:
            out.append(idx)
            continue
        c = -(-len(idx) // target)
        sub = data[idx]
        centres = _kmeans(sub, c, binary, rng, n_iter=4, plusplus=False)
        labels = _assign(_prep_queries(sub, binary), _Rows(centres, binary))
        parts = [idx[labels == j] for j in range(len(centres))]
        parts = [p for p in parts if len(p)]
        if len(parts) == 1:
            parts = [idx[: len(idx) // 2], idx[len(idx) // 2 :]]
        stack.extend(reversed(parts))
    return out


def _allocate(total: int, sizes: np.ndarray) -> np.ndarray:
    """Split ``total`` words over cells of ``sizes`` rows: proportional, 1 <= k_c <= n_c."""
    share = total * sizes / sizes.sum()
    k = np.clip(np.floor(share).astype(np.int64), 1, sizes)
    rest = share - np.floor(share)
    while k.sum() < total:  # largest remainders first, only where a cell has room
        room = k < sizes
        i = int(np.argmax(np.where(room, rest, -np.inf)))
        k[i] += 1
        rest[i] = -1.0
    while k.sum() > total:  # the clip to >= 1 overshot: take from the largest allocations
        i = int(np.argmax(np.where(k > 1, k - share, -np.inf)))
        k[i] -= 1
    return k


def _n_words(alpha: float, n: int) -> int:
    """``k_r = max(1, round(alpha * N_r))``, halves rounded up (not to even)."""
    return max(1, int(np.floor(alpha * n + 0.5)))


def _region_vocabulary(
    data: np.ndarray, k: int, binary: bool, rng: np.random.Generator, n_iter: int
) -> np.ndarray:
    """``k`` words for one region's descriptors (see RegionBowLocalizer for the method)."""
    n = len(data)
    if k >= n:
        return data.copy()
    n_cells = -(-n // _CELL)
    # small regions, or so few words that plain k-means is cheap: k-means on the whole region
    if n <= 2 * _CELL or k < 2 * n_cells:
        return _kmeans(data, k, binary, rng, n_iter=n_iter, plusplus=True)
    cells = _split_cells(data, binary, rng, _CELL)
    if len(cells) > k:
        return _kmeans(data, k, binary, rng, n_iter=n_iter, plusplus=True)
    alloc = _allocate(k, np.array([len(c) for c in cells]))
    words = [
        _kmeans(data[c], int(kc), binary, rng, n_iter=n_iter, plusplus=True)
        for c, kc in zip(cells, alloc, strict=True)
    ]
    return np.concatenate(words)


# ----------------------------------------------------------------------------- voting


def _check_map(descriptors: np.ndarray, regions: np.ndarray, binary: bool) -> np.ndarray:
    """Validate map descriptors/regions; return regions as int64."""
    d = np.asarray(descriptors)
    r = np.asarray(regions)
    if d.ndim != 2:
        raise InputError(None, f"map descriptors must be (M, D), got shape {d.shape}")
    if len(d) == 0:
        raise InputError(None, "the map has no descriptors: nothing to localize against")
    if binary and d.dtype != np.uint8:
        raise InputError(None, f"binary map descriptors must be packed uint8, got {d.dtype}")
    if not binary and d.dtype.kind != "f":
        raise InputError(
            None, f"float map descriptors must be floating point, got {d.dtype} (binary=False)"
        )
    if not binary and not np.isfinite(d).all():
        raise InputError(None, "map descriptors contain NaN or infinite values")
    if r.shape != (len(d),):
        raise InputError(None, f"{r.shape} region ids for {len(d)} map descriptors")
    if r.dtype.kind not in "iu":
        raise InputError(None, f"region ids must be integers, got {r.dtype}")
    if (r < 0).any():
        raise InputError(None, "region ids must be >= 0 (-1 is reserved for 'unknown')")
    return r.astype(np.int64)


class _VotingLocalizer:
    """Shared voting over an index whose rows each belong to one region."""

    search: str
    n_probe: int
    min_confidence: float
    seed: int

    # learned state (set by fit / from_arrays)
    binary_: bool
    n_dims_: int
    region_ids_: np.ndarray
    _row_region: np.ndarray  # region index (into region_ids_) of every index row
    _index: _ExactIndex | _IVFIndex

    def _check_params(self) -> None:
        if self.search not in _SEARCHES:
            raise InputError(None, f"unknown search {self.search!r} (choices: exact, approx)")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InputError(None, f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if int(self.n_probe) < 1:
            raise InputError(None, f"n_probe must be >= 1, got {self.n_probe}")

    def _build(self, rows: np.ndarray, row_regions: np.ndarray, binary: bool) -> None:
        """Index ``rows`` (sorted by region) tagged with region ids ``row_regions``."""
        self.binary_ = bool(binary)
        self.n_dims_ = int(rows.shape[1])
        self.region_ids_, inverse = np.unique(row_regions, return_inverse=True)
        self._row_region = inverse.astype(np.int64)
        self._index = _make_index(rows, self.binary_, self.search, int(self.n_probe), self.seed)

    def _check_fitted(self) -> None:
        if not hasattr(self, "_index"):
            raise InputError(None, f"{type(self).__name__} is not fitted: call fit() first")

    def _check_query(self, q: np.ndarray | None) -> np.ndarray | None:
        """The query as an array, or None when it has no descriptors (zero keypoints)."""
        if q is None:  # what OpenCV's detectAndCompute returns for an image without keypoints
            return None
        q = np.asarray(q)
        if q.size == 0:
            return None
        if q.ndim != 2:
            raise InputError(None, f"query descriptors must be (n, D), got shape {q.shape}")
        kind = "binary (uint8)" if self.binary_ else "float"
        if self.binary_ and q.dtype != np.uint8:
            raise InputError(None, f"the map holds {kind} descriptors, the query is {q.dtype}")
        if not self.binary_ and q.dtype.kind != "f":
            raise InputError(None, f"the map holds {kind} descriptors, the query is {q.dtype}")
        if q.shape[1] != self.n_dims_:
            raise InputError(
                None,
                f"query descriptors are {q.shape[1]} wide, the map's are {self.n_dims_} "
                "(same detector and settings needed)",
            )
        if not self.binary_ and not np.isfinite(q).all():
            raise InputError(None, "query descriptors contain NaN or infinite values")
        return q

    def _ratio_test(self) -> tuple[float | None, str]:
        """Lowe ratio (None: every descriptor votes) and what it compares with."""
        return None, "neighbour"

    def _votes(self, q: np.ndarray) -> np.ndarray:
        """Region index each query descriptor votes for, -1 for those that abstain."""
        prepared = _prep_queries(q, self.binary_)
        ratio, scope = self._ratio_test()
        if ratio is not None and scope == "region":
            n_regions = len(self.region_ids_)
            g = self._index.group_minima(prepared, self._row_region, n_regions)
            vote = g.argmin(axis=1)  # first minimum: the lowest region id among ties
            d1 = g[np.arange(len(g)), vote].astype(np.float64)
            if n_regions > 1:
                d2 = np.partition(g, 1, axis=1)[:, 1].astype(np.float64)
            else:
                d2 = np.full(len(g), np.inf)
        else:
            best = self._index.search(prepared, two=ratio is not None)
            # -1: every probed cell was empty (approximate search), no neighbour, no vote
            vote = np.where(best.i1 >= 0, self._row_region[best.i1], -1)
            d1, d2 = best.d1, best.d2
        if ratio is not None:
            if not self.binary_:  # squared L2 minus |q|^2: restore true squared distances
                qq = np.einsum("ij,ij->i", prepared, prepared).astype(np.float64)
                d1, d2 = np.maximum(d1 + qq, 0.0), np.maximum(d2 + qq, 0.0)
                ratio = ratio**2
            # Lowe: keep a match only when clearly nearer than the second neighbour, or
            # the nearest descriptor of another region (none: d2 = inf, the match is kept)
            vote = np.where(d1 < ratio * d2, vote, -1)
        return vote

    def _tally(self, frame: np.ndarray, vote: np.ndarray, n_frames: int) -> list[Localization]:
        """Localizations of ``n_frames`` frames from (frame, region-index) votes."""
        n_regions = len(self.region_ids_)
        ok = vote >= 0
        counts = np.bincount(
            frame[ok] * n_regions + vote[ok], minlength=n_frames * n_regions
        ).reshape(n_frames, n_regions)
        total = counts.sum(axis=1)
        # stable sort of -votes: ties keep region order, i.e. the lowest region id wins
        order = np.argsort(-counts, axis=1, kind="stable")[:, :2]
        top = np.take_along_axis(counts, order, axis=1)
        if n_regions == 1:
            top = np.c_[top, np.zeros(n_frames, np.int64)]
            order = np.c_[order, np.zeros(n_frames, np.int64)]
        out = []
        for i in range(n_frames):
            n = int(total[i])
            conf = top[i, 0] / n if n else 0.0
            conf2 = top[i, 1] / n if n else 0.0
            unknown = n == 0 or conf < self.min_confidence
            out.append(
                Localization(
                    region=-1 if unknown else int(self.region_ids_[order[i, 0]]),
                    confidence=float(conf),
                    runner_up=int(self.region_ids_[order[i, 1]]) if top[i, 1] > 0 else -1,
                    runner_up_confidence=float(conf2),
                    n_votes=n,
                    unknown=bool(unknown),
                )
            )
        return out

    def localize(self, query_descriptors: np.ndarray | None) -> Localization:
        """Localize one query frame from its descriptors.

        Parameters
        ----------
        query_descriptors : (n, D) array like the map's, or None / empty
            A frame without keypoints gives an unknown result (region -1), not an error.

        Returns
        -------
        Localization
        """
        self._check_fitted()
        q = self._check_query(query_descriptors)
        if q is None:
            return self._tally(np.zeros(0, np.int64), np.zeros(0, np.int64), 1)[0]
        return self._tally(np.zeros(len(q), np.int64), self._votes(q), 1)[0]

    def localize_many(self, features: FeatureSet, *, quiet: bool = True) -> list[Localization]:
        """Localize every frame of ``features``; frames are searched together in batches.

        Parameters
        ----------
        features : FeatureSet
            Query frames (same descriptor type and width as the map).
        quiet : bool
            No progress bar when True.

        Returns
        -------
        list of Localization, one per frame
        """
        self._check_fitted()
        if bool(features.binary) != self.binary_:
            want = "binary" if self.binary_ else "float"
            got = "binary" if features.binary else "float"
            raise InputError(None, f"the map holds {want} descriptors, the queries are {got}")
        n_frames = len(features)
        offsets = np.asarray(features.offsets, dtype=np.int64)
        out: list[Localization] = []
        batches = list(_batches(offsets))
        for f0, f1 in progress(batches, desc="localize", total=len(batches), quiet=quiet):
            q = self._check_query(features.descriptors[offsets[f0] : offsets[f1]])
            if q is None:
                out += self._tally(np.zeros(0, np.int64), np.zeros(0, np.int64), f1 - f0)
                continue
            frame = np.repeat(np.arange(f1 - f0), np.diff(offsets[f0 : f1 + 1]))
            out += self._tally(frame, self._votes(q), f1 - f0)
        assert len(out) == n_frames
        return out


def _batches(offsets: np.ndarray) -> Iterator[tuple[int, int]]:
    """Frame ranges [f0, f1) holding about _BATCH descriptors each (at least one frame)."""
    n = len(offsets) - 1
    f0 = 0
    while f0 < n:
        f1 = int(np.searchsorted(offsets, offsets[f0] + _BATCH, side="right")) - 1
        f1 = min(max(f1, f0 + 1), n)
        yield f0, f1
        f0 = f1


def _sorted_by_region(
    descriptors: np.ndarray, regions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    # rows ordered by region: nearest-neighbour ties (lowest row) then go to the lowest region
    order = np.argsort(regions, kind="stable")
    return descriptors[order], regions[order]


class FeatureVotingLocalizer(_VotingLocalizer):
    """Feature voting: each query descriptor's nearest map descriptor votes for its region.

    Parameters
    ----------
    search : {"exact", "approx"}
        Brute force, or the seeded inverted-file index (module docstring).
    ratio : float or None
        Lowe's ratio test: a descriptor votes only when its nearest neighbour is closer than
        ``ratio`` times the second nearest (L2 or Hamming distance). None: everyone votes.
    ratio_scope : {"neighbour", "region"}
        What the nearest neighbour is compared with: the second nearest descriptor (Lowe's
        test), or the nearest descriptor of any *other* region. On a map of consecutive
        frames the second neighbour is usually the same landmark seen in the next frame, in
        the same region, so Lowe's test silences exactly the distinctive features; the
        region test only silences features that could as well vote elsewhere. Corridor
        (ORB, regions of 10 ref frames): 92% correct without a test, 70% with Lowe 0.8,
        85% with the region test at 0.8 (landmarks seen across a region border are
        ambiguous for it): the default, no test, is the paper's method.
    min_confidence : float
        Frames whose best vote share is below this are flagged unknown.
    seed : int
        Seeds the approximate index.
    n_probe : int
        Cells scanned per query descriptor with ``search="approx"``.

    Attributes
    ----------
    region_ids_ : (R,) int64
        Sorted region ids present in the map.
    binary_ : bool
    n_dims_ : int
        Descriptor width (bytes for binary descriptors).

    Examples
    --------
    >>> import numpy as np
    >>> zeros = np.zeros((3, 32), np.uint8); ones = np.full((3, 32), 255, np.uint8)
    >>> loc = FeatureVotingLocalizer().fit(
    ...     np.vstack([zeros, ones]), np.array([4, 4, 4, 9, 9, 9]), binary=True)
    >>> r = loc.localize(np.vstack([zeros[:2], ones[:1]]))
    >>> r.region, round(r.confidence, 3), r.runner_up, r.n_votes
    (4, 0.667, 9, 3)
    """

    def __init__(
        self,
        *,
        search: str = "exact",
        ratio: float | None = None,
        ratio_scope: str = "neighbour",
        min_confidence: float = 0.0,
        seed: int = 0,
        n_probe: int = 8,
    ) -> None:
        self.search = search
        self.ratio = ratio
        self.ratio_scope = ratio_scope
        self.min_confidence = min_confidence
        self.seed = seed
        self.n_probe = n_probe

    def _ratio_test(self) -> tuple[float | None, str]:
        return self.ratio, self.ratio_scope

    def fit(
        self, descriptors: np.ndarray, regions: np.ndarray, binary: bool
    ) -> FeatureVotingLocalizer:
        """Index the map's descriptors.

        Parameters
        ----------
        descriptors : (M, D) uint8 packed bits (binary) or float
        regions : (M,) int
            Region id of every descriptor (>= 0, need not be contiguous).
        binary : bool
            Hamming (True) or L2 (False) distances.

        Returns
        -------
        self
        """
        self._check_params()
        if self.ratio is not None and not 0.0 < self.ratio <= 1.0:
            raise InputError(None, f"ratio must be in (0, 1] or None, got {self.ratio}")
        if self.ratio_scope not in ("neighbour", "region"):
            raise InputError(
                None, f"unknown ratio_scope {self.ratio_scope!r} (choices: neighbour, region)"
            )
        r = _check_map(descriptors, regions, binary)
        rows, row_regions = _sorted_by_region(np.asarray(descriptors), r)
        self._build(rows, row_regions, binary)
        return self


class RegionBowLocalizer(_VotingLocalizer):
    """Per-region BoW voting: each query descriptor votes for the region of its nearest word.

    Each region r gets ``k_r = max(1, round(alpha * N_r))`` words (``N_r``: descriptors in
    region r): k-means in L2 for float descriptors, k-majority in Hamming space (centres are
    bitwise majorities, ties set the bit as DBoW2 does) for binary ones; k-means++ seeding,
    at most ``n_iter`` Lloyd iterations, stopping once assignments are stable.

    With ``alpha = 0.3`` clusters hold ~3 descriptors, so one k-means over a whole region
    (``N_r * k_r`` distances per iteration, 600M for a 45k-descriptor region) would be far
    too slow. Regions above 1024 descriptors are therefore first cut into cells of 512-1024
    descriptors by a coarse k-means (recursively), and k-means runs inside each cell with
    the region's words shared out in proportion to cell sizes (exactly ``k_r`` in total).
    Descriptors in different cells are far apart and would rarely share a word anyway; this
    turns hours into seconds (a 3000-frame ORB map, 627k descriptors: about 15 s on one
    core). Regions this small, or with so few words that ``N_r * k_r`` stays small, get one
    plain k-means.

    Parameters
    ----------
    alpha : float
        Words per region descriptor, in (0, 1] (paper: 0.3).
    min_confidence : float
        Frames whose best vote share is below this are flagged unknown.
    seed : int
        Seeds the vocabularies (and the approximate index).
    n_iter : int
        Maximum Lloyd iterations per vocabulary.
    search : {"exact", "approx"}
        How the nearest word is found (module docstring).
    n_probe : int
        Cells scanned per query descriptor with ``search="approx"``.

    Attributes
    ----------
    words_ : (K, D) uint8 or float32
        All regions' words, grouped by region (ascending id).
    word_regions_ : (K,) int64
        Region id owning each word.
    region_ids_ : (R,) int64
    region_sizes_ : (R,) int64
        ``N_r``, map descriptors per region.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(40, 8)).astype(np.float32)
    >>> x[20:] += 10.0
    >>> bow = RegionBowLocalizer(alpha=0.25).fit(x, np.repeat([2, 7], 20), binary=False)
    >>> bow.words_.shape, np.bincount(bow.word_regions_).tolist()[2::5]
    ((10, 8), [5, 5])
    >>> bow.localize(x[25:30] + 0.01).region
    7
    """

    def __init__(
        self,
        *,
        alpha: float = 0.3,
        min_confidence: float = 0.0,
        seed: int = 0,
        n_iter: int = 10,
        search: str = "exact",
        n_probe: int = 8,
    ) -> None:
        self.alpha = alpha
        self.min_confidence = min_confidence
        self.seed = seed
        self.n_iter = n_iter
        self.search = search
        self.n_probe = n_probe

    def _check_bow_params(self) -> None:
        self._check_params()
        if not 0.0 < self.alpha <= 1.0:
            raise InputError(None, f"alpha must be in (0, 1], got {self.alpha}")
        if int(self.n_iter) < 1:
            raise InputError(None, f"n_iter must be >= 1, got {self.n_iter}")

    def fit(
        self, descriptors: np.ndarray, regions: np.ndarray, binary: bool, *, quiet: bool = True
    ) -> RegionBowLocalizer:
        """Build one vocabulary per region.

        Parameters
        ----------
        descriptors : (M, D) uint8 packed bits (binary) or float
        regions : (M,) int
            Region id of every descriptor (>= 0, need not be contiguous).
        binary : bool
            k-majority / Hamming (True) or k-means / L2 (False).
        quiet : bool
            No progress bar when True.

        Returns
        -------
        self
        """
        self._check_bow_params()
        r = _check_map(descriptors, regions, binary)
        d = np.asarray(descriptors)
        if not binary:
            d = d.astype(np.float32, copy=False)
        rows, row_regions = _sorted_by_region(d, r)
        ids, sizes = np.unique(row_regions, return_counts=True)
        starts = np.r_[0, np.cumsum(sizes)]
        # one independent stream per region: a region's words do not depend on the others
        rngs = np.random.default_rng(self.seed).spawn(len(ids))
        words, owners = [], []
        for i in progress(range(len(ids)), desc="region vocabularies", quiet=quiet):
            k = _n_words(self.alpha, int(sizes[i]))
            w = _region_vocabulary(
                rows[starts[i] : starts[i + 1]], k, bool(binary), rngs[i], int(self.n_iter)
            )
            words.append(w)
            owners.append(np.full(len(w), ids[i], np.int64))
        self.words_ = np.concatenate(words)
        self.word_regions_ = np.concatenate(owners)
        self.region_sizes_ = sizes.astype(np.int64)
        self._build(self.words_, self.word_regions_, binary)
        return self

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The learned vocabularies as plain arrays (for the map file; no pickle).

        Keys: ``words`` (K, D), ``word_regions`` (K,) int64, ``region_ids`` (R,) int64,
        ``region_sizes`` (R,) int64, ``binary`` () bool.
        """
        self._check_fitted()
        return {
            "words": self.words_.copy(),
            "word_regions": self.word_regions_.copy(),
            "region_ids": self.region_ids_.copy(),
            "region_sizes": self.region_sizes_.copy(),
            "binary": np.array(self.binary_),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **params: Any) -> RegionBowLocalizer:
        """A fitted localizer from :meth:`to_arrays` output; ``params`` go to ``__init__``.

        Raises
        ------
        InputError
            When arrays are missing or inconsistent (e.g. a map stored without
            per-region vocabularies).
        """
        need = ("words", "word_regions", "region_ids", "region_sizes", "binary")
        missing = [k for k in need if k not in arrays]
        if missing:
            raise InputError(
                None, f"no per-region vocabularies stored (missing {', '.join(missing)})"
            )
        self = cls(**params)
        self._check_bow_params()
        words = np.asarray(arrays["words"])
        owners = np.asarray(arrays["word_regions"])
        ids = np.asarray(arrays["region_ids"])
        sizes = np.asarray(arrays["region_sizes"])
        binary = bool(np.asarray(arrays["binary"]))
        problems = []
        if words.ndim != 2 or len(words) == 0:
            problems.append(f"words must be (K, D) with K > 0, got {words.shape}")
        elif binary != (words.dtype == np.uint8) or (not binary and words.dtype != np.float32):
            problems.append(f"words dtype {words.dtype} does not match binary={binary}")
        if owners.shape != (len(words),) or owners.dtype.kind not in "iu":
            problems.append(f"word_regions must be ({len(words)},) int, got {owners.shape}")
        elif len(owners) and (np.diff(owners) < 0).any():
            problems.append("word_regions must be sorted (words grouped by region)")
        elif not np.array_equal(np.unique(owners), ids):
            problems.append("region_ids do not match word_regions")
        if sizes.shape != ids.shape:
            problems.append("region_sizes and region_ids differ in length")
        if problems:
            raise InputError(None, "bad per-region vocabularies: " + "; ".join(problems))
        self.words_ = words.copy()
        self.word_regions_ = owners.astype(np.int64)
        self.region_sizes_ = sizes.astype(np.int64)
        self._build(self.words_, self.word_regions_, binary)
        return self


# ----------------------------------------------------------------------------- evaluation


def regions_to_places(frame_regions: np.ndarray, frame_labels: Any) -> dict[int, str]:
    """Place label of each map region: the majority label of its frames.

    Ties go to the alphabetically first label. Frames of region -1 are ignored.

    Parameters
    ----------
    frame_regions : (N,) int
        Region of every map frame.
    frame_labels : sequence of str, length N
        Ground-truth place of every map frame.

    Returns
    -------
    dict int -> str

    Examples
    --------
    >>> regions_to_places([0, 0, 0, 5, 5], ["hall", "hall", "lab", "lab", "kitchen"])
    {0: 'hall', 5: 'kitchen'}
    """
    regions = np.asarray(frame_regions)
    labels = [str(x) for x in frame_labels]
    if regions.shape != (len(labels),):
        raise InputError(None, f"{regions.shape} frame regions for {len(labels)} frame labels")
    counts: dict[int, dict[str, int]] = {}
    for r, lab in zip(regions.tolist(), labels, strict=True):
        if r < 0:
            continue
        c = counts.setdefault(int(r), {})
        c[lab] = c.get(lab, 0) + 1
    return {r: min(c, key=lambda lab: (-c[lab], lab)) for r, c in sorted(counts.items())}


def localization_accuracy(
    predicted_regions: np.ndarray, true_labels: Any, region_places: dict[int, str]
) -> LocalizationScore:
    """% of query frames localized in a region of their true place (Balaska Table 3).

    Parameters
    ----------
    predicted_regions : (Q,) int
        Region per query frame, -1 for unknown (always wrong).
    true_labels : sequence of str, length Q
        Ground-truth place of every query frame.
    region_places : dict int -> str
        Place of each map region (:func:`regions_to_places`).

    Returns
    -------
    LocalizationScore

    Examples
    --------
    >>> s = localization_accuracy([0, 0, 5, -1], ["hall", "lab", "lab", "lab"],
    ...                           {0: "hall", 5: "lab"})
    >>> s.per_place, s.overall
    ({'hall': 100.0, 'lab': 33.333333333333336}, 50.0)
    >>> s.confusion.tolist()  # rows hall, lab; columns hall, lab, unknown
    [[1, 0, 0], [1, 1, 1]]
    """
    pred = np.asarray(predicted_regions)
    truth = [str(x) for x in true_labels]
    if pred.shape != (len(truth),):
        raise InputError(None, f"{pred.shape} predictions for {len(truth)} true labels")
    if pred.size and pred.dtype.kind not in "iu":
        raise InputError(None, f"predicted regions must be integers, got {pred.dtype}")
    labels = tuple(sorted(set(truth) | set(region_places.values())))
    col = {lab: i for i, lab in enumerate(labels)}
    unknown = len(labels)
    confusion = np.zeros((len(labels), len(labels) + 1), np.int64)
    for p, t in zip(pred.tolist(), truth, strict=True):
        place = region_places.get(int(p))
        confusion[col[t], unknown if place is None else col[place]] += 1
    rows = confusion.sum(axis=1)
    per_place = {
        lab: float(100.0 * confusion[i, i] / rows[i]) for i, lab in enumerate(labels) if rows[i] > 0
    }
    n = len(truth)
    overall = 100.0 * np.trace(confusion[:, :unknown]) / n if n else 0.0
    return LocalizationScore(per_place, float(overall), labels, confusion, n)


# ----------------------------------------------------------------------------- maps


class MapLocalizer:
    """Localize query frames in a saved :class:`~topomap.types.TopoMap` (localization-only mode).

    The map is only read: features of query frames are extracted with the map's own detector
    settings and matched against the map's features (feature voting) or its per-region
    vocabularies (BoW voting). Frames can be streamed one at a time (:meth:`localize_image`)
    or a whole sequence at once (:meth:`localize_sequence`).

    Parameters
    ----------
    topo : TopoMap
    method : {"feature", "bow"}
        Feature voting (nearest map descriptor votes) or per-region BoW voting.
    search : {"exact", "approx"}
        Exact brute force or the inverted-file approximate index.
    ratio : float or None
        Lowe ratio test for feature voting.
    min_confidence : float
        Vote share below which a frame is flagged unknown ("not in the map").
    seed : int

    Examples
    --------
    >>> import tempfile
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import simulate
    >>> from topomap.io.sequences import read_sequence
    >>> seq = read_sequence(simulate(Path(tempfile.mkdtemp()) / "w", frames=60, quiet=True))
    >>> topo = build_map(seq, MapConfig(levels=2), quiet=True)
    >>> loc = MapLocalizer(topo, method="feature").localize_image(seq.image(10))
    >>> loc.region == topo.regions[10]
    True
    """

    def __init__(
        self,
        topo: TopoMap,
        *,
        method: str = "feature",
        search: str = "exact",
        ratio: float | None = None,
        min_confidence: float = 0.0,
        seed: int = 0,
    ) -> None:
        from topomap.features import FeatureConfig

        self.topo = topo
        self.method = method
        self.feature_config = FeatureConfig(
            detector=str(topo.config.get("detector", "orb")),
            n_features=int(topo.config.get("n_features", 300)),
        )
        if method == "feature":
            if topo.features is None:
                raise InputError(
                    topo.source or None,
                    "this map was built without its features (keep_features=False): "
                    "feature voting needs them; use --method bow",
                )
            f = topo.features
            self._localizer: FeatureVotingLocalizer | RegionBowLocalizer = FeatureVotingLocalizer(
                search=search, ratio=ratio, min_confidence=min_confidence, seed=seed
            ).fit(f.descriptors, topo.regions[f.frame_of_row()], f.binary)
        elif method == "bow":
            if topo.region_vocabularies is None:
                raise InputError(
                    topo.source or None,
                    "this map has no per-region vocabularies (built with "
                    "region_vocabulary_alpha=0): BoW voting needs them; rebuild the map with "
                    "--region-vocabulary-alpha 0.3, or use --method feature",
                )
            self._localizer = RegionBowLocalizer.from_arrays(
                topo.region_vocabularies,
                min_confidence=min_confidence,
                seed=seed,
                search=search,
            )
        else:
            raise InputError(None, f"method must be 'feature' or 'bow', got {method!r}")

    def localize_features(self, features: FeatureSet, *, quiet: bool = True) -> list[Localization]:
        """One :class:`Localization` per frame of ``features``."""
        return self._localizer.localize_many(features, quiet=quiet)

    def localize_image(self, image: np.ndarray) -> Localization:
        """Localize one frame given as an (H, W[, 3]) uint8 image."""
        from topomap.features import extract_image

        return self.localize_features(extract_image(image, self.feature_config))[0]

    def localize_sequence(
        self, seq: Sequence, *, cache_dir: Path | None = None, quiet: bool = False
    ) -> list[Localization]:
        """Localize every frame of ``seq`` (features extracted, optionally cached)."""
        from topomap.features import extract_features

        feats = extract_features(seq, self.feature_config, cache_dir=cache_dir, quiet=quiet)
        return self.localize_features(feats, quiet=quiet)
