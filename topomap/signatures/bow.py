"""Bag-of-words signatures on a vocabulary tree (METHODS.md §2, §10a–b).

``tfidf-bow``
    Local features quantised by a :class:`~topomap.vocabulary.VocabularyTree` fitted on the
    database frames; L2-normalised TF-IDF vectors; Balaska similarity
    S = 1 − 0.5·‖ū − v̄‖ (Eq. 4).
``semantic-pruned-bow``
    Semantically guided location recognition: the vocabulary and IDF come from *all* database
    features; database frames then keep only the features whose 7 × 7 patch has at least 50%
    of its pixels in the kept classes (man-made structure by default) and get new TF vectors;
    queries keep all their features; rank by cosine. Only the database needs masks.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np
import scipy.sparse as sp

from topomap.engine import Engine
from topomap.errors import InputError
from topomap.io.checks import check_shape
from topomap.signatures.base import FrameData, cosine_similarity
from topomap.signatures.common import check_choice, frame_features, frame_masks
from topomap.similarity import similarity_matrix
from topomap.types import FeatureSet
from topomap.vocabulary import VocabularyTree

#: Class names kept by ``semantic-pruned-bow`` by default: man-made, static structure
#: (the paper's "building / man-made structure", plus its indoor and street equivalents).
MAN_MADE_CLASSES = (
    "building",
    "man-made structure",
    "man-made",
    "wall",
    "fence",
    "bridge",
    "pole",
    "traffic sign",
    "traffic light",
    "door",
    "window",
    "poster",
    "furniture",
)


def vocabulary_to_arrays(voc: VocabularyTree) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A fitted vocabulary as ``(meta, arrays)``.

    Examples
    --------
    >>> x = np.random.default_rng(1).random((50, 8), dtype=np.float32)
    >>> meta, arrays = vocabulary_to_arrays(VocabularyTree(3, 2).fit(x, [0, 25, 50]))
    >>> meta["branching"], meta["levels"], sorted(arrays)
    (3, 2, ['centres_1', 'centres_2', 'children_1', 'children_2', 'idf'])
    """
    return voc.to_arrays()


