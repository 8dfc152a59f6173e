"""Semantic bag-of-words signatures: local descriptors grouped by the class under them.

Each keypoint takes the class of the mask pixel it falls on (Flores §3.1.3); the class table's
"unlabelled" class is left out (Flores §4.1). Binary descriptors (ORB, as in the paper) are
unpacked to 0/1 bit vectors, so means, k-means and cosines are taken on bits.

``bosw`` (Ouni et al. 2022, §3.1, as evaluated by Flores et al.)
    Per class the mean of its descriptors: an M x D matrix, rows concatenated, L1-normalised.
``bosvw`` (Flores et al.)
    Per class a vocabulary of k = 10 words (k-means; k = n for a class with n < 10 database
    descriptors); every descriptor counts for the nearest word of its own class, by Euclidean
    distance or by cosine (``assignment``); the M histograms concatenated, L1-normalised.
``bosvw-star``
    As ``bosvw``, but a bin sums the cosine distances (1 − cos) between its word and the
    descriptors assigned to it instead of counting them.

All three rank by cosine similarity. Classes (and vocabularies) come from the database
frames in ``fit``; classes that only queries show are ignored.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from topomap.errors import InputError
from topomap.io.checks import check_finite, check_offsets, check_shape, meta_int
from topomap.signatures.base import FrameData, cosine_similarity
from topomap.signatures.common import (
    as_dense,
    check_choice,
    frame_features,
    frame_masks,
    keypoint_classes,
    labelled_class_ids,
    unpack_descriptors,
)
from topomap.types import FeatureSet


def l1_normalise(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to unit L1 norm (rows of a 2-D array; zero rows stay zero).

    Examples
    --------
    >>> l1_normalise(np.array([[1.0, 3.0], [0.0, 0.0]])).tolist()
    [[0.25, 0.75], [0.0, 0.0]]
    """
    v = np.asarray(v, np.float32)
    n = np.abs(v).sum(axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


class _SemanticFeatures:
    """Shared plumbing: features + masks -> per-frame (descriptors as floats, class ids)."""

    name: ClassVar[str] = "semantic"
    needs: ClassVar[frozenset[str]] = frozenset({"features", "masks"})
    detector: str
    n_features: int
    quiet: bool

    def _labelled(self, data: FrameData) -> tuple[FeatureSet, list[np.ndarray]]:
        data.require("masks", who=self.name)
        fs = frame_features(data, self.detector, self.n_features, who=self.name, quiet=self.quiet)
        masks = frame_masks(data, who=self.name, quiet=self.quiet)
        labels = [keypoint_classes(fs.frame_keypoints(i), masks[i]) for i in range(len(fs))]
        return fs, labels

    def _classes(self, data: FrameData, masks: list[np.ndarray]) -> np.ndarray:
        present: np.ndarray | list[int] = (
            np.unique(np.concatenate([np.unique(m) for m in masks])) if masks else []
        )
        ids = labelled_class_ids(data.sequence.classes, np.asarray(present))
        if len(ids) == 0:
            raise InputError(
                data.sequence.source or None,
                f"signature {self.name!r}: the database masks hold no labelled class",
            )
        return ids

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return cosine_similarity(as_dense(a), as_dense(b))


class BoswSignature(_SemanticFeatures):
    """Bag of semantic words: per-class mean descriptors, concatenated, L1-normalised.

    Parameters
    ----------
    detector, n_features : str, int
        Local features (ORB in Flores et al.).
    quiet : bool

    Attributes
    ----------
    classes_ : (M,) int64
        Class ids of the rows, from the database masks.
    width_ : int
        D, descriptor width (bits for binary descriptors).

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = BoswSignature(n_features=100).fit(data)
    >>> [data.sequence.classes[c] for c in sig.classes_][:4], sig.width_  # ORB: 256 bits
    (['wall', 'floor', 'ceiling', 'door'], 256)
    >>> v = sig.transform(data)
    >>> v.shape, round(float(v[0].sum()), 6)  # 8 classes x 256 bits, L1-normalised
    ((6, 2048), 1.0)
    """

    name: ClassVar[str] = "bosw"

    def __init__(self, detector: str = "orb", n_features: int = 300, quiet: bool = True):
        self.detector = detector
        self.n_features = n_features
        self.quiet = quiet
        self.classes_: np.ndarray | None = None
        self.width_: int | None = None

    def fit(self, data: FrameData) -> BoswSignature:
        fs, _ = self._labelled(data)
        self.classes_ = self._classes(data, frame_masks(data, who=self.name))
        self.width_ = unpack_descriptors(fs.descriptors[:0], fs.binary).shape[1]
        return self

    def class_means(self, desc: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(M, D) mean descriptor per fitted class (zeros for a class without keypoints)."""
        if self.classes_ is None or self.width_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        out = np.zeros((len(self.classes_), self.width_), np.float32)
        row = np.minimum(np.searchsorted(self.classes_, labels), len(self.classes_) - 1)
        ok = self.classes_[row] == labels  # keypoints on unlabelled / unfitted classes drop out
        if ok.any():
            np.add.at(out, row[ok], desc[ok])
            counts = np.bincount(row[ok], minlength=len(self.classes_)).astype(np.float32)
            out /= np.maximum(counts, 1)[:, None]
        return out

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, M * D) float32, L1-normalised rows."""
        fs, labels = self._labelled(data)
        if self.classes_ is None or self.width_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        rows = [
            self.class_means(unpack_descriptors(fs.frame(i), fs.binary), labels[i]).ravel()
            for i in range(len(fs))
        ]
        width = len(self.classes_) * self.width_
        return l1_normalise(np.array(rows, np.float32).reshape(len(fs), width))

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta = {"detector": self.detector, "n_features": self.n_features, "width": self.width_}
        arrays = {} if self.classes_ is None else {"classes": self.classes_.copy()}
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> BoswSignature:
        sig = cls(str(meta["detector"]), int(meta["n_features"]))
        if "classes" in arrays:
            sig.classes_ = _stored_classes(arrays["classes"])
            # D of the unpacked descriptors: bits of a binary one, values of a float one
            sig.width_ = meta_int(meta, "width", 1, 1 << 16, what="bosw")
        return sig


def _stored_classes(classes: np.ndarray) -> np.ndarray:
    """Stored class ids as int64, refused unless 1-D, non-empty and strictly increasing."""
    check_shape(classes, "classes", "int", (None,))
    if len(classes) == 0 or bool((classes[1:] <= classes[:-1]).any()):
        raise InputError(None, "stored classes must be non-empty and strictly increasing")
    return np.asarray(classes, np.int64)


def nearest_words(x: np.ndarray, words: np.ndarray, assignment: str) -> np.ndarray:
    """(n,) index of the nearest row of ``words`` for each row of ``x``.

    ``"euclidean"``: smallest L2 distance; ``"cosine"``: largest cosine (ties: lowest index).

    Examples
    --------
    >>> w = np.array([[1.0, 0.0], [3.0, 3.0]])
    >>> nearest_words(np.array([[2.0, 0.5], [0.9, 0.9]]), w, "euclidean").tolist()
    [0, 0]
    >>> nearest_words(np.array([[2.0, 0.5], [0.9, 0.9]]), w, "cosine").tolist()
    [0, 1]
    """
    if assignment == "euclidean":
        d2 = (x * x).sum(1)[:, None] - 2.0 * x @ words.T + (words * words).sum(1)[None, :]
        return np.argmin(d2, axis=1)
    return np.argmax(_cosines(x, words), axis=1)


def _cosines(x: np.ndarray, words: np.ndarray) -> np.ndarray:
    nx = np.linalg.norm(x, axis=1, keepdims=True)
    nw = np.linalg.norm(words, axis=1, keepdims=True)
    xs = np.divide(x, nx, out=np.zeros_like(x), where=nx > 0)
    ws = np.divide(words, nw, out=np.zeros_like(words), where=nw > 0)
    return xs @ ws.T


class BosvwSignature(_SemanticFeatures):
    """Bag of semantic visual words: one small vocabulary per class, frequency histograms.

    Parameters
    ----------
    k : int
        Words per class (10; fewer for a class with fewer database descriptors).
    assignment : {"euclidean", "cosine"}
        How a descriptor finds its nearest word (Flores: Euclidean 50.4%, cosine 49.1%).
    detector, n_features : str, int
    seed : int
        Seeds the per-class k-means and the per-class training subsample.
    max_per_class : int
        At most this many database descriptors train a class's vocabulary.
    quiet : bool

    Attributes
    ----------
    classes_ : (M,) int64
    words_ : (W, D) float32
        All words, class by class.
    word_offsets_ : (M + 1,) int64
        Class m owns words ``word_offsets_[m]:word_offsets_[m + 1]``.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = BosvwSignature(k=4, n_features=100).fit(data)
    >>> np.diff(sig.word_offsets_).tolist()  # words per class (no keypoint on the ceiling)
    [4, 4, 0, 4, 4, 4, 4, 4]
    >>> v = sig.transform(data)
    >>> v.shape, sig.similarity(v, v).argmax(axis=1).tolist()
    ((6, 28), [0, 1, 2, 3, 4, 5])
    """

    name: ClassVar[str] = "bosvw"
    #: what a bin accumulates: a count (BoSVW) or cosine distances (BoSVW*)
    weighting: ClassVar[str] = "count"

    def __init__(
        self,
        k: int = 10,
        assignment: str = "euclidean",
        detector: str = "orb",
        n_features: int = 300,
        seed: int = 0,
        max_per_class: int = 20_000,
        quiet: bool = True,
    ):
        check_choice(f"{self.name} assignment", assignment, ("euclidean", "cosine"))
        if k < 1:
            raise InputError(None, f"{self.name} k must be >= 1, got {k}")
        self.k = k
        self.assignment = assignment
        self.detector = detector
        self.n_features = n_features
        self.seed = seed
        self.max_per_class = max_per_class
        self.quiet = quiet
        self.classes_: np.ndarray | None = None
        self.words_: np.ndarray | None = None
        self.word_offsets_: np.ndarray | None = None

    def fit(self, data: FrameData) -> BosvwSignature:
        fs, labels = self._labelled(data)
        classes = self._classes(data, frame_masks(data, who=self.name))
        desc = unpack_descriptors(fs.descriptors, fs.binary)
        lab = np.concatenate(labels) if labels else np.zeros(0, np.int32)
        rng = np.random.default_rng(self.seed)
        words, offsets = [], [0]
        for c in classes.tolist():
            x = desc[lab == c]
            if len(x) > self.max_per_class:
                x = x[np.sort(rng.choice(len(x), self.max_per_class, replace=False))]
            if len(x) <= self.k:
                w = x  # k = n: every descriptor is a word (Flores §4)
            else:
                from sklearn.cluster import KMeans  # imported when used: 0.9 s

                km = KMeans(n_clusters=self.k, n_init=3, random_state=int(rng.integers(2**31)))
                w = km.fit(x).cluster_centers_.astype(np.float32)
            words.append(w)
            offsets.append(offsets[-1] + len(w))
        self.classes_ = classes
        self.words_ = np.concatenate(words).astype(np.float32).reshape(-1, desc.shape[1])
        self.word_offsets_ = np.array(offsets, dtype=np.int64)
        return self

    def histogram(self, desc: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(W,) un-normalised bins of one frame's descriptors ``desc`` with classes ``labels``."""
        if self.classes_ is None or self.words_ is None or self.word_offsets_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        out = np.zeros(len(self.words_), np.float32)
        for m, c in enumerate(self.classes_.tolist()):
            lo, hi = int(self.word_offsets_[m]), int(self.word_offsets_[m + 1])
            x = desc[labels == c]
            if hi == lo or len(x) == 0:
                continue
            words = self.words_[lo:hi]
            j = nearest_words(x, words, self.assignment)
            if self.weighting == "count":
                np.add.at(out, lo + j, 1.0)
            else:
                cos = _cosines(x, words)[np.arange(len(x)), j]
                np.add.at(out, lo + j, (1.0 - cos).astype(np.float32))
        return out

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, W) float32, L1-normalised rows."""
        fs, labels = self._labelled(data)
        if self.words_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        rows = [
            self.histogram(unpack_descriptors(fs.frame(i), fs.binary), labels[i])
            for i in range(len(fs))
        ]
        return l1_normalise(np.array(rows, np.float32).reshape(len(fs), len(self.words_)))

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta = {
            "k": self.k,
            "assignment": self.assignment,
            "detector": self.detector,
            "n_features": self.n_features,
            "seed": self.seed,
            "max_per_class": self.max_per_class,
        }
        arrays: dict[str, np.ndarray] = {}
        if self.words_ is not None and self.classes_ is not None:
            assert self.word_offsets_ is not None
            arrays = {
                "classes": self.classes_.copy(),
                "words": self.words_.copy(),
                "word_offsets": self.word_offsets_.copy(),
            }
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> BosvwSignature:
        sig = cls(
            k=int(meta["k"]),
            assignment=str(meta["assignment"]),
            detector=str(meta["detector"]),
            n_features=int(meta["n_features"]),
            seed=int(meta["seed"]),
            max_per_class=int(meta["max_per_class"]),
        )
        if "words" in arrays:
            classes = _stored_classes(arrays["classes"])
            words, offsets = arrays["words"], arrays["word_offsets"]
            check_shape(words, "words", np.float32, (None, None))
            check_finite(words, "words")
            check_shape(offsets, "word_offsets", "int", (len(classes) + 1,))
            check_offsets(offsets, "word_offsets", len(words))
            sig.classes_ = classes
            sig.words_ = words
            sig.word_offsets_ = np.asarray(offsets, np.int64)
        return sig


class BosvwStarSignature(BosvwSignature):
    """BoSVW* (Flores et al.): bins sum the cosine distances of their assigned descriptors.

    Examples
    --------
    The same words as :class:`BosvwSignature` (same seed), other bins:

    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> star = BosvwStarSignature(k=4, n_features=100).fit(data)
    >>> plain = BosvwSignature(k=4, n_features=100).fit(data)
    >>> bool((star.words_ == plain.words_).all())
    True
    >>> bool(np.allclose(star.transform(data), plain.transform(data)))
    False
    """

    name: ClassVar[str] = "bosvw-star"
    weighting: ClassVar[str] = "cosine-distance"
