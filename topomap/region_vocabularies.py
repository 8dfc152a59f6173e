"""Per-region vocabularies: a small bag of words for every region of a map (METHODS.md §8).

A build stage after the regions are known (:func:`fit_region_vocabularies`); the BoW voting
localizer (:class:`topomap.localize.RegionBowLocalizer`) only reads its output. Each region
r gets ``k_r = max(1, round(alpha * N_r))`` words (``N_r``: descriptors in region r):
k-means in L2 for float descriptors, k-majority in Hamming space (centres are bitwise
majorities, ties set the bit as DBoW2 does) for binary ones; k-means++ seeding, at most
``n_iter`` Lloyd iterations, stopping once assignments are stable (Balaska et al. 2020 §3.2:
``alpha = 0.3``).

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

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> x = rng.normal(size=(40, 8)).astype(np.float32)
>>> rv = fit_region_vocabularies(x, np.repeat([2, 7], 20), False, alpha=0.25)
>>> rv.words.shape, rv.region_ids.tolist(), np.bincount(rv.word_regions).tolist()[2::5]
((10, 8), [2, 7], [5, 5])
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from topomap.engine import Engine, LocalEngine
from topomap.errors import InputError
from topomap.io.checks import Shaped, check_shape
from topomap.kernels.kmeans import grouped_kmeans, grouped_nearest
from topomap.kernels.nn import prep_queries

__all__ = [
    "RegionVocabularies",
    "allocate",
    "check_paths",
    "check_region_rows",
    "fit_region_vocabularies",
    "partition",
    "partition_along",
    "region_order",
    "region_vocabulary",
    "sorted_by_region",
    "word_count",
]

# what RegionVocabularies.to_arrays gives: its parameters (meta) and its arrays
META_KEYS = ("binary",)
ARRAY_NAMES = ("words", "word_regions", "region_ids", "region_sizes")
# Regions are cut into leaves of at most _LEAF descriptors (_BRANCHING children per tree
# node), with >= _MIN_LEAF_WORDS words each.
_LEAF = 256
_BRANCHING = 16
_MIN_LEAF_WORDS = 16
_SPLIT_SAMPLE = 32
_SPLIT_ITER = 4


@dataclass(frozen=True)
class RegionVocabularies:
    """The words of every region of a map.

    Saved as every fitted object is (docs/ARCHITECTURE.md, "Saved state"): :meth:`to_arrays`
    gives ``(meta, arrays)``, a JSON-ready dictionary and plain arrays, :meth:`from_arrays`
    checks and restores them; only :mod:`topomap.io` turns them into bytes.

    Attributes
    ----------
    words : (K, D) uint8 (packed bits) or float32
        All regions' words, grouped by region (ascending id).
    word_regions : (K,) int64
        Region id owning each word (sorted).
    region_ids : (R,) int64
        The distinct region ids.
    region_sizes : (R,) int64
        ``N_r``, map descriptors per region.
    binary : bool
        Hamming (packed bits) or L2 words.

    Examples
    --------
    >>> import json
    >>> import numpy as np
    >>> rv = RegionVocabularies(np.array([[1], [2], [3]], np.uint8), np.array([0, 0, 4]),
    ...                         np.array([0, 4]), np.array([6, 1]), True)
    >>> meta, arrays = rv.to_arrays()
    >>> meta, sorted(arrays)
    ({'binary': True}, ['region_ids', 'region_sizes', 'word_regions', 'words'])
    >>> back = RegionVocabularies.from_arrays(json.loads(json.dumps(meta)), arrays)
    >>> back.binary, back.words.ravel().tolist(), back.word_regions.tolist()
    (True, [1, 2, 3], [0, 0, 4])
    """

    words: np.ndarray
    word_regions: np.ndarray
    region_ids: np.ndarray
    region_sizes: np.ndarray
    binary: bool

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The vocabularies as JSON-ready ``meta`` and plain arrays (no pickle).

        ``meta``: ``{"binary": bool}``. Arrays (copies): ``words`` (K, D), ``word_regions``
        (K,) int64, ``region_ids`` (R,) int64, ``region_sizes`` (R,) int64.
        """
        meta: dict[str, Any] = {"binary": bool(self.binary)}
        arrays = {
            "words": self.words.copy(),
            "word_regions": self.word_regions.copy(),
            "region_ids": self.region_ids.copy(),
            "region_sizes": self.region_sizes.copy(),
        }
        return meta, arrays

    @classmethod
    def from_arrays(
        cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]
    ) -> RegionVocabularies:
        """Vocabularies from :meth:`to_arrays` output, after :meth:`check_arrays`.

        The arrays are used as given (ids as int64), not copied.

        Raises
        ------
        InputError
            When ``meta`` or the arrays are missing or inconsistent.
        """
        cls.check_arrays(meta, arrays)
        return cls(
            words=np.asarray(arrays["words"]),
            word_regions=np.asarray(arrays["word_regions"]).astype(np.int64, copy=False),
            region_ids=np.asarray(arrays["region_ids"]).astype(np.int64, copy=False),
            region_sizes=np.asarray(arrays["region_sizes"]).astype(np.int64, copy=False),
            binary=bool(meta["binary"]),
        )

    @staticmethod
    def check_layout(arrays: Mapping[str, Shaped]) -> None:
        """Refuse :meth:`to_arrays` arrays whose names, shapes or dtypes are wrong.

        ``arrays`` may hold arrays or :class:`~topomap.io.bundle.ArrayHeader` objects (a map
        file's headers, checked before its data is read); ``meta`` needs no data and is
        checked by :meth:`check_arrays`.

        Raises
        ------
        InputError
            Naming the first problem.
        """
        missing = [k for k in ARRAY_NAMES if k not in arrays]
        if missing:
            raise InputError(
                None, f"no per-region vocabularies stored (missing {', '.join(missing)})"
            )
        extra = sorted(set(arrays) - set(ARRAY_NAMES))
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
        except InputError as exc:
            raise InputError(None, f"bad per-region vocabularies: {exc.problem}") from None

    @staticmethod
    def check_arrays(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        """Refuse :meth:`to_arrays` output that is not one fit's.

        Beyond :meth:`check_layout`: ``meta`` is ``{"binary": true or false}`` and matches the
        words' dtype, words are grouped by region (``word_regions`` sorted), ``region_ids`` are
        the distinct ``word_regions`` (all ``>= 0``), every region has
        ``1 <= words <= region_sizes`` descriptors, float words are finite.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.random.default_rng(0).normal(size=(40, 8)).astype(np.float32)
        >>> meta, arrays = fit_region_vocabularies(x, np.repeat([2, 7], 20), False).to_arrays()
        >>> RegionVocabularies.check_arrays(meta, arrays)
        >>> arrays["region_sizes"][:] = 0
        >>> try:
        ...     RegionVocabularies.check_arrays(meta, arrays)
        ... except InputError as e:
        ...     print(e)
        bad per-region vocabularies: a region has more words than descriptors
        """
        if not isinstance(meta, Mapping) or set(meta) != set(META_KEYS):
            got = sorted(meta) if isinstance(meta, Mapping) else type(meta).__name__
            raise InputError(
                None, f"bad per-region vocabularies: parameters {got}, {list(META_KEYS)} needed"
            )
        if not isinstance(meta["binary"], (bool, np.bool_)):
            raise InputError(None, "bad per-region vocabularies: binary must be true or false")
        RegionVocabularies.check_layout(arrays)
        words = np.asarray(arrays["words"])
        owners = np.asarray(arrays["word_regions"])
        ids = np.asarray(arrays["region_ids"])
        sizes = np.asarray(arrays["region_sizes"])
        binary = bool(meta["binary"])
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


def fit_region_vocabularies(
    descriptors: np.ndarray,
    regions: np.ndarray,
    binary: bool,
    *,
    alpha: float = 0.3,
    seed: int = 0,
    n_iter: int = 1,
    paths: np.ndarray | None = None,
    workers: int | None = None,
    quiet: bool = True,
    engine: Engine | None = None,
) -> RegionVocabularies:
    """Fit one vocabulary per region (module docstring: the method).

    Parameters
    ----------
    descriptors : (M, D) uint8 packed bits (binary) or float
    regions : (M,) int
        Region id of every descriptor (>= 0, need not be contiguous).
    binary : bool
        k-majority / Hamming (True) or k-means / L2 (False).
    alpha : float
        Words per region descriptor, in (0, 1] (paper: 0.3).
    seed : int
        Seeds every region's own random stream.
    n_iter : int
        Maximum Lloyd iterations per vocabulary (default 1, module docstring).
    paths : (M, L) int, optional
        Every descriptor's node at each level of a tree already trained on them, e.g.
        ``VocabularyTree.ancestors(voc.words(descriptors))``: regions are cut into leaves
        along it instead of by their own hierarchical k-means.
    workers : int or None
        Threads fitting regions (default: CPU count); the words do not depend on it.
    quiet : bool
        No progress bar when True.
    engine : Engine or None
        Where the regions are fitted, one task per region, the largest first: threads of
        this process (None: a :class:`~topomap.engine.LocalEngine` of ``workers`` threads)
        or the workers of a :class:`~topomap.engine.DaskEngine`. Each region's random
        stream is spawned here from ``seed``, in region order, and travels with its task, so
        the words do not depend on the engine either.

    Returns
    -------
    RegionVocabularies
    """
    if not 0.0 < alpha <= 1.0:
        raise InputError(None, f"alpha must be in (0, 1], got {alpha}")
    if int(n_iter) < 1:
        raise InputError(None, f"n_iter must be >= 1, got {n_iter}")
    r = check_region_rows(descriptors, regions, binary)
    d = np.asarray(descriptors)
    if not binary:
        d = d.astype(np.float32, copy=False)
    order = region_order(r)
    rows, row_regions = d[order], r[order]
    row_paths = None if paths is None else check_paths(paths, len(d))[order]
    ids, sizes = np.unique(row_regions, return_counts=True)
    starts = np.r_[0, np.cumsum(sizes)]
    # one independent stream per region: a region's words do not depend on the others
    rngs = np.random.default_rng(seed).spawn(len(ids))

    def one(i: int) -> np.ndarray:
        return region_vocabulary(
            rows[starts[i] : starts[i + 1]],
            word_count(alpha, int(sizes[i])),
            float(alpha),
            bool(binary),
            rngs[i],
            int(n_iter),
            None if row_paths is None else row_paths[starts[i] : starts[i + 1]],
        )

    # regions in threads (numpy releases the GIL in its loops) or on a cluster's workers,
    # the largest first; each region has its own random stream, so the words do not depend
    # on the scheduling
    by_size = np.argsort(-sizes, kind="stable").tolist()
    words: list[np.ndarray] = [np.empty(0)] * len(ids)
    if engine is not None and engine.distributed:
        # paths travel in the smallest integer type that holds them (ids < n_words)
        small = None if row_paths is None else _compact(row_paths)
        tasks = [
            (
                rows[starts[i] : starts[i + 1]],
                word_count(alpha, int(sizes[i])),
                rngs[i],
                None if small is None else small[starts[i] : starts[i + 1]],
            )
            for i in by_size
        ]
        shared = {"alpha": float(alpha), "binary": bool(binary), "n_iter": int(n_iter)}
        done = engine.map(
            _region_task, tasks, shared=shared, desc="region vocabularies", quiet=quiet
        )
    else:
        n_workers = max(1, min(int(workers or os.cpu_count() or 1), len(ids)))
        # float k-means runs thousands of small GEMMs: a threaded BLAS spends far longer
        # waking its threads than computing (measured up to 100x slower on a busy machine);
        # scikit-learn's KMeans limits BLAS the same way
        with threadpool_limits(1, "blas"):
            local = engine if engine is not None else LocalEngine(n_workers)
            done = local.map(one, by_size, desc="region vocabularies", quiet=quiet)
    for i, w in zip(by_size, done, strict=True):
        words[i] = w
    owners = [np.full(len(w), rid, np.int64) for w, rid in zip(words, ids, strict=True)]
    return RegionVocabularies(
        words=np.concatenate(words),
        word_regions=np.concatenate(owners),
        region_ids=ids.astype(np.int64),
        region_sizes=sizes.astype(np.int64),
        binary=bool(binary),
    )


def _compact(paths: np.ndarray) -> np.ndarray:
    """Node ids (>= 0) in the smallest unsigned type that holds them."""
    top = int(paths.max()) if paths.size else 0
    return paths.astype(np.min_scalar_type(top), copy=False)


def _region_task(
    task: tuple[np.ndarray, int, np.random.Generator, np.ndarray | None],
    alpha: float,
    binary: bool,
    n_iter: int,
) -> np.ndarray:
    """One region's words (a task of a distributed build): :func:`region_vocabulary`."""
    data, k, rng, paths = task
    with threadpool_limits(1, "blas"):
        return region_vocabulary(
            data, k, alpha, binary, rng, n_iter, None if paths is None else paths.astype(np.int64)
        )


def allocate(total: int, sizes: np.ndarray) -> np.ndarray:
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


def word_count(alpha: float, n: int) -> int:
    """``k_r = max(1, round(alpha * N_r))``, halves rounded up (not to even)."""
    return max(1, int(np.floor(alpha * n + 0.5)))


def partition(
    data: np.ndarray, binary: bool, rng: np.random.Generator, leaf: int
) -> list[np.ndarray]:
    """Cut rows into leaves of at most ``leaf`` rows by hierarchical k-means.

    A node of n rows gets ``min(_BRANCHING, ceil(n / leaf))`` children, whose centres are
    trained on a sample of _SPLIT_SAMPLE rows per child (k-means++, _SPLIT_ITER steps)
    before all n rows are assigned; children above ``leaf`` are split again. All nodes of a
    level are split together (:func:`grouped_kmeans`, :func:`grouped_nearest`). A split
    that fails (duplicates) halves the node by row order, so the recursion always ends.
    """
    q = prep_queries(data, binary)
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
        centres = grouped_kmeans(data, samples, bs, binary, rng, _SPLIT_ITER, plusplus=True)
        level = []
        for idx, b, lab in zip(big, bs, grouped_nearest(q, big, centres, bs, binary), strict=True):
            order = np.argsort(lab, kind="stable")
            bounds = np.searchsorted(lab[order], np.arange(b + 1))
            parts = [idx[order[s:e]] for s, e in itertools.pairwise(bounds) if e > s]
            if len(parts) == 1:
                parts = [idx[: len(idx) // 2], idx[len(idx) // 2 :]]
            level += parts
    return out


def partition_along(paths: np.ndarray, leaf: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Cut rows into leaves of at most ``leaf`` rows along a given hierarchy.

    ``paths`` (n, L): every row's node at each level of a tree (e.g.
    :meth:`topomap.vocabulary.VocabularyTree.ancestors` of its words). Rows sharing a node
    stay together while they fit in ``leaf``; a node with more rows is cut by the next level,
    and its children that fit are packed into leaves of up to ``leaf`` rows (consecutive
    siblings, so leaves are not needlessly small). Returns the leaves (row indices, coarsest
    first, siblings in node order) and the groups still above ``leaf`` at the last level
    (many rows in one word), for :func:`partition`.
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


def region_vocabulary(
    data: np.ndarray,
    k: int,
    alpha: float,
    binary: bool,
    rng: np.random.Generator,
    n_iter: int,
    paths: np.ndarray | None = None,
) -> np.ndarray:
    """``k`` words for one region's descriptors (module docstring: the method)."""
    n = len(data)
    if k >= n:
        return data.copy()
    # leaves small enough for cheap k-means, large enough for _MIN_LEAF_WORDS words each
    leaf = max(_LEAF, int(np.ceil(_MIN_LEAF_WORDS / alpha)))
    if n <= leaf:
        leaves = [np.arange(n)]
    elif paths is not None:
        leaves, big = partition_along(paths, leaf)
        for rows in big:
            leaves += [rows[i] for i in partition(data[rows], binary, rng, leaf)]
    else:
        leaves = partition(data, binary, rng, leaf)
    if len(leaves) > k:  # fewer words than leaves (tiny alpha): one k-means over the region
        leaves = [np.arange(n)]
    alloc = allocate(k, np.array([len(c) for c in leaves]))
    return grouped_kmeans(data, leaves, alloc, binary, rng, n_iter, plusplus=True)


def check_region_rows(descriptors: np.ndarray, regions: np.ndarray, binary: bool) -> np.ndarray:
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


def check_paths(paths: np.ndarray, m: int) -> np.ndarray:
    """Validate tree paths for m descriptors: (m, L) integers >= 0, as int64."""
    p = np.asarray(paths)
    if p.ndim != 2 or len(p) != m:
        raise InputError(None, f"paths must be (M, L) for {m} descriptors, got shape {p.shape}")
    if p.dtype.kind not in "iu":
        raise InputError(None, f"paths must be integer node ids, got {p.dtype}")
    if p.size and int(p.min()) < 0:
        raise InputError(None, "paths must hold node ids >= 0")
    return p.astype(np.int64, copy=False)


def region_order(regions: np.ndarray) -> np.ndarray:
    # rows ordered by region: nearest-neighbour ties (lowest row) then go to the lowest region
    return np.argsort(regions, kind="stable")


def sorted_by_region(descriptors: np.ndarray, regions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = region_order(regions)
    return descriptors[order], regions[order]