def vocabulary_from_arrays(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> VocabularyTree:
    """Inverse of :func:`vocabulary_to_arrays` (validated by the vocabulary).

    Examples
    --------
    >>> x = np.random.default_rng(1).random((50, 8), dtype=np.float32)
    >>> voc = VocabularyTree(3, 2).fit(x, [0, 25, 50])
    >>> back = vocabulary_from_arrays(*vocabulary_to_arrays(voc))
    >>> bool((back.words(x) == voc.words(x)).all())
    True
    """
    return VocabularyTree.from_arrays(meta, arrays)


class TfidfBowSignature:
    """TF-IDF bag of visual words on a vocabulary tree.

    Parameters
    ----------
    detector : str
        Local features (``orb``, ``sift``, ...), used unless the caller passes features.
    n_features : int
        f, strongest keypoints per image (Balaska: 300).
    branching, levels : int
        K and L of the tree (10, 5: up to 10^5 words).
    seed : int
    max_descriptors : int
        Training subsample size of the tree.
    node_sample : int or None
        Rows each tree node is fitted on (``VocabularyTree``; None: all of its rows).
    scoring : {"balaska", "cosine"}
        Balaska S = 1 − 0.5·‖ū − v̄‖ (Eq. 4, range [0.293, 1]) or the cosine ⟨ū, v̄⟩ (what
        TSVLoc's re-ranking thresholds are defined on). Both rank identically.
    quiet : bool

    Attributes
    ----------
    vocabulary_ : VocabularyTree

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = TfidfBowSignature(n_features=100, levels=2).fit(data)
    >>> v = sig.transform(data)  # at most 10^2 words
    >>> v.shape, np.round(sp.linalg.norm(v, axis=1), 3).tolist()
    ((6, 100), [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    >>> sig.similarity(v, v).argmax(axis=1).tolist()  # every frame finds itself
    [0, 1, 2, 3, 4, 5]
    """

    name: ClassVar[str] = "tfidf-bow"
    needs: ClassVar[frozenset[str]] = frozenset({"features"})

    def __init__(
        self,
        detector: str = "orb",
        n_features: int = 300,
        branching: int = 10,
        levels: int = 5,
        seed: int = 0,
        max_descriptors: int = 200_000,
        scoring: str = "balaska",
        quiet: bool = True,
        node_sample: int | None = None,
    ):
        check_choice("scoring", scoring, ("balaska", "cosine"))
        self.detector = detector
        self.n_features = n_features
        self.branching = branching
        self.levels = levels
        self.seed = seed
        self.max_descriptors = max_descriptors
        self.node_sample = node_sample
        self.scoring = scoring
        self.quiet = quiet
        self.vocabulary_: VocabularyTree | None = None

    def _features(self, data: FrameData) -> FeatureSet:
        return frame_features(data, self.detector, self.n_features, who=self.name, quiet=self.quiet)

    def _vocabulary(self) -> VocabularyTree:
        if self.vocabulary_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        return self.vocabulary_

    def _new_tree(self) -> VocabularyTree:
        return VocabularyTree(
            self.branching,
            self.levels,
            seed=self.seed,
            max_descriptors=self.max_descriptors,
            node_sample=self.node_sample,
            quiet=self.quiet,
        )

    def _check_has_features(self, fs: FeatureSet, data: FrameData) -> None:
        if len(fs.descriptors) == 0:
            raise InputError(
                data.sequence.source or None,
                f"signature {self.name!r}: the database frames have no local features "
                f"({self.detector}); try a holistic signature (thumbnail, holistic)",
            )

    def fit(self, data: FrameData) -> TfidfBowSignature:
        fs = self._features(data)
        self._check_has_features(fs, data)
        self.vocabulary_ = self._new_tree().fit(fs.descriptors, fs.offsets)
        return self

    def fit_transform_words(
        self, data: FrameData, *, engine: Engine | None = None
    ) -> tuple[sp.csr_matrix, np.ndarray]:
        """:meth:`fit` then :meth:`transform` of the same frames in one descent of the tree.

        Returns the (N, n_words) TF-IDF rows and every descriptor's word ((M,) int64), what
        the map build uses (the words also cut the per-region vocabularies). A distributed
        ``engine`` runs the descent on its workers (:meth:`VocabularyTree.fit_transform`).
        """
        fs = self._features(data)
        self._check_has_features(fs, data)
        tree = self._new_tree()
        vectors, words = tree.fit_transform(
            fs.descriptors, fs.offsets, return_words=True, engine=engine
        )
        self.vocabulary_ = tree
        return vectors, words

    def transform_words(
        self, data: FrameData, *, engine: Engine | None = None
    ) -> tuple[sp.csr_matrix, np.ndarray]:
        """:meth:`transform` and every descriptor's word ((M,) int64), one descent of the tree
        (what a map build with a given vocabulary uses; on the workers of a distributed
        ``engine``)."""
        fs = self._features(data)
        return self._vocabulary().transform_words(fs.descriptors, fs.offsets, engine=engine)

    def transform(self, data: FrameData) -> sp.csr_matrix:
        """(N, n_words) CSR float32, L2-normalised TF-IDF rows (zero rows: no features)."""
        fs = self._features(data)
        return self._vocabulary().transform(fs.descriptors, fs.offsets)

    def similarity(self, a: sp.csr_matrix, b: sp.csr_matrix) -> np.ndarray:
        if self.scoring == "cosine":
            return cosine_similarity(a, b)
        return similarity_matrix(a, b)

    def _params(self) -> dict[str, Any]:
        return {
            "detector": self.detector,
            "n_features": self.n_features,
            "branching": self.branching,
            "levels": self.levels,
            "seed": self.seed,
            "max_descriptors": self.max_descriptors,
            "scoring": self.scoring,
            # only when set: states stored before the parameter existed stay the same
            **({"node_sample": self.node_sample} if self.node_sample is not None else {}),
        }

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"params": self._params(), "vocabulary": None}
        arrays: dict[str, np.ndarray] = {}
        if self.vocabulary_ is not None:
            vmeta, varrays = vocabulary_to_arrays(self.vocabulary_)
            meta["vocabulary"] = vmeta
            arrays = {f"vocabulary/{k}": v for k, v in varrays.items()}
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> TfidfBowSignature:
        sig = cls(**meta["params"])
        if meta.get("vocabulary") is not None:
            head = "vocabulary/"
            varrays = {k[len(head) :]: v for k, v in arrays.items() if k.startswith(head)}
            sig.vocabulary_ = vocabulary_from_arrays(meta["vocabulary"], varrays)
        return sig


