"""Multi-session maps: a saved map extended by a later traverse, its odometry aligned to the map.

A robot maps a building once and comes back on other days. :func:`extend_map` adds a new
session to a map without rebuilding it:

1. the new frames' features (the map's detector) and TF-IDF signatures (the map's own
   vocabulary tree, so its words and IDF);
2. every new frame matched to its most similar map frames by signature (each side summed
   over the map's temporal context, as the build does), which vote for their regions
   (:func:`match_frames`);
3. the new session's odometry aligned to the map's frame: a rigid 2-D transform fitted to
   (new odometry position, matched map frame position) pairs of confidently matched frames
   by RANSAC over pairs of matches, then refined by re-choosing, among each frame's best
   appearance matches, the one closest to where the current transform puts it, with a
   shrinking inlier radius (:func:`align_poses`); then a transform per frame from the
   matches near it in time, which follows the odometry's drift (:func:`local_alignments`);
4. runs of frames unlike the map and away from its path are new places
   (:func:`novel_runs`): they go through the build pipeline of their own (communities,
   temporal split, odometry merge, back-merge: :func:`topomap.mapping.build_map_timed` with
   the map's config and vocabulary) and become new regions. Any other frame whose vote
   share is at least ``min_confidence`` and whose aligned position is within
   ``max_distance`` metres of a map frame of the voted region is *recognised* and joins that
   region; the rest take the region of the nearest recognised frame in time;
5. the region graph gains the passages of the new session (never an edge across the gap
   between sessions); regions that gained frames get a new keyframe and per-region words for
   the new descriptors, the others are kept; the map records its sessions (frames, time
   span, alignment).

docs/METHODS.md §8a has the method with its constants and the figures they were chosen on.

An existing region's frames keep their region: extending never relabels the map.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from topomap.engine import Engine
from topomap.errors import InputError
from topomap.features import concatenate, extract_features
from topomap.mapping import MapConfig, build_map_timed, region_keyframes, region_transitions
from topomap.region_vocabularies import RegionVocabularies, fit_region_vocabularies
from topomap.similarity import context_norms, window_sums
from topomap.temporal import temporal_split
from topomap.timing import StageTimer
from topomap.types import FeatureSet, Sequence, TopoMap

__all__ = [
    "Alignment",
    "ExtendConfig",
    "ExtendResult",
    "MergeResult",
    "add_words",
    "align_poses",
    "compose",
    "extend_map",
    "fill_from_nearest",
    "local_alignments",
    "map_sessions",
    "match_frames",
    "matched_pairs",
    "merge_maps",
    "novel_runs",
    "rigid_fit",
    "self_similarity",
    "session_transitions",
]


@dataclass(frozen=True)
class Alignment:
    """A rigid 2-D transform from a session's odometry frame to the map's.

    ``p_map = R(theta) @ p + translation``; headings gain ``theta``.

    Attributes
    ----------
    theta : float
        Rotation in radians.
    translation : (float, float)
        Metres.
    matches : int
        Candidate correspondences (confidently localized frames).
    inliers : int
        Correspondences within the final inlier radius.
    rms : float
        Root-mean-square residual of the inliers, metres.

    Examples
    --------
    >>> a = Alignment(np.pi / 2, (1.0, 0.0), 10, 10, 0.0)
    >>> a.apply_xy(np.array([[1.0, 0.0]])).round(6).tolist()
    [[1.0, 1.0]]
    """

    theta: float
    translation: tuple[float, float]
    matches: int = 0
    inliers: int = 0
    rms: float = 0.0

    @property
    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.theta), np.sin(self.theta)
        return np.array([[c, -s], [s, c]])

    def apply_xy(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) positions in the map's frame."""
        return np.asarray(xy, np.float64) @ self.rotation.T + np.asarray(self.translation)

    def apply(
        self, positions: np.ndarray, headings: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(N, 3) positions (z kept) and (N,) headings in the map's frame."""
        out = np.array(positions, np.float64, copy=True)
        out[:, :2] = self.apply_xy(out[:, :2])
        if headings is None:
            return out, None
        h = np.asarray(headings, np.float64) + self.theta
        return out, np.arctan2(np.sin(h), np.cos(h))

    def describe(self) -> str:
        """One line: the transform and the fit.

        Examples
        --------
        >>> Alignment(0.1, (1.0, -2.0), 50, 40, 0.25).describe()
        'alignment 5.7 deg, (1.00, -2.00) m, 40/50 inliers, residual 0.25 m'
        """
        x, y = self.translation
        return (
            f"alignment {np.degrees(self.theta):.1f} deg, ({x:.2f}, {y:.2f}) m, "
            f"{self.inliers}/{self.matches} inliers, residual {self.rms:.2f} m"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "theta": float(self.theta),
            "translation": [float(v) for v in self.translation],
            "matches": int(self.matches),
            "inliers": int(self.inliers),
            "rms": float(self.rms),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Alignment:
        t = d["translation"]
        return cls(
            float(d["theta"]),
            (float(t[0]), float(t[1])),
            int(d["matches"]),
            int(d["inliers"]),
            float(d["rms"]),
        )


IDENTITY = Alignment(0.0, (0.0, 0.0))


def rigid_fit(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """Least-squares rotation angle and translation taking ``src`` (n, 2) onto ``dst`` (n, 2).

    The 2-D Kabsch / Umeyama solution without scale.

    Examples
    --------
    >>> src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> theta, t = rigid_fit(src, src @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + [3.0, 4.0])
    >>> round(theta, 6), t.round(6).tolist()
    (1.570796, [3.0, 4.0])
    """
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    ms, md = w @ src, w @ dst
    a, b = src - ms, dst - md
    # the rotation maximising sum w (R a) . b: atan2 of the cross and dot sums
    theta = float(np.arctan2(w @ (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), w @ (a * b).sum(1)))
    c, s = np.cos(theta), np.sin(theta)
    t = md - np.array([[c, -s], [s, c]]) @ ms
    return theta, t


def align_poses(
    src: np.ndarray,
    candidates: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    radii: tuple[float, ...] = (2.0, 1.5, 1.0),
    iterations: int = 500,
    seed: int = 0,
) -> Alignment:
    """Robust rigid 2-D alignment of ``src`` positions to candidate positions in the map.

    Parameters
    ----------
    src : (n, 2) float
        Positions in the session's odometry frame.
    candidates : (n, c, 2) float
        For each source position, ``c`` candidate matching positions in the map frame, best
        first (e.g. the positions of its most similar map frames); NaN rows are no candidate.
    valid : (n,) bool, optional
        Which source positions take part (default all).
    radii : tuple of float
        Inlier radii in metres: the first for RANSAC over the best candidates (two pairs per
        hypothesis), then one refinement per radius, each re-choosing every position's
        candidate nearest to where the current transform puts it.
    iterations : int
        RANSAC hypotheses.
    seed : int

    Returns
    -------
    Alignment

    Raises
    ------
    InputError
        Fewer than two usable correspondences.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> src = rng.uniform(0, 20, (60, 2))
    >>> true = Alignment(0.3, (5.0, -2.0))
    >>> cand = true.apply_xy(src)[:, None, :] + rng.normal(0, 0.05, (60, 1, 2))
    >>> cand[:10] += 8.0  # wrong matches
    >>> a = align_poses(src, cand, seed=0)
    >>> round(a.theta, 2), [round(v, 1) for v in a.translation], a.inliers
    (0.3, [5.0, -2.0], 50)
    """
    src = np.asarray(src, np.float64)
    cand = np.asarray(candidates, np.float64)
    use = np.ones(len(src), bool) if valid is None else np.asarray(valid, bool).copy()
    use &= np.isfinite(cand[:, 0]).all(axis=1) & np.isfinite(src).all(axis=1)
    idx = np.flatnonzero(use)
    if len(idx) < 2:
        raise InputError(None, f"{len(idx)} confident matches: at least 2 are needed to align")
    s, d = src[idx], cand[idx, 0]
    rng = np.random.default_rng(seed)
    best_count, best = -1, (0.0, np.zeros(2))
    r0 = radii[0]
    for _ in range(int(iterations)):
        i, j = rng.choice(len(idx), 2, replace=False)
        if np.hypot(*(s[i] - s[j])) < 1e-6:
            continue
        theta, t = rigid_fit(s[[i, j]], d[[i, j]])
        c, si = np.cos(theta), np.sin(theta)
        res = np.hypot(*(s @ np.array([[c, -si], [si, c]]).T + t - d).T)
        count = int((res < r0).sum())
        if count > best_count:
            best_count, best = count, (theta, t)
    theta, t = best
    inl = np.zeros(len(idx), bool)
    res = np.zeros(len(idx))
    for radius in radii:
        moved = Alignment(theta, (float(t[0]), float(t[1]))).apply_xy(s)
        # each position's candidate nearest to where the transform puts it
        dist = np.linalg.norm(cand[idx] - moved[:, None, :], axis=2)
        dist = np.where(np.isfinite(dist), dist, np.inf)
        pick = np.argmin(dist, axis=1)
        target = cand[idx, pick]
        res = dist[np.arange(len(idx)), pick]
        inl = res < radius
        if inl.sum() < 2:
            break
        theta, t = rigid_fit(s[inl], target[inl])
        moved = Alignment(theta, (float(t[0]), float(t[1]))).apply_xy(s)
        res = np.linalg.norm(moved - target, axis=1)
    if inl.sum() < 2:
        raise InputError(None, "no transform agrees with more than one match: cannot align")
    rms = float(np.sqrt(np.mean(res[inl] ** 2)))
    return Alignment(float(theta), (float(t[0]), float(t[1])), len(idx), int(inl.sum()), rms)


def matched_pairs(
    src: np.ndarray, candidates: np.ndarray, alignment: Alignment, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each position's candidate nearest to where ``alignment`` puts it, and whether it lies
    within ``radius`` metres: ((n, 2) targets, (n,) bool).

    Examples
    --------
    >>> cand = np.array([[[5.0, 5.0], [1.1, 0.0]], [[9.0, 9.0], [np.nan, np.nan]]])
    >>> t, ok = matched_pairs(np.array([[1.0, 0.0], [2.0, 0.0]]), cand, IDENTITY, 0.5)
    >>> t.tolist(), ok.tolist()
    ([[1.1, 0.0], [9.0, 9.0]], [True, False])
    """
    moved = alignment.apply_xy(np.asarray(src, np.float64))
    dist = np.linalg.norm(np.asarray(candidates, np.float64) - moved[:, None, :], axis=2)
    dist = np.where(np.isfinite(dist), dist, np.inf)
    pick = np.argmin(dist, axis=1)
    rows = np.arange(len(src))
    return candidates[rows, pick], dist[rows, pick] < radius


def local_alignments(
    src: np.ndarray,
    dst: np.ndarray,
    times: np.ndarray,
    use: np.ndarray,
    fallback: Alignment,
    *,
    sigma: float = 30.0,
    min_weight: float = 10.0,
    block: int = 1024,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame rigid transforms fitted to the matches near in time: odometry drifts, so
    one transform for a whole session leaves metres of error at its far end.

    Frame i's transform is the weighted least-squares fit (:func:`rigid_fit`) of the pairs
    ``src[j] -> dst[j]`` (``use[j]``), weighted by a Gaussian of ``times[j] - times[i]``
    (``sigma`` seconds); where the weights sum to less than ``min_weight`` (few matches
    nearby) the ``fallback`` transform is used.

    Returns
    -------
    theta : (N,) float64
    translation : (N, 2) float64

    Examples
    --------
    >>> t = np.arange(200.0)
    >>> src = np.c_[t * 0.5, np.zeros(200)]
    >>> dst = src + np.c_[np.zeros(200), t * 0.01]  # a drift growing along the run
    >>> theta, tr = local_alignments(src, dst, t, np.ones(200, bool), IDENTITY, sigma=10.0)
    >>> moved = np.einsum("nij,nj->ni", np.stack([np.stack([np.cos(theta), -np.sin(theta)], 1),
    ...                    np.stack([np.sin(theta), np.cos(theta)], 1)], 1), src) + tr
    >>> bool(np.abs(moved - dst).max() < 0.05)
    True
    """
    s_all, d_all = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    t_all = np.asarray(times, np.float64)
    j = np.flatnonzero(use)
    s, d, tj = s_all[j], d_all[j], t_all[j]
    n = len(s_all)
    theta = np.full(n, fallback.theta)
    trans = np.tile(np.asarray(fallback.translation, np.float64), (n, 1))
    if len(j) < 2:
        return theta, trans
    for a in range(0, n, block):
        w = np.exp(-0.5 * ((t_all[a : a + block, None] - tj[None, :]) / sigma) ** 2)
        ws = w.sum(axis=1)
        ok = ws >= min_weight
        safe = np.where(ok, ws, 1.0)[:, None]
        ms, md = (w @ s) / safe, (w @ d) / safe
        dot = w @ (s * d).sum(axis=1) - ws * (ms * md).sum(axis=1)
        cross = w @ (s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]) - ws * (
            ms[:, 0] * md[:, 1] - ms[:, 1] * md[:, 0]
        )
        th = np.arctan2(cross, dot)
        c, si = np.cos(th), np.sin(th)
        tr = md - np.c_[c * ms[:, 0] - si * ms[:, 1], si * ms[:, 0] + c * ms[:, 1]]
        theta[a : a + block] = np.where(ok, th, theta[a : a + block])
        trans[a : a + block] = np.where(ok[:, None], tr, trans[a : a + block])
    return theta, trans


@dataclass(frozen=True)
class ExtendConfig:
    """How :func:`extend_map` decides which new frames the map already knows.

    Attributes
    ----------
    min_confidence : float
        Vote share (BoW voting) a frame needs to count as recognised.
    max_distance : float
        Metres: a recognised frame joins its voted region only if its aligned position is this
        close to one of the region's frames.
    novelty : float
        A frame is *unseen* when its best similarity to a map frame is below ``novelty``
        times its best similarity to its own neighbours ``self_window`` seconds away
        (:func:`self_similarity`). Freiburg world, world seed 0: frames of a room the map
        never entered had ratios of 0.19-0.38 (10th-90th percentile); mapped places under
        sunlight 0.49-2.0 and at night 0.19-1.4, which is why unseen alone never makes a
        place new (see ``far_distance``).
    far_distance : float
        Metres: a frame is *far* when its aligned position is further than this from every
        map frame.
    drift_window : float
        Seconds: after the session's one rigid alignment, each frame gets a transform of its
        own fitted to the matches within about this time of it (:func:`local_alignments`),
        which follows the odometry's drift; 0 keeps the one transform.
    self_window : (float, float)
        Seconds: the neighbours a frame's own similarity is measured against (past the
        near-duplicates right beside it).
    min_new : float
        Seconds: a run of unseen-or-far frames at least this long, mostly both unseen and far,
        becomes new regions (:func:`novel_runs`); other unrecognised frames take the region
        of the nearest recognised frame in time.
    candidates : int
        Most similar map frames kept per new frame for the alignment.
    align_confidence : float
        Vote share of the frames whose matches the alignment uses.
    seed : int
        Seeds the alignment's RANSAC and the rebuilt per-region vocabularies.
    """

    min_confidence: float = 0.3
    max_distance: float = 2.0
    novelty: float = 0.4
    far_distance: float = 1.0
    drift_window: float = 30.0
    min_new: float = 5.0
    self_window: tuple[float, float] = (1.0, 3.0)
    candidates: int = 10
    align_confidence: float = 0.4
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_confidence <= 1.0 or not 0.0 <= self.align_confidence <= 1.0:
            raise InputError(None, "min_confidence and align_confidence must be in [0, 1]")
        if not (np.isfinite(self.max_distance) and self.max_distance > 0):
            raise InputError(None, f"max_distance must be > 0 metres, got {self.max_distance}")
        if not (self.novelty >= 0 and np.isfinite(self.far_distance) and self.far_distance >= 0):
            raise InputError(None, "novelty and far_distance must be >= 0")
        if not (np.isfinite(self.min_new) and self.min_new > 0) or int(self.candidates) < 1:
            raise InputError(None, "min_new must be > 0 seconds and candidates >= 1")
        lo, hi = self.self_window
        if not 0 < lo <= hi:
            raise InputError(None, f"self_window must be (lo, hi) seconds, 0 < lo <= hi: {lo, hi}")


@dataclass(frozen=True)
class ExtendResult:
    """The extended map and what happened to the new session's frames.

    Attributes
    ----------
    map : TopoMap
    alignment : Alignment
    known : (N',) bool
        New frames recognised as a place of the map (the others took the region of the
        nearest recognised frame in time, or are in new regions).
    new_regions : tuple of int
        Ids of the regions the session added.
    timings : dict of str -> float
        Seconds per step.
    """

    map: TopoMap
    alignment: Alignment
    known: np.ndarray
    new_regions: tuple[int, ...]
    timings: dict[str, float] = field(default_factory=dict)


def map_sessions(topo: TopoMap) -> list[dict[str, Any]]:
    """The map's sessions (one per traverse added), as JSON-native dicts.

    A map built in one batch has one session, its whole sequence. Keys: ``source``,
    ``start`` (first frame), ``frames``, ``t0``, ``t1`` (first and last timestamp) and
    ``alignment`` (:meth:`Alignment.to_dict`; identity for the first session).

    Examples
    --------
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import example_sequence
    >>> m = build_map(example_sequence(frames=40, width=320, height=240),
    ...               MapConfig(levels=2), quiet=True)
    >>> [(s["start"], s["frames"]) for s in map_sessions(m)]
    [(0, 40)]
    """
    if topo.sessions:
        return [dict(s) for s in topo.sessions]
    ts = np.asarray(topo.timestamps)
    return [
        {
            "source": topo.source,
            "start": 0,
            "frames": len(topo),
            "t0": float(ts[0]) if len(ts) else 0.0,
            "t1": float(ts[-1]) if len(ts) else 0.0,
            "alignment": IDENTITY.to_dict(),
        }
    ]


def session_transitions(regions: np.ndarray, starts: list[int]) -> np.ndarray:
    """Region graph edges ``(a, b, count)`` summed over sessions starting at ``starts``.

    No passage is counted across the gap between two sessions.

    Examples
    --------
    >>> session_transitions(np.array([0, 1, 1, 2, 0, 1]), [0, 3]).tolist()
    [[0, 1, 2], [0, 2, 1]]
    """
    bounds = [*starts, len(regions)]
    parts = [region_transitions(regions[a:b]) for a, b in itertools.pairwise(bounds)]
    edges = np.concatenate([p for p in parts if len(p)] or [np.zeros((0, 3), np.int64)])
    if not len(edges):
        return np.zeros((0, 3), np.int64)
    pairs, inv = np.unique(edges[:, :2], axis=0, return_inverse=True)
    counts = np.bincount(inv.reshape(-1), weights=edges[:, 2]).astype(np.int64)
    return np.column_stack([pairs, counts]).astype(np.int64)


def _check_extendable(topo: TopoMap, seq: Sequence) -> MapConfig:
    _check_extendable_map(topo)
    if seq.positions is None:
        raise InputError(seq.source or None, "the new session has no poses (odometry)")
    if len(seq) == 0:
        raise InputError(seq.source or None, "the new session has no frames")
    return MapConfig.from_dict(topo.config)


def _check_extendable_map(topo: TopoMap) -> None:
    where = topo.source or None
    if topo.vocabulary is None or topo.signature_state is not None:
        raise InputError(
            where, "only maps with the tfidf-bow node descriptor (the default) can be extended"
        )
    if topo.features is None:
        raise InputError(
            where,
            "this map was built without its features (keep_features=False): "
            "extending needs them to rebuild the per-region vocabularies",
        )
    if topo.region_vocabularies is None:
        raise InputError(
            where,
            "this map has no per-region vocabularies (region_vocabulary_alpha=0): "
            "extending localizes the new frames with them",
        )
    if topo.positions is None:
        raise InputError(where, "this map has no poses: extending aligns sessions by odometry")


def novel_runs(unseen: np.ndarray, far: np.ndarray, min_new: int) -> np.ndarray:
    """(N,) bool: the frames of a place the map does not have.

    A run is a maximal stretch of frames that look unlike the map (``unseen``) or stand away
    from every map frame (``far``); it is new when it has at least ``min_new`` frames and most
    of them are both unseen and far. Its frames from the first to the last far one are new
    (the approach to a new room's door stays with the mapped corridor). A dark stretch of a
    mapped corridor is unseen but not far; a stretch of a wide hall driven on another line is
    far but not unseen; a room the map never entered is both.

    Examples
    --------
    >>> u = np.array([0, 1, 1, 1, 1, 0, 1, 1, 0], bool)
    >>> f = np.array([0, 1, 1, 1, 0, 0, 0, 0, 0], bool)
    >>> novel_runs(u, f, 3).astype(int).tolist()
    [0, 1, 1, 1, 0, 0, 0, 0, 0]
    """
    cand = unseen | far
    out = np.zeros(len(cand), bool)
    change = np.flatnonzero(np.diff(np.r_[0, cand.astype(np.int8), 0]))
    for a, b in zip(change[::2], change[1::2], strict=True):
        if b - a >= min_new and unseen[a:b].mean() >= 0.5 and far[a:b].mean() >= 0.5:
            away = a + np.flatnonzero(far[a:b])
            out[away[0] : away[-1] + 1] = True  # from the first to the last frame away
    return out


def fill_from_nearest(labels: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``labels`` with every ``target`` frame that is not a ``source`` frame given the label
    of the nearest ``source`` frame in time (ties: the earlier).

    Examples
    --------
    >>> lab = np.array([4, -1, -1, -1, 7, -1])
    >>> src = lab >= 0
    >>> fill_from_nearest(lab, src, np.ones(6, bool)).tolist()
    [4, 4, 4, 7, 7, 7]
    """
    out = labels.copy()
    idx = np.flatnonzero(source)
    todo = np.flatnonzero(target & ~source)
    if not len(idx) or not len(todo):
        return out
    k = np.searchsorted(idx, todo)
    prev = idx[np.maximum(k - 1, 0)]
    nxt = idx[np.minimum(k, len(idx) - 1)]
    use_prev = (k > 0) & ((k == len(idx)) | (todo - prev <= nxt - todo))
    out[todo] = labels[np.where(use_prev, prev, nxt)]
    return out


def add_words(old: RegionVocabularies, added: RegionVocabularies) -> RegionVocabularies:
    """Per region (ascending id): the old words, then the added ones; sizes summed.

    Examples
    --------
    >>> a = RegionVocabularies(np.zeros((2, 4), np.float32), np.array([0, 1]),
    ...                        np.array([0, 1]), np.array([5, 3]), False)
    >>> b = RegionVocabularies(np.ones((2, 4), np.float32), np.array([1, 2]),
    ...                        np.array([1, 2]), np.array([4, 6]), False)
    >>> c = add_words(a, b)
    >>> c.word_regions.tolist(), c.region_ids.tolist(), c.region_sizes.tolist()
    ([0, 1, 1, 2], [0, 1, 2], [5, 7, 6])
    """
    words = np.concatenate([old.words, added.words])
    owners = np.concatenate([old.word_regions, added.word_regions]).astype(np.int64)
    order = np.argsort(owners, kind="stable")
    ids = np.concatenate([old.region_ids, added.region_ids]).astype(np.int64)
    sizes = np.concatenate([old.region_sizes, added.region_sizes]).astype(np.int64)
    uniq, inv = np.unique(ids, return_inverse=True)
    return RegionVocabularies(
        words=words[order],
        word_regions=owners[order],
        region_ids=uniq,
        region_sizes=np.bincount(inv.reshape(-1), weights=sizes).astype(np.int64),
        binary=old.binary,
    )


def match_frames(
    queries: sp.csr_matrix,
    database: Any,
    regions: np.ndarray,
    *,
    k: int = 10,
    context: int = 0,
    block: int = 1024,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each query frame's ``k`` most similar database frames, and the region they vote for.

    Signatures are summed over ``context`` frames either side on both sides (as the build's
    similarity graph), compared by dot product, in blocks of ``block`` query rows (memory
    O(block x N)). Each of the ``k`` frames votes for its region with its similarity.

    Parameters
    ----------
    queries : (Q, W) sparse
        L2-normalised query signatures.
    database : (N, W) sparse
        The map's signatures.
    regions : (N,) int
        Region of each database frame.

    Returns
    -------
    top : (Q, k) int64
        Database frames, most similar first (ties: the lower index).
    region : (Q,) int64
        The region with most similarity among them (-1: nothing similar).
    share : (Q,) float64
        Its share of the similarity of the ``k`` frames, in [0, 1].
    best : (Q,) float64
        The similarity of the most similar frame.

    Examples
    --------
    >>> db = sp.csr_matrix(np.eye(4, dtype=np.float32))
    >>> q = sp.csr_matrix(np.array([[0.0, 0.6, 0.8, 0.0]], np.float32))
    >>> top, region, share, best = match_frames(q, db, np.array([0, 0, 1, 1]), k=2)
    >>> top.tolist(), region.tolist(), share.round(2).tolist(), best.round(2).tolist()
    ([[2, 1]], [1], [0.57], [0.8])
    """
    # the windows' dot products as band sums of the single frames' ones: the product of the
    # plain rows needs ~(2 context + 1)^2 times fewer multiply-adds than that of the summed
    # rows (freiburg, 1600 x 1600 frames, context 2: 0.68 -> 0.44 s, the same matches)
    a = sp.csr_matrix(queries, dtype=np.float64)
    b = sp.csr_matrix(database, dtype=np.float64)
    na, nb = context_norms(a, context), context_norms(b, context)
    bt = b.T.tocsc()
    n, q = b.shape[0], a.shape[0]
    k = max(1, min(int(k), n))
    reg = np.asarray(regions, np.int64)
    n_regions = int(reg.max()) + 1 if len(reg) else 0
    tops, wins, shares, bests = [], [], [], []
    for s0 in range(0, q, block):
        s1 = min(q, s0 + block)
        lo, hi = max(0, s0 - context), min(q, s1 + context)
        raw = np.asarray((a[lo:hi] @ bt).todense(), np.float64)
        rows = window_sums(raw, context, axis=0)[s0 - lo : s1 - lo]
        s = window_sums(rows, context, axis=1)
        scale = na[s0:s1, None] * nb[None, :]
        s = np.divide(s, scale, out=np.zeros_like(s), where=scale > 0)
        part = (
            np.argpartition(-s, k - 1, axis=1)[:, :k]
            if k < n
            else np.tile(np.arange(n), (len(s), 1))
        )
        vals = np.take_along_axis(s, part, axis=1)
        # most similar first, ties by index
        order = np.lexsort((part, -vals), axis=1)
        top = np.take_along_axis(part, order, axis=1)
        w = np.maximum(np.take_along_axis(vals, order, axis=1), 0.0)
        mass = np.zeros((len(s), n_regions))
        np.add.at(mass, (np.repeat(np.arange(len(s)), k), reg[top].ravel()), w.ravel())
        total = mass.sum(axis=1)
        win = np.where(total > 0, np.argmax(mass, axis=1), -1)
        tops.append(top.astype(np.int64))
        wins.append(win.astype(np.int64))
        shares.append(np.where(total > 0, mass.max(axis=1) / np.where(total > 0, total, 1), 0.0))
        bests.append(w[:, 0])
    return np.concatenate(tops), np.concatenate(wins), np.concatenate(shares), np.concatenate(bests)


def self_similarity(
    vectors: Any, lo: int = 5, hi: int = 15, *, context: int = 0, block: int = 1024
) -> np.ndarray:
    """(N,) each frame's highest similarity to the frames ``lo`` to ``hi`` steps away in time.

    What a frame's similarity to a place it really is in looks like (the sequence's own
    nearby frames, past the near-duplicates right beside it): the yardstick for its
    similarity to the map. Frames are compared as windows of ``context`` frames either side
    (the cosine of the summed rows, as :func:`~topomap.similarity.temporal_context`), from
    the single rows' dot products summed over the windows.

    Examples
    --------
    >>> v = sp.csr_matrix(np.array([[1, 0], [1, 0], [0, 1], [1, 1]], np.float32))
    >>> self_similarity(v, 2, 3).round(3).tolist()
    [0.707, 0.707, 0.0, 0.707]
    """
    x = sp.csr_matrix(vectors, dtype=np.float64)
    n = x.shape[0]
    norms = context_norms(x, context)
    out = np.zeros(n)
    reach = int(hi) + context
    for s0 in range(0, n, block):
        s1 = min(n, s0 + block)
        r0, r1 = max(0, s0 - context), min(n, s1 + context)
        c0, c1 = max(0, s0 - reach), min(n, s1 + reach)
        raw = np.asarray((x[r0:r1] @ x[c0:c1].T).todense(), np.float64)
        win = window_sums(window_sums(raw, context, axis=0), context, axis=1)[s0 - r0 : s1 - r0]
        i = np.arange(s0, s1)
        for o in range(int(lo), int(hi) + 1):
            for j in (i - o, i + o):
                ok = (j >= 0) & (j < n)
                scale = norms[i[ok]] * norms[j[ok]]
                sim = np.divide(
                    win[np.flatnonzero(ok), j[ok] - c0],
                    scale,
                    out=np.zeros(int(ok.sum())),
                    where=scale > 0,
                )
                np.maximum.at(out, i[ok], sim)
    return out


def extend_map(
    topo: TopoMap,
    seq: Sequence,
    config: ExtendConfig = ExtendConfig(),
    *,
    features: FeatureSet | None = None,
    cache_dir: Path | None = None,
    quiet: bool = False,
    engine: Engine | None = None,
) -> ExtendResult:
    """Add the traverse ``seq`` to the map ``topo`` as a new session (module docstring).

    Parameters
    ----------
    topo : TopoMap
        A map with the default node descriptor, its features, per-region vocabularies and
        poses. It is not modified.
    seq : Sequence
        The new traverse, with odometry in a frame of its own.
    config : ExtendConfig
    features : FeatureSet, optional
        The new frames' features (else extracted with the map's detector settings).
    cache_dir : Path, optional
        Feature cache.
    quiet : bool
        No progress bars.
    engine : Engine or None
        A distributed engine (:class:`topomap.engine.DaskEngine`, ``topomap extend
        --workers N``) runs on its workers what a build runs there: the new frames' features,
        their descent through the map's vocabulary tree, the build of the new places and the
        per-region words for the new descriptors. The same map, bit for bit, as without it.

    Returns
    -------
    ExtendResult

    Raises
    ------
    InputError
        The map cannot be extended (another node descriptor, no features, no poses), the new
        session has no poses, or too few of its frames are recognised to align it (an
        unaligned session would put its places in the wrong part of the map, so it is refused
        rather than added).

    Examples
    --------
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import example_sequence
    >>> seq = example_sequence(frames=120, width=320, height=240)
    >>> m = build_map(seq, MapConfig(levels=3), quiet=True)
    >>> r = extend_map(m, seq, quiet=True)
    >>> len(r.map) == 240, r.map.regions[:120].tolist() == m.regions.tolist()
    (True, True)
    """
    mcfg = _check_extendable(topo, seq)
    assert seq.positions is not None
    timer = StageTimer()
    lap = timer.lap
    fcfg = mcfg.feature_config  # the map's detector, f and projection
    if features is None:
        features = extract_features(seq, fcfg, cache_dir=cache_dir, quiet=quiet, engine=engine)
    elif len(features) != len(seq):
        raise InputError(None, f"{len(features)} feature frames for {len(seq)} sequence frames")
    lap("features")
    m = _match_and_align(
        topo,
        mcfg,
        features,
        seq.positions,
        seq.headings,
        seq.timestamps,
        seq.source,
        config,
        engine=engine,
    )
    timer.wall.update(m.timings)
    timer.restart()

    # 4. recognised frames join their region; long runs of unseen, unmapped frames are new
    n_old_regions = topo.n_regions
    labels = fill_from_nearest(np.where(m.known, m.voted, -1), m.known, ~m.novel)
    novel = np.flatnonzero(m.novel)
    new_regions: tuple[int, ...] = ()
    communities = _joined_communities(topo, m.top, labels)
    groups: dict[int, int] = {}
    if len(novel):
        sub_seq = replace(
            seq.subset(novel),
            positions=m.positions[novel],
            headings=None if m.headings is None else m.headings[novel],
        )
        sub = build_map_timed(
            sub_seq,
            replace(mcfg, region_vocabulary_alpha=0.0, keep_features=False),
            features=features.subset(novel),
            vocabulary=topo.vocabulary,
            quiet=True,
            engine=engine,
        ).map
        labels[novel] = sub.regions + n_old_regions
        new_regions = tuple(range(n_old_regions, n_old_regions + sub.n_regions))
        communities[novel] = sub.communities + int(topo.communities.max()) + 1
        # a new region's pieces keep the odometry group the sub-build gave them
        sub_group = sub.piece_groups[sub.pieces]
        groups = {int(f): int(g) for f, g in zip(novel, sub_group, strict=True)}
    lap("new regions")

    ts = np.asarray(seq.timestamps, np.float64)
    session = {
        "source": seq.source,
        "start": len(topo),
        "frames": len(seq),
        "t0": float(ts[0]),
        "t1": float(ts[-1]),
        "alignment": m.alignment.to_dict(),
    }
    extended = _compose(
        topo,
        mcfg,
        names=tuple(seq.names),
        timestamps=ts,
        positions=m.positions,
        headings=m.headings,
        labels_gt=seq.labels,
        features=features,
        matched=m,
        regions=labels,
        communities=communities,
        new_groups=groups,
        sessions=[session],
        seed=config.seed,
        quiet=quiet,
        engine=engine,
    )
    lap("region vocabularies")
    return ExtendResult(extended, m.alignment, m.known, new_regions, dict(timer.wall))


@dataclass(frozen=True)
class _Matched:
    """New frames against a map: matches, votes, novelty cues, the alignment."""

    sig: sp.csr_matrix
    words: np.ndarray
    top: np.ndarray
    voted: np.ndarray
    known: np.ndarray
    novel: np.ndarray
    alignment: Alignment
    positions: np.ndarray
    headings: np.ndarray | None
    timings: dict[str, float]


def _match_and_align(
    topo: TopoMap,
    mcfg: MapConfig,
    features: FeatureSet,
    positions: np.ndarray,
    headings: np.ndarray | None,
    timestamps: np.ndarray,
    source: str,
    config: ExtendConfig,
    *,
    engine: Engine | None = None,
) -> _Matched:
    """Steps 1-4 of the module docstring for frames given by their features and odometry."""
    assert topo.vocabulary is not None and topo.features is not None
    assert topo.positions is not None
    timer = StageTimer()
    lap = timer.lap
    if features.binary != topo.features.binary or (
        features.descriptors.shape[1] != topo.features.descriptors.shape[1]
    ):
        raise InputError(
            source or None,
            "the new frames' features are not of the map's detector "
            f"({mcfg.detector}): extract them with the map's settings",
        )
    sig, words = topo.vocabulary.transform_words(
        features.descriptors, features.offsets, engine=engine
    )
    lap("bow")

    # 2. the new frames' most similar map frames vote for regions
    top, voted, conf, best = match_frames(
        sig, topo.signatures, topo.regions, k=int(config.candidates), context=mcfg.context
    )
    dt = float(np.median(np.diff(timestamps))) if len(timestamps) > 1 else 1.0
    dt = dt if np.isfinite(dt) and dt > 0 else 1.0
    lo, hi = (max(1, round(v / dt)) for v in config.self_window)
    own = self_similarity(sig, lo, max(lo, hi), context=mcfg.context)
    # a frame unlike anything in the map, compared with how alike its own neighbours are
    unseen = best < config.novelty * own
    lap("localize")

    # 3. align the new odometry to the map
    map_xy = np.asarray(topo.positions)[:, :2]
    src = np.asarray(positions)[:, :2]
    same = topo.regions[top] == voted[:, None]
    cand = np.where(same[:, :, None], map_xy[top], np.nan)
    order = np.argsort(~same, axis=1, kind="stable")  # same-region candidates first
    cand = np.take_along_axis(cand, order[:, :, None], axis=1)
    valid = (conf >= config.align_confidence) & same.any(axis=1)
    if int(valid.sum()) < 2:
        raise InputError(
            source or None,
            f"only {int(valid.sum())} of {len(src)} new frames are recognised in the map "
            "confidently: cannot align the session (is it the same building?); nothing added",
        )
    alignment = align_poses(src, cand, valid=valid, seed=config.seed)
    moved, moved_headings = alignment.apply(np.asarray(positions), headings)
    if config.drift_window > 0:
        # the odometry drifts: each frame's own transform, from the matches near it in time
        target, inlier = matched_pairs(src, cand, alignment, 1.5)
        theta, trans = local_alignments(
            src, target, np.asarray(timestamps), valid & inlier, alignment,
            sigma=config.drift_window,
        )  # fmt: skip
        c, si = np.cos(theta), np.sin(theta)
        moved = np.array(positions, np.float64, copy=True)
        moved[:, 0] = c * src[:, 0] - si * src[:, 1] + trans[:, 0]
        moved[:, 1] = si * src[:, 0] + c * src[:, 1] + trans[:, 1]
        if headings is not None:
            h = np.asarray(headings, np.float64) + theta
            moved_headings = np.arctan2(np.sin(h), np.cos(h))
    lap("align")

    # 4. recognised frames; runs of unseen frames away from the map's path
    trees = {r: cKDTree(map_xy[topo.regions == r]) for r in range(topo.n_regions)}
    dist = np.full(len(src), np.inf)
    for r in np.unique(voted[voted >= 0]):
        rows = np.flatnonzero(voted == r)
        dist[rows] = trees[int(r)].query(moved[rows, :2])[0]
    far = cKDTree(map_xy).query(moved[:, :2])[0] > config.far_distance
    known = (voted >= 0) & (conf >= config.min_confidence) & (dist <= config.max_distance)
    novel = novel_runs(unseen, far, max(1, round(config.min_new / dt)))
    known &= ~novel
    return _Matched(
        sig,
        words,
        top,
        voted,
        known,
        novel,
        alignment,
        moved,
        moved_headings,
        dict(timer.wall),
    )


def _joined_communities(topo: TopoMap, top: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """A new frame in a map region takes the community of its best-matching map frame of that
    region, or the region's most common community; other frames get -1."""
    out = np.full(len(labels), -1, np.int64)
    comm = topo.communities
    for i in np.flatnonzero((labels >= 0) & (labels < topo.n_regions)):
        hits = top[i][topo.regions[top[i]] == labels[i]]
        out[i] = (
            comm[hits[0]] if len(hits) else np.bincount(comm[topo.regions == labels[i]]).argmax()
        )
    return out


def _compose(
    topo: TopoMap,
    mcfg: MapConfig,
    *,
    names: tuple[str, ...],
    timestamps: np.ndarray,
    positions: np.ndarray,
    headings: np.ndarray | None,
    labels_gt: tuple[str, ...] | None,
    features: FeatureSet,
    matched: _Matched,
    regions: np.ndarray,
    communities: np.ndarray,
    new_groups: dict[int, int],
    sessions: list[dict[str, Any]],
    seed: int,
    quiet: bool,
    engine: Engine | None = None,
) -> TopoMap:
    """The map with the new frames (their regions, communities, sub-build groups) appended."""
    assert topo.features is not None and topo.positions is not None
    assert topo.vocabulary is not None and topo.region_vocabularies is not None
    n_old_regions = topo.n_regions
    all_regions = np.concatenate([topo.regions, regions]).astype(np.int64)
    n_regions = int(all_regions.max()) + 1
    all_sessions = map_sessions(topo) + sessions
    starts = [int(x["start"]) - len(topo) for x in sessions]
    # pieces: runs of one region within each new session; a piece in a map region joins the
    # odometry group of that region's first piece, a new region's piece its own group
    new_pieces = _pieces_by_session(regions, starts) + len(topo.piece_groups)
    first_piece = {
        r: int(topo.pieces[np.flatnonzero(topo.regions == r)[0]]) for r in range(n_old_regions)
    }
    n_groups = int(topo.piece_groups.max()) + 1
    new_group_ids: dict[tuple[int, int], int] = {}  # (region, sub-build group) -> new group
    piece_groups = list(topo.piece_groups)
    for p in np.unique(new_pieces):
        f = int(np.flatnonzero(new_pieces == p)[0])
        if regions[f] < n_old_regions:
            piece_groups.append(int(topo.piece_groups[first_piece[int(regions[f])]]))
        else:
            key = (int(regions[f]), new_groups.get(f, -1))
            piece_groups.append(new_group_ids.setdefault(key, n_groups + len(new_group_ids)))
    signatures = sp.vstack([sp.csr_matrix(topo.signatures), matched.sig]).tocsr()
    signatures = signatures.astype(np.float32)
    changed = np.zeros(n_regions, bool)
    changed[np.unique(regions)] = True
    keyframes = np.concatenate([topo.keyframes, np.zeros(n_regions - n_old_regions, np.int64)])
    fresh = region_keyframes(all_regions, signatures)
    keyframes[changed] = fresh[changed]
    all_features = concatenate(
        [
            replace(topo.features, histograms=None, image_sizes=None),
            replace(features, histograms=None, image_sizes=None),
        ]
    )
    # the regions that gained frames get words for the new descriptors, fitted on those alone
    # (alpha per new descriptor, as the build's): the old words stay
    added = fit_region_vocabularies(
        features.descriptors,
        regions[features.frame_of_row()],
        features.binary,
        alpha=mcfg.region_vocabulary_alpha,
        seed=seed,
        paths=topo.vocabulary.ancestors(matched.words),
        quiet=quiet,
        engine=engine,
    )
    comm = communities.copy()
    unset = comm < 0  # frames of new regions without a community of their own: one per region
    base = int(max(topo.communities.max(), comm.max())) + 1
    comm[unset] = base + np.unique(regions[unset], return_inverse=True)[1].reshape(-1)
    both_labels = None
    if topo.labels is not None and labels_gt is not None:
        both_labels = tuple(topo.labels) + tuple(labels_gt)
    size = topo.image_size if topo.image_size == features.image_size() else None
    return TopoMap(
        names=tuple(topo.names) + tuple(names),
        timestamps=np.concatenate([topo.timestamps, timestamps]),
        positions=np.concatenate([topo.positions, positions]),
        headings=(
            None
            if topo.headings is None or headings is None
            else np.concatenate([topo.headings, headings])
        ),
        communities=np.concatenate([topo.communities, comm]).astype(np.int64),
        pieces=np.concatenate([topo.pieces, new_pieces]).astype(np.int64),
        piece_groups=np.asarray(piece_groups, np.int64),
        regions=all_regions,
        keyframes=keyframes,
        transitions=session_transitions(all_regions, [int(x["start"]) for x in all_sessions]),
        signatures=signatures,
        features=all_features,
        vocabulary=topo.vocabulary,
        region_vocabularies=add_words(topo.region_vocabularies, added),
        modularity=topo.modularity,
        config=dict(topo.config),
        versions=dict(topo.versions),
        labels=both_labels,
        source=topo.source,
        signature_state=None,
        image_size=size,
        sessions=tuple(all_sessions),
    )


def _pieces_by_session(regions: np.ndarray, starts: list[int]) -> np.ndarray:
    """Temporal pieces of ``regions``, never joined across a session start."""
    out = np.empty(len(regions), np.int64)
    base = 0
    for a, b in itertools.pairwise([*starts, len(regions)]):
        p = temporal_split(regions[a:b])
        out[a:b] = p + base
        base += int(p.max()) + 1 if b > a else 0
    return out


def compose(outer: Alignment, inner: Alignment) -> Alignment:
    """The transform applying ``inner`` first, then ``outer`` (fit figures: ``outer``'s).

    Examples
    --------
    >>> a = compose(Alignment(np.pi / 2, (1.0, 0.0)), Alignment(0.0, (1.0, 0.0)))
    >>> round(a.theta, 6), np.round(a.translation, 6).tolist()
    (1.570796, [1.0, 1.0])
    """
    t = outer.apply_xy(np.array([inner.translation]))[0]
    theta = float(np.arctan2(np.sin(outer.theta + inner.theta), np.cos(outer.theta + inner.theta)))
    return Alignment(theta, (float(t[0]), float(t[1])), outer.matches, outer.inliers, outer.rms)


@dataclass(frozen=True)
class MergeResult:
    """Two maps of one building as one.

    Attributes
    ----------
    map : TopoMap
        The first map with the second's frames appended as its later sessions.
    alignment : Alignment
        From the second map's frame to the first's.
    region_map : dict of int -> int
        Each region of the second map -> its region in the merged map (a region of the first
        map, or a new one).
    """

    map: TopoMap
    alignment: Alignment
    region_map: dict[int, int]


def merge_maps(a: TopoMap, b: TopoMap, config: ExtendConfig = ExtendConfig()) -> MergeResult:
    """Merge map ``b`` into map ``a`` (two maps of the same building built separately).

    ``b``'s frames are matched and aligned as :func:`extend_map` does a new session (with
    ``b``'s stored features, re-described in ``a``'s vocabulary), but ``b``'s own regions are
    kept as units: a region of ``b`` whose frames are mostly recognised as one region of
    ``a`` joins it, any other becomes a new region. No images are needed. ``b``'s sessions
    follow ``a``'s, their alignments composed with the fitted one.

    Raises
    ------
    InputError
        ``a`` cannot be extended, ``b`` has no features or poses, the two maps' detectors
        differ, or ``b`` cannot be aligned to ``a``.

    Examples
    --------
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import example_sequence
    >>> seq = example_sequence(frames=120, width=320, height=240)
    >>> m = build_map(seq, MapConfig(levels=3), quiet=True)
    >>> r = merge_maps(m, m)
    >>> len(r.map), sorted(set(r.region_map.values())) == list(range(m.n_regions))
    (240, True)
    """
    mcfg = MapConfig.from_dict(a.config)
    _check_extendable_map(a)
    where = b.source or None
    if b.features is None or b.positions is None:
        raise InputError(where, "the second map needs its features and poses to be merged")
    other = MapConfig.from_dict(b.config)
    if (other.detector, other.n_features) != (mcfg.detector, mcfg.n_features):
        raise InputError(
            where,
            f"the maps were built with other features ({other.detector}, {other.n_features} "
            f"against {mcfg.detector}, {mcfg.n_features}): their descriptors do not compare",
        )
    m = _match_and_align(
        a, mcfg, b.features, b.positions, b.headings, b.timestamps, b.source, config
    )
    # each region of b, as a unit: to the region of a most of its recognised frames voted for
    labels = np.empty(len(b), np.int64)
    region_map: dict[int, int] = {}
    n_new = 0
    for r in range(b.n_regions):
        frames = np.flatnonzero(b.regions == r)
        votes = m.voted[frames][m.known[frames]]
        if len(votes) and np.bincount(votes).max() >= 0.5 * len(frames):
            region_map[r] = int(np.bincount(votes).argmax())
        else:
            region_map[r] = a.n_regions + n_new
            n_new += 1
        labels[frames] = region_map[r]
    communities = _joined_communities(a, m.top, labels)
    fresh = labels >= a.n_regions  # b's own communities for its new regions
    communities[fresh] = int(a.communities.max()) + 1 + b.communities[fresh]
    sessions = []
    for x in map_sessions(b):
        inner = Alignment.from_dict(x["alignment"])
        sessions.append(
            {**x, "start": len(a) + int(x["start"]),
             "alignment": compose(m.alignment, inner).to_dict()}
        )  # fmt: skip
    merged = _compose(
        a,
        mcfg,
        names=tuple(b.names),
        timestamps=np.asarray(b.timestamps, np.float64),
        positions=m.positions,
        headings=m.headings,
        labels_gt=b.labels,
        features=b.features,
        matched=m,
        regions=labels,
        communities=communities,
        new_groups={},
        sessions=sessions,
        seed=config.seed,
        quiet=True,
    )
    return MergeResult(merged, m.alignment, region_map)
