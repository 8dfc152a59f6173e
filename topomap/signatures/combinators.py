"""Signatures made of two signatures: linear fusion and two-stage re-ranking (TSVLoc).

Both encode a frame as the two component vectors side by side (one ``[A | B]`` matrix, CSR
when either part is sparse) and split it again in ``similarity``.

``fusion``
    S = (1 − α)·S_a + α·S_b (TSVLoc §IV-C, α = 0.1). With ``normalise="std"`` each component
    score is first standardised by the mean and standard deviation of its scores over pairs
    of database frames (learned in ``fit``), so components on different scales (a mean
    absolute difference and a cosine) mix in proportion to α. The default is ``"none"``,
    the paper's raw sum.
``rerank``
    Two-stage re-ranking (TSVLoc §III-D): rank the database by the base signature, take the
    top N = 5, start from the first and walk down the list, switching to a candidate when
    its base similarity is less than γ₁ = 0.06 below the current choice's and its semantic
    similarity more than γ₂ = 0.4 above it. ``similarity(queries, database)`` returns the
    base scores with the top-N re-ordered so that the choice ranks first (rows = queries;
    not symmetric). By default γ₁ is relative to each query's base-score spread (see
    :class:`RerankSignature`; ``relative=False`` is the paper's absolute rule).
``holistic``
    The preset that reaches Corridor R@1 0.86 without local features: ``fusion`` of
    ``colour-thumbnail`` and ``hog``, both standardised and weighted equally (α = 0.5).
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

import numpy as np
import scipy.sparse as sp

from topomap.errors import InputError
from topomap.io.checks import check_finite, check_shape
from topomap.signatures.base import FrameData, Matrix, Signature, create_signature
from topomap.signatures.common import check_choice
from topomap.signatures.state import (
    nest,
    signature_from_arrays,
    signature_to_arrays,
    transform_database,
    unnest,
)

_FusionT = TypeVar("_FusionT", bound="FusionSignature")


def _make(component: str | Signature, params: dict[str, Any] | None) -> Signature:
    if isinstance(component, str):
        return create_signature(component, **(params or {}))
    if params:
        raise InputError(None, "component parameters need a component name, not an instance")
    return component


def _width(m: Matrix) -> int:
    return int(m.shape[1])


def _hstack(a: Matrix, b: Matrix) -> Matrix:
    if a.shape[0] != b.shape[0]:
        raise InputError(None, f"components encoded {a.shape[0]} and {b.shape[0]} frames")
    if sp.issparse(a) or sp.issparse(b):
        return sp.hstack([sp.csr_matrix(a), sp.csr_matrix(b)], format="csr", dtype=np.float32)
    return np.hstack([np.asarray(a, np.float32), np.asarray(b, np.float32)])


class _Pair:
    """Two component signatures side by side (shared by fusion and re-ranking)."""

    name: ClassVar[str] = "pair"
    needs: ClassVar[frozenset[str]] = frozenset()
    _roles: ClassVar[tuple[str, str]] = ("a", "b")

    def _init_pair(
        self,
        first: str | Signature,
        second: str | Signature,
        first_params: dict[str, Any] | None,
        second_params: dict[str, Any] | None,
    ) -> None:
        self.first_ = _make(first, first_params)
        self.second_ = _make(second, second_params)
        # instance attribute on purpose: what a combinator needs depends on its components
        self.needs = frozenset(self.first_.needs) | frozenset(self.second_.needs)  # type: ignore[misc]
        self.width_first_: int | None = None

    def _fit_pair(self, data: FrameData) -> tuple[Matrix, Matrix]:
        self.first_.fit(data)
        self.second_.fit(data)
        va, vb = transform_database(self.first_, data), transform_database(self.second_, data)
        self.width_first_ = _width(va)
        data.cache[("pair-database", id(self))] = _hstack(va, vb)
        return va, vb

    def transform(self, data: FrameData) -> Matrix:
        """(N, W_a + W_b): the two component encodings side by side."""
        va, vb = self.first_.transform(data), self.second_.transform(data)
        self._check_width(va)
        return _hstack(va, vb)

    def transform_database(self, data: FrameData) -> Matrix:
        """As :meth:`transform`, with each component's database encoding (reused after fit)."""
        cached = data.cache.get(("pair-database", id(self)))
        if cached is not None:
            return cached
        va = transform_database(self.first_, data)
        vb = transform_database(self.second_, data)
        self._check_width(va)
        return _hstack(va, vb)

    def _check_width(self, va: Matrix) -> None:
        if self.width_first_ is None:
            self.width_first_ = _width(va)
        elif _width(va) != self.width_first_:
            raise InputError(
                None,
                f"{self.name}: first component encodes {_width(va)} values, "
                f"fitted with {self.width_first_}",
            )

    def _split(self, m: Matrix) -> tuple[Matrix, Matrix]:
        if self.width_first_ is None:
            raise InputError(None, f"signature {self.name!r} is not fitted")
        if sp.issparse(m):
            m = sp.csr_matrix(m)
            return m[:, : self.width_first_], m[:, self.width_first_ :]
        m = np.asarray(m)
        return m[:, : self.width_first_], m[:, self.width_first_ :]

    def _pair_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        ra, rb = self._roles
        ma, aa = nest(ra, *signature_to_arrays(self.first_))
        mb, ab = nest(rb, *signature_to_arrays(self.second_))
        meta = {ra: ma, rb: mb, "width_first": self.width_first_}
        return meta, {**aa, **ab}

    def _restore_pair(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        ra, rb = self._roles
        self.first_ = signature_from_arrays(meta[ra], unnest(ra, arrays))
        self.second_ = signature_from_arrays(meta[rb], unnest(rb, arrays))
        self.needs = frozenset(self.first_.needs) | frozenset(self.second_.needs)  # type: ignore[misc]
        w = meta.get("width_first")
        self.width_first_ = None if w is None else int(w)


def _pair_scores(sig: Signature, a: Matrix, b: Matrix) -> np.ndarray:
    return np.asarray(sig.similarity(a, b), dtype=np.float32)


class FusionSignature(_Pair):
    """Linear fusion S = (1 − α)·S_a + α·S_b of two signatures.

    Parameters
    ----------
    a, b : str or Signature
        Registered names (instantiated with ``a_params`` / ``b_params``) or instances.
    alpha : float
        Weight of ``b`` in [0, 1] (TSVLoc: 0.1 on a semantic ``b``).
    normalise : {"none", "std"}
        ``"std"``: standardise each component's scores by their mean and standard deviation
        over database pairs (learned in ``fit`` on at most ``calibration_frames`` frames).
    a_params, b_params : dict or None
    calibration_frames : int
    seed : int
        Picks the calibration frames when the database is larger than that.

    Examples
    --------
    >>> sig = FusionSignature("thumbnail", "colour-thumbnail", alpha=0.5)
    >>> sorted(sig.needs)
    []
    """

    name: ClassVar[str] = "fusion"
    _roles: ClassVar[tuple[str, str]] = ("a", "b")

    def __init__(
        self,
        a: str | Signature = "tfidf-bow",
        b: str | Signature = "vsa-scene",
        alpha: float = 0.1,
        normalise: str = "none",
        a_params: dict[str, Any] | None = None,
        b_params: dict[str, Any] | None = None,
        calibration_frames: int = 500,
        seed: int = 0,
    ):
        if not 0.0 <= alpha <= 1.0:
            raise InputError(None, f"fusion alpha must be in [0, 1], got {alpha}")
        check_choice("fusion normalise", normalise, ("none", "std"))
        self.a = a
        self.b = b
        self.alpha = alpha
        self.normalise = normalise
        self.a_params = a_params
        self.b_params = b_params
        self.calibration_frames = calibration_frames
        self.seed = seed
        self._init_pair(a, b, a_params, b_params)
        # (mean, std) of each component's database-pair scores; identity until fitted
        self.scale_ = np.array([[0.0, 1.0], [0.0, 1.0]])

    def fit(self, data: FrameData) -> FusionSignature:
        va, vb = self._fit_pair(data)
        self.scale_ = np.array([[0.0, 1.0], [0.0, 1.0]])
        if self.normalise == "std" and len(data) >= 2:
            n = len(data)
            rng = np.random.default_rng(self.seed)
            pick = np.sort(rng.choice(n, min(n, self.calibration_frames), replace=False))
            iu = np.triu_indices(len(pick), k=1)
            for row, (sig, v) in enumerate(((self.first_, va), (self.second_, vb))):
                sub = v[pick]
                s = _pair_scores(sig, sub, sub)[iu]
                std = float(s.std())
                self.scale_[row] = (float(s.mean()), std if std > 1e-12 else 1.0)
        return self

    def similarity(self, a: Matrix, b: Matrix) -> np.ndarray:
        a1, a2 = self._split(a)
        b1, b2 = self._split(b)
        (m1, s1), (m2, s2) = self.scale_
        s_first = (_pair_scores(self.first_, a1, b1) - m1) / s1
        s_second = (_pair_scores(self.second_, a2, b2) - m2) / s2
        return ((1.0 - self.alpha) * s_first + self.alpha * s_second).astype(np.float32)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta, arrays = self._pair_arrays()
        meta.update(
            alpha=self.alpha,
            normalise=self.normalise,
            calibration_frames=self.calibration_frames,
            seed=self.seed,
        )
        return meta, {**arrays, "scale": self.scale_.copy()}

    @classmethod
    def from_arrays(
        cls: type[_FusionT], meta: dict[str, Any], arrays: dict[str, np.ndarray]
    ) -> _FusionT:
        sig = cls.__new__(cls)
        sig.a = meta["a"]["signature"]
        sig.b = meta["b"]["signature"]
        sig.alpha = float(meta["alpha"])
        sig.normalise = str(meta["normalise"])
        sig.a_params = sig.b_params = None
        sig.calibration_frames = int(meta["calibration_frames"])
        sig.seed = int(meta["seed"])
        sig._restore_pair(meta, arrays)
        check_shape(arrays["scale"], "scale", np.float64, (2, 2))
        check_finite(arrays["scale"], "scale")
        if (arrays["scale"][:, 1] <= 0).any():
            raise InputError(None, "scale: standard deviations must be > 0")
        sig.scale_ = np.asarray(arrays["scale"])
        return sig


class HolisticSignature(FusionSignature):
    """Colour layout + gradient grid: ``colour-thumbnail`` fused with ``hog``.

    Both component scores are standardised over database pairs and weighted equally. The
    best single-image signature on Corridor (R@1 0.86; HOG alone 0.61, the colour thumbnail
    alone 0.72). Needs neither local features nor masks.

    Parameters
    ----------
    alpha : float
        Weight of the HOG scores (0.5: equal weights, no tuning; Corridor R@1 stays within
        0.80–0.86 for any α in 0.2–0.5).
    colour_params, hog_params : dict or None
        Parameters of the two components.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = HolisticSignature().fit(data)
    >>> sig.first_.name, sig.second_.name, sorted(sig.needs)
    ('colour-thumbnail', 'hog', [])
    >>> v = transform_database(sig, data)
    >>> sig.similarity(v, v).argmax(axis=1).tolist()  # every frame finds itself
    [0, 1, 2, 3, 4, 5]
    """

    name: ClassVar[str] = "holistic"

    def __init__(
        self,
        alpha: float = 0.5,
        colour_params: dict[str, Any] | None = None,
        hog_params: dict[str, Any] | None = None,
        calibration_frames: int = 500,
        seed: int = 0,
    ):
        super().__init__(
            "colour-thumbnail",
            "hog",
            alpha=alpha,
            normalise="std",
            a_params=colour_params,
            b_params=hog_params,
            calibration_frames=calibration_frames,
            seed=seed,
        )
        self.colour_params = colour_params
        self.hog_params = hog_params

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> HolisticSignature:
        sig = super().from_arrays(meta, arrays)
        sig.colour_params = sig.hog_params = None
        return sig


def rerank_choice(
    base: np.ndarray,
    semantic: np.ndarray,
    top_n: int = 5,
    gamma1: float = 0.06,
    gamma2: float = 0.4,
    relative: bool = True,
) -> tuple[np.int64, np.ndarray]:
    """TSVLoc's second stage for one query: the chosen index and the re-ordered top-N.

    Parameters
    ----------
    base, semantic : (Nb,) float
        Base and semantic similarity of one query to every database frame.
    top_n, gamma1, gamma2
        See :class:`RerankSignature`.
    relative : bool
        γ₁ as a fraction of the query's base-score spread (top-1 score − median score);
        False: in absolute base-score units (TSVLoc).

    Returns
    -------
    choice : int
    order : (min(top_n, Nb),) int64
        The top-N by base score (ties by index) with ``choice`` moved to the front.

    Examples
    --------
    >>> base = np.array([0.90, 0.88, 0.70, 0.86])
    >>> sem = np.array([0.10, 0.60, 0.90, 0.95])
    >>> choice, order = rerank_choice(base, sem, top_n=3, relative=False)
    >>> int(choice), order.tolist()  # 1 beats 0 (−0.02 base, +0.5 sem); 3 is not +0.4 over 1
    (1, [1, 0, 3])
    >>> int(rerank_choice(base, sem, top_n=3)[0])  # spread 0.03: a drop of 0.02 is too much
    0
    """
    order = np.argsort(-base, kind="stable")[: max(1, top_n)]
    cur = int(order[0])
    limit = gamma1 * (float(base[cur]) - float(np.median(base))) if relative else gamma1
    for cand in order[1:].tolist():
        if base[cur] - base[cand] < limit and semantic[cand] - semantic[cur] > gamma2:
            cur = int(cand)
    rest = [int(i) for i in order if i != cur]
    return np.int64(cur), np.array([cur, *rest], dtype=np.int64)


class RerankSignature(_Pair):
    """Two-stage re-ranking of a base signature by a semantic one (TSVLoc).

    Parameters
    ----------
    base, semantic : str or Signature
        Registered names (with ``base_params`` / ``semantic_params``) or instances.
    top_n : int
        Candidates re-examined (N = 5).
    gamma1, gamma2 : float
        Largest base-score drop and smallest semantic-score gain of a switch (0.06, 0.4).
    relative : bool
        True (default): γ₁ is a fraction of the query's base-score spread (its top-1 score
        minus its median score over the database), so it means the same on any base scale
        (Balaska S, cosines near 0.1 for BoW, standardised holistic scores). False: absolute
        base-score units, as in TSVLoc, whose NetVLAD cosines (top-1 ≈ 0.8–0.9, median
        ≈ 0.3) make the two nearly the same; on BoW cosines an absolute 0.06 spans the whole
        top 5 and the semantic score alone decides.
    base_params : dict or None
        None: ``{"scoring": "cosine"}`` for ``tfidf-bow`` (TSVLoc's S is a cosine), else {}.

    Notes
    -----
    ``similarity(queries, database)``: rows are queries. The top-N scores of each row are the
    base top-N scores in decreasing order, assigned to the re-ranked candidates, so the
    choice ranks first, the row keeps the base score range, and the R@1 score used for
    precision–recall is the base top-1 score.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> sig = RerankSignature(base_params={"n_features": 100, "levels": 2, "scoring": "cosine"},
    ...                       semantic_params={"dim": 256}).fit(data)
    >>> sorted(sig.needs)  # tfidf-bow needs features, vsa-scene masks
    ['features', 'masks']
    >>> s = sig.similarity(sig.transform(data), transform_database(sig, data))
    >>> s.shape, s.argmax(axis=1).tolist()
    ((6, 6), [0, 1, 2, 3, 4, 5])
    """

    name: ClassVar[str] = "rerank"
    _roles: ClassVar[tuple[str, str]] = ("base", "semantic")

    def __init__(
        self,
        base: str | Signature = "tfidf-bow",
        semantic: str | Signature = "vsa-scene",
        top_n: int = 5,
        gamma1: float = 0.06,
        gamma2: float = 0.4,
        relative: bool = True,
        base_params: dict[str, Any] | None = None,
        semantic_params: dict[str, Any] | None = None,
    ):
        if top_n < 1:
            raise InputError(None, f"rerank top_n must be >= 1, got {top_n}")
        self.base = base
        self.semantic = semantic
        self.top_n = top_n
        self.gamma1 = gamma1
        self.gamma2 = gamma2
        self.relative = relative
        self.base_params = base_params
        self.semantic_params = semantic_params
        resolved = base_params
        if base_params is None and base == "tfidf-bow":
            resolved = {"scoring": "cosine"}
        self._init_pair(base, semantic, resolved, semantic_params)

    def fit(self, data: FrameData) -> RerankSignature:
        self._fit_pair(data)
        return self

    def similarity(self, a: Matrix, b: Matrix) -> np.ndarray:
        """(Na, Nb) re-ranked scores of queries ``a`` against database frames ``b``."""
        a1, a2 = self._split(a)
        b1, b2 = self._split(b)
        base = _pair_scores(self.first_, a1, b1)
        sem = _pair_scores(self.second_, a2, b2)
        out = base.copy()
        for q in range(base.shape[0]):
            _, order = rerank_choice(
                base[q], sem[q], self.top_n, self.gamma1, self.gamma2, self.relative
            )
            scores = np.sort(base[q, order])[::-1]
            # strictly decreasing, so equal base scores cannot undo the new order
            for i in range(1, len(scores)):
                scores[i] = min(scores[i], np.nextafter(scores[i - 1], np.float32(-np.inf)))
            out[q, order] = scores
        return out

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta, arrays = self._pair_arrays()
        meta.update(
            top_n=self.top_n, gamma1=self.gamma1, gamma2=self.gamma2, relative=self.relative
        )
        return meta, arrays

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> RerankSignature:
        sig = cls.__new__(cls)
        sig.base = meta["base"]["signature"]
        sig.semantic = meta["semantic"]["signature"]
        sig.top_n = int(meta["top_n"])
        sig.gamma1 = float(meta["gamma1"])
        sig.gamma2 = float(meta["gamma2"])
        sig.relative = bool(meta["relative"])
        sig.base_params = sig.semantic_params = None
        sig._restore_pair(meta, arrays)
        return sig