def resolve_classes(
    wanted: tuple[str | int, ...], classes: dict[int, str], *, who: str, source: str | None
) -> np.ndarray:
    """Sorted class ids of ``wanted`` (ids, or names matched case-insensitively in ``classes``).

    Examples
    --------
    >>> resolve_classes(("Wall", 7, "sky"), {1: "wall", 2: "floor"}, who="x", source=None)
    array([1, 7])
    """
    by_name = {name.strip().lower(): cid for cid, name in classes.items()}
    ids = set()
    for w in wanted:
        if isinstance(w, (int, np.integer)) and not isinstance(w, bool):
            ids.add(int(w))
        elif str(w).strip().lower() in by_name:
            ids.add(by_name[str(w).strip().lower()])
    if not ids:
        have = ", ".join(sorted(by_name)) or "none (no classes.json)"
        raise InputError(
            source,
            f"signature {who!r}: none of the kept classes {list(wanted)} is in the sequence's "
            f"class table (classes: {have}); pass kept_classes as names or ids",
        )
    return np.array(sorted(ids), dtype=np.int64)


def patch_fraction(
    mask: np.ndarray, kept: np.ndarray, keypoints: np.ndarray, patch: int
) -> np.ndarray:
    """(K,) fraction of the ``patch`` x ``patch`` pixels around each keypoint in ``kept``.

    Only pixels inside the image count (a patch at the border is judged on its visible part).

    Examples
    --------
    >>> m = np.zeros((9, 9), np.int32); m[:, :4] = 1  # class 1 on the left 4 columns
    >>> f = patch_fraction(m, np.array([1]), np.array([[4.0, 4.0], [0.0, 4.0]]), 3)
    >>> [round(float(v), 3) for v in f]  # 3 of 9 pixels; at the border 6 of 6 visible ones
    [0.333, 1.0]
    """
    if len(keypoints) == 0:
        return np.zeros(0, np.float32)
    inside = np.isin(mask, kept).astype(np.float32)
    ones = np.ones_like(inside)
    k = (patch, patch)
    border = cv2.BORDER_CONSTANT
    num = cv2.boxFilter(inside, -1, k, normalize=False, borderType=border)
    den = cv2.boxFilter(ones, -1, k, normalize=False, borderType=border)
    h, w = mask.shape
    x = np.clip(np.rint(keypoints[:, 0]).astype(np.int64), 0, w - 1)
    y = np.clip(np.rint(keypoints[:, 1]).astype(np.int64), 0, h - 1)
    return (num[y, x] / den[y, x]).astype(np.float32)


