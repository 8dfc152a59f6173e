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

Defaults: feature voting searches exactly (the reference method), BoW voting approximately
(see :class:`RegionBowLocalizer`). Indexes are built on first use (or by ``build_index``),
so fitting vocabularies during a map build costs no index.
"""

from __future__ import annotations

import itertools
import os
import warnings
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from scipy import sparse
from threadpoolctl import threadpool_limits

from topomap.errors import InputError, TopomapWarning
from topomap.io.checks import Shaped, check_shape
from topomap.progress import progress
from topomap.types import FeatureSet, Sequence, TopoMap
from topomap.vocabulary import _cluster_centres

__all__ = [
    "FeatureVotingLocalizer",
    "Localization",
    "LocalizationScore",
    "RegionBowLocalizer",
    "localization_accuracy",
    "regions_to_places",
    "warn_size_mismatch",
]

# what RegionBowLocalizer.to_arrays stores (a map keeps them as rv_<name>)
_RV_ARRAYS = ("words", "word_regions", "region_ids", "region_sizes", "binary")

_SEARCHES = ("exact", "approx")
# Elements of one distance block (rows x columns): ~2 MB of uint64 temporaries, inside L2.
_BLOCK = 1 << 18
# Query descriptors searched together by localize_many (bounds memory, amortises overheads).
_BATCH = 8192
# Per-region vocabularies (see RegionBowLocalizer): regions are cut into leaves of at most
# _LEAF descriptors (_BRANCHING children per tree node), with >= _MIN_LEAF_WORDS words each.
_LEAF = 256
_BRANCHING = 16
_MIN_LEAF_WORDS = 16
_SPLIT_SAMPLE = 32
_SPLIT_ITER = 4
# Elements of one padded (groups x rows x centres) distance array in grouped k-means.
_GROUP_BATCH = 1 << 18
# Padded (groups x rows) elements seeded together by k-means++: its steps touch one distance
# per row, so batches of _GROUP_BATCH / k would leave numpy's per-call overhead dominant
_SEED_BATCH = 1 << 16

_Loc = TypeVar("_Loc", bound="_VotingLocalizer")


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
    # small sets: one (n, n) matrix of sampling weights (<= 8 MB) turns each of the k
    # sequential steps into a few cheap vector operations
    table = n <= 1024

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
    data: np.ndarray,
    labels: np.ndarray,
    centres: np.ndarray,
    binary: bool,
    values: np.ndarray | None = None,
) -> np.ndarray:
    """New centres: means (float) or bitwise majorities (binary); empty clusters keep theirs.

    ``values``: float rows as float64 (what the means sum), when the caller already has them.
    """
    new = centres.copy()  # empty clusters keep their centre
    if binary:
        # majority as DBoW2 (a bit is set when at least half of the members have it), by the
        # vocabulary tree's byte-lane sums: ~10 % of a region vocabulary's fit saved over
        # summing unpacked bits
        present, major = _cluster_centres(_to_words(data), np.arange(len(labels)), labels, True)
        new[present] = major.view(np.uint8)[:, : data.shape[1]]
        return new
    k = len(centres)
    n = len(labels)
    if values is None:
        values = data.astype(np.float64)
    counts = np.bincount(labels, minlength=k)
    present = counts > 0
    # one-hot sparse product (built as the (n, k) CSR transposed: no sort, no conversion):
    # ~4x faster than sorting + np.add.reduceat on the values
    onehot = sparse.csr_matrix((np.ones(n, values.dtype), labels, np.arange(n + 1)), shape=(n, k)).T
    sums = np.asarray(onehot @ values)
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


def _allocate(total: int, sizes: np.ndarray) -> np.ndarray:
    """Split ``total`` words over cells of ``sizes`` rows: proportional, 1 <= k_c <= n_c.

    Largest remainders first (ties: the first cell); needs ``len(sizes) <= total <= sum``.
    """
    share = total * sizes / sizes.sum()
    k = np.clip(np.floor(share).astype(np.int64), 1, sizes)
    # cells the clip raised to 1 already got their share rounded up
    rest = np.where(k > np.floor(share), -1.0, share - np.floor(share))
    while k.sum() < total:  # largest remainders first, only where a cell has room
        room = np.flatnonzero(k < sizes)
        top = room[np.argsort(-rest[room], kind="stable")][: total - int(k.sum())]
        k[top] += 1
        rest[top] = -1.0
    while k.sum() > total:  # the clip to >= 1 overshot: take from the largest excesses
        can = np.flatnonzero(k > 1)
        top = can[np.argsort(share[can] - k[can], kind="stable")][: int(k.sum()) - total]
        k[top] -= 1
    return k


def _n_words(alpha: float, n: int) -> int:
    """``k_r = max(1, round(alpha * N_r))``, halves rounded up (not to even)."""
    return max(1, int(np.floor(alpha * n + 0.5)))


def _group_distances(x: np.ndarray, c: np.ndarray, binary: bool) -> np.ndarray:
    """(L, n, k) distances between the rows and the centres of L groups at once.

    ``x``: (L, n, W) uint64 words or (L, n, D) float32; ``c`` likewise (L, k, .). Hamming
    as int32, or squared L2 minus ``|x|^2`` (a per-row constant) as float32.
    """
    if binary:
        acc = np.bitwise_count(x[:, :, None, 0] ^ c[:, None, :, 0]).astype(np.int32)
        for j in range(1, x.shape[2]):
            acc += np.bitwise_count(x[:, :, None, j] ^ c[:, None, :, j])
        return acc
    sq = np.einsum("lkd,lkd->lk", c, c)
    if c.shape[1] == 1:
        # one centre per group (k-means++ steps): OpenBLAS's threaded GEMM with k = 1 costs
        # milliseconds per call on a busy machine, numpy's own loop microseconds
        prod = np.einsum("lnd,lkd->lnk", x, c)
    else:
        prod = np.matmul(x, c.transpose(0, 2, 1))
    return sq[:, None, :] - 2.0 * prod


def _size_batches(n: np.ndarray, k: np.ndarray, budget: int = _GROUP_BATCH) -> list[np.ndarray]:
    """Groups (``n`` rows, ``k`` centres each) in batches of similar sizes.

    Groups are taken by increasing size and a batch closes before its padded distance
    array (groups x max n x max k) would pass ``budget`` elements: little padding, and
    temporaries that stay in cache.
    """
    order = np.argsort(n, kind="stable")
    out = []
    first = 0
    while first < len(order):
        last, n_max, k_max = first + 1, n[order[first]], k[order[first]]
        while last < len(order):
            n2, k2 = max(n_max, n[order[last]]), max(k_max, k[order[last]])
            if (last - first + 1) * n2 * k2 > budget:
                break
            n_max, k_max, last = n2, k2, last + 1
        out.append(order[first:last])
        first = last
    return out


def _padded(groups: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(L, max n) row indices of the groups (0 in the padding) and the mask of real rows."""
    sizes = np.array([len(g) for g in groups])
    valid = np.arange(sizes.max())[None, :] < sizes[:, None]
    pos = np.zeros(valid.shape, np.int64)
    pos[valid] = np.concatenate(groups)
    return pos, valid


