"""Vocabulary tree with TF-IDF weighting (METHODS.md §2; Nistér & Stewénius 2006; DBoW2).

A hierarchical k-means tree quantises local descriptors into visual words; an image becomes the
L2-normalised TF-IDF histogram of its words, a sparse row of a :class:`scipy.sparse.csr_matrix`.

* Binary descriptors (``uint8``, packed bits: ORB, AKAZE) are clustered in Hamming space by
  k-majority (each centre is the bitwise majority of its members).
* Float descriptors (``float32``: SIFT) are clustered by L2 k-means.
* Both are seeded by k-means++ and trained on a seeded subsample.

Flat layout
-----------
Nodes are numbered level by level: level ``l`` (1 … L) has ``n_l`` nodes, their centres are
``level_centres_[l - 1]`` (``(n_l, D)``) and ``level_children_[l - 1][p, b]`` is the id, at
level ``l``, of branch ``b`` of node ``p`` of level ``l - 1`` (level 0 is the root alone). The
level-L nodes are the words. Two conventions make the tree a set of rectangular arrays, so that
descending it is a fixed loop of L levels (compiled for binary descriptors,
:mod:`topomap.kernels.tree`; a few array operations per level for float ones) and saving it is
a handful of ``.npy`` files:

* a node with ``c < K`` children fills its unused branch slots with its first child, so a
  descriptor never picks a padding slot (ties go to the lowest slot);
* a node that stops early (a leaf above level L) gets one child at the next level, a copy of
  itself, down to level L ("pass-through" nodes), so every descriptor descends exactly L levels.

Children are ordered by their earliest training descriptor, so word ids do not depend on the
order k-means++ happened to pick the seeds in.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
import scipy.sparse as sp

from topomap.engine import Engine
from topomap.errors import InputError, MapFileError
from topomap.io.checks import Shaped, check_finite, check_range, check_shape, meta_int
from topomap.kernels.kmeans import cluster_centres, sorted_kmeans
from topomap.kernels.nn import in_threads, nearest_slot_float, slot_chunk
from topomap.progress import progress

if TYPE_CHECKING:
    from types import ModuleType

    from topomap.io.bundle import BundleLimits

__all__ = ["VocabularyTree", "flat_words"]

_META_KEYS = frozenset(
    (
        "branching",
        "levels",
        "seed",
        "max_descriptors",
        "n_iter",
        "node_sample",
        "binary",
        "n_features_in",
        "n_words",
        "n_training_images",
    )
)
_MAX_LEVELS = 64  # a stored tree deeper than this is not one this library wrote
# a stored tree's descent tables may be this many times its centres (padding), or this big
_MAX_PADDING = 16
_SMALL_TABLES = 256 << 20
# Fewest descent blocks in one task of a distributed descent.
_DESCENT_TASK_CHUNKS = 8
# Offsets checked as Python integers up to this length (NumPy calls cost ~1 µs each).
_FEW_OFFSETS = 16


# --------------------------------------------------------------------------------------------
# input checks


def _as_descriptors(descriptors: np.ndarray, what: str = "descriptors") -> tuple[np.ndarray, bool]:
    """The descriptor array (not copied when uint8 or float32) and whether it is binary."""
    x = np.asarray(descriptors)
    if x.ndim != 2:
        raise InputError(None, f"{what} must be a 2-D (M, D) array, got shape {x.shape}")
    if x.shape[1] == 0:
        raise InputError(None, f"{what} have width D = 0")
    if x.dtype == np.uint8:
        return x, True
    if x.dtype.kind == "f":
        x = x.astype(np.float32, copy=False)
        if not np.isfinite(x).all():
            raise InputError(None, f"{what} contain NaN or infinite values")
        return x, False
    raise InputError(
        None,
        f"{what} must be uint8 (binary, packed bits) or float32 (L2), got dtype {x.dtype}",
    )


def _as_offsets(offsets: np.ndarray, m: int, what: str = "offsets") -> np.ndarray:
    """``offsets`` as int64 after checking they split ``m`` rows into images."""
    o = np.asarray(offsets)
    if o.ndim != 1 or len(o) == 0:
        raise InputError(None, f"{what} must be a 1-D (N + 1,) array, got shape {o.shape}")
    if o.dtype.kind not in "iu":
        raise InputError(None, f"{what} must be integers, got dtype {o.dtype}")
    o = o.astype(np.int64, copy=False)
    if len(o) <= _FEW_OFFSETS:  # a few images (one per call): Python integers are cheaper
        v = o.tolist()
        first, last = v[0], v[-1]
        decreasing = any(b < a for a, b in itertools.pairwise(v))
    else:
        first, last = int(o[0]), int(o[-1])
        decreasing = bool(np.any(o[1:] < o[:-1]))
    if first != 0 or last != m:
        raise InputError(
            None,
            f"{what} must start at 0 and end at the number of descriptors ({m}), "
            f"got {first} … {last}",
        )
    if decreasing:
        raise InputError(None, f"{what} must be non-decreasing")
    return o


def _padded_words(x: np.ndarray, width: int) -> np.ndarray:
    """(M, width // 8) uint64 view of uint8 descriptors, zero-padded to ``width`` bytes.

    Zero bytes in both the descriptor and the centre add nothing to a Hamming distance, so any
    width works with the uint64 popcount. No copy when the rows are already ``width`` bytes.
    """
    if x.shape[1] == width and x.flags.c_contiguous:
        return x.view(np.uint64)
    buf = np.zeros((len(x), width), np.uint8)
    buf[:, : x.shape[1]] = x
    return buf.view(np.uint64)


def _tree() -> ModuleType:
    """:mod:`topomap.kernels.tree`, imported on first use (it imports numba, ~0.5 s)."""
    from topomap.kernels import tree

    return tree


def _csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n_cols: int) -> sp.csr_matrix:
    """A csr_matrix of valid CSR arrays (sorted indices < ``n_cols``, one index dtype), as
    SciPy's constructor would build it, without its checks for a single row when this SciPy
    allows.

    The constructor re-derives the index dtype and re-checks the arrays in Python: 22 µs a
    call, a fifth of the 0.1 ms budget of transforming one image. Arrays from
    :func:`~topomap.kernels.tree.tfidf_rows` are valid by construction, so when this SciPy's
    csr_matrix holds exactly the attributes the constructor is known to set (checked once
    against the constructor, :func:`_csr_direct`), a one-row matrix gets them directly
    (~1 µs); otherwise the constructor builds it.
    """
    shape = (len(indptr) - 1, n_cols)
    if shape[0] == 1 and _csr_direct():
        return _csr_set(data, indices, indptr, shape)
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def _csr_set(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]
) -> sp.csr_matrix:
    m = sp.csr_matrix.__new__(sp.csr_matrix)
    fields = {"_shape": shape, "maxprint": _CSR_STATE["maxprint"]}
    m.__dict__.update(fields, indices=indices, indptr=indptr, data=data)
    return m


_CSR_STATE: dict[str, Any] = {}  # "direct": whether _csr_set may be used, "maxprint"


def _csr_direct() -> bool:
    """Whether :func:`_csr_set` gives what SciPy's constructor does (decided on first use)."""
    if "direct" not in _CSR_STATE:
        parts = (np.ones(1, np.float32), np.zeros(1, np.int32), np.array([0, 1], np.int32))
        ref = sp.csr_matrix(parts, shape=(1, 3))
        ok = list(vars(ref)) == ["_shape", "maxprint", "indices", "indptr", "data"]
        if ok:
            _CSR_STATE["maxprint"] = ref.maxprint
            m = _csr_set(*parts, (1, 3))
            ok = vars(m).keys() == vars(ref).keys() and (m != ref).nnz == 0
            ok = ok and m.shape == ref.shape and bool(m.has_sorted_indices)
        _CSR_STATE["direct"] = ok
    return bool(_CSR_STATE["direct"])


@dataclass(frozen=True)
class _Descent:
    """What :meth:`VocabularyTree._descend_rows` reads (:meth:`VocabularyTree._tables`)."""

    blocks: np.ndarray  # binary: (n_parents, K, W) uint64, the children's centres
    ids: np.ndarray  # binary: (n_parents, K) int32, the children's global ids
    first_word: int  # binary: global id of word 0
    width: int  # binary: bytes of a padded descriptor
    levels: list[tuple[np.ndarray, np.ndarray]]  # float: (K, P, D) blocks, flat child table


@dataclass(frozen=True)
class _WordCounts:
    """Occurrences of each (image, word) pair, sorted by image then word."""

    images: np.ndarray  # (P,) int64
    words: np.ndarray  # (P,) int64
    counts: np.ndarray  # (P,) int64, >= 1
    sizes: np.ndarray  # (N,) int64, descriptors per image


def _word_counts(words: np.ndarray, off: np.ndarray, n_words: int) -> _WordCounts:
    sizes = off[1:] - off[:-1]
    key = np.repeat(np.arange(len(sizes), dtype=np.int64), sizes) * n_words + words
    key.sort()
    first = np.ones(len(key), bool)
    np.not_equal(key[1:], key[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    uniq = key[starts]
    images = uniq // n_words
    return _WordCounts(images, uniq - images * n_words, np.diff(starts, append=len(key)), sizes)


# --------------------------------------------------------------------------------------------
# training


def _canonical(
    centres: np.ndarray, labels: np.ndarray, group: np.ndarray, n_groups: int, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A level's children from :func:`~topomap.kernels.kmeans.sorted_kmeans`' centres
    (K, G, W|D) and labels of all rows.

    Returns ``centres`` in canonical order (by earliest member) with unused slots holding
    the first centre, ``n_children`` (G,) non-empty clusters per group, and ``labels`` (n,)
    slots in that order.
    """
    n = len(labels)
    # canonical order: children sorted by their earliest member (rows are in training order
    # within each group); empty clusters sort last and are dropped
    key = labels * n_groups + group
    first: np.ndarray = np.full(k * n_groups, n, np.intp)
    np.minimum.at(first, key, np.arange(n))
    first = first.reshape(k, n_groups)
    order = np.argsort(first, axis=0, kind="stable")  # new slot j <- old slot order[j]
    n_children = (first < n).sum(axis=0)
    centres = np.take_along_axis(centres, order[:, :, None], axis=0)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(k)[:, None], axis=0)
    labels = rank[labels, group]
    unused = np.arange(k)[:, None] >= n_children[None, :]
    centres[unused] = np.broadcast_to(centres[0], centres.shape)[unused]
    return centres, n_children, labels


def _build_tree(
    x: np.ndarray,
    binary: bool,
    k: int,
    levels: int,
    n_iter: int,
    rng: np.random.Generator,
    quiet: bool,
    node_sample: int | None = None,
    workers: int = 1,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Hierarchical k-means, one level at a time over all nodes of the level.

    ``x``: (n, W) uint64 words or (n, D) float32. Every level clusters the rows of all the
    nodes that split at once (:func:`~topomap.kernels.kmeans.sorted_kmeans`, whose
    :func:`~topomap.kernels.kmeans.nearest_slots` is the descent's kernel too). Returns per
    level the node centres (n_l, W|D) and the child tables (n_{l-1}, K) int32.
    """
    rows = np.arange(len(x))  # training rows still in nodes that may split
    node = np.zeros(len(x), np.intp)  # their node at the previous level
    n_prev = 1
    leaf_prev = np.zeros(1, bool)
    centres_prev: np.ndarray | None = None  # the root has no centre unless it is a leaf
    all_centres: list[np.ndarray] = []
    all_children: list[np.ndarray] = []
    for _ in progress(range(levels), desc="vocabulary tree", total=levels, quiet=quiet):
        sizes = np.bincount(node, minlength=n_prev)
        # a node with fewer descriptors than branches is not split: it stays a leaf
        split = (sizes >= k) & ~leaf_prev
        keep = split[node]
        rows, node = rows[keep], node[keep]
        order = np.argsort(node, kind="stable")
        rows, node = rows[order], node[order]
        groups = np.flatnonzero(split)
        group = np.searchsorted(groups, node)
        if len(groups):
            fitted = sorted_kmeans(
                x[rows],
                group,
                len(groups),
                k,
                binary,
                rng,
                n_iter,
                sample=node_sample,
                workers=workers,
            )
            c, n_children, labels = _canonical(*fitted, group, len(groups), k)
        else:
            c = np.empty((k, 0, x.shape[1]), x.dtype)
            n_children = labels = np.empty(0, np.intp)

        n_child = np.ones(n_prev, np.intp)  # leaves get one pass-through child
        real = n_children >= 2  # a group that stayed in one cluster did not split either
        n_child[groups[real]] = n_children[real]
        first = np.cumsum(n_child) - n_child
        slot = np.arange(k)[None, :]
        children = first[:, None] + np.where(slot < n_child[:, None], slot, 0)
        n_cur = int(n_child.sum())

        centres = np.empty((n_cur, x.shape[1]), x.dtype)
        through = n_child == 1
        if centres_prev is None:  # level 1: a pass-through root needs a centre of its own
            centres_prev = np.empty((1, x.shape[1]), x.dtype)
            if through[0]:
                values = x if binary else x.astype(np.float64)
                _, centres_prev = cluster_centres(
                    values, np.arange(len(x)), np.zeros(len(x), np.intp), binary
                )
        centres[first[through]] = centres_prev[through]
        g_real = np.flatnonzero(real)
        for j in range(k):  # copy slot j of every group that has a child there
            gj = g_real[n_children[g_real] > j]
            centres[first[groups[gj]] + j] = c[j, gj]

        # rows of groups that really split move to their child; the others are leaves now
        moved = real[group]
        rows = rows[moved]
        node = children[node[moved], labels[moved]]
        leaf_cur = np.zeros(n_cur, bool)
        leaf_cur[first[through]] = True
        all_centres.append(centres)
        all_children.append(children.astype(np.int32))
        centres_prev, leaf_prev, n_prev = centres, leaf_cur, n_cur
    return all_centres, all_children


# --------------------------------------------------------------------------------------------
# the estimator


class VocabularyTree:
    """Hierarchical k-means vocabulary with TF-IDF weighting (METHODS.md §2).

    Parameters
    ----------
    branching : int, default 10
        K, children per node (Nistér & Stewénius; DBoW2's default).
    levels : int, default 5
        L, depth of the tree: up to K^L words.
    seed : int, default 0
        Seeds the subsample and the k-means++ / k-majority initialisation
        (``np.random.default_rng(seed)`` inside :meth:`fit`; no global state).
    max_descriptors : int or None, default 200_000
        Train the tree on at most this many descriptors drawn at random without replacement
        (None: all of them). The IDF always uses every training descriptor.
    n_iter : int, default 10
        Maximum centre updates per level (a node stops as soon as its labels stop changing).
    node_sample : int or None, default 5000
        A node with more training descriptors than this fits its K centres on a seeded sample
        of this many of them (>= 500 per centre at K = 10), then all its descriptors go to the
        nearest centre. Only the top two levels are that large at the default sizes; on 200k
        ORB descriptors (3000 synthetic frames) it cuts training from ~3.0 s to ~1.8 s and
        changes the mean descriptor-to-word Hamming distance by +0.3 % (45.51 -> 45.64 bits).
        None: every node fits on all of its descriptors.
    workers : int or None, default None
        Threads for the Lloyd steps and the descent (None: CPU count). The tree and the words
        do not depend on it: groups and rows are independent there, and every random draw
        (subsample, seeds) stays in one thread.
    quiet : bool, default True
        No progress bar.

    Attributes
    ----------
    binary_ : bool
        True for Hamming (``uint8`` packed bits), False for L2 (``float32``).
    n_features_in_ : int
        D, descriptor width (bytes for binary, values for float).
    n_words_ : int
        Number of words (the level-L nodes).
    idf_ : (n_words_,) float32
        Word weights ``log(N / N_i)``; all ones in the degenerate case described in Notes.
    n_training_images_ : int
        N, training images (including any without descriptors).
    level_centres_ : tuple of L arrays (n_l, D), uint8 or float32
        Centres of the nodes of each level; ``level_centres_[-1]`` are the word centres.
    level_children_ : tuple of L arrays (n_{l-1}, K) int32
        Child tables (see the module docstring for the padding and pass-through rules).
    descent_chunk : int
        Descriptors sent down the tree together (float trees), and the unit in which rows
        are shared out among threads and workers (a tuning knob; the words do not depend
        on it).

    Notes
    -----
    * Binary centres are bitwise majorities: a bit is set when at least half of the members
      have it (DBoW2's ``>= ceil(n/2)`` rule; a tie sets the bit).
    * A node with fewer than K training descriptors, or whose descriptors are all identical, is
      not split: it is a word at a shallower depth (DBoW2 instead makes each descriptor a word).
    * Words: ``tf(i, I) = n_i / n`` (n = descriptors in the image), ``u = tf · idf``,
      ``ū = u / ‖u‖₂``. An image without descriptors, or whose words all have weight 0, gets an
      all-zero row (its similarity to anything is then the minimum, never NaN).
    * **Every idf is 0** (always with one training image, ``log(1/1) = 0``; also when every word
      occurs in every training image): tf-idf would make every vector zero, so the tree falls
      back to uniform weights (``idf_`` all ones), i.e. plain L2-normalised term frequencies.
      With zero weights no two images could be compared at all; uniform weights keep the
      vectors meaningful and are what TF-IDF tends to when N_i/N carries no information.
    * :meth:`fit` never writes to its inputs (DBoW2/3 overwrite part of the caller's
      descriptors in place while training).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> desc = rng.integers(0, 256, size=(600, 32), dtype=np.uint8)  # 600 ORB-like rows
    >>> offsets = np.arange(0, 601, 100)  # 6 images of 100 descriptors
    >>> voc = VocabularyTree(branching=4, levels=3, seed=0).fit(desc, offsets)
    >>> voc.binary_, voc.n_words_ <= 4**3
    (True, True)
    >>> bow = voc.transform(desc, offsets)
    >>> bow.shape == (6, voc.n_words_), bool(np.allclose((bow.multiply(bow)).sum(axis=1), 1))
    (True, True)
    """

    def __init__(
        self,
        branching: int = 10,
        levels: int = 5,
        *,
        seed: int = 0,
        max_descriptors: int | None = 200_000,
        n_iter: int = 10,
        node_sample: int | None = 5000,
        workers: int | None = None,
        quiet: bool = True,
    ) -> None:
        self.branching = branching
        self.levels = levels
        self.seed = seed
        self.max_descriptors = max_descriptors
        self.n_iter = n_iter
        self.node_sample = node_sample
        self.workers = workers
        self.quiet = quiet

    # -- fitting ------------------------------------------------------------------------------

    def _check_params(self) -> None:
        def integer(v: object) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        if not integer(self.branching) or not 2 <= self.branching <= 1 << 16:
            raise InputError(
                None, f"branching must be an integer in [2, 65536], got {self.branching!r}"
            )
        if not integer(self.levels) or self.levels < 1:
            raise InputError(None, f"levels must be an integer >= 1, got {self.levels!r}")
        if not integer(self.n_iter) or self.n_iter < 1:
            raise InputError(None, f"n_iter must be an integer >= 1, got {self.n_iter!r}")
        if self.node_sample is not None and (
            not integer(self.node_sample) or self.node_sample < self.branching
        ):
            raise InputError(
                None,
                f"node_sample must be None or an integer >= branching ({self.branching}), "
                f"got {self.node_sample!r}",
            )
        if self.workers is not None and (not integer(self.workers) or self.workers < 1):
            raise InputError(None, f"workers must be None or an integer >= 1, got {self.workers!r}")
        if self.max_descriptors is not None and (
            not integer(self.max_descriptors) or self.max_descriptors < 1
        ):
            raise InputError(
                None,
                f"max_descriptors must be None or an integer >= 1, got {self.max_descriptors!r}",
            )

    def fit(self, descriptors: np.ndarray, offsets: np.ndarray) -> VocabularyTree:
        """Learn the tree from ``descriptors`` and the IDF from the images of ``offsets``.

        Parameters
        ----------
        descriptors : (M, D) uint8 or float32
            ``uint8``: packed binary descriptors, Hamming distance, k-majority centres.
            Floating point (cast to float32): L2 distance, k-means centres.
        offsets : (N + 1,) int
            Image i owns rows ``offsets[i]:offsets[i + 1]`` (:class:`topomap.types.FeatureSet`).

        Returns
        -------
        self : VocabularyTree
        """
        self._fit(descriptors, offsets)
        return self

    def _fit(
        self, descriptors: np.ndarray, offsets: np.ndarray, engine: Engine | None = None
    ) -> np.ndarray:
        """:meth:`fit`; returns every descriptor's word."""
        self._check_params()
        x, binary = _as_descriptors(descriptors)
        m, d = x.shape
        if m == 0:
            raise InputError(None, "cannot fit a vocabulary on zero descriptors")
        off = _as_offsets(offsets, m)
        k = int(self.branching)
        rng = np.random.default_rng(self.seed)

        if self.max_descriptors is not None and m > self.max_descriptors:
            train = x[np.sort(rng.choice(m, int(self.max_descriptors), replace=False))]
        else:
            train = x.copy()  # a private copy: training never touches the caller's array
        if binary:
            width = -(-d // 8) * 8
            data = _padded_words(train, width)
        else:
            data = np.ascontiguousarray(train)
        centres, children = _build_tree(
            data,
            binary,
            k,
            int(self.levels),
            int(self.n_iter),
            rng,
            self.quiet,
            self.node_sample,
            self._n_workers(),
        )
        if binary:  # stored as the caller's bytes, unpadded
            centres = [np.ascontiguousarray(c.view(np.uint8)[:, :d]) for c in centres]

        self.binary_ = binary
        self.n_features_in_ = d
        self.level_centres_ = tuple(centres)
        self.level_children_ = tuple(children)
        self.n_words_ = len(centres[-1])
        self._compile()

        # IDF over every training descriptor, not only the subsample
        n_images = len(off) - 1
        words = self._descend(x, engine)
        counts = _word_counts(words, off, self.n_words_)
        n_i = np.bincount(counts.words, minlength=self.n_words_)  # images holding each word
        idf = np.log(n_images / np.maximum(n_i, 1))
        if not np.any(idf > 0):
            idf = np.ones_like(idf)  # every weight 0 (e.g. one image): see Notes
        self.idf_ = idf.astype(np.float32)
        self.n_training_images_ = n_images
        return words

    @overload
    def fit_transform(
        self,
        descriptors: np.ndarray,
        offsets: np.ndarray,
        *,
        return_words: Literal[False] = ...,
        engine: Engine | None = ...,
    ) -> sp.csr_matrix: ...

    @overload
    def fit_transform(
        self,
        descriptors: np.ndarray,
        offsets: np.ndarray,
        *,
        return_words: Literal[True],
        engine: Engine | None = ...,
    ) -> tuple[sp.csr_matrix, np.ndarray]: ...

    def fit_transform(
        self,
        descriptors: np.ndarray,
        offsets: np.ndarray,
        *,
        return_words: bool = False,
        engine: Engine | None = None,
    ) -> sp.csr_matrix | tuple[sp.csr_matrix, np.ndarray]:
        """:meth:`fit`, then :meth:`transform` of the same images, descending the tree once.

        The IDF already needs every descriptor's word, so the vectors come almost for free
        (3000 frames, 886k ORB descriptors: ~0.6 s less than ``fit`` + ``transform``).
        Same result as ``fit(d, o).transform(d, o)``, bit for bit. With ``return_words``
        also returns every descriptor's word, ``(M,) int64`` (= :meth:`words`). A
        distributed ``engine`` (:class:`topomap.engine.DaskEngine`) sends the descriptors
        down the trained tree on its workers, in blocks of rows (the same words).

        Examples
        --------
        >>> import numpy as np
        >>> rng = np.random.default_rng(0)
        >>> desc = rng.integers(0, 256, size=(600, 32), dtype=np.uint8)
        >>> offsets = np.arange(0, 601, 100)
        >>> a = VocabularyTree(branching=4, levels=3).fit_transform(desc, offsets)
        >>> b = VocabularyTree(branching=4, levels=3).fit(desc, offsets).transform(desc, offsets)
        >>> bool((a != b).nnz == 0)
        True
        """
        words = self._fit(descriptors, offsets, engine)
        vectors = self._bow(words, _as_offsets(offsets, len(words)))
        return (vectors, words) if return_words else vectors

    def _compile(self) -> None:
        """Set the descent's block size and drop any descent tables; they are built on the
        first descent (:meth:`_tables`), so loading a tree only checks it."""
        self.descent_chunk = slot_chunk(self.binary_, int(self.branching), self.n_features_in_)
        self._descent: _Descent | None = None

    def _tables(self) -> _Descent:
        """The descent tables of the fitted tree, built on first use.

        Binary trees: the ``uint64`` centres of every parent's K children side by side and
        their ids, numbered globally (root 0, then level by level), for
        :func:`~topomap.kernels.tree.descend_binary`. Float trees: per level the (K, P, D)
        centre blocks of every parent's children and the flat child table.
        """
        tables = getattr(self, "_descent", None)
        if tables is not None:
            return tables
        k = int(self.branching)
        if self.binary_:
            width = -(-self.n_features_in_ // 8) * 8
            sizes = [len(c) for c in self.level_centres_]
            start = np.cumsum([1, *sizes]).tolist()  # global id of each level's first node
            blocks = np.empty((start[-2], k, width // 8), np.uint64)
            ids = np.empty((start[-2], k), np.int32)
            pairs = zip(self.level_centres_, self.level_children_, strict=True)
            for i, (c, ch) in enumerate(pairs):
                rows = slice(0, 1) if i == 0 else slice(start[i - 1], start[i])  # level i
                blocks[rows] = _padded_words(c, width)[ch]
                ids[rows] = ch + start[i]
            tables = _Descent(blocks, ids, start[-2], width, [])
        else:
            levels = [
                (np.take(c, ch.T, axis=0), ch.ravel().astype(np.intp))
                for c, ch in zip(self.level_centres_, self.level_children_, strict=True)
            ]
            tables = _Descent(np.empty((0, k, 0)), np.empty((0, k), np.int32), 0, 0, levels)
        self._descent = tables
        return tables

    # -- using it -----------------------------------------------------------------------------

    def _check_fitted(self) -> None:
        if not hasattr(self, "idf_"):
            raise InputError(
                None, "this VocabularyTree is not fitted: call fit() or VocabularyTree.load() first"
            )

    def _check_query(self, descriptors: np.ndarray) -> np.ndarray:
        self._check_fitted()
        x, binary = _as_descriptors(descriptors)
        if binary != self.binary_:
            raise InputError(
                None,
                f"the vocabulary is {'binary (uint8)' if self.binary_ else 'float (float32)'} "
                f"but the descriptors are {'binary (uint8)' if binary else 'float'}",
            )
        if x.shape[1] != self.n_features_in_:
            raise InputError(
                None,
                f"descriptors have width {x.shape[1]}, the vocabulary was trained on width "
                f"{self.n_features_in_}",
            )
        return x

    def words(self, descriptors: np.ndarray) -> np.ndarray:
        """Word id of every descriptor: the leaf reached by descending the tree.

        Binary descriptors go down in one compiled loop, all of them one level at a time
        (:func:`~topomap.kernels.tree.descend_binary`); float ones in blocks of rows, a few
        array operations per level and block. Never a Python loop per descriptor.

        Parameters
        ----------
        descriptors : (M, D) uint8 or float32, same kind and width as in :meth:`fit`

        Returns
        -------
        (M,) int64 word ids in ``[0, n_words_)``.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.array([[0.0, 0.0], [0.1, 0.0], [10.0, 10.0], [10.0, 10.1]], np.float32)
        >>> voc = VocabularyTree(branching=2, levels=1).fit(x, [0, 4])
        >>> voc.words(np.array([[9.0, 9.0], [0.5, 0.5]], np.float32)).tolist()
        [1, 0]
        """
        return self._descend(self._check_query(descriptors))

    def ancestors(self, words: np.ndarray) -> np.ndarray:
        """The path of every word down the tree: its node id at levels 1 … L.

        Parameters
        ----------
        words : (M,) int
            Word ids in ``[0, n_words_)`` (from :meth:`words`).

        Returns
        -------
        (M, L) int64
            Column ``l - 1`` holds the level-``l`` node (an index into ``level_centres_[l - 1]``);
            the last column is the word itself. Rows sharing a node at a level share it at
            every level above, so the columns are a hierarchical partition of the rows.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.array([[0.0], [0.1], [5.0], [5.1], [9.0], [9.1]], np.float32)
        >>> voc = VocabularyTree(branching=2, levels=2).fit(x, [0, 6])
        >>> voc.ancestors(voc.words(x)).tolist()
        [[0, 0], [0, 1], [1, 2], [1, 2], [1, 3], [1, 3]]
        """
        self._check_fitted()
        w = np.asarray(words)
        if w.ndim != 1 or w.dtype.kind not in "iu":
            raise InputError(None, f"words must be a 1-D integer array, got {w.dtype} {w.shape}")
        if len(w) and (int(w.min()) < 0 or int(w.max()) >= self.n_words_):
            raise InputError(None, f"word ids must be in [0, {self.n_words_})")
        out = np.empty((len(w), len(self.level_children_)), np.int64)
        out[:, -1] = w
        for level in range(len(self.level_children_) - 1, 0, -1):
            ch = self.level_children_[level]  # level -> level + 1 (0-based levels of nodes)
            parent = np.empty(len(self.level_centres_[level]), np.int64)
            # padding slots repeat a parent's first child, so every write names the true parent
            parent[ch.ravel()] = np.repeat(np.arange(len(ch)), ch.shape[1])
            out[:, level - 1] = parent[out[:, level]]
        return out

    def _n_workers(self) -> int:
        return max(1, int(self.workers or os.cpu_count() or 1))

    def _descend(self, x: np.ndarray, engine: Engine | None = None) -> np.ndarray:
        """:meth:`words` for checked descriptors (rows shared out to the threads, or to the
        workers of a distributed ``engine``: every row descends on its own, so the words do
        not depend on how the rows are cut)."""
        if engine is not None and engine.distributed and len(x) > 0:
            chunk = self.descent_chunk
            n_blocks = -(-len(x) // chunk)
            per_task = max(_DESCENT_TASK_CHUNKS, -(-n_blocks // (4 * engine.workers))) * chunk
            blocks = [x[s : s + per_task] for s in range(0, len(x), per_task)]
            words = engine.map(_descend_task, blocks, shared={"tree": self})
            return np.concatenate(words)
        tables = self._tables()
        if self.binary_:
            x = _padded_words(x, tables.width)
        out = np.empty(len(x), np.int64)
        # whole chunks per thread; below a few chunks threads cost more than they save
        n_parts = min(self._n_workers(), max(1, len(x) // (4 * self.descent_chunk)))
        if n_parts == 1:
            self._descend_rows(x, out, 0, len(x))
            return out
        cuts = (
            np.linspace(0, -(-len(x) // self.descent_chunk), n_parts + 1).astype(np.intp)
            * self.descent_chunk
        )
        spans = [(a, min(b, len(x))) for a, b in itertools.pairwise(cuts.tolist())]
        in_threads(lambda a, b: self._descend_rows(x, out, a, b), spans, n_parts)
        return out

    def _descend_rows(self, x: np.ndarray, out: np.ndarray, start: int, stop: int) -> None:
        """Words of rows ``start:stop`` of prepared ``x`` into ``out``."""
        tables = self._tables()
        if self.binary_:
            _tree().descend_binary(
                x[start:stop],
                tables.blocks,
                tables.ids,
                len(self.level_children_),
                tables.first_word,
                out[start:stop],
            )
            return
        k = int(self.branching)
        for s in range(start, stop, self.descent_chunk):
            xc = x[s : min(s + self.descent_chunk, stop)]
            node = np.zeros(len(xc), np.intp)
            for blocks, child in tables.levels:
                node = child.take(node * k + nearest_slot_float(xc, node, blocks))
            out[s : s + len(xc)] = node

    def transform(self, descriptors: np.ndarray, offsets: np.ndarray) -> sp.csr_matrix:
        """L2-normalised TF-IDF vectors of the images of ``offsets``.

        Parameters
        ----------
        descriptors : (M, D) uint8 or float32
        offsets : (N + 1,) int
            Image i owns rows ``offsets[i]:offsets[i + 1]``; empty images are allowed.

        Returns
        -------
        (N, n_words_) csr_matrix, float32
            Row i is ``ū`` of image i (unit L2 norm, or all zero; see the class Notes); sorted
            indices, no explicit zeros. Cosine similarity is then ``A @ B.T``.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.array([[0.0], [0.1], [5.0], [5.1], [9.0], [9.1]], np.float32)
        >>> voc = VocabularyTree(branching=3, levels=1).fit(x, [0, 2, 4, 6])
        >>> voc.transform(x[[0, 1, 2]], [0, 3, 3]).toarray().round(3)  # 2nd image is empty
        array([[0.894, 0.447, 0.   ],
               [0.   , 0.   , 0.   ]], dtype=float32)
        """
        x = self._check_query(descriptors)
        off = _as_offsets(offsets, len(x))
        return self._bow(self._descend(x), off)

    def transform_words(
        self, descriptors: np.ndarray, offsets: np.ndarray, *, engine: Engine | None = None
    ) -> tuple[sp.csr_matrix, np.ndarray]:
        """:meth:`transform` and every descriptor's word ((M,) int64, = :meth:`words`), in one
        descent of the tree (on the workers of a distributed ``engine``, in blocks of rows).

        Examples
        --------
        >>> import numpy as np
        >>> x = np.array([[0.0], [0.1], [5.0], [5.1], [9.0], [9.1]], np.float32)
        >>> voc = VocabularyTree(branching=3, levels=1).fit(x, [0, 2, 4, 6])
        >>> v, w = voc.transform_words(x, [0, 3, 6])
        >>> bool((v != voc.transform(x, [0, 3, 6])).nnz == 0), w.tolist() == voc.words(x).tolist()
        (True, True)
        """
        x = self._check_query(descriptors)
        off = _as_offsets(offsets, len(x))
        words = self._descend(x, engine)
        return self._bow(words, off), words

    def _bow(self, words: np.ndarray, off: np.ndarray) -> sp.csr_matrix:
        """:meth:`transform` from every descriptor's word and the images' offsets."""
        indptr, indices, data = _tree().tfidf_rows(words, off, self.idf_)
        idx_dtype = np.int32 if self.n_words_ < 2**31 else np.int64
        return _csr(data, indices.astype(idx_dtype), indptr.astype(idx_dtype), self.n_words_)

    # -- files --------------------------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """Write the vocabulary to a file (:func:`topomap.io.mapfile.save_vocabulary`).

        The same fitted tree always gives the same bytes.
        """
        from topomap.io.mapfile import save_vocabulary

        save_vocabulary(self, path)

    def to_arrays(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The fitted tree as JSON-able ``meta`` and plain arrays (for embedding in maps)."""
        self._check_fitted()
        meta = {
            "branching": int(self.branching),
            "levels": int(self.levels),
            "seed": None if self.seed is None else int(self.seed),
            "max_descriptors": None if self.max_descriptors is None else int(self.max_descriptors),
            "n_iter": int(self.n_iter),
            "node_sample": None if self.node_sample is None else int(self.node_sample),
            "binary": bool(self.binary_),
            "n_features_in": int(self.n_features_in_),
            "n_words": int(self.n_words_),
            "n_training_images": int(self.n_training_images_),
        }
        arrays = {"idf": self.idf_}
        for i, (c, ch) in enumerate(zip(self.level_centres_, self.level_children_, strict=True)):
            arrays[f"centres_{i + 1}"] = c
            arrays[f"children_{i + 1}"] = ch
        return meta, arrays

    @classmethod
    def load(cls, path: str | Path, *, limits: BundleLimits | None = None) -> VocabularyTree:
        """Read a vocabulary written by :meth:`save`, checking everything first.

        :func:`topomap.io.mapfile.load_vocabulary`; ``limits`` bounds the file's sizes
        (:class:`~topomap.io.bundle.BundleLimits`).

        Raises
        ------
        MapFileError
            Missing, truncated, altered or inconsistent file.

        Examples
        --------
        >>> import tempfile, numpy as np
        >>> from pathlib import Path
        >>> x = np.random.default_rng(1).random((50, 8), dtype=np.float32)
        >>> voc = VocabularyTree(branching=3, levels=2).fit(x, [0, 25, 50])
        >>> p = Path(tempfile.mkdtemp()) / "voc.bundle"
        >>> voc.save(p)
        >>> back = VocabularyTree.load(p)
        >>> bool((back.words(x) == voc.words(x)).all())
        True
        """
        from topomap.io.mapfile import load_vocabulary

        return load_vocabulary(path, limits=limits)

    @staticmethod
    def check_layout(meta: dict[str, Any], arrays: Mapping[str, Shaped]) -> None:
        """Refuse ``meta`` and ``arrays`` unless they describe one tree, from shapes alone.

        ``arrays`` may hold arrays or :class:`~topomap.io.bundle.ArrayHeader` objects (a file's
        headers, checked before its data is read). Checks the parameters, the exact set of
        array names, every level's centres ``(n_l, D)`` and child table ``(n_{l-1}, K)``
        int32, and the word weights ``(n_L,)`` float32.

        Raises
        ------
        InputError
            Naming the first problem.
        """
        what = "vocabulary"
        if not isinstance(meta, dict):
            raise InputError(None, f"{what}: no parameters")
        extra = set(meta) - _META_KEYS
        missing = _META_KEYS - {"node_sample"} - set(meta)  # older files have no node_sample
        if extra or missing:
            raise InputError(
                None, f"{what}: unknown entries {sorted(extra)} / missing {sorted(missing)}"
            )
        levels = meta_int(meta, "levels", 1, _MAX_LEVELS, what=what)
        k = meta_int(meta, "branching", 2, 1 << 16, what=what)
        d = meta_int(meta, "n_features_in", 1, None, what=what)
        n_words = meta_int(meta, "n_words", 1, None, what=what)
        meta_int(meta, "n_training_images", 0, None, what=what)
        meta_int(meta, "n_iter", 1, None, what=what)
        for key, lo in (("seed", None), ("max_descriptors", 1), ("node_sample", k)):
            if meta.get(key) is not None:
                meta_int(meta, key, -(1 << 63) if lo is None else lo, None, what=what)
        if not isinstance(meta["binary"], bool):
            raise InputError(None, f"{what}: binary must be true or false")
        names = {"idf"} | {f"{p}_{i + 1}" for p in ("centres", "children") for i in range(levels)}
        if set(arrays) != names:
            odd = sorted(set(arrays) ^ names)[:4]
            raise InputError(None, f"{what}: arrays {odd} missing or not part of a tree")
        n_parent, stored, blocks = 1, 0, 0
        width = -(-d // 8) * 8 if meta["binary"] else 4 * d  # bytes of one descent row
        for i in range(levels):
            c, ch = arrays[f"centres_{i + 1}"], arrays[f"children_{i + 1}"]
            where = f"{what} level {i + 1}"
            check_shape(
                c, f"{where} centres", np.uint8 if meta["binary"] else np.float32, (None, d)
            )
            check_shape(ch, f"{where} children", np.int32, (n_parent, k))
            if c.shape[0] == 0:
                raise InputError(None, f"{where}: no nodes")
            stored += c.shape[0] * width
            blocks += n_parent * k * width  # the (K, P, W) descent table of this level
            n_parent = c.shape[0]
        check_shape(arrays["idf"], f"{what} word weights", np.float32, (n_parent,))
        # padding slots are copied into the descent tables: a real tree pads a few slots a
        # node, a crafted one (huge K, one child each) would make tables far beyond the file
        if blocks > max(_MAX_PADDING * stored, _SMALL_TABLES):
            raise InputError(
                None, f"{what}: descent tables of {blocks} bytes for {stored} bytes of centres"
            )
        if n_words != n_parent:
            raise InputError(None, f"{what}: {n_words} words declared, {n_parent} stored")

    @classmethod
    def from_arrays(
        cls,
        meta: dict[str, Any],
        arrays: Mapping[str, np.ndarray],
        *,
        path: str | Path | None = None,
    ) -> VocabularyTree:
        """Rebuild a tree from :meth:`to_arrays` output, checking everything first.

        Beyond :meth:`check_layout`: every child id is a node of the next level and every
        node has exactly one parent, centres and word weights are finite, weights are
        ``>= 0``. ``path`` only names the file in error messages.

        Raises
        ------
        MapFileError
            ``"inconsistent vocabulary: <problem>"``.

        Examples
        --------
        >>> import numpy as np
        >>> x = np.random.default_rng(1).random((50, 8), dtype=np.float32)
        >>> voc = VocabularyTree(branching=3, levels=2).fit(x, [0, 25, 50])
        >>> meta, arrays = voc.to_arrays()
        >>> VocabularyTree.from_arrays(meta, arrays).n_words_ == voc.n_words_
        True
        >>> arrays["children_2"] = arrays["children_2"] * 0  # one node, many parents
        >>> try:
        ...     VocabularyTree.from_arrays(meta, arrays)
        ... except MapFileError as e:
        ...     print(e)
        inconsistent vocabulary: level 2: every node needs exactly one parent
        """
        try:
            cls.check_layout(meta, arrays)
            voc = cls(
                branching=meta["branching"],
                levels=meta["levels"],
                seed=meta["seed"],
                max_descriptors=meta["max_descriptors"],
                n_iter=meta["n_iter"],
                # files written before node sampling existed trained every node on all rows
                node_sample=meta.get("node_sample"),
            )
            voc._check_params()
            levels = voc.levels
            centres = tuple(np.asarray(arrays[f"centres_{i + 1}"]) for i in range(levels))
            children = tuple(np.asarray(arrays[f"children_{i + 1}"]) for i in range(levels))
            idf = np.asarray(arrays["idf"])
            for i, (c, ch) in enumerate(zip(centres, children, strict=True)):
                where = f"level {i + 1}"
                check_range(ch, f"{where} children", 0, len(c))
                if not _one_parent_each(ch, len(c)):
                    raise InputError(None, f"{where}: every node needs exactly one parent")
                if not meta["binary"]:
                    check_finite(c, f"{where} centres")
            check_finite(idf, "word weights")
            if idf.size and float(idf.min()) < 0:
                raise InputError(None, "word weights must be >= 0")
            voc.binary_ = bool(meta["binary"])
            voc.n_features_in_ = int(meta["n_features_in"])
            voc.level_centres_ = centres
            voc.level_children_ = children
            voc.n_words_ = len(centres[-1])
            voc.idf_ = idf
            voc.n_training_images_ = int(meta["n_training_images"])
            voc._compile()
        except InputError as exc:
            problem = exc.problem.removeprefix("vocabulary: ").removeprefix("vocabulary ")
            raise MapFileError(path, f"inconsistent vocabulary: {problem}") from None
        return voc


def _descend_task(x: np.ndarray, tree: VocabularyTree) -> np.ndarray:
    """Words of checked descriptors ``x`` in one thread (a task of a distributed descent)."""
    if tree.binary_:
        x = _padded_words(x, tree._tables().width)
    out = np.empty(len(x), np.int64)
    tree._descend_rows(x, out, 0, len(x))
    return out


def _one_parent_each(children: np.ndarray, n_nodes: int) -> bool:
    """Whether the child table names every one of ``n_nodes`` nodes under exactly one parent.

    Padding slots repeat a real child of the same parent, so a node may appear several times,
    but in one row only: each node records the last row naming it, and every entry must then
    name a node whose record is its own row (ids already checked to be in range). Two passes
    over the table; sorting every row, as the check did before, cost 5x more when loading.
    """
    rows = np.arange(len(children), dtype=np.int32)[:, None]
    parent = np.full(n_nodes, -1, np.int32)
    parent[children] = rows
    return bool((parent >= 0).all()) and bool((parent[children] == rows).all())


# --------------------------------------------------------------------------------------------
# flat baseline


def flat_words(descriptors: np.ndarray, centres: np.ndarray, binary: bool) -> np.ndarray:
    """Nearest of all ``centres`` for every descriptor, by brute force (ties: lowest index).

    The exact quantiser a vocabulary tree approximates; the benchmark compares the two with the
    same words (``flat_words(x, voc.level_centres_[-1], voc.binary_)``). Cost is O(M × n_words).

    Parameters
    ----------
    descriptors : (M, D) uint8 or float32
    centres : (n_words, D), same dtype
    binary : bool
        Hamming (packed bits) when True, L2 otherwise.

    Returns
    -------
    (M,) int64

    Examples
    --------
    >>> import numpy as np
    >>> c = np.array([[0b0000_0000], [0b1111_0000]], np.uint8)
    >>> flat_words(np.array([[0b0111_0000], [0b0000_0001]], np.uint8), c, True).tolist()
    [1, 0]
    """
    x, is_binary = _as_descriptors(descriptors)
    c, c_binary = _as_descriptors(centres, "centres")
    if is_binary != binary or c_binary != binary or x.shape[1] != c.shape[1]:
        raise InputError(
            None,
            f"descriptors {x.dtype}{x.shape} and centres {c.dtype}{c.shape} do not match "
            f"binary={binary}",
        )
    out = np.empty(len(x), np.int64)
    if len(c) == 0:
        if len(x):
            raise InputError(None, "no centres")
        return out
    if binary:
        width = -(-x.shape[1] // 8) * 8
        xw = _padded_words(x, width)
        cw = [np.ascontiguousarray(col) for col in _padded_words(c, width).T]
        step = max(1, (1 << 20) // len(c))
        for s in range(0, len(x), step):
            xs = xw[s : s + step]
            dist = np.zeros((len(xs), len(c)), np.uint32)
            for j, col in enumerate(cw):
                dist += np.bitwise_count(xs[:, j, None] ^ col[None, :])
            out[s : s + step] = dist.argmin(axis=1)
    else:
        c2 = np.einsum("nd,nd->n", c, c)
        step = max(1, (1 << 22) // len(c))
        for s in range(0, len(x), step):
            xs = x[s : s + step]
            d = c2[None, :] - 2.0 * (xs @ c.T)  # |x|² is the same for every centre
            out[s : s + step] = d.argmin(axis=1)
    return out