class SemanticPrunedBowSignature(TfidfBowSignature):
    """TF-IDF BoW whose database frames keep only features on the kept classes.

    Parameters
    ----------
    kept_classes : tuple of str or int
        Class names (matched case-insensitively in the sequence's class table) or ids.
    patch : int
        Side of the square patch judged around each keypoint (7).
    min_fraction : float
        Smallest fraction of kept-class pixels in the patch (0.5).
    detector, n_features, branching, levels, seed, max_descriptors, scoring, quiet
        As :class:`TfidfBowSignature`.

    Notes
    -----
    Use :func:`~topomap.signatures.state.transform_database` (retrieval and map building do)
    for database frames: plain ``transform`` is the query encoding and prunes nothing.
    Scoring defaults to the cosine (the paper), which ranks exactly as Balaska S.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = SemanticPrunedBowSignature(n_features=100, levels=2).fit(data)
    >>> [data.sequence.classes[c] for c in sig.kept_ids_]  # MAN_MADE_CLASSES in the table
    ['wall', 'door', 'window', 'poster', 'furniture']
    >>> keep = sig.keep(data)  # a feature whose patch is mostly floor or ceiling is dropped
    >>> bool(0 < keep.mean() < 1)
    True
    """

    name: ClassVar[str] = "semantic-pruned-bow"
    needs: ClassVar[frozenset[str]] = frozenset({"features", "masks"})

    def __init__(
        self,
        kept_classes: tuple[str | int, ...] = MAN_MADE_CLASSES,
        patch: int = 7,
        min_fraction: float = 0.5,
        detector: str = "orb",
        n_features: int = 300,
        branching: int = 10,
        levels: int = 5,
        seed: int = 0,
        max_descriptors: int = 200_000,
        scoring: str = "cosine",
        quiet: bool = True,
    ):
        super().__init__(
            detector, n_features, branching, levels, seed, max_descriptors, scoring, quiet
        )
        self.kept_classes = tuple(kept_classes)
        self.patch = patch
        self.min_fraction = min_fraction
        self.kept_ids_: np.ndarray | None = None

    def fit(self, data: FrameData) -> SemanticPrunedBowSignature:
        data.require("masks", who=self.name)
        seq = data.sequence
        self.kept_ids_ = resolve_classes(
            self.kept_classes, seq.classes, who=self.name, source=seq.source or None
        )
        super().fit(data)
        return self

    def keep(self, data: FrameData) -> np.ndarray:
        """(M,) bool: which features of ``data`` survive the semantic pruning."""
        if self.kept_ids_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        fs = self._features(data)
        masks = frame_masks(data, who=self.name, quiet=self.quiet)
        out = np.zeros(len(fs.descriptors), dtype=bool)
        for i in range(len(fs)):
            lo, hi = int(fs.offsets[i]), int(fs.offsets[i + 1])
            frac = patch_fraction(masks[i], self.kept_ids_, fs.keypoints[lo:hi], self.patch)
            out[lo:hi] = frac >= self.min_fraction
        return out

    def transform_database(self, data: FrameData) -> sp.csr_matrix:
        """(N, n_words) TF-IDF of the pruned database features (IDF of the full vocabulary)."""
        fs = self._features(data)
        keep = self.keep(data)
        counts = np.bincount(fs.frame_of_row()[keep], minlength=len(fs))
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return self._vocabulary().transform(fs.descriptors[keep], offsets)

    def _params(self) -> dict[str, Any]:
        return {
            **super()._params(),
            "kept_classes": list(self.kept_classes),
            "patch": self.patch,
            "min_fraction": self.min_fraction,
        }

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta, arrays = super().to_arrays()
        if self.kept_ids_ is not None:
            arrays["kept_ids"] = self.kept_ids_.copy()
        return meta, arrays

    @classmethod
    def from_arrays(
        cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> SemanticPrunedBowSignature:
        params = dict(meta["params"])
        params["kept_classes"] = tuple(params["kept_classes"])
        sig = cls(**params)
        if meta.get("vocabulary") is not None:
            head = "vocabulary/"
            varrays = {k[len(head) :]: v for k, v in arrays.items() if k.startswith(head)}
            sig.vocabulary_ = vocabulary_from_arrays(meta["vocabulary"], varrays)
        if "kept_ids" in arrays:
            check_shape(arrays["kept_ids"], "kept_ids", "int", (None,))
            sig.kept_ids_ = np.asarray(arrays["kept_ids"], dtype=np.int64)
        return sig