def _padded_centres(
    centres: np.ndarray, ks: np.ndarray, binary: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Prepared (L, max k, .) centres of L groups and the (L, 1, max k) padding penalty.

    ``centres`` (sum ks, D) in group order; the penalty (0 or far beyond any distance)
    keeps padding centres from ever being nearest.
    """
    cvalid = np.arange(ks.max())[None, :] < ks[:, None]
    prepared = _prep_queries(centres, binary)
    c = np.zeros((len(ks), cvalid.shape[1], prepared.shape[1]), prepared.dtype)
    c[cvalid] = prepared
    if binary:
        penalty = np.where(cvalid, 0, 1 << 20).astype(np.int32)
    else:
        penalty = np.where(cvalid, 0.0, np.inf).astype(np.float32)
    return c, penalty[:, None, :]


def _grouped_nearest(
    q: np.ndarray, groups: list[np.ndarray], centres: np.ndarray, ks: np.ndarray, binary: bool
) -> list[np.ndarray]:
    """For every group of rows (of prepared ``q``), each row's nearest of the group's centres.

    ``centres`` (sum ks, D) hold ``ks[g]`` centres per group, in group order. Returns, per
    group, indices into its own centres (lowest on ties).
    """
    starts = np.r_[0, np.cumsum(ks)]
    # groups too big for one batch are cut into pieces that share the group's centres
    piece_group, piece_rows = [], []
    for g, rows in enumerate(groups):
        step = max(1, _GROUP_BATCH // int(ks[g]))
        for a in range(0, len(rows), step):
            piece_group.append(g)
            piece_rows.append(rows[a : a + step])
    pg = np.array(piece_group)
    labels: list[np.ndarray] = [np.empty(0, np.int64)] * len(piece_rows)
    for batch in _size_batches(np.array([len(r) for r in piece_rows]), ks[pg]):
        members = pg[batch]
        cidx = np.concatenate([np.arange(starts[g], starts[g + 1]) for g in members])
        c, penalty = _padded_centres(centres[cidx], ks[members], binary)
        pos, _ = _padded([piece_rows[i] for i in batch])
        lab = (_group_distances(q[pos], c, binary) + penalty).argmin(axis=2)
        for j, i in enumerate(batch):
            labels[i] = lab[j, : len(piece_rows[i])]
    out: list[list[np.ndarray]] = [[] for _ in groups]
    for g, lab in zip(piece_group, labels, strict=True):
        out[g].append(lab)
    return [np.concatenate(parts) for parts in out]


def _grouped_plusplus(
    x: np.ndarray, valid: np.ndarray, ks: np.ndarray, binary: bool, rng: np.random.Generator
) -> np.ndarray:
    """k-means++ seeding in L groups at once: (L, max k) row indices, -1 past each k.

    ``x`` (L, n, .) prepared rows, ``valid`` (L, n) marks real rows (the rest is padding),
    ``ks`` (L,) seeds wanted per group (<= its rows). Step j draws the j-th seed of every
    group, with probability D^2 as :func:`_plusplus`.
    """
    n_groups, n = valid.shape
    gid = np.arange(n_groups)
    chosen = np.full((n_groups, int(ks.max())), -1, np.int64)
    dmin = np.where(valid, np.inf, 0.0)
    i = np.minimum((rng.random(n_groups) * valid.sum(axis=1)).astype(np.int64), n - 1)
    for j in range(chosen.shape[1]):
        chosen[:, j] = np.where(j < ks, i, -1)
        if j == chosen.shape[1] - 1:
            break
        d = _group_distances(x, x[gid, i][:, None], binary)[:, :, 0].astype(np.float64)
        if binary:
            d *= d
        else:  # true squared L2: add back |x|^2
            d = np.maximum(d + np.einsum("lnd,lnd->ln", x, x), 0.0)
        # groups that already have all their seeds keep drawing: harmless, never recorded
        np.minimum(dmin, d, out=dmin)
        dmin[gid, i] = 0.0  # round-off in the L2 trick must not leave a chosen row drawable
        cum = np.cumsum(dmin, axis=1)
        empty = cum[:, -1] <= 0
        if empty.any():  # only duplicates of chosen rows left: any unchosen row, uniformly
            taken = ~valid[empty]
            taken[np.arange(len(taken))[:, None], np.maximum(chosen[empty, : j + 1], 0)] = True
            cum[empty] = np.cumsum(~taken, axis=1)
        u = rng.random(n_groups) * cum[:, -1]
        i = (cum <= u[:, None]).sum(axis=1)
        # u rounded up to the total: the last drawable row (none: the group is complete)
        for g in np.flatnonzero(i >= n):
            drawable = np.flatnonzero(np.diff(cum[g], prepend=0.0) > 0)
            i[g] = drawable[-1] if len(drawable) else 0
    return chosen


def _grouped_kmeans(
    data: np.ndarray,
    groups: list[np.ndarray],
    ks: np.ndarray,
    binary: bool,
    rng: np.random.Generator,
    n_iter: int,
    *,
    plusplus: bool,
) -> np.ndarray:
    """``ks[g]`` centres for every group of rows of ``data``, concatenated in group order.

    Like :func:`_kmeans` in each group (k-means++ or distinct random rows as start, at most
    ``n_iter`` Lloyd steps, stopping once the batch is stable), but groups of similar sizes
    are padded into one (L, n, .) array, so seeding and every Lloyd step are a few
    whole-array operations instead of thousands of small k-means.
    """
    q = _prep_queries(data, binary)
    sizes = np.array([len(g) for g in groups])
    # seeds first, in batches of their own (see _SEED_BATCH): rows of data, per group
    seeds: list[np.ndarray] = [np.empty(0, np.int64)] * len(groups)
    for batch in _size_batches(sizes, np.ones_like(ks), _SEED_BATCH):
        kb = ks[batch]
        pos, valid = _padded([groups[i] for i in batch])
        if plusplus:
            picked = _grouped_plusplus(q[pos], valid, kb, binary, rng)
        else:  # distinct random rows: the first k of a random order of each group's rows
            keys = np.where(valid, rng.random(valid.shape), np.inf)
            picked = np.argsort(keys, axis=1)[:, : int(kb.max())]
        for j, g in enumerate(batch):
            seeds[g] = pos[j, picked[j, : kb[j]]]
    out: list[np.ndarray] = [np.empty((0, data.shape[1]), data.dtype)] * len(groups)
    for batch in _size_batches(sizes, ks):
        kb = ks[batch]
        pos, valid = _padded([groups[i] for i in batch])
        x = q[pos]
        centres = data[np.concatenate([seeds[g] for g in batch])]
        rows = data[pos[valid]]
        values = None if binary else rows.astype(np.float64)
        offsets = np.r_[0, np.cumsum(kb)[:-1]]
        labels = None
        for _ in range(n_iter):
            c, penalty = _padded_centres(centres, kb, binary)
            nearest = (_group_distances(x, c, binary) + penalty).argmin(axis=2)
            new = (nearest + offsets[:, None])[valid]
            if labels is not None and np.array_equal(new, labels):
                break
            labels = new
            centres = _centre_update(rows, labels, centres, binary, values)
        for i, c in zip(batch, np.split(centres, np.cumsum(kb)[:-1]), strict=True):
            out[i] = c
    return np.concatenate(out)


def _partition(
    data: np.ndarray, binary: bool, rng: np.random.Generator, leaf: int
) -> list[np.ndarray]:
    """Cut rows into leaves of at most ``leaf`` rows by hierarchical k-means.

    A node of n rows gets ``min(_BRANCHING, ceil(n / leaf))`` children, whose centres are
    trained on a sample of _SPLIT_SAMPLE rows per child (k-means++, _SPLIT_ITER steps)
    before all n rows are assigned; children above ``leaf`` are split again. All nodes of a
    level are split together (:func:`_grouped_kmeans`, :func:`_grouped_nearest`). A split
    that fails (duplicates) halves the node by row order, so the recursion always ends.
    """
    q = _prep_queries(data, binary)
    out: list[np.ndarray] = []
    level = [np.arange(len(data))]
    while level:
        out += [idx for idx in level if len(idx) <= leaf]
        big = [idx for idx in level if len(idx) > leaf]
        if not big:
            break
        bs = np.array([min(_BRANCHING, -(-len(idx) // leaf)) for idx in big])
        samples = [
            idx[np.sort(rng.choice(len(idx), min(len(idx), _SPLIT_SAMPLE * b), replace=False))]
            for idx, b in zip(big, bs, strict=True)
        ]
        centres = _grouped_kmeans(data, samples, bs, binary, rng, _SPLIT_ITER, plusplus=True)
        level = []
        for idx, b, lab in zip(big, bs, _grouped_nearest(q, big, centres, bs, binary), strict=True):
            order = np.argsort(lab, kind="stable")
            bounds = np.searchsorted(lab[order], np.arange(b + 1))
            parts = [idx[order[s:e]] for s, e in itertools.pairwise(bounds) if e > s]
            if len(parts) == 1:
                parts = [idx[: len(idx) // 2], idx[len(idx) // 2 :]]
            level += parts
    return out


def _partition_along(paths: np.ndarray, leaf: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Cut rows into leaves of at most ``leaf`` rows along a given hierarchy.

    ``paths`` (n, L): every row's node at each level of a tree (e.g.
    :meth:`topomap.vocabulary.VocabularyTree.ancestors` of its words). Rows sharing a node
    stay together while they fit in ``leaf``; a node with more rows is cut by the next level,
    and its children that fit are packed into leaves of up to ``leaf`` rows (consecutive
    siblings, so leaves are not needlessly small). Returns the leaves (row indices, coarsest
    first, siblings in node order) and the groups still above ``leaf`` at the last level
    (many rows in one word), for :func:`_partition`.
    """
    n = len(paths)
    leaves: list[np.ndarray] = []
    rows = np.arange(n)
    group = np.zeros(n, np.int64)  # group of each open row, within the open rows
    parent = np.zeros(1, np.int64)  # open group of the previous level each group comes from
    for level in range(paths.shape[1] + 1):
        order = np.argsort(group, kind="stable")
        rows, group = rows[order], group[order]
        sizes = np.bincount(group)
        starts = np.r_[0, np.cumsum(sizes)]
        small = sizes <= leaf
        run: list[np.ndarray] = []
        filled = 0
        prev: int | np.intp = -1
        for g in np.flatnonzero(small):  # greedy packing of consecutive small siblings
            if run and (parent[g] != parent[prev] or filled + sizes[g] > leaf):
                leaves.append(np.concatenate(run))
                run, filled = [], 0
            run.append(rows[starts[g] : starts[g + 1]])
            filled += int(sizes[g])
            prev = g
        if run:
            leaves.append(np.concatenate(run))
        keep = ~small[group]
        rows, group = rows[keep], group[keep]
        if len(rows) == 0 or level == paths.shape[1]:
            break
        # next level: (open group, node) pairs, numbered in sorted order
        node = paths[rows, level].astype(np.int64)
        span = int(node.max()) + 1
        keys, group = np.unique(group * span + node, return_inverse=True)
        parent = keys // span
    big = [rows[group == g] for g in np.unique(group)] if len(rows) else []
    return leaves, big


def _region_vocabulary(
    data: np.ndarray,
    k: int,
    alpha: float,
    binary: bool,
    rng: np.random.Generator,
    n_iter: int,
    paths: np.ndarray | None = None,
) -> np.ndarray:
    """``k`` words for one region's descriptors (see RegionBowLocalizer for the method)."""
    n = len(data)
    if k >= n:
        return data.copy()
    # leaves small enough for cheap k-means, large enough for _MIN_LEAF_WORDS words each
    leaf = max(_LEAF, int(np.ceil(_MIN_LEAF_WORDS / alpha)))
    if n <= leaf:
        leaves = [np.arange(n)]
    elif paths is not None:
        leaves, big = _partition_along(paths, leaf)
        for rows in big:
            leaves += [rows[i] for i in _partition(data[rows], binary, rng, leaf)]
    else:
        leaves = _partition(data, binary, rng, leaf)
    if len(leaves) > k:  # fewer words than leaves (tiny alpha): one k-means over the region
        leaves = [np.arange(n)]
    alloc = _allocate(k, np.array([len(c) for c in leaves]))
    return _grouped_kmeans(data, leaves, alloc, binary, rng, n_iter, plusplus=True)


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
    _rows: np.ndarray | None  # the rows to index, until the index is built
    _built: _ExactIndex | _IVFIndex | None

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
        # the index is built on first use: a map build only stores the vocabularies
        self._rows, self._built = rows, None

    @property
    def _index(self) -> _ExactIndex | _IVFIndex:
        if self._built is None:
            assert self._rows is not None
            self._built = _make_index(
                self._rows, self.binary_, self.search, int(self.n_probe), self.seed
            )
            self._rows = None
        return self._built

    def build_index(self: _Loc) -> _Loc:
        """Build the search index now (else the first query does); returns ``self``.

        Useful before timing queries, or to keep the first streamed frame fast.
        """
        self._check_fitted()
        _ = self._index
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "_built"):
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


