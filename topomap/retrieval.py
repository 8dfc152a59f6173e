"""Place retrieval with any signature (METHODS.md §11).

:func:`retrieve` fits a signature on database frames and ranks them for every query (the
top-K frames with their scores, and the query -> retrieved distances when both sequences have
poses). The field's retrieval metrics (Recall@K, precision-recall, AR@1 within d metres) are
in :mod:`topomap.evaluation.retrieval`; the matches CSV and ground-truth files in
:mod:`topomap.io.retrieval_files`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from topomap.engine import Engine
from topomap.errors import InputError
from topomap.progress import progress
from topomap.signatures.base import FrameData, Matrix, Signature, create_signature
from topomap.signatures.state import transform_frames
from topomap.types import Sequence

#: Distances (metres) of Flores' AR@1 when the caller names none.
FLORES_RADIUS = 20.0


@dataclass(frozen=True)
class Matches:
    """The top-k database frames of every query, best first.

    Attributes
    ----------
    query_names : tuple of str, length Nq
    indices : (Nq, k) int64
        Database frame indices, best first (ties by lower index).
    scores : (Nq, k) float32
        The signature's similarity (higher = more similar).
    db_names : (Nq, k) str
        Names of the retrieved database frames.
    n_db : int
        Database size.
    distances : (Nq, k) float64 or None
        Metres from the query to each retrieved frame, when both sequences have poses.
    nearest_distances : (Nq,) float64 or None
        Metres from the query to its nearest database frame (decides whether a true match
        exists within a radius).
    signature : str
        Registered name of the signature that ranked.
    timings : dict
        Seconds spent: ``fit``, ``encode_db``, ``encode_queries``, ``match``.

    Examples
    --------
    Two queries, the two best of three database frames each:

    >>> m = Matches(("q0", "q1"), np.array([[2, 0], [1, 2]]), np.array([[0.9, 0.4], [0.8, 0.7]]),
    ...             np.array([["c", "a"], ["b", "c"]]), n_db=3)
    >>> len(m), m.k, m.db_names[:, 0].tolist()
    (2, 2, ['c', 'b'])
    """

    query_names: tuple[str, ...]
    indices: np.ndarray
    scores: np.ndarray
    db_names: np.ndarray
    n_db: int
    distances: np.ndarray | None = None
    nearest_distances: np.ndarray | None = None
    signature: str = ""
    timings: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        nq = len(self.query_names)
        shape = np.shape(self.indices)
        if len(shape) != 2 or shape[0] != nq:
            raise InputError(None, f"indices must be ({nq}, k), got {shape}")
        for what, a in (("scores", self.scores), ("db_names", self.db_names)):
            if np.shape(a) != shape:
                raise InputError(None, f"{what} must be {shape}, got {np.shape(a)}")
        if self.distances is not None and np.shape(self.distances) != shape:
            raise InputError(None, f"distances must be {shape}, got {np.shape(self.distances)}")
        if self.nearest_distances is not None and np.shape(self.nearest_distances) != (nq,):
            raise InputError(None, f"nearest_distances must be ({nq},)")

    def __len__(self) -> int:
        return len(self.query_names)

    @property
    def k(self) -> int:
        return int(self.indices.shape[1])

    @property
    def ms_per_query(self) -> float | None:
        """Query encoding + matching time per query, in milliseconds (None: not timed)."""
        if "encode_queries" not in self.timings or len(self) == 0:
            return None
        t = self.timings["encode_queries"] + self.timings.get("match", 0.0)
        return 1000.0 * t / len(self)


def _frames(data: FrameData | Sequence) -> FrameData:
    return data if isinstance(data, FrameData) else FrameData(data)


def top_k(similarity: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the ``k`` best columns (ties by lower index) and their scores.

    The order is that of a stable sort of every row by decreasing score, but only the
    columns scoring at least the row's ``k``-th best value are sorted (found with
    ``np.partition``): O(N) per row instead of O(N log N), the same result, bit for bit.

    Examples
    --------
    >>> idx, sc = top_k(np.array([[0.1, 0.9, 0.9, 0.3]]), 3)
    >>> idx.tolist(), sc.tolist()
    ([[1, 2, 3]], [[0.9, 0.9, 0.3]])
    """
    s = np.asarray(similarity)
    if s.ndim != 2:
        raise InputError(None, f"a similarity matrix must be 2-D, got shape {s.shape}")
    k = min(k, s.shape[1])
    if not np.all(np.isfinite(s)):
        raise InputError(None, "the similarity matrix has NaN or infinite entries")
    if k == 0 or 4 * k >= s.shape[1]:
        order = np.argsort(-s, axis=1, kind="stable")[:, :k]
        return order.astype(np.int64), np.take_along_axis(s, order, axis=1)
    # the k-th best value of each row (one partitioned copy of the block); every column at
    # least as good is a candidate (ties at the k-th value included), and the candidates
    # come in column order, so a stable sort of them by decreasing score is the full sort's
    # first k
    n = s.shape[1]
    kth = np.partition(s, n - k, axis=1)[:, n - k]
    order = np.empty((len(s), k), np.int64)
    for r in range(len(s)):
        cand = np.flatnonzero(s[r] >= kth[r])
        order[r] = cand[np.argsort(-s[r, cand], kind="stable")[:k]]
    return order, np.take_along_axis(s, order, axis=1)


