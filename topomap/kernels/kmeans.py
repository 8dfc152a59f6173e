"""k-means (L2) and k-majority (Hamming) with k-means++ seeding, alone or in many groups.

Every clustering here runs the same Lloyd loop, :func:`lloyd` (assign, update the centres,
stop a group once its labels are stable); centres are means accumulated in float64, or
bitwise majorities as DBoW2 (a bit is set when at least half of the members have it;
:func:`cluster_centres`, :func:`centre_update`). What differs is the layout of the rows, the
seeding rule and the nearest-centre arithmetic, each of which decides the words a model
ends with:

* :func:`kmeans`: one set of rows (the cells of an inverted-file index).
* :func:`grouped_kmeans`: many small groups at once, given as lists of rows (the per-region
  vocabularies): groups of similar sizes are padded into one ``(L, n, .)`` array, so seeding
  (:func:`grouped_plusplus`) and every Lloyd step are a few whole-array operations instead
  of thousands of small k-means; distances are the BLAS ``|c|^2 - 2x·c`` of
  :mod:`topomap.kernels.nn`, as their later searches.
* :func:`sorted_kmeans`: a few large groups of rows sorted by group (the nodes of one level
  of a vocabulary tree), seeded all at once (:func:`sorted_plusplus`), with the exact
  distances (:func:`nearest_slots`) the tree's descent uses, in threads.

Seeding is k-means++: the next seed is drawn with probability proportional to D^p, D the
distance to the nearest seed so far (:func:`seed_weights`, the one weight rule of every
seeder). Float rows take squared L2 (p = 2). Binary rows take p = :data:`BINARY_SEED_POWER`
= 2 (squared Hamming) in :func:`kmeans` and the per-region vocabularies, and p =
:data:`TREE_SEED_POWER` = 1 (DBoW2's rule) in the nodes of a vocabulary tree. D was
measured worse for the per-region vocabularies (1600-frame synthetic map, 134 sunny / night
queries, three seeds: query descriptors voting as their exact nearest map descriptor 78.3 /
74.3 % with D against 78.8 / 74.6 % with D^2, mean distance to the nearest own-region word
24.05 against 23.48 bits); in the tree D^2 improved nothing
(``benchmarks/bench_tree_seeding.py``, three seeds: on ``bow_bench`` 2 % fewer words, 0.1 bits
farther from held-out descriptors, TF-IDF Recall@1 85.36 against 85.39 %; on 1600-frame
bag-of-words maps of the synthetic world BoW localization 0.75-1 point lower).
The three seeders draw their random numbers in different orders over different layouts
(one ``rng.integers`` start then one draw a round for one set; one draw per group and round
over groups of sorted rows, with per-level cumulative sums; one per batch of padded
groups, with per-group sums), and every stored tree and map depends on those orders and
sums, so the draws are not expressed through one another.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> x = np.r_[rng.normal(0, 0.1, (20, 2)), rng.normal(5, 0.1, (20, 2))].astype(np.float32)
>>> c = kmeans(x, 2, False, np.random.default_rng(1), n_iter=5, plusplus=True)
>>> sorted(np.round(c.mean(axis=1)).astype(int).tolist())
[0, 5]
>>> groups = [np.arange(20), np.arange(20, 40)]
>>> g = grouped_kmeans(x, groups, np.array([1, 1]), False, np.random.default_rng(1), 3,
...                    plusplus=True)
>>> np.round(g).astype(int).tolist()
[[0, 0], [5, 5]]
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from scipy import sparse

from topomap.kernels.nn import (
    Rows,
    assign,
    distances,
    hamming_rows,
    in_threads,
    nearest_slot_binary,
    nearest_slot_float,
    prep_queries,
    slot_chunk,
    slot_key_dtype,
    sqdist_rows,
    to_words,
)

__all__ = [
    "BINARY_SEED_POWER",
    "GROUP_BATCH",
    "SEED_BATCH",
    "TREE_SEED_POWER",
    "centre_update",
    "cluster_centres",
    "group_distances",
    "grouped_kmeans",
    "grouped_nearest",
    "grouped_plusplus",
    "kmeans",
    "lloyd",
    "nearest_slots",
    "padded",
    "padded_centres",
    "plusplus_seeds",
    "seed_weights",
    "size_batches",
    "sorted_kmeans",
    "sorted_plusplus",
]

#: Exponent p of the seeding weights D^p of binary rows in :func:`kmeans` and
#: :func:`grouped_kmeans` (module docstring; ``benchmarks/bench_region_vocabularies.py``
#: compares 1, DBoW2's rule, and 2).
BINARY_SEED_POWER = 2
#: The same exponent for the binary nodes of a vocabulary tree (:func:`sorted_kmeans`): DBoW2's
#: D (``benchmarks/bench_tree_seeding.py`` compares it with D^2).
TREE_SEED_POWER = 1
# Elements of one padded (groups x rows x centres) distance array in grouped k-means.
GROUP_BATCH = 1 << 18
# Padded (groups x rows) elements seeded together by k-means++: its steps touch one distance
# per row, so batches of GROUP_BATCH / k would leave numpy's per-call overhead dominant
SEED_BATCH = 1 << 16


def cluster_centres(
    x: np.ndarray, rows: np.ndarray, key: np.ndarray, binary: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Centres of the clusters of rows ``x[rows]`` labelled ``key``: (keys present, centres).

    Binary: bitwise majority, a bit is set when at least half of the members have it (DBoW2's
    ``>= ceil(n/2)`` rule). Members are sorted by cluster and their bits summed along
    contiguous rows of a transposed copy (``reduceat`` over axis 0 of a (n, W) array is ~10x
    slower), eight counters at a time in the byte lanes of uint64 words (SWAR), in blocks of
    at most 255 members so a lane never overflows. Float: the mean (pass float64 ``x`` to
    accumulate in float64).
    """
    order = np.argsort(key)
    ks = key[order]
    new = np.empty(len(ks), bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    sizes = np.diff(starts, append=len(ks))
    members = rows[order]
    n_keys = len(starts)
    if not binary:
        # sums as a sparse one-hot product (members sorted, so the CSR arrays come for free):
        # ~7x faster than reduceat over a transposed copy
        onehot = sparse.csr_matrix(
            (np.ones(len(ks)), members, np.append(starts, len(ks))), shape=(n_keys, len(x))
        )
        return ks[starts], ((onehot @ x) / sizes[:, None]).astype(np.float32)
    # (B, members) uint64 for B descriptor bytes: byte i of lanes[j, m] is bit i of byte j of
    # member m (unpackbits on a flat array is ~4x faster than a 256-entry table lookup)
    member_bytes = np.ascontiguousarray(x.view(np.uint8)[members].T)
    n_bytes = len(member_bytes)
    lanes = np.unpackbits(member_bytes.ravel()).view(np.uint64).reshape(n_bytes, -1)
    if sizes.max() <= 255:
        # all in SWAR: adding 128 - ceil(size/2) to every byte counter sets its top bit exactly
        # when the bit has a majority (no byte overflows: count + 128 - ceil(size/2) <= 255);
        # the multiply then gathers the eight top bits of a word into one byte, bit 7 first
        counts = np.add.reduceat(lanes, starts, axis=1)
        counts += ((128 - (sizes + 1) // 2) * 0x0101010101010101).astype(np.uint64)
        counts &= 0x8080808080808080
        counts >>= 7
        counts *= 0x8040201008040201
        counts >>= 56
        centres = counts.astype(np.uint8).T
        return ks[starts], np.ascontiguousarray(centres).view(np.uint64)
    # large clusters: byte counters summed over blocks of <= 255 members, then blocks in int32
    pos = np.arange(len(ks)) - np.repeat(starts, sizes)
    block = np.flatnonzero(new | (pos % 255 == 0))
    part = np.add.reduceat(lanes, block, axis=1).view(np.uint8)
    part = np.ascontiguousarray(
        part.reshape(n_bytes, len(block), 8).transpose(0, 2, 1), dtype=np.int32
    )
    counts = np.add.reduceat(part, np.searchsorted(block, starts), axis=2)
    major = counts.transpose(0, 2, 1) >= ((sizes + 1) // 2)[None, :, None]
    centres = np.packbits(major, axis=-1).reshape(n_bytes, n_keys).T
    return ks[starts], np.ascontiguousarray(centres).view(np.uint64)


def seed_weights(d: np.ndarray, binary: bool, power: int) -> np.ndarray:
    """k-means++ sampling weights D^p of distances ``d`` to the nearest seed (float64).

    Binary rows: ``d`` is the Hamming distance and the weight ``d ** power``. Float rows: ``d``
    is the squared L2 distance already, taken as is (D^2).

    Examples
    --------
    >>> seed_weights(np.array([0.0, 1.0, 3.0]), True, 2).tolist()
    [0.0, 1.0, 9.0]
    >>> seed_weights(np.array([0.0, 1.0, 3.0]), True, 1).tolist()
    [0.0, 1.0, 3.0]
    >>> seed_weights(np.array([4.0]), False, 1).tolist()  # squared L2 is D^2 whatever power
    [4.0]
    """
    if not binary or power == 1:
        return d
    return d * d if power == 2 else d**power


def plusplus_seeds(
    data: np.ndarray,
    k: int,
    binary: bool,
    rng: np.random.Generator,
    *,
    power: int | None = None,
) -> np.ndarray:
    """k-means++ seeding (D^p sampling in Hamming, D^2 in L2): indices of k distinct rows.

    ``power``: p for binary rows (default :data:`BINARY_SEED_POWER`).
    """
    p = BINARY_SEED_POWER if power is None else power
    q = prep_queries(data, binary)
    rows = Rows(data, binary)
    n = len(data)
    # small sets: one (n, n) matrix of sampling weights (<= 8 MB) turns each of the k
    # sequential steps into a few cheap vector operations
    table = n <= 1024

    def weights(index: np.ndarray | slice) -> np.ndarray:
        d = distances(q[index], rows).astype(np.float64)
        if binary:
            return seed_weights(d, True, p)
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


def centre_update(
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
        present, major = cluster_centres(to_words(data), np.arange(len(labels)), labels, True)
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


def lloyd(
    assign: Callable[[np.ndarray], np.ndarray],
    update: Callable[[np.ndarray, np.ndarray], None],
    group: np.ndarray,
    n_iter: int,
    *,
    final_labels: bool = True,
) -> np.ndarray:
    """Lloyd iterations over groups of rows: the one loop behind every k-means here.

    Starts from ``assign`` of every row, then at most ``n_iter`` times: ``update`` the centres
    from the labels, ``assign`` again. A group whose labels did not change has converged for
    good (same members, same centres), so later steps only revisit the groups still moving:
    each group ends as if it had been clustered alone, whatever the others do. ``assign`` and
    ``update`` are the caller's, so each model keeps the distance arithmetic it is later
    searched with.

    Parameters
    ----------
    assign : callable (rows) -> labels
        The nearest centre of each of ``rows`` (a sorted subset of ``arange(n)`` made of
        whole groups), in the caller's numbering of centres.
    update : callable (rows, labels) -> None
        Recompute, in place, the centres of the clusters of ``rows`` (whole groups) from
        their ``labels``; a cluster without members keeps its centre.
    group : (n,) int
        The group of every row (>= 0); groups share no centre.
    n_iter : int
        Centre updates at most.
    final_labels : bool
        Assign the rows once more after the last update (the labels returned are then those
        of the final centres); False skips that last search when only the centres matter.

    Returns
    -------
    (n,) labels
        The last labels ``assign`` gave.

    Examples
    --------
    One-dimensional 2-means in two groups, centres stored per group:

    >>> import numpy as np
    >>> x = np.array([0.0, 1.0, 9.0, 10.0, 0.0, 2.0, 3.0])
    >>> group = np.array([0, 0, 0, 0, 1, 1, 1])
    >>> centres = np.array([[0.0, 1.0], [0.0, 2.0]])  # (group, slot)
    >>> def assign(rows):
    ...     return np.abs(x[rows, None] - centres[group[rows]]).argmin(axis=1)
    >>> def update(rows, labels):
    ...     for g, j in set(zip(group[rows].tolist(), labels.tolist())):
    ...         centres[g, j] = x[rows][(group[rows] == g) & (labels == j)].mean()
    >>> lloyd(assign, update, group, 10).tolist()
    [0, 0, 1, 1, 0, 1, 1]
    >>> centres.tolist()
    [[0.5, 9.5], [0.0, 2.5]]
    """
    rows = np.arange(len(group))
    labels = assign(rows)
    for step in range(n_iter):
        update(rows, labels[rows])
        if step == n_iter - 1 and not final_labels:
            break
        new = assign(rows)
        changed = new != labels[rows]
        labels[rows] = new
        if not changed.any():
            break
        moving = np.zeros(int(group.max()) + 1, bool)
        moving[group[rows][changed]] = True
        rows = rows[moving[group[rows]]]
    return labels


def kmeans(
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
        start = plusplus_seeds(data, k, binary, rng)
    else:
        start = np.sort(rng.choice(n, k, replace=False))
    centres = data[start].copy()
    q = prep_queries(data, binary)

    def update(rows: np.ndarray, labels: np.ndarray) -> None:  # one group: rows are all rows
        nonlocal centres
        centres = centre_update(data, labels, centres, binary)

    lloyd(
        lambda rows: assign(q, Rows(centres, binary)),
        update,
        np.zeros(n, np.intp),
        n_iter,
        final_labels=False,
    )
    return centres


def nearest_slots(
    x: np.ndarray, group: np.ndarray, centres: np.ndarray, binary: bool, *, workers: int = 1
) -> np.ndarray:
    """Each row's nearest of its group's K centres, by exact distances (lowest slot on ties).

    The kernel of :func:`sorted_kmeans`; a vocabulary tree descends with the same
    :func:`~topomap.kernels.nn.nearest_slot_binary` and
    :func:`~topomap.kernels.nn.nearest_slot_float`, so training and descent break ties alike.

    Parameters
    ----------
    x : (n, W) uint64 or (n, D) float32
        Prepared rows (:func:`~topomap.kernels.nn.prep_queries`).
    group : (n,) int
        Group of every row: a column of ``centres``.
    centres : (K, G, W) uint64 or (K, G, D) float32
        K centres per group (slot-major).
    binary : bool
    workers : int
        Threads sharing the rows; the result does not depend on it.

    Returns
    -------
    (n,) intp
        Slots in ``[0, K)``.

    Examples
    --------
    >>> import numpy as np
    >>> centres = np.array([[[0.0], [10.0]], [[4.0], [20.0]]], np.float32)  # (K=2, G=2, D=1)
    >>> x = np.array([[3.0], [1.0], [14.0], [16.0]], np.float32)
    >>> nearest_slots(x, np.array([0, 0, 1, 1]), centres, False).tolist()
    [1, 0, 0, 1]
    """
    k = centres.shape[0]
    if binary:
        dtype, shift = slot_key_dtype(8 * x.shape[1], k)
        slots = np.arange(k, dtype=dtype)[:, None]
    chunk = slot_chunk(binary, k, x.shape[1])

    def rows(a: int, b: int) -> np.ndarray:
        out = np.empty(b - a, np.intp)
        for s in range(a, b, chunk):
            e = min(s + chunk, b)
            if binary:
                out[s - a : e - a] = nearest_slot_binary(x[s:e], group[s:e], centres, slots, shift)
            else:
                out[s - a : e - a] = nearest_slot_float(x[s:e], group[s:e], centres)
        return out

    cuts = np.linspace(0, len(x), workers + 1).astype(np.intp).tolist()
    parts = in_threads(rows, itertools.pairwise(cuts), workers)
    return np.concatenate(parts) if parts else np.empty(0, np.intp)


def sorted_plusplus(
    x: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    k: int,
    binary: bool,
    rng: np.random.Generator,
    *,
    power: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """k-means++ seeds in every group of rows sorted by group, all groups each round.

    The next seed of a group is drawn with probability proportional to :func:`seed_weights`
    of the distance to its nearest seed so far: D^p for Hamming (p = ``power``, default
    :data:`TREE_SEED_POWER` = 1, the k-medians analogue DBoW2 uses), D² for L2; one
    draw per group every round, so the stream does not depend on the data. A group whose
    remaining weight is 0 has no distinct row left and keeps fewer seeds. The layout suits a
    few large groups (the nodes of a vocabulary tree level); :func:`grouped_plusplus` pads
    many small ones into one array.

    Parameters
    ----------
    x : (n, W) uint64 or (n, D) float32
        Prepared rows, sorted by group.
    group : (n,) int
        Non-decreasing group ids in ``[0, n_groups)``, every group non-empty.
    n_groups : int
    k : int
        Seeds wanted per group.
    binary : bool
    rng : numpy.random.Generator
    power : int or None
        Exponent p of the binary weights D^p (None: :data:`TREE_SEED_POWER`).

    Returns
    -------
    chosen : (k, n_groups) intp
        Row indices; slots past a group's seeds repeat its first seed.
    n_seeds : (n_groups,) intp
        Distinct seeds per group.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0], [0.0], [1.0], [7.0], [7.0], [8.0]], np.float32)
    >>> chosen, n_seeds = sorted_plusplus(x, np.array([0, 0, 0, 1, 1, 1]), 2, 3, False,
    ...                                   np.random.default_rng(0))
    >>> n_seeds.tolist(), sorted(x[chosen[:2, 1], 0].tolist())
    ([2, 2], [7.0, 8.0])
    """
    p = TREE_SEED_POWER if power is None else power
    sizes = np.bincount(group, minlength=n_groups)
    ends = np.cumsum(sizes)
    starts = ends - sizes

    def dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return seed_weights(hamming_rows(a, b), True, p) if binary else sqdist_rows(a, b)

    chosen = np.empty((k, n_groups), np.intp)
    chosen[0] = starts + np.minimum((rng.random(n_groups) * sizes).astype(np.intp), sizes - 1)
    mind = dist(x, x[chosen[0]][group])
    n_seeds = np.ones(n_groups, np.intp)
    for r in range(1, k):
        cs = np.cumsum(mind)
        base = np.where(starts > 0, cs[np.maximum(starts - 1, 0)], 0.0)
        total = cs[ends - 1] - base
        live = total > 0
        # one draw per group every round, live or not: the stream does not depend on the data
        target = base + rng.random(n_groups) * total
        pick = np.clip(np.searchsorted(cs, target, side="right"), starts, ends - 1)
        chosen[r] = np.where(live, pick, chosen[0])
        n_seeds += live
        mind = np.minimum(mind, dist(x, x[chosen[r]][group]))
    return chosen, n_seeds


def sorted_kmeans(
    x: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    k: int,
    binary: bool,
    rng: np.random.Generator,
    n_iter: int,
    *,
    sample: int | None = None,
    workers: int = 1,
    power: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """k-means / k-majority with up to ``k`` centres in every group of rows sorted by group.

    :func:`sorted_plusplus` seeds, then :func:`lloyd` with :func:`nearest_slots` and
    :func:`cluster_centres` (float means accumulated in float64); a vocabulary tree fits one
    level with it. Groups are refined in parts of contiguous rows, in threads: no random
    draw happens there and groups are independent, so the result does not depend on
    ``workers``.

    Parameters
    ----------
    x : (n, W) uint64 or (n, D) float32
        Prepared rows, sorted by group.
    group : (n,) int
        Non-decreasing group ids in ``[0, n_groups)``, every group with at least ``k`` rows.
    n_groups, k : int
    binary : bool
    rng : numpy.random.Generator
    n_iter : int
        Centre updates at most (a group stops once its labels are stable).
    sample : int or None
        A group with more rows fits its centres on a seeded sample of this many of them
        (>= ``k``), then every row goes to its nearest centre.
    workers : int
    power : int or None
        Exponent of the binary seeding weights (:func:`sorted_plusplus`; None:
        :data:`TREE_SEED_POWER`).

    Returns
    -------
    centres : (k, n_groups, W|D)
        Slot-major; slots past a group's distinct seeds hold its first centre.
    labels : (n,) intp
        Every row's slot (nearest of its group's final centres).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0], [0.2], [5.0], [5.2], [1.0], [1.1], [9.0]], np.float32)
    >>> centres, labels = sorted_kmeans(x, np.array([0, 0, 0, 0, 1, 1, 1]), 2, 2, False,
    ...                                 np.random.default_rng(0), 10)
    >>> sorted(centres[:, 0, 0].round(1).tolist())
    [0.1, 5.1]
    >>> bool(labels[0] == labels[1] != labels[2] == labels[3])
    True
    """
    sizes = np.bincount(group, minlength=n_groups)
    if sample is not None and sizes.max() > sample:
        # rank of every row in a random order within its group; a group's first ``sample``
        # rows in that order are its sample (kept in row order, so group stays sorted)
        order = np.lexsort((rng.random(len(x)), group))
        rank = np.empty(len(x), np.intp)
        rank[order] = np.arange(len(x)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
        fit = np.flatnonzero(rank < sample)
        centres = sorted_kmeans(
            x[fit], group[fit], n_groups, k, binary, rng, n_iter, workers=workers, power=power
        )[0]
        return centres, nearest_slots(x, group, centres, binary, workers=workers)
    chosen, n_seeds = sorted_plusplus(x, group, n_groups, k, binary, rng, power=power)
    centres = x[chosen]  # (K, G, .)
    pad = np.arange(k)[:, None] >= n_seeds[None, :]
    ends = np.cumsum(sizes)
    starts = ends - sizes
    n_parts = min(n_groups, 2 * workers) if workers > 1 else 1
    cuts = np.unique(np.searchsorted(ends, np.linspace(0, len(x), n_parts + 1)[1:-1], "right"))
    bounds = np.r_[0, cuts[(cuts > 0) & (cuts < n_groups)], n_groups]

    def part(g0: int, g1: int) -> tuple[np.ndarray, np.ndarray]:
        r0, r1 = starts[g0], ends[g1 - 1]
        c = np.ascontiguousarray(centres[:, g0:g1])
        return c, _sorted_lloyd(x[r0:r1], group[r0:r1] - g0, c, pad[:, g0:g1], binary, n_iter)

    labels = np.empty(len(x), np.intp)
    spans = list(itertools.pairwise(bounds.tolist()))
    for (g0, g1), (c, lab) in zip(spans, in_threads(part, spans, workers), strict=True):
        centres[:, g0:g1] = c
        labels[starts[g0] : ends[g1 - 1]] = lab
    return centres, labels


def _sorted_lloyd(
    x: np.ndarray,
    group: np.ndarray,
    centres: np.ndarray,
    pad: np.ndarray,
    binary: bool,
    n_iter: int,
) -> np.ndarray:
    """:func:`lloyd` on ``centres`` (K, G, .) in place, padding slots ``pad`` (K, G): labels."""
    k, n_groups = pad.shape
    flat = centres.reshape(k * n_groups, -1)
    values = x if binary else x.astype(np.float64)  # float means accumulate in float64

    def assign(rows: np.ndarray) -> np.ndarray:
        if len(rows) == len(x):
            return nearest_slots(x, group, centres, binary)
        return nearest_slots(x[rows], group[rows], centres, binary)

    def update(rows: np.ndarray, labels: np.ndarray) -> None:
        present, c = cluster_centres(values, rows, labels * n_groups + group[rows], binary)
        flat[present] = c  # empty clusters keep their previous centre
        centres[pad] = np.broadcast_to(centres[0], centres.shape)[pad]

    return lloyd(assign, update, group, n_iter)


def group_distances(x: np.ndarray, c: np.ndarray, binary: bool) -> np.ndarray:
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


def size_batches(n: np.ndarray, k: np.ndarray, budget: int = GROUP_BATCH) -> list[np.ndarray]:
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


def padded(groups: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(L, max n) row indices of the groups (0 in the padding) and the mask of real rows."""
    sizes = np.array([len(g) for g in groups])
    valid = np.arange(sizes.max())[None, :] < sizes[:, None]
    pos = np.zeros(valid.shape, np.int64)
    pos[valid] = np.concatenate(groups)
    return pos, valid


def padded_centres(
    centres: np.ndarray, ks: np.ndarray, binary: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Prepared (L, max k, .) centres of L groups and the (L, 1, max k) padding penalty.

    ``centres`` (sum ks, D) in group order; the penalty (0 or far beyond any distance)
    keeps padding centres from ever being nearest.
    """
    cvalid = np.arange(ks.max())[None, :] < ks[:, None]
    prepared = prep_queries(centres, binary)
    c = np.zeros((len(ks), cvalid.shape[1], prepared.shape[1]), prepared.dtype)
    c[cvalid] = prepared
    if binary:
        penalty = np.where(cvalid, 0, 1 << 20).astype(np.int32)
    else:
        penalty = np.where(cvalid, 0.0, np.inf).astype(np.float32)
    return c, penalty[:, None, :]


def grouped_nearest(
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
        step = max(1, GROUP_BATCH // int(ks[g]))
        for a in range(0, len(rows), step):
            piece_group.append(g)
            piece_rows.append(rows[a : a + step])
    pg = np.array(piece_group)
    labels: list[np.ndarray] = [np.empty(0, np.int64)] * len(piece_rows)
    for batch in size_batches(np.array([len(r) for r in piece_rows]), ks[pg]):
        members = pg[batch]
        cidx = np.concatenate([np.arange(starts[g], starts[g + 1]) for g in members])
        c, penalty = padded_centres(centres[cidx], ks[members], binary)
        pos, _ = padded([piece_rows[i] for i in batch])
        lab = (group_distances(q[pos], c, binary) + penalty).argmin(axis=2)
        for j, i in enumerate(batch):
            labels[i] = lab[j, : len(piece_rows[i])]
    out: list[list[np.ndarray]] = [[] for _ in groups]
    for g, lab in zip(piece_group, labels, strict=True):
        out[g].append(lab)
    return [np.concatenate(parts) for parts in out]


def grouped_plusplus(
    x: np.ndarray,
    valid: np.ndarray,
    ks: np.ndarray,
    binary: bool,
    rng: np.random.Generator,
    *,
    power: int | None = None,
) -> np.ndarray:
    """k-means++ seeding in L groups at once: (L, max k) row indices, -1 past each k.

    ``x`` (L, n, .) prepared rows, ``valid`` (L, n) marks real rows (the rest is padding),
    ``ks`` (L,) seeds wanted per group (<= its rows). Step j draws the j-th seed of every
    group, with probability :func:`seed_weights` (binary: D^``power``, default
    :data:`BINARY_SEED_POWER`) as :func:`plusplus_seeds`.
    """
    p = BINARY_SEED_POWER if power is None else power
    n_groups, n = valid.shape
    gid = np.arange(n_groups)
    chosen = np.full((n_groups, int(ks.max())), -1, np.int64)
    dmin = np.where(valid, np.inf, 0.0)
    i = np.minimum((rng.random(n_groups) * valid.sum(axis=1)).astype(np.int64), n - 1)
    for j in range(chosen.shape[1]):
        chosen[:, j] = np.where(j < ks, i, -1)
        if j == chosen.shape[1] - 1:
            break
        d = group_distances(x, x[gid, i][:, None], binary)[:, :, 0].astype(np.float64)
        if binary:
            d = seed_weights(d, True, p)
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


def grouped_kmeans(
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

    Like :func:`kmeans` in each group (k-means++ or distinct random rows as start, at most
    ``n_iter`` Lloyd steps of :func:`lloyd`, a group stopping once its labels are stable),
    but groups of similar sizes are padded into one (L, n, .) array, so seeding and every
    Lloyd step are a few whole-array operations instead of thousands of small k-means.
    """
    q = prep_queries(data, binary)
    sizes = np.array([len(g) for g in groups])
    # seeds first, in batches of their own (see SEED_BATCH): rows of data, per group
    seeds: list[np.ndarray] = [np.empty(0, np.int64)] * len(groups)
    for batch in size_batches(sizes, np.ones_like(ks), SEED_BATCH):
        kb = ks[batch]
        pos, valid = padded([groups[i] for i in batch])
        if plusplus:
            picked = grouped_plusplus(q[pos], valid, kb, binary, rng)
        else:  # distinct random rows: the first k of a random order of each group's rows
            keys = np.where(valid, rng.random(valid.shape), np.inf)
            picked = np.argsort(keys, axis=1)[:, : int(kb.max())]
        for j, g in enumerate(batch):
            seeds[g] = pos[j, picked[j, : kb[j]]]
    out: list[np.ndarray] = [np.empty((0, data.shape[1]), data.dtype)] * len(groups)
    for batch in size_batches(sizes, ks):
        kb = ks[batch]
        pos, valid = padded([groups[i] for i in batch])
        out_batch = _padded_lloyd(
            q[pos],
            valid,
            data[pos[valid]],
            data[np.concatenate([seeds[g] for g in batch])],
            kb,
            binary,
            n_iter,
        )
        for i, c in zip(batch, np.split(out_batch, np.cumsum(kb)[:-1]), strict=True):
            out[i] = c
    return np.concatenate(out)


def _padded_lloyd(
    x: np.ndarray,
    valid: np.ndarray,
    rows: np.ndarray,
    centres: np.ndarray,
    kb: np.ndarray,
    binary: bool,
    n_iter: int,
) -> np.ndarray:
    """:func:`lloyd` on one batch of padded groups: ``x`` (L, n, .) prepared rows, ``valid``
    (L, n), ``rows`` the real rows in group order, ``centres`` (sum kb, D) seeds: centres."""
    values = None if binary else rows.astype(np.float64)
    offsets = np.r_[0, np.cumsum(kb)[:-1]]
    group = np.repeat(np.arange(len(kb)), valid.sum(axis=1))

    def assign(sel: np.ndarray) -> np.ndarray:
        c, penalty = padded_centres(centres, kb, binary)
        if len(sel) == len(group):
            xs, vs, offs = x, valid, offsets
        else:  # the groups still moving, at the batch's padded sizes
            gs = np.unique(group[sel])
            xs, c, penalty, vs, offs = x[gs], c[gs], penalty[gs], valid[gs], offsets[gs]
        nearest = (group_distances(xs, c, binary) + penalty).argmin(axis=2)
        return (nearest + offs[:, None])[vs]

    def update(sel: np.ndarray, labels: np.ndarray) -> None:
        nonlocal centres
        if len(sel) == len(group):
            centres = centre_update(rows, labels, centres, binary, values)
        else:
            part = None if values is None else values[sel]
            centres = centre_update(rows[sel], labels, centres, binary, part)

    lloyd(assign, update, group, n_iter, final_labels=False)
    return centres