def _check_paths(paths: np.ndarray, m: int) -> np.ndarray:
    """Validate tree paths for m descriptors: (m, L) integers >= 0, as int64."""
    p = np.asarray(paths)
    if p.ndim != 2 or len(p) != m:
        raise InputError(None, f"paths must be (M, L) for {m} descriptors, got shape {p.shape}")
    if p.dtype.kind not in "iu":
        raise InputError(None, f"paths must be integer node ids, got {p.dtype}")
    if p.size and int(p.min()) < 0:
        raise InputError(None, "paths must hold node ids >= 0")
    return p.astype(np.int64, copy=False)


def _region_order(regions: np.ndarray) -> np.ndarray:
    # rows ordered by region: nearest-neighbour ties (lowest row) then go to the lowest region
    return np.argsort(regions, kind="stable")


def _sorted_by_region(
    descriptors: np.ndarray, regions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    order = _region_order(regions)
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
    (``N_r * k_r`` distances per iteration, 45 billion for a 385k-descriptor region) is out
    of reach. Regions are therefore cut into leaves of at most 256 descriptors by a
    hierarchical k-means (16 children per node, trained on samples), and k-means runs inside
    every leaf with the region's words shared out in proportion to leaf sizes (exactly
    ``k_r`` in total). Leaves of similar sizes are padded into one array, so seeding and
    Lloyd steps run for thousands of leaves at once (a k-means++ step touches one distance
    per row, so seeding batches hold k times more leaves than Lloyd batches), and regions
    are fitted in ``workers`` threads (two threads: 0.64 of one thread's time). 3000-frame
    synthetic ORB map (886k descriptors, 266k words), one thread: 2.6-2.8 s CPU (4.2-5.6 s
    in the same run before the seeding batches, byte-lane majorities and the single Lloyd
    step; this machine is noisy); 34 s for the previous flat cells of 512-1024 descriptors
    trained on all rows, whose words sat ~8% closer to the descriptors (mean Hamming
    distance to the nearest word 18.8 vs 20.3 bits; SIFT on the same map: 25 s vs 6 s, 6%
    closer) at the same localization accuracy on the synthetic world (ORB and SIFT) and on
    ``bow_bench`` (``benchmarks/bench_localize*.py``).

    One Lloyd step after the k-means++ seeds by default: with clusters of ~3 descriptors
    the seeds nearly are the answer. On the 1600-frame map below, a second step doubles the
    fit (1.5 -> 2.9 s CPU) and raises the share of query descriptors voting as their exact
    nearest map descriptor by 0.1 / 0.3 points only (78.2 / 74.6 % -> 78.3 / 74.9 %); on
    Corridor (111 queries, 4 vocabulary seeds) it lands 80.4 instead of 78.8 % of queries in
    a region holding a true ref frame (exact word search: 81.1 vs 80.6 %), inside the
    spread between seeds (76.6-81.1 %). 3 or 10 steps lowered the mean distance to the
    nearest word by 0.2-0.3 %.

    Given ``paths`` (a map build passes its vocabulary tree's, ``VocabularyTree.ancestors``),
    the leaves are cut along that tree instead, which costs nothing: a node's rows stay
    together while they fit in a leaf, small sibling nodes are packed together, and only
    words holding more than a leaf of one region's rows are split by k-means. On the
    3000-frame map's 7 regions, best of three single-thread fits (two Lloyd steps): 3.8 s
    instead of 5.7 s. 1600-frame map, 400 sunny / night queries: 78.5 / 74.9 % of query
    descriptors vote for the region of their exact nearest map descriptor (own partition:
    79.0 / 75.0 %), the same % correct by place (93.5 / 93.0 with exact search).

    The default search is the approximate index (module docstring) over the words: exact
    search compares with 30% as many rows as feature voting, so it is at most ~3.3x faster
    than exact feature voting; the index made BoW voting 50-90x faster with 99.5% of its
    accuracy on the 3000-frame synthetic map, and 70x faster at equal accuracy on
    ``bow_bench`` (``benchmarks/bench_localize*.py``).

    Parameters
    ----------
    alpha : float
        Words per region descriptor, in (0, 1] (paper: 0.3).
    min_confidence : float
        Frames whose best vote share is below this are flagged unknown.
    seed : int
        Seeds the vocabularies (and the approximate index).
    n_iter : int
        Maximum Lloyd iterations per vocabulary (default 1, see above).
    search : {"exact", "approx"}
        How the nearest word is found (module docstring); default approx.
    n_probe : int
        Cells scanned per query descriptor with ``search="approx"``. Corridor (6k words in
        78 cells): 8 lost 4.5 points against exact search, 16 none.
    workers : int or None
        Threads fitting regions (default: CPU count); the words do not depend on it.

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
        n_iter: int = 1,
        search: str = "approx",
        n_probe: int = 16,
        workers: int | None = None,
    ) -> None:
        self.alpha = alpha
        self.min_confidence = min_confidence
        self.seed = seed
        self.n_iter = n_iter
        self.search = search
        self.n_probe = n_probe
        self.workers = workers

    def _check_bow_params(self) -> None:
        self._check_params()
        if not 0.0 < self.alpha <= 1.0:
            raise InputError(None, f"alpha must be in (0, 1], got {self.alpha}")
        if int(self.n_iter) < 1:
            raise InputError(None, f"n_iter must be >= 1, got {self.n_iter}")

    def fit(
        self,
        descriptors: np.ndarray,
        regions: np.ndarray,
        binary: bool,
        *,
        paths: np.ndarray | None = None,
        quiet: bool = True,
    ) -> RegionBowLocalizer:
        """Build one vocabulary per region.

        Parameters
        ----------
        descriptors : (M, D) uint8 packed bits (binary) or float
        regions : (M,) int
            Region id of every descriptor (>= 0, need not be contiguous).
        binary : bool
            k-majority / Hamming (True) or k-means / L2 (False).
        paths : (M, L) int, optional
            Every descriptor's node at each level of a tree already trained on them, e.g.
            ``VocabularyTree.ancestors(voc.words(descriptors))``: regions are cut into
            leaves along it instead of by their own hierarchical k-means (class Notes).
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
        order = _region_order(r)
        rows, row_regions = d[order], r[order]
        row_paths = None if paths is None else _check_paths(paths, len(d))[order]
        ids, sizes = np.unique(row_regions, return_counts=True)
        starts = np.r_[0, np.cumsum(sizes)]
        # one independent stream per region: a region's words do not depend on the others
        rngs = np.random.default_rng(self.seed).spawn(len(ids))

        def one(i: int) -> np.ndarray:
            return _region_vocabulary(
                rows[starts[i] : starts[i + 1]],
                _n_words(self.alpha, int(sizes[i])),
                float(self.alpha),
                bool(binary),
                rngs[i],
                int(self.n_iter),
                None if row_paths is None else row_paths[starts[i] : starts[i + 1]],
            )

        # regions in threads (numpy releases the GIL in its loops), the largest first; each
        # region has its own random stream, so the words do not depend on the scheduling
        workers = max(1, min(int(self.workers or os.cpu_count() or 1), len(ids)))
        order = np.argsort(-sizes, kind="stable").tolist()
        words: list[np.ndarray] = [np.empty(0)] * len(ids)
        # float k-means runs thousands of small GEMMs: a threaded BLAS spends far longer
        # waking its threads than computing (measured up to 100x slower on a busy machine);
        # scikit-learn's KMeans limits BLAS the same way
        with ThreadPoolExecutor(max_workers=workers) as pool, threadpool_limits(1, "blas"):
            done = pool.map(one, order) if workers > 1 else map(one, order)
            bar = progress(
                zip(order, done, strict=True),
                desc="region vocabularies",
                total=len(ids),
                quiet=quiet,
            )
            for i, w in bar:
                words[i] = w
        owners = [np.full(len(w), r, np.int64) for w, r in zip(words, ids, strict=True)]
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

    @staticmethod
    def check_layout(arrays: Mapping[str, Shaped]) -> None:
        """Refuse :meth:`to_arrays` output whose names, shapes or dtypes are wrong.

        ``arrays`` may hold arrays or :class:`~topomap.io.bundle.ArrayHeader` objects (a map
        file's headers, checked before its data is read).

        Raises
        ------
        InputError
            Naming the first problem.
        """
        missing = [k for k in _RV_ARRAYS if k not in arrays]
        if missing:
            raise InputError(
                None, f"no per-region vocabularies stored (missing {', '.join(missing)})"
            )
        extra = sorted(set(arrays) - set(_RV_ARRAYS))
        try:
            if extra:
                raise InputError(None, f"unknown arrays {extra[:4]}")
            words = arrays["words"]
            if np.dtype(words.dtype) not in (np.uint8, np.float32):
                raise InputError(None, f"words dtype {words.dtype} (uint8 or float32)")
            if len(words.shape) != 2 or words.shape[0] == 0 or words.shape[1] == 0:
                raise InputError(None, f"words must be (K, D) with K, D > 0, got {words.shape}")
            check_shape(arrays["word_regions"], "word_regions", "int", (words.shape[0],))
            check_shape(arrays["region_ids"], "region_ids", "int", (None,))
            check_shape(arrays["region_sizes"], "region_sizes", "int", arrays["region_ids"].shape)
            check_shape(arrays["binary"], "binary", "bool")
            if tuple(arrays["binary"].shape) not in ((), (1,)):  # files hold (1,)
                raise InputError(None, f"binary must be one value, got {arrays['binary'].shape}")
        except InputError as exc:
            raise InputError(None, f"bad per-region vocabularies: {exc.problem}") from None

    @staticmethod
    def check_arrays(arrays: Mapping[str, np.ndarray]) -> None:
        """Refuse :meth:`to_arrays` output that is not one fitted localizer's.

        Beyond :meth:`check_layout`: ``binary`` matches the words' dtype, words are grouped by
        region (``word_regions`` sorted), ``region_ids`` are the distinct ``word_regions``
        (all ``>= 0``), every region has ``1 <= words <= region_sizes`` descriptors, float
        words are finite.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.random.default_rng(0).normal(size=(40, 8)).astype(np.float32)
        >>> arrays = RegionBowLocalizer().fit(x, np.repeat([2, 7], 20), binary=False).to_arrays()
        >>> RegionBowLocalizer.check_arrays(arrays)
        >>> arrays["region_sizes"][:] = 0
        >>> try:
        ...     RegionBowLocalizer.check_arrays(arrays)
        ... except InputError as e:
        ...     print(e)
        bad per-region vocabularies: a region has more words than descriptors
        """
        RegionBowLocalizer.check_layout(arrays)
        words = np.asarray(arrays["words"])
        owners = np.asarray(arrays["word_regions"])
        ids = np.asarray(arrays["region_ids"])
        sizes = np.asarray(arrays["region_sizes"])
        binary = bool(np.asarray(arrays["binary"]))
        problems = []
        if binary != (words.dtype == np.uint8):
            problems.append(f"words dtype {words.dtype} does not match binary={binary}")
        if not binary and not (np.isfinite(words.min()) and np.isfinite(words.max())):
            problems.append("words contain NaN or infinite values")
        if len(owners) and (owners[1:] < owners[:-1]).any():
            problems.append("word_regions must be sorted (words grouped by region)")
        elif not np.array_equal(np.unique(owners), ids):
            problems.append("region_ids do not match word_regions")
        elif len(ids) and int(ids[0]) < 0:
            problems.append("region ids must be >= 0")
        elif (np.diff(np.r_[np.searchsorted(owners, ids), len(owners)]) > sizes).any():
            problems.append("a region has more words than descriptors")
        if problems:
            raise InputError(None, "bad per-region vocabularies: " + "; ".join(problems))

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], **params: Any) -> RegionBowLocalizer:
        """A fitted localizer from :meth:`to_arrays` output; ``params`` go to ``__init__``.

        Raises
        ------
        InputError
            When arrays are missing or inconsistent (e.g. a map stored without
            per-region vocabularies; :meth:`check_arrays` lists the checks).
        """
        cls.check_layout(arrays)
        self = cls(**params)
        self._check_bow_params()
        cls.check_arrays(arrays)
        words = np.asarray(arrays["words"])
        self.words_ = words.copy()
        self.word_regions_ = np.asarray(arrays["word_regions"]).astype(np.int64)
        self.region_sizes_ = np.asarray(arrays["region_sizes"]).astype(np.int64)
        self._build(self.words_, self.word_regions_, bool(np.asarray(arrays["binary"])))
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


def warn_size_mismatch(
    map_size: tuple[int, int] | None, query_sizes: np.ndarray | None, where: str | None = None
) -> bool:
    """Warn when query frames of ``query_sizes`` ((N, 2) width, height) differ from ``map_size``.

    Returns whether it warned; nothing is known (no warning) when either is None.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     warn_size_mismatch((320, 240), np.array([[160, 120], [320, 240]]), "q")
    True
    >>> str(caught[0].message).split(";")[0]
    "q: 1 of 2 query frames are not 320 x 240 like the map's (e.g. 160 x 120)"
    """
    if map_size is None or query_sizes is None or len(query_sizes) == 0:
        return False
    sizes = np.asarray(query_sizes).reshape(-1, 2)
    off = np.flatnonzero(np.any(sizes != np.asarray(map_size), axis=1))
    if not off.size:
        return False
    w, h = (int(v) for v in sizes[off[0]])
    prefix = f"{where}: " if where else ""
    warnings.warn(
        f"{prefix}{off.size} of {len(sizes)} query frames are not {map_size[0]} x {map_size[1]} "
        f"like the map's (e.g. {w} x {h}); localization is less accurate across image sizes",
        TopomapWarning,
        stacklevel=3,
    )
    return True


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
    search : {"exact", "approx"} or None
        Exact brute force or the inverted-file approximate index; None: each method's
        default (exact for feature voting, approx for BoW voting).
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
    >>> bool(loc.region == topo.regions[10])
    True
    """

    def __init__(
        self,
        topo: TopoMap,
        *,
        method: str = "feature",
        search: str | None = None,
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
                search=search or "exact", ratio=ratio, min_confidence=min_confidence, seed=seed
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
                search=search or "approx",
            )
        else:
            raise InputError(None, f"method must be 'feature' or 'bow', got {method!r}")
        self.search = self._localizer.search
        # built now, not by the first frame: streamed frames all take the same time
        self._localizer.build_index()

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
        """Localize every frame of ``seq`` (features extracted, optionally cached).

        Warns (:class:`~topomap.errors.TopomapWarning`) when the query frames are not the
        size of the map's: local features depend on scale, and such queries localize worse.
        """
        from topomap.features import extract_features

        feats = extract_features(seq, self.feature_config, cache_dir=cache_dir, quiet=quiet)
        warn_size_mismatch(self.topo.image_size, feats.image_sizes, seq.source or None)
        return self.localize_features(feats, quiet=quiet)
