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

from topomap.errors import InputError
from topomap.signatures.base import FrameData, Signature, create_signature
from topomap.signatures.state import transform_database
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
    order = np.argsort(-s, axis=1, kind="stable")[:, :k]
    return order.astype(np.int64), np.take_along_axis(s, order, axis=1)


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
    if fit:
        sig.fit(db_data)
    t1 = time.perf_counter()
    db_vecs = transform_database(sig, db_data)
    t2 = time.perf_counter()
    q_vecs = sig.transform(q_data)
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
    for s in range(0, len(q_data) if sequence is None else 0, block):
        sim = np.asarray(sig.similarity(q_vecs[s : s + block], db_vecs))
        expected = (min(block, len(q_data) - s), len(db_data))
        if sim.shape != expected:
            raise InputError(None, f"signature {sig.name!r} gave {sim.shape}, not {expected}")
        i, sc = top_k(sim, k)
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


def _distances(
    qpos: np.ndarray, dpos: np.ndarray, indices: np.ndarray, block: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    qpos = np.asarray(qpos, np.float64)
    dpos = np.asarray(dpos, np.float64)
    dist = np.linalg.norm(qpos[:, None, :] - dpos[indices], axis=2)
    nearest = np.empty(len(qpos))
    for s in range(0, len(qpos), block):
        d = np.linalg.norm(qpos[s : s + block, None, :] - dpos[None, :, :], axis=2)
        nearest[s : s + block] = d.min(axis=1)
    return dist, nearest
