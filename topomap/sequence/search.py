"""SeqSLAM-style sequence search over a difference matrix (METHODS.md §10h).

Milford & Wyeth's SeqSLAM (ICRA 2012; OpenSeqSLAM, Sünderhauf 2013): single-image matches of
tiny, patch-normalised thumbnails are weak, but a *sequence* of weak matches along a straight
line of the difference matrix is strong. Two steps:

1. **Local contrast enhancement**: each entry becomes ``(D - mean) / std`` of the entries of the
   same query column within ``enhance_window`` database frames, so that every query column
   has its own scale and a database region that is close to everything (a "hub") no longer
   wins every query.
2. **Trajectory search**: for query q and database frame i, the score is the mean enhanced
   difference along ``ds`` consecutive query frames q + k, crossing database frame
   i + round(v · k), for velocities v in [v_min, v_max]; the best db index per query is the
   lowest score over i and v.

Both run on blocks of query columns (enhanced in float32, transposed so that a query's row of
database differences is contiguous); within a block every trajectory offset is one shifted
slice added to an accumulator, so the work is ``ds`` x ``n_velocities`` array additions per
block, never a Python step per cell, and memory beyond the input is a few blocks. Velocities
whose rounded shifts agree share their partial sums. Matrices follow METHODS.md §11:
rows = database, columns = queries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import uniform_filter1d

from topomap.errors import InputError
from topomap.progress import progress
from topomap.sequence.distances import similarity_to_difference

if TYPE_CHECKING:
    from topomap.signatures.base import Signature

#: accumulator size (elements) kept small enough to stay in a core's L2 cache
_CACHE_ELEMENTS = 1 << 18


@dataclass(frozen=True)
class SequenceMatches:
    """Best database match of every query by sequence search.

    Attributes
    ----------
    best_db : (Q,) int64
        Database index of the best trajectory at each query.
    score : (Q,) float32
        Its mean enhanced difference (lower = better; 0 is an average database frame).
    velocity : (Q,) float32
        Database frames per query frame along the best trajectory.
    margin : (Q,) float32
        Best score outside ``uniqueness_window`` of ``best_db`` minus ``score`` (>= 0; larger
        = more distinctive; SeqSLAM's uniqueness test, as a difference so that it works for
        negative scores). inf when the whole database is within the window.
    ranked_db : (Q, K) int64
        The K best database indices, best first (``ranked_db[:, 0] == best_db``).
    ranked_similarity : (Q, K) float32
        Their scores negated (higher = better), as :class:`topomap.retrieval.Matches` wants.
    ds : int
        Sequence length used.

    Examples
    --------
    >>> d = np.ones((20, 10), dtype=np.float32)
    >>> d[np.arange(5, 15), np.arange(10)] = 0.0  # the queries replay database frames 5..14
    >>> m = seqslam(d, ds=4, enhance_window=None)
    >>> len(m), m.ds, m.best_db[:3].tolist(), m.velocity[:3].tolist()
    (10, 4, [5, 6, 7], [1.0, 1.0, 1.0])
    >>> bool((m.similarity == -m.score).all()), bool((m.margin > 0).all())
    (True, True)
    """

    best_db: np.ndarray
    score: np.ndarray
    velocity: np.ndarray
    margin: np.ndarray
    ranked_db: np.ndarray
    ranked_similarity: np.ndarray
    ds: int

    def __len__(self) -> int:
        return len(self.best_db)

    @property
    def similarity(self) -> np.ndarray:
        """(Q,) float32 top-1 score with higher = better (for precision-recall curves)."""
        return -self.score


def window_offsets(ds: int, anchor: str) -> np.ndarray:
    if anchor == "end":  # online: the last ds query frames, ending at the query
        return np.arange(-(ds - 1), 1)
    if anchor == "centre":  # offline: ds frames around the query, as OpenSeqSLAM
        return np.arange(ds) - ds // 2
    raise InputError(None, f"unknown anchor {anchor!r} (end, centre)")


def enhance_contrast(difference: np.ndarray, window: int | None = 10) -> np.ndarray:
    """SeqSLAM local contrast enhancement of a (db, Q) difference matrix, per query column.

    Parameters
    ----------
    difference : (Ndb, Q) array
    window : int or None
        Entry (i, q) is normalised by the mean and standard deviation of column q over
        database rows i - window//2 .. i + window//2 (clipped at the ends); None normalises
        each column as a whole (a z-score per query), better when consecutive database
        frames look alike for much longer than ``window``.

    Returns
    -------
    (Ndb, Q) float32

    Examples
    --------
    >>> e = enhance_contrast(np.array([[1.0], [2.0], [3.0]]), window=None)
    >>> np.round(e.ravel().astype(float), 3).tolist()
    [-1.225, 0.0, 1.225]
    """
    d = np.asarray(difference, dtype=np.float32)
    if d.ndim != 2:
        raise InputError(None, f"difference must be (db, Q), got shape {d.shape}")
    return _enhance_rows(np.ascontiguousarray(d.T), window).T


def _enhance_rows(dt: np.ndarray, window: int | None) -> np.ndarray:
    """Enhance each row of dt (queries x db) along the db axis; float32 in and out."""
    # centring first keeps E[x^2] - E[x]^2 well conditioned in float32
    x = dt - dt.mean(axis=1, keepdims=True, dtype=np.float64).astype(np.float32)
    if window is None:
        std = x.std(axis=1, keepdims=True)
        return np.divide(x, std, out=np.zeros_like(x), where=std > 1e-12)
    if window < 1:
        raise InputError(None, f"enhance_window must be >= 1 or None, got {window}")
    size = 2 * (window // 2) + 1
    n = x.shape[1]
    # mode="constant" sums zeros outside; dividing by the filtered ones gives clipped windows
    count = uniform_filter1d(np.ones(n, dtype=np.float32), size, mode="constant")
    mean = uniform_filter1d(x, size, axis=1, mode="constant") / count
    mean_sq = uniform_filter1d(x * x, size, axis=1, mode="constant") / count
    var = np.maximum(mean_sq - mean * mean, 0.0)
    std = np.sqrt(var, out=var)
    x -= mean
    return np.divide(x, std, out=np.zeros_like(x), where=std > 1e-6)


def _velocity_program(shifts: np.ndarray, priority: np.ndarray) -> list[tuple[int, int, int]]:
    """The velocities' trajectories as a depth-first walk of their shared shift prefixes.

    Returns ``(step, shift, leaf)`` operations: partial sum ``step`` = partial sum
    ``step - 1`` + the block slice at offset ``ks[step]`` shifted by ``shift``; ``leaf`` is
    the velocity id whose trajectory is then complete, else -1. Velocities whose rounded
    shifts agree up to a step share the additions so far (5 velocities, ds = 10: 34
    additions instead of 50). Siblings go in order of ``priority`` (lower first), so on exact
    ties the search keeps the velocity nearest the middle of the range (first leaf wins).
    """
    program: list[tuple[int, int, int]] = []

    def visit(ids: np.ndarray, step: int) -> None:
        groups = [ids[shifts[ids, step] == s] for s in np.unique(shifts[ids, step])]
        groups.sort(key=lambda g: priority[g].min())
        for g in groups:
            last = step == shifts.shape[1] - 1
            leaf = int(g[np.argmin(priority[g])]) if last else -1
            program.append((step, int(shifts[g[0], step]), leaf))
            if not last:
                visit(g, step + 1)

    visit(np.arange(shifts.shape[0]), 0)
    return program


def seqslam(
    difference: np.ndarray,
    *,
    ds: int = 10,
    v_min: float = 0.8,
    v_max: float = 1.2,
    n_velocities: int = 5,
    enhance_window: int | None = 10,
    anchor: str = "end",
    uniqueness_window: int = 10,
    top_k: int = 1,
    block: int | None = None,
    quiet: bool = True,
) -> SequenceMatches:
    """Best database match of every query by SeqSLAM trajectory search.

    Parameters
    ----------
    difference : (Ndb, Q) array
        Rows = database frames, columns = queries, lower = more alike (e.g. mean absolute
        difference of thumbnails; :func:`similarity_to_difference` for any signature).
        Converted to float32.
    ds : int
        Query frames per sequence (SeqSLAM's d_s, 10-20 typical).
    v_min, v_max, n_velocities : float, float, int
        Velocities (database frames per query frame) tried, evenly spaced; negative values
        search a database traversed in the opposite direction.
    enhance_window : int or None
        Contrast-enhancement window in database frames (OpenSeqSLAM: 10); None: whole
        column. It must be several times wider than the valley a true match makes along the
        database axis: with densely sampled traverses (consecutive frames alike, e.g.
        Corridor) use a wider window or None. See :func:`enhance_contrast`.
    anchor : {"end", "centre"}
        ``end``: the sequence is the query and the ds - 1 frames before it (online use;
        the first queries have shorter sequences). ``centre``: ds frames around the query
        (offline; as OpenSeqSLAM).
    uniqueness_window : int
        Database frames around the best match excluded when finding the runner-up
        for ``margin`` (OpenSeqSLAM's Rwindow).
    top_k : int
        Database indices kept per query in ``ranked_db``.
    block : int or None
        Query columns per block (None: sized for ~1 MB accumulators).

    Returns
    -------
    SequenceMatches

    Notes
    -----
    Database frames a trajectory would visit outside ``0..Ndb-1`` count as 0, the local
    mean after enhancement (neither a good nor a bad match); query frames outside
    ``0..Q-1`` are left out of the mean. Cost: about ``ds x n_velocities x Ndb x Q`` float32
    additions (fewer where velocities share rounded shifts); memory: the input plus a few
    blocks of ``block x Ndb`` float32.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> d = rng.random((50, 30)).astype(np.float32)
    >>> d[np.arange(10, 40), np.arange(30)] -= 0.6  # queries replay db 10..39 at speed 1
    >>> m = seqslam(d, ds=5)
    >>> int((m.best_db == np.arange(10, 40)).sum())  # query 0 has no history yet
    29
    >>> m.best_db[:3].tolist(), m.velocity[10].item()
    ([38, 11, 12], 1.0)
    """
    d = np.asarray(difference)
    if d.ndim != 2 or d.shape[0] == 0 or d.shape[1] == 0:
        raise InputError(None, f"difference must be a non-empty (db, Q) matrix, got {d.shape}")
    if ds < 1 or n_velocities < 1 or v_max < v_min or top_k < 1:
        raise InputError(
            None,
            f"bad sequence parameters: ds={ds}, v=[{v_min}, {v_max}] x {n_velocities}, "
            f"top_k={top_k}",
        )
    n_db, n_q = d.shape
    top_k = min(top_k, n_db)
    ks = window_offsets(ds, anchor)
    velocities = np.linspace(v_min, v_max, n_velocities) if n_velocities > 1 else np.array([v_min])
    shifts = np.rint(velocities[:, None] * ks[None, :]).astype(np.int64)  # (V, ds)
    # order the steps from the query outwards so that velocities share long prefixes
    order = np.argsort(np.abs(ks), kind="stable")
    ks, shifts = ks[order], shifts[:, order]
    priority = np.argsort(np.argsort(np.abs(velocities - velocities.mean()), kind="stable"))
    program = _velocity_program(shifts, priority)
    pad_lo = int(max(0, -shifts.min()))  # db frames before 0 reached by some trajectory
    pad_hi = int(max(0, shifts.max()))
    k_lo, k_hi = int(ks.min()), int(ks.max())
    width = n_db + pad_lo + pad_hi
    bq = block or max(8, min(512, _CACHE_ELEMENTS // max(1, n_db)))
    db_chunk = max(256, _CACHE_ELEMENTS // bq)

    best_db = np.empty(n_q, dtype=np.int64)
    score = np.empty(n_q, dtype=np.float32)
    margin = np.empty(n_q, dtype=np.float32)
    velocity = np.empty(n_q, dtype=np.float32)
    ranked = np.empty((n_q, top_k), dtype=np.int64)
    ranked_sim = np.empty((n_q, top_k), dtype=np.float32)
    half = uniqueness_window // 2
    work = np.empty((len(ks), bq, min(db_chunk, n_db)), dtype=np.float32)
    mask = np.empty((bq, min(db_chunk, n_db)), dtype=bool)
    starts = range(0, n_q, bq)
    for q0 in progress(starts, desc="sequence search", total=len(starts), quiet=quiet):
        q1 = min(n_q, q0 + bq)
        c0, c1 = max(0, q0 + k_lo), min(n_q, q1 + k_hi)  # query columns the block reads
        # padded enhanced block: row r <-> query column q0 + k_lo + r, col pad_lo + i <-> db i
        ep = np.zeros((q1 - q0 + k_hi - k_lo, width), dtype=np.float32)
        r0 = c0 - (q0 + k_lo)
        block_t = np.ascontiguousarray(d[:, c0:c1].T, dtype=np.float32)
        if not np.isfinite(block_t).all():  # checked per block: no full-size temporary
            raise InputError(None, "difference matrix contains NaN or inf")
        ep[r0 : r0 + (c1 - c0), pad_lo : pad_lo + n_db] = _enhance_rows(block_t, enhance_window)
        q = np.arange(q0, q1)
        n_valid = ((q[:, None] + ks[None, :] >= 0) & (q[:, None] + ks[None, :] < n_q)).sum(1)
        scores = np.empty((q1 - q0, n_db), dtype=np.float32)
        which = np.zeros((q1 - q0, n_db), dtype=np.int16)
        for i0 in range(0, n_db, db_chunk):
            i1 = min(n_db, i0 + db_chunk)
            best_c = np.empty((q1 - q0, i1 - i0), dtype=np.float32)
            which_c = np.zeros((q1 - q0, i1 - i0), dtype=np.int16)
            _search_chunk(ep, program, ks, pad_lo + i0, best_c, which_c, work, mask)
            scores[:, i0:i1], which[:, i0:i1] = best_c, which_c
        scores /= n_valid[:, None].astype(np.float32)
        best = np.argmin(scores, axis=1)
        rows = np.arange(q1 - q0)
        best_db[q0:q1] = best
        score[q0:q1] = scores[rows, best]
        velocity[q0:q1] = velocities[which[rows, best]]
        # runner-up outside best +- half: prefix minimum left of it, suffix minimum right of it
        left = np.minimum.accumulate(scores, axis=1)
        right = np.minimum.accumulate(scores[:, ::-1], axis=1)[:, ::-1]
        lo, hi = best - half - 1, best + half + 1
        runner = np.full(q1 - q0, np.inf, dtype=np.float32)
        has = lo >= 0
        runner[has] = left[rows[has], lo[has]]
        has = hi < n_db
        runner[has] = np.minimum(runner[has], right[rows[has], hi[has]])
        margin[q0:q1] = runner - score[q0:q1]
        if top_k == 1:
            ranked[q0:q1, 0] = best
        else:
            part = np.argpartition(scores, top_k - 1, axis=1)[:, :top_k]
            ranked[q0:q1] = np.take_along_axis(
                part, np.argsort(np.take_along_axis(scores, part, axis=1), axis=1), axis=1
            )
            ranked[q0:q1, 0] = best  # ties: keep argmin's choice first
        ranked_sim[q0:q1] = -np.take_along_axis(scores, ranked[q0:q1], axis=1)
    return SequenceMatches(best_db, score, velocity, margin, ranked, ranked_sim, ds)


def _search_chunk(
    ep: np.ndarray,
    program: list[tuple[int, int, int]],
    ks: np.ndarray,
    col0: int,
    best: np.ndarray,
    which: np.ndarray,
    work: np.ndarray,
    mask: np.ndarray,
) -> None:
    """Min over velocities of the trajectory sums of ``best.shape[1]`` db frames starting at
    padded column ``col0``, into ``best`` (float32) and ``which`` (velocity id).

    ``work`` (ds, nq, n) holds one partial sum per step and ``mask`` (nq, n) bool is scratch:
    preallocated because fresh megabyte arrays cost page faults on every addition.
    """
    nq, n = best.shape
    k_lo = int(ks.min())
    best.fill(np.inf)
    m = mask[:nq, :n]
    for step, shift, leaf in program:
        r = int(ks[step]) - k_lo
        part = ep[r : r + nq, col0 + shift : col0 + shift + n]
        acc = work[step, :nq, :n]
        if step == 0:
            np.copyto(acc, part)
        else:  # depth-first order: partial sum step - 1 is this node's parent
            np.add(work[step - 1, :nq, :n], part, out=acc)
        if leaf >= 0:
            np.less(acc, best, out=m)
            np.minimum(best, acc, out=best)
            np.putmask(which, m, leaf)


def sequence_retrieve(
    database: np.ndarray | sp.spmatrix,
    queries: np.ndarray | sp.spmatrix,
    signature: Signature | Callable[[np.ndarray, np.ndarray], np.ndarray],
    *,
    ds: int = 10,
    kind: str = "negate",
    **params: Any,
) -> SequenceMatches:
    """Sequence-based retrieval with any signature: D from its similarity, then :func:`seqslam`.

    Parameters
    ----------
    database, queries : (Ndb, W), (Q, W)
        Signature vectors of the two traverses (``signature.transform``), in traverse order.
    signature : Signature or callable (a, b) -> (Na, Nb)
        A fitted signature (its ``similarity`` is used; higher = more alike), or such a
        similarity function itself (e.g. ``sad_similarity``).
    ds : int
        Sequence length; ``ds=1`` with ``enhance_window=None`` is single-image retrieval.
    kind : {"negate", "gaussian"}
        How similarity becomes difference (:func:`similarity_to_difference`).
    **params
        Passed to :func:`seqslam` (``v_min``, ``v_max``, ``n_velocities``,
        ``enhance_window``, ``anchor``, ``top_k``, ...).

    Examples
    --------
    >>> from topomap.signatures.thumbnail import sad_similarity
    >>> rng = np.random.default_rng(1)
    >>> db = rng.standard_normal((40, 16)).astype(np.float32)
    >>> q = db[5:25] + rng.standard_normal((20, 16)).astype(np.float32)  # noisy replay
    >>> m = sequence_retrieve(db, q, sad_similarity, ds=8, anchor="centre")
    >>> float(np.mean(m.best_db == np.arange(5, 25)))
    1.0
    """
    similarity = getattr(signature, "similarity", signature)
    if not callable(similarity):
        raise InputError(None, "signature must be a Signature or a similarity function")
    # signatures score (queries, database), rows = queries (asymmetric ones such as rerank
    # only that way round); SeqSLAM takes database rows
    sim = np.asarray(similarity(queries, database)).T
    return seqslam(similarity_to_difference(sim, kind=kind), ds=ds, **params)
