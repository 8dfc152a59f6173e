"""Transition (landmark) detection and place classification with pruning (METHODS.md §10g).

The landmark paper's hypothesis: a nearest-neighbour place classifier errs mostly where two
places meet (doorways), frames nobody can label well. So: take the frames around each change
of place label of a labelled training traverse as *transition templates*; on a new traverse,
match every window of the last 10..80 frames against every template by DTW (IV-DTW, one new
row per frame), and report local minima of the best distance below a threshold, at least 60
frames apart. Pruning the transition frames from the classifier's training set (VTBL) beats
using every frame (VTM) — the paper's Table I.

Scores are per frame, as the paper's Table II: a frame is a true positive when it lies in a
detected window and within ``half_width`` frames of a true label change.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from topomap.errors import InputError
from topomap.evaluation.transitions import ConfusionMatrix, confusion_matrix
from topomap.progress import progress
from topomap.sequence.distances import histogram_intersection, intersection_difference
from topomap.sequence.warping import BUFFER, MIN_WINDOW, IncrementalDTW

#: Paper (§IV-B): two landmarks are at least 60 frames apart.
MIN_SEPARATION = 60


@dataclass(frozen=True)
class TransitionTemplate:
    """Frames ``start``..``stop - 1`` of a training traverse around one change of place label.

    Attributes
    ----------
    start, stop : int
        Frame range (half-open) in the training traverse.
    change : int
        First frame of the new place.
    before, after : str
        Place labels on either side.
    """

    start: int
    stop: int
    change: int
    before: str
    after: str

    def __len__(self) -> int:
        return self.stop - self.start

    @property
    def frames(self) -> np.ndarray:
        return np.arange(self.start, self.stop)


def label_changes(labels: Sequence[str] | np.ndarray) -> np.ndarray:
    """(C,) int64 frames whose label differs from the previous frame's.

    Examples
    --------
    >>> label_changes(["a", "a", "b", "b", "a"]).tolist()
    [2, 4]
    """
    lab = np.asarray(labels, dtype=str)
    return np.flatnonzero(lab[1:] != lab[:-1]).astype(np.int64) + 1


def transition_mask(labels: Sequence[str] | np.ndarray, half_width: int) -> np.ndarray:
    """(N,) bool: frames within ``half_width`` frames of a label change (the ground truth).

    A change at frame c marks frames c - half_width .. c + half_width - 1.

    Examples
    --------
    >>> transition_mask(["a"] * 4 + ["b"] * 4, 2).astype(int).tolist()
    [0, 0, 1, 1, 1, 1, 0, 0]
    """
    lab = np.asarray(labels, dtype=str)
    mask = np.zeros(lab.size, dtype=bool)
    for c in label_changes(lab):
        mask[max(0, c - half_width) : c + half_width] = True
    return mask


def transition_templates(
    labels: Sequence[str] | np.ndarray, *, half_width: int = 15, min_length: int = MIN_WINDOW
) -> tuple[TransitionTemplate, ...]:
    """One template per label change of a training traverse: frames c ± ``half_width``.

    Parameters
    ----------
    labels : (N,) str
        Place label per training frame.
    half_width : int
        Frames kept on each side of the change (the paper's hand-picked segments held
        10-80 frames; 2 x 15 = 30 here).
    min_length : int
        Changes closer together than this many frames (or to the traverse ends) are merged
        into one template / clipped; shorter templates are dropped.

    Examples
    --------
    >>> [(t.start, t.stop, t.before, t.after)
    ...  for t in transition_templates(["a"] * 20 + ["b"] * 20, half_width=5)]
    [(15, 25, 'a', 'b')]
    """
    lab = np.asarray(labels, dtype=str)
    if half_width < 1:
        raise InputError(None, f"half_width must be >= 1, got {half_width}")
    out: list[TransitionTemplate] = []
    for c in label_changes(lab):
        start, stop = max(0, int(c) - half_width), min(lab.size, int(c) + half_width)
        if out and start < out[-1].stop:  # overlapping changes: one longer template
            prev = out.pop()
            start = prev.start
            c, before = prev.change, prev.before
        else:
            before = str(lab[c - 1])
        out.append(TransitionTemplate(start, stop, int(c), before, str(lab[stop - 1])))
    return tuple(t for t in out if len(t) >= min_length)


@dataclass(frozen=True)
class TransitionCurve:
    """Best IV-DTW distance per frame of a traverse (the paper's Fig. 6 curve).

    Attributes
    ----------
    distance : (N,) float64
        min over templates and window lengths of the DTW distance of the window ending at
        each frame (divided by the template length when normalised); inf before
        ``min_window`` frames.
    template : (N,) int64
        Template achieving it (-1 where inf).
    window : (N,) int64
        Its window length in frames (0 where inf).
    """

    distance: np.ndarray
    template: np.ndarray
    window: np.ndarray


def transition_curve(
    differences: Sequence[np.ndarray],
    *,
    buffer: int = BUFFER,
    min_window: int = MIN_WINDOW,
    normalise: bool = True,
    quiet: bool = True,
) -> TransitionCurve:
    """Run IV-DTW over a traverse and keep the best match per frame.

    Parameters
    ----------
    differences : sequence of (K_t, N) arrays
        Per template t, differences between its frames (rows) and the traverse (columns),
        e.g. ``intersection_difference(histogram_intersection(template_sigs, traverse_sigs))``.
    buffer, min_window : int
        Window lengths (paper: 10..80).
    normalise : bool
        Divide each template's distances by its length K_t, so that long templates (whose
        every frame must be matched) are not penalised against short ones. It does not
        change which window wins for a given template.

    Examples
    --------
    >>> d = np.ones((5, 30)); d[:, 10:15] = 1 - np.eye(5)  # frames 10-14 replay the template
    >>> c = transition_curve([d], buffer=8, min_window=3)
    >>> int(np.argmin(c.distance)), int(c.window[14])
    (14, 5)
    """
    mats = [np.asarray(d, dtype=np.float64) for d in differences]
    if not mats or any(d.ndim != 2 for d in mats) or len({d.shape[1] for d in mats}) != 1:
        raise InputError(None, "need one (K_t, N) difference matrix per template, same N")
    n = mats[0].shape[1]
    lengths = np.array([d.shape[0] for d in mats])
    inc = IncrementalDTW(lengths, buffer=buffer, min_window=min_window)
    padded = np.zeros((n, len(mats), lengths.max()))
    for j, d in enumerate(mats):
        padded[:, j, : d.shape[0]] = d.T
    scale = lengths[:, None].astype(np.float64) if normalise else 1.0
    dist = np.full(n, np.inf)
    tmpl = np.full(n, -1, dtype=np.int64)
    win = np.zeros(n, dtype=np.int64)
    for i in progress(range(n), desc="IV-DTW", total=n, quiet=quiet):
        out = inc.push(padded[i]) / scale
        flat = int(np.argmin(out))
        if np.isfinite(out.flat[flat]):
            t, w = np.unravel_index(flat, out.shape)
            dist[i], tmpl[i], win[i] = out[t, w], t, inc.window_lengths[w]
    return TransitionCurve(dist, tmpl, win)


@dataclass(frozen=True)
class Detection:
    """A detected transition: the window ``start``..``frame`` matched ``template``."""

    frame: int
    start: int
    template: int
    distance: float


def relative_threshold(curve: TransitionCurve, fraction: float = 0.5) -> float:
    """``fraction`` x the median finite distance of the curve.

    Transitions are rare, so the median is a typical non-transition distance; a match must
    be markedly better than it. A heuristic for traverses without a calibration run.

    Examples
    --------
    >>> c = TransitionCurve(np.array([np.inf, 1.0, 1.0, 0.2]), np.zeros(4, int), np.ones(4, int))
    >>> relative_threshold(c)
    0.5
    """
    finite = curve.distance[np.isfinite(curve.distance)]
    if finite.size == 0:
        raise InputError(None, "the transition curve has no finite distance yet")
    return float(fraction * np.median(finite))


def detect_transitions(
    curve: TransitionCurve,
    *,
    threshold: float | None = None,
    min_separation: int = MIN_SEPARATION,
    max_detections: int | None = None,
) -> tuple[Detection, ...]:
    """Local minima of the curve below ``threshold``, at least ``min_separation`` apart.

    Minima are taken best first (the paper sorts the distances), each suppressing every other
    frame closer than ``min_separation``; so every detection is the lowest point within
    ``min_separation`` frames that was not suppressed by a better one.

    Parameters
    ----------
    curve : TransitionCurve
    threshold : float or None
        Keep distances strictly below it (None: no threshold).
    min_separation : int
        Frames between two detections (paper: 60).
    max_detections : int or None
        Keep at most this many (the paper kept as many as there were landmarks).

    Returns
    -------
    tuple of Detection, in frame order

    Examples
    --------
    >>> d = np.array([5.0, 1.0, 5.0, 5.0, 2.0, 5.0, 0.5, 5.0])
    >>> c = TransitionCurve(d, np.zeros(8, dtype=np.int64), np.ones(8, dtype=np.int64))
    >>> [x.frame for x in detect_transitions(c, threshold=3.0, min_separation=3)]
    [1, 6]
    """
    if min_separation < 1:
        raise InputError(None, f"min_separation must be >= 1, got {min_separation}")
    dist = np.asarray(curve.distance, dtype=np.float64)
    ok = np.isfinite(dist)
    if threshold is not None:
        ok &= dist < threshold
    order = np.flatnonzero(ok)
    order = order[np.argsort(dist[order], kind="stable")]
    blocked = np.zeros(dist.size, dtype=bool)
    picked: list[int] = []
    for i in order.tolist():
        if blocked[i]:
            continue
        picked.append(i)
        blocked[max(0, i - min_separation + 1) : i + min_separation] = True
        if max_detections is not None and len(picked) >= max_detections:
            break
    return tuple(
        Detection(
            frame=i,
            start=max(0, i - int(curve.window[i]) + 1),
            template=int(curve.template[i]),
            distance=float(dist[i]),
        )
        for i in sorted(picked)
    )


def histogram_transitions(
    train: np.ndarray,
    test: np.ndarray,
    templates: Sequence[TransitionTemplate],
    *,
    fraction: float = 0.5,
) -> tuple[TransitionCurve, tuple[Detection, ...]]:
    """Transitions of a test traverse from bag-of-words histograms, with no calibration run.

    Each template's frames of ``train`` are compared with ``test`` by
    ``intersection_difference(histogram_intersection(...))``; the IV-DTW curve
    (:func:`transition_curve`) gives at most one detection per template, below
    :func:`relative_threshold` (``fraction`` x the median distance).

    Parameters
    ----------
    train, test : (N_train, V), (N_test, V) array or sparse matrix
        Histograms of the training and the test traverse.
    templates : sequence of TransitionTemplate
        Frame ranges of ``train`` (:func:`transition_templates`).
    fraction : float
        Of the curve's median distance: the detection threshold.

    Returns
    -------
    (TransitionCurve, tuple of Detection)

    Examples
    --------
    >>> from topomap.sequence.synthetic import toy_traverse, toy_world
    >>> world = toy_world(seed=0)
    >>> train, test = toy_traverse(world, seed=1), toy_traverse(world, seed=2)
    >>> templates = transition_templates(train.labels)
    >>> curve, found = histogram_transitions(train.histograms, test.histograms, templates)
    >>> len(curve.distance) == len(test.labels), len(found) <= len(templates)
    (True, True)
    """
    diffs = [
        intersection_difference(histogram_intersection(train[t.start : t.stop], test))
        for t in templates
    ]
    curve = transition_curve(diffs)
    found = detect_transitions(
        curve, threshold=relative_threshold(curve, fraction), max_detections=len(templates)
    )
    return curve, found


def detected_mask(detections: Sequence[Detection], n_frames: int) -> np.ndarray:
    """(N,) bool: frames inside a detected window.

    Examples
    --------
    >>> found = [Detection(frame=5, start=3, template=0, distance=0.1)]
    >>> detected_mask(found, 8).astype(int).tolist()
    [0, 0, 0, 1, 1, 1, 0, 0]
    """
    mask = np.zeros(n_frames, dtype=bool)
    for d in detections:
        mask[d.start : d.frame + 1] = True
    return mask


def nearest_neighbour_labels(
    similarity: np.ndarray, train_labels: Sequence[str] | np.ndarray
) -> np.ndarray:
    """(Nq,) str label of each query's most similar training frame.

    Parameters
    ----------
    similarity : (Ntrain, Nq) array, rows = training (database) frames, higher = more alike
    train_labels : (Ntrain,) str

    Examples
    --------
    >>> s = np.array([[0.9, 0.1], [0.2, 0.3], [0.1, 0.8]])  # three training frames, two queries
    >>> nearest_neighbour_labels(s, ["a", "b", "c"]).tolist()
    ['a', 'c']
    """
    s = np.asarray(similarity)
    lab = np.asarray(train_labels, dtype=str)
    if s.ndim != 2 or s.shape[0] != lab.size or lab.size == 0:
        raise InputError(None, f"similarity {s.shape} does not match {lab.size} training labels")
    return lab[np.argmax(s, axis=0)]


@dataclass(frozen=True)
class PruningComparison:
    """VTM (every training frame) vs VTBL (transition frames pruned).

    Attributes
    ----------
    vtm : ConfusionMatrix
        Every training frame, every test frame.
    vtm_kept : ConfusionMatrix
        Every training frame, only the test frames VTBL classifies: compared with ``vtbl``
        it shows what pruning the training set does by itself, apart from skipping.
    vtbl : ConfusionMatrix
        Transition frames pruned from the training set; test frames flagged as transitions
        are not classified (Algorithm 3: "don't do semantic place recognition").
    pruned_train, skipped_test : int
        Frames removed from the training set / left unclassified.
    """

    vtm: ConfusionMatrix
    vtm_kept: ConfusionMatrix
    vtbl: ConfusionMatrix
    pruned_train: int
    skipped_test: int

    def table(self) -> str:
        return (
            f"VTM (no pruning)\n{self.vtm.table()}\n\n"
            f"VTBL (pruned {self.pruned_train} training frames, "
            f"skipped {self.skipped_test} test frames)\n{self.vtbl.table()}\n"
            f"(VTM on the same {self.vtm_kept.n} test frames: {self.vtm_kept.accuracy:.4f})"
        )


def compare_pruning(
    similarity: Callable[[np.ndarray, np.ndarray], np.ndarray],
    train: np.ndarray,
    train_labels: Sequence[str] | np.ndarray,
    test: np.ndarray,
    test_labels: Sequence[str] | np.ndarray,
    *,
    train_transitions: np.ndarray,
    test_transitions: np.ndarray | None = None,
) -> PruningComparison:
    """Nearest-neighbour place classification with and without transition pruning.

    Parameters
    ----------
    similarity : callable (a, b) -> (Na, Nb), higher = more alike
        E.g. ``Signature.similarity`` or :func:`histogram_intersection`.
    train, test : (N, W) signatures
    train_labels, test_labels : (N,) str
    train_transitions : (Ntrain,) bool
        Training frames to prune for VTBL (the frames of the transition templates).
    test_transitions : (Ntest,) bool or None
        Test frames VTBL leaves unclassified (e.g. :func:`detected_mask`); None: none.

    Examples
    --------
    >>> tr = np.eye(3)[[0, 0, 1, 1, 2, 2]]; te = np.eye(3)[[0, 1, 2]]
    >>> r = compare_pruning(lambda a, b: a @ b.T, tr, list("aabbcc"), te, list("abc"),
    ...                     train_transitions=np.zeros(6, bool))
    >>> r.vtm.accuracy, r.vtbl.accuracy
    (1.0, 1.0)
    """
    train_lab = np.asarray(train_labels, dtype=str)
    test_lab = np.asarray(test_labels, dtype=str)
    prune = np.asarray(train_transitions, dtype=bool)
    skip = (
        np.zeros(test_lab.size, dtype=bool)
        if test_transitions is None
        else np.asarray(test_transitions, dtype=bool)
    )
    if prune.shape != train_lab.shape or skip.shape != test_lab.shape:
        raise InputError(None, "transition masks must have one entry per frame")
    if prune.all():
        raise InputError(None, "pruning would remove every training frame")
    names = tuple(sorted(set(train_lab.tolist()) | set(test_lab.tolist())))
    sim = np.asarray(similarity(train, test))
    vtm = nearest_neighbour_labels(sim, train_lab)
    vtbl = nearest_neighbour_labels(sim[~prune], train_lab[~prune])
    return PruningComparison(
        vtm=confusion_matrix(test_lab, vtm, names),
        vtm_kept=confusion_matrix(test_lab[~skip], vtm[~skip], names),
        vtbl=confusion_matrix(test_lab[~skip], vtbl[~skip], names),
        pruned_train=int(prune.sum()),
        skipped_test=int(skip.sum()),
    )