def search(
    signature: Signature,
    queries: Matrix,
    database: Matrix,
    k: int = 10,
    *,
    block: int = 512,
    engine: Engine | None = None,
    quiet: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` best database rows of every query row by ``signature.similarity``.

    Queries are scored ``block`` rows at a time, so the memory of the search is that of the
    two signature matrices plus one ``(block, N)`` similarity block (and the signature's own
    temporaries: the thumbnail's SAD kernel keeps a uint8 copy of the database, a quarter of
    its float32 size), never the whole ``(M, N)`` matrix.

    Parameters
    ----------
    signature : Signature
        A fitted signature (its ``similarity`` scores the blocks).
    queries, database : (M, D), (N, D) matrices
        Rows of ``signature.transform`` (dense or sparse).
    k : int
        Rows kept per query (at most N).
    block : int
        Queries per similarity block. A block's scores depend only on its rows and the
        database, so the result is the same for any ``engine``.
    engine : Engine or None
        A distributed engine (:class:`topomap.engine.DaskEngine`) scores the blocks on its
        workers, one task per block, the database sent to each worker once; None (or a
        local engine): here, one block after the other.
    quiet : bool
        No progress bar.

    Returns
    -------
    indices : (M, k) int64
        Best first, ties by lower index.
    scores : (M, k)
        The similarity of each.

    Examples
    --------
    >>> from topomap.signatures import create_signature
    >>> sig = create_signature("thumbnail")
    >>> db = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]], np.float32)
    >>> idx, sc = search(sig, db[[1, 0]], db, k=2, block=1)
    >>> idx.tolist(), sc.tolist()
    ([[1, 0], [0, 1]], [[-0.0, -0.5], [-0.0, -0.5]])
    """
    if k < 1:
        raise InputError(None, f"k must be >= 1, got {k}")
    n_db, n_q = _rows(database), _rows(queries)
    kk = min(k, n_db)
    block = max(1, int(block))
    starts = list(range(0, n_q, block))
    if engine is not None and engine.distributed and len(starts) > 1:
        parts = [queries[s : s + block] for s in starts]
        done = engine.map(
            _search_task,
            parts,
            shared={"signature": signature, "database": database, "k": kk, "n_db": n_db},
            desc="search",
            quiet=quiet,
        )
    else:
        bar = progress(starts, desc="search", total=len(starts), quiet=quiet or len(starts) < 2)
        done = [_search_task(queries[s : s + block], signature, database, kk, n_db) for s in bar]
    if not done:
        return np.zeros((0, kk), np.int64), np.zeros((0, kk), np.float32)
    return np.concatenate([i for i, _ in done]), np.concatenate([sc for _, sc in done])


def _rows(m: Matrix) -> int:
    return int(m.shape[0])


def _search_task(
    queries: Matrix, signature: Signature, database: Matrix, k: int, n_db: int
) -> tuple[np.ndarray, np.ndarray]:
    """One block of :func:`search` (a task of a distributed engine)."""
    sim = np.asarray(signature.similarity(queries, database))
    expected = (_rows(queries), n_db)
    if sim.shape != expected:
        raise InputError(None, f"signature {signature.name!r} gave {sim.shape}, not {expected}")
    return top_k(sim, k)


def retrieve(
    db: FrameData | Sequence,
    queries: FrameData | Sequence,
    signature: Signature | str,
    k: int = 10,
    *,
    fit: bool = True,
    block: int = 512,
    sequence: int | None = None,
    sequence_params: dict[str, Any] | None = None,
    engine: Engine | None = None,
    quiet: bool = True,
    **params: Any,
) -> Matches:
    """Rank the database frames for every query (single images, or sequences SeqSLAM-style).

    Parameters
    ----------
    db, queries : FrameData or Sequence
    signature : Signature or str
        An instance, or a registered name instantiated with ``params``.
    k : int
        Frames kept per query (at most the database size).
    fit : bool
        Fit the signature on ``db`` first (False: it is already fitted).
    block : int
        Queries scored at a time (bounds the memory of the similarity rows).
    sequence : int or None
        d_s: match sequences of this many frames (:func:`topomap.sequence.seqslam` over the
        difference matrix of the signature) instead of single images. Frames of both
        sequences must be in traverse order.
    sequence_params : dict or None
        Passed to :func:`topomap.sequence.seqslam` (``v_min``, ``v_max``, ``n_velocities``,
        ``enhance_window``, ``anchor``).
    engine : Engine or None
        A distributed engine (:class:`topomap.engine.DaskEngine`, ``topomap retrieve
        --workers N``) runs on its workers: the local features of a signature that needs
        them (chunks of frames, :func:`topomap.features.extract_features`), the rows of a
        frame-local signature (thumbnail, hog, colour-thumbnail; chunks of frames,
        :func:`topomap.signatures.transform_frames`) and the similarity blocks with their
        top-k (:func:`search`). Fitting the signature and sequence matching stay here. The
        matches are the same, bit for bit, as without it.
    quiet : bool
        No progress bars.

    Returns
    -------
    Matches
        With distances when both sequences have poses.

    Examples
    --------
    >>> import tempfile, cv2
    >>> from pathlib import Path
    >>> from topomap.io.sequences import read_sequence
    >>> d = Path(tempfile.mkdtemp())
    >>> rng = np.random.default_rng(0)
    >>> for i in range(3):
    ...     _ = cv2.imwrite(str(d / f"{i}.png"), rng.integers(0, 255, (48, 64, 3), np.uint8))
    >>> seq = read_sequence(d)
    >>> m = retrieve(seq, seq, "thumbnail", k=2, width=16, height=8, patch=8)
    >>> m.indices[:, 0].tolist()  # every frame finds itself first
    [0, 1, 2]
    """
    if k < 1:
        raise InputError(None, f"k must be >= 1, got {k}")
    if isinstance(signature, str):
        try:
            sig = create_signature(signature, **params)
        except TypeError as exc:  # an unknown or misspelt parameter
            raise InputError(None, f"signature {signature!r}: {exc}") from None
    elif params:
        raise InputError(None, "signature parameters need a signature name, not an instance")
    else:
        sig = signature
    db_data, q_data = _frames(db), _frames(queries)
    if len(db_data) == 0:
        raise InputError(db_data.sequence.source or None, "the database has no frames")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if engine is not None and engine.distributed:
        db_data = _with_features(sig, db_data, engine, quiet)
        q_data = _with_features(sig, q_data, engine, quiet)
    if fit:
        sig.fit(db_data)
    t1 = time.perf_counter()
    db_vecs = transform_frames(sig, db_data, engine)
    t2 = time.perf_counter()
    q_vecs = transform_frames(sig, q_data, engine, database=False)
    t3 = time.perf_counter()
    idx_parts, score_parts = [], []
    if sequence is not None:
        from topomap.sequence import sequence_retrieve

        m = sequence_retrieve(
            db_vecs, q_vecs, sig, ds=sequence, top_k=min(k, len(db_data)), **(sequence_params or {})
        )
        idx_parts.append(np.asarray(m.ranked_db, dtype=np.int64).reshape(len(q_data), -1))
        score_parts.append(
            np.asarray(m.ranked_similarity, dtype=np.float32).reshape(len(q_data), -1)
        )
    if sequence is None:
        i, sc = search(sig, q_vecs, db_vecs, k, block=block, engine=engine, quiet=quiet)
        idx_parts.append(i)
        score_parts.append(sc)
    t4 = time.perf_counter()
    kk = min(k, len(db_data))
    indices = np.concatenate(idx_parts) if idx_parts else np.zeros((0, kk), np.int64)
    scores = np.concatenate(score_parts) if score_parts else np.zeros((0, kk), np.float32)
    timings.update(fit=t1 - t0, encode_db=t2 - t1, encode_queries=t3 - t2, match=t4 - t3)

    dseq, qseq = db_data.sequence, q_data.sequence
    distances = nearest = None
    if dseq.positions is not None and qseq.positions is not None:
        distances, nearest = _distances(qseq.positions, dseq.positions, indices)
    db_names = np.asarray(dseq.names, dtype=str)[indices] if len(indices) else indices.astype(str)
    return Matches(
        query_names=tuple(qseq.names),
        indices=indices,
        scores=scores.astype(np.float32),
        db_names=db_names.reshape(indices.shape),
        n_db=len(db_data),
        distances=distances,
        nearest_distances=nearest,
        signature=sig.name,
        timings=timings,
    )


def _with_features(sig: Signature, data: FrameData, engine: Engine, quiet: bool) -> FrameData:
    """``data`` with the local features a signature would extract itself, extracted by the
    workers of ``engine`` (the same features: :func:`topomap.signatures.common.frame_features`
    extracts with the signature's ``detector`` and ``n_features`` and the sequence's camera)."""
    detector, n_features = getattr(sig, "detector", None), getattr(sig, "n_features", None)
    if (
        "features" not in sig.needs
        or data.features is not None
        or not isinstance(detector, str)
        or not isinstance(n_features, int)
    ):
        return data
    from topomap.features import FeatureConfig, extract_features

    config = FeatureConfig(detector, n_features, data.sequence.projection)
    features = extract_features(data.sequence, config, quiet=quiet, engine=engine)
    return FrameData(data.sequence, features)


def _distances(
    qpos: np.ndarray, dpos: np.ndarray, indices: np.ndarray, cells: int = 1 << 22
) -> tuple[np.ndarray, np.ndarray]:
    """Metres to each retrieved frame, and to the nearest database frame (queries in blocks
    of at most ``cells`` query-frame pairs: a few tens of MB whatever the database size)."""
    qpos = np.asarray(qpos, np.float64)
    dpos = np.asarray(dpos, np.float64)
    dist = np.linalg.norm(qpos[:, None, :] - dpos[indices], axis=2)
    nearest = np.empty(len(qpos))
    block = max(1, cells // max(1, len(dpos)))
    for s in range(0, len(qpos), block):
        d = np.linalg.norm(qpos[s : s + block, None, :] - dpos[None, :, :], axis=2)
        nearest[s : s + block] = d.min(axis=1)
    return dist, nearest
