"""Voting localizers: query descriptors vote for map regions (Balaska et al. 2020 §3.2).

Two localizers, both array-level (they know nothing about the map file):

- :class:`FeatureVotingLocalizer`: every query descriptor's nearest map descriptor votes for
  the region that descriptor came from ("rigorous" method of the paper).
- :class:`RegionBowLocalizer`: every query descriptor votes for the region owning its
  nearest word among the per-region vocabularies (:mod:`topomap.region_vocabularies`;
  "efficient" method).

The region with most votes wins; its vote share is the confidence, the second region is
reported as runner-up, and a frame below ``min_confidence`` (or without any vote) is flagged
unknown.

Nearest neighbours come from :mod:`topomap.kernels.index`: ``search="exact"`` (brute force
in blocks) or ``search="approx"`` (a seeded inverted file). Defaults: feature voting
searches exactly (the reference method), BoW voting approximately. Indexes are built on
first use (or by ``build_index``), so fitting vocabularies during a map build costs no index.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any, TypeVar

import numpy as np

from topomap.errors import InputError
from topomap.io.checks import Shaped
from topomap.kernels.index import SEARCHES, ExactIndex, IVFIndex, make_index
from topomap.kernels.nn import prep_queries
from topomap.localize.results import Localization
from topomap.progress import progress
from topomap.region_vocabularies import (
    RegionVocabularies,
    check_region_rows,
    fit_region_vocabularies,
    sorted_by_region,
)
from topomap.types import FeatureSet

__all__ = ["FeatureVotingLocalizer", "RegionBowLocalizer"]

# Query descriptors searched together by localize_many (bounds memory, amortises overheads).
QUERY_BATCH = 8192

_Loc = TypeVar("_Loc", bound="_VotingLocalizer")


class _VotingLocalizer:
    """Shared voting over an index whose rows each belong to one region."""

    search: str
    n_probe: int
    min_confidence: float
    seed: int

    # learned state (set by fit / from_arrays)
    binary_: bool
    n_dims_: int
    region_ids_: np.ndarray
    row_regions_: np.ndarray  # region index (into region_ids_) of every index row
    _rows: np.ndarray | None  # the rows to index, until the index is built
    _built: ExactIndex | IVFIndex | None

    def _check_params(self) -> None:
        if self.search not in SEARCHES:
            raise InputError(None, f"unknown search {self.search!r} (choices: exact, approx)")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InputError(None, f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if int(self.n_probe) < 1:
            raise InputError(None, f"n_probe must be >= 1, got {self.n_probe}")

    def _build(self, rows: np.ndarray, row_regions: np.ndarray, binary: bool) -> None:
        """Index ``rows`` (sorted by region) tagged with region ids ``row_regions``."""
        self.binary_ = bool(binary)
        self.n_dims_ = int(rows.shape[1])
        self.region_ids_, inverse = np.unique(row_regions, return_inverse=True)
        self.row_regions_ = inverse.astype(np.int64)
        # the index is built on first use: a map build only stores the vocabularies
        self._rows, self._built = rows, None

    @property
    def index(self) -> ExactIndex | IVFIndex:
        """The search index over the map's rows (built on first use)."""
        if self._built is None:
            assert self._rows is not None
            self._built = make_index(
                self._rows, self.binary_, self.search, int(self.n_probe), self.seed
            )
            self._rows = None
        return self._built

    def build_index(self: _Loc) -> _Loc:
        """Build the search index now (else the first query does); returns ``self``.

        Useful before timing queries, or to keep the first streamed frame fast.
        """
        self._check_fitted()
        _ = self.index
        return self

    @property
    def index_built(self) -> bool:
        """Whether the search index exists yet (a map build stores rows, never an index)."""
        return self._built is not None

    def _check_fitted(self) -> None:
        if not hasattr(self, "_built"):
            raise InputError(None, f"{type(self).__name__} is not fitted: call fit() first")

    def _check_query(self, q: np.ndarray | None) -> np.ndarray | None:
        """The query as an array, or None when it has no descriptors (zero keypoints)."""
        if q is None:  # what OpenCV's detectAndCompute returns for an image without keypoints
            return None
        q = np.asarray(q)
        if q.size == 0:
            return None
        if q.ndim != 2:
            raise InputError(None, f"query descriptors must be (n, D), got shape {q.shape}")
        kind = "binary (uint8)" if self.binary_ else "float"
        if self.binary_ and q.dtype != np.uint8:
            raise InputError(None, f"the map holds {kind} descriptors, the query is {q.dtype}")
        if not self.binary_ and q.dtype.kind != "f":
            raise InputError(None, f"the map holds {kind} descriptors, the query is {q.dtype}")
        if q.shape[1] != self.n_dims_:
            raise InputError(
                None,
                f"query descriptors are {q.shape[1]} wide, the map's are {self.n_dims_} "
                "(same detector and settings needed)",
            )
        if not self.binary_ and not np.isfinite(q).all():
            raise InputError(None, "query descriptors contain NaN or infinite values")
        return q

    def _ratio_test(self) -> tuple[float | None, str]:
        """Lowe ratio (None: every descriptor votes) and what it compares with."""
        return None, "neighbour"

    def votes(self, q: np.ndarray) -> np.ndarray:
        """Region index (into ``region_ids_``) each descriptor of ``q`` votes for, -1: abstains.

        ``q`` (n, D): checked query descriptors of one or more frames.
        """
        prepared = prep_queries(q, self.binary_)
        ratio, scope = self._ratio_test()
        if ratio is not None and scope == "region":
            n_regions = len(self.region_ids_)
            g = self.index.group_minima(prepared, self.row_regions_, n_regions)
            vote = g.argmin(axis=1)  # first minimum: the lowest region id among ties
            d1 = g[np.arange(len(g)), vote].astype(np.float64)
            if n_regions > 1:
                d2 = np.partition(g, 1, axis=1)[:, 1].astype(np.float64)
            else:
                d2 = np.full(len(g), np.inf)
        else:
            best = self.index.search(prepared, two=ratio is not None)
            # -1: every probed cell was empty (approximate search), no neighbour, no vote
            vote = np.where(best.i1 >= 0, self.row_regions_[best.i1], -1)
            d1, d2 = best.d1, best.d2
        if ratio is not None:
            if not self.binary_:  # squared L2 minus |q|^2: restore true squared distances
                qq = np.einsum("ij,ij->i", prepared, prepared).astype(np.float64)
                d1, d2 = np.maximum(d1 + qq, 0.0), np.maximum(d2 + qq, 0.0)
                ratio = ratio**2
            # Lowe: keep a match only when clearly nearer than the second neighbour, or
            # the nearest descriptor of another region (none: d2 = inf, the match is kept)
            vote = np.where(d1 < ratio * d2, vote, -1)
        return vote

    def _tally(self, frame: np.ndarray, vote: np.ndarray, n_frames: int) -> list[Localization]:
        """Localizations of ``n_frames`` frames from (frame, region-index) votes."""
        n_regions = len(self.region_ids_)
        ok = vote >= 0
        counts = np.bincount(
            frame[ok] * n_regions + vote[ok], minlength=n_frames * n_regions
        ).reshape(n_frames, n_regions)
        total = counts.sum(axis=1)
        # stable sort of -votes: ties keep region order, i.e. the lowest region id wins
        order = np.argsort(-counts, axis=1, kind="stable")[:, :2]
        top = np.take_along_axis(counts, order, axis=1)
        if n_regions == 1:
            top = np.c_[top, np.zeros(n_frames, np.int64)]
            order = np.c_[order, np.zeros(n_frames, np.int64)]
        out = []
        for i in range(n_frames):
            n = int(total[i])
            conf = top[i, 0] / n if n else 0.0
            conf2 = top[i, 1] / n if n else 0.0
            unknown = n == 0 or conf < self.min_confidence
            out.append(
                Localization(
                    region=-1 if unknown else int(self.region_ids_[order[i, 0]]),
                    confidence=float(conf),
                    runner_up=int(self.region_ids_[order[i, 1]]) if top[i, 1] > 0 else -1,
                    runner_up_confidence=float(conf2),
                    n_votes=n,
                    unknown=bool(unknown),
                )
            )
        return out

    def localize(self, query_descriptors: np.ndarray | None) -> Localization:
        """Localize one query frame from its descriptors.

        Parameters
        ----------
        query_descriptors : (n, D) array like the map's, or None / empty
            A frame without keypoints gives an unknown result (region -1), not an error.

        Returns
        -------
        Localization
        """
        self._check_fitted()
        q = self._check_query(query_descriptors)
        if q is None:
            return self._tally(np.zeros(0, np.int64), np.zeros(0, np.int64), 1)[0]
        return self._tally(np.zeros(len(q), np.int64), self.votes(q), 1)[0]

    def localize_many(self, features: FeatureSet, *, quiet: bool = True) -> list[Localization]:
        """Localize every frame of ``features``; frames are searched together in batches.

        Parameters
        ----------
        features : FeatureSet
            Query frames (same descriptor type and width as the map).
        quiet : bool
            No progress bar when True.

        Returns
        -------
        list of Localization, one per frame
        """
        self._check_fitted()
        if bool(features.binary) != self.binary_:
            want = "binary" if self.binary_ else "float"
            got = "binary" if features.binary else "float"
            raise InputError(None, f"the map holds {want} descriptors, the queries are {got}")
        n_frames = len(features)
        offsets = np.asarray(features.offsets, dtype=np.int64)
        out: list[Localization] = []
        batches = list(_batches(offsets))
        for f0, f1 in progress(batches, desc="localize", total=len(batches), quiet=quiet):
            q = self._check_query(features.descriptors[offsets[f0] : offsets[f1]])
            if q is None:
                out += self._tally(np.zeros(0, np.int64), np.zeros(0, np.int64), f1 - f0)
                continue
            frame = np.repeat(np.arange(f1 - f0), np.diff(offsets[f0 : f1 + 1]))
            out += self._tally(frame, self.votes(q), f1 - f0)
        assert len(out) == n_frames
        return out


def _batches(offsets: np.ndarray) -> Iterator[tuple[int, int]]:
    """Frame ranges [f0, f1) holding about QUERY_BATCH descriptors each (at least one frame)."""
    n = len(offsets) - 1
    f0 = 0
    while f0 < n:
        f1 = int(np.searchsorted(offsets, offsets[f0] + QUERY_BATCH, side="right")) - 1
        f1 = min(max(f1, f0 + 1), n)
        yield f0, f1
        f0 = f1


class FeatureVotingLocalizer(_VotingLocalizer):
    """Feature voting: each query descriptor's nearest map descriptor votes for its region.

    Parameters
    ----------
    search : {"exact", "approx"}
        Brute force, or the seeded inverted-file index (module docstring).
    ratio : float or None
        Lowe's ratio test: a descriptor votes only when its nearest neighbour is closer than
        ``ratio`` times the second nearest (L2 or Hamming distance). None: everyone votes.
    ratio_scope : {"neighbour", "region"}
        What the nearest neighbour is compared with: the second nearest descriptor (Lowe's
        test), or the nearest descriptor of any *other* region. On a map of consecutive
        frames the second neighbour is usually the same landmark seen in the next frame, in
        the same region, so Lowe's test silences exactly the distinctive features; the
        region test only silences features that could as well vote elsewhere. Corridor
        (ORB, regions of 10 ref frames): 92% correct without a test, 70% with Lowe 0.8,
        85% with the region test at 0.8 (landmarks seen across a region border are
        ambiguous for it): the default, no test, is the paper's method.
    min_confidence : float
        Frames whose best vote share is below this are flagged unknown.
    seed : int
        Seeds the approximate index.
    n_probe : int
        Cells scanned per query descriptor with ``search="approx"``.

    Attributes
    ----------
    region_ids_ : (R,) int64
        Sorted region ids present in the map.
    binary_ : bool
    n_dims_ : int
        Descriptor width (bytes for binary descriptors).

    Examples
    --------
    >>> import numpy as np
    >>> zeros = np.zeros((3, 32), np.uint8); ones = np.full((3, 32), 255, np.uint8)
    >>> loc = FeatureVotingLocalizer().fit(
    ...     np.vstack([zeros, ones]), np.array([4, 4, 4, 9, 9, 9]), binary=True)
    >>> r = loc.localize(np.vstack([zeros[:2], ones[:1]]))
    >>> r.region, round(r.confidence, 3), r.runner_up, r.n_votes
    (4, 0.667, 9, 3)
    """

    def __init__(
        self,
        *,
        search: str = "exact",
        ratio: float | None = None,
        ratio_scope: str = "neighbour",
        min_confidence: float = 0.0,
        seed: int = 0,
        n_probe: int = 8,
    ) -> None:
        self.search = search
        self.ratio = ratio
        self.ratio_scope = ratio_scope
        self.min_confidence = min_confidence
        self.seed = seed
        self.n_probe = n_probe

    def _ratio_test(self) -> tuple[float | None, str]:
        return self.ratio, self.ratio_scope

    def fit(
        self, descriptors: np.ndarray, regions: np.ndarray, binary: bool
    ) -> FeatureVotingLocalizer:
        """Index the map's descriptors.

        Parameters
        ----------
        descriptors, regions, binary
            The map's (M, D) descriptors, the region id (>= 0) of each, and whether they are
            packed bits (Hamming distance) or float (L2), as for
            :func:`~topomap.region_vocabularies.fit_region_vocabularies`.

        Returns
        -------
        self
        """
        self._check_params()
        if self.ratio is not None and not 0.0 < self.ratio <= 1.0:
            raise InputError(None, f"ratio must be in (0, 1] or None, got {self.ratio}")
        if self.ratio_scope not in ("neighbour", "region"):
            raise InputError(
                None, f"unknown ratio_scope {self.ratio_scope!r} (choices: neighbour, region)"
            )
        r = check_region_rows(descriptors, regions, binary)
        rows, row_regions = sorted_by_region(np.asarray(descriptors), r)
        self._build(rows, row_regions, binary)
        return self


class RegionBowLocalizer(_VotingLocalizer):
    """Per-region BoW voting: each query descriptor votes for the region of its nearest word.

    Each region has its own small vocabulary of ``k_r = max(1, round(alpha * N_r))`` words
    (k-means in L2 or k-majority in Hamming space,
    :func:`~topomap.region_vocabularies.fit_region_vocabularies`); :meth:`fit` builds them,
    :meth:`from_vocabularies` and :meth:`from_arrays` take a map's.

    The default search is the approximate index over the words: exact search compares with
    30% as many rows as feature voting, so it is at most ~3.3x faster than exact feature
    voting; the index makes BoW voting 14-17x faster than its exact search at equal accuracy
    on the 1600-frame synthetic map and on ``bow_bench`` (``benchmarks/bench_localize*.py``).

    Parameters
    ----------
    alpha : float
        Words per region descriptor, in (0, 1] (paper: 0.3).
    min_confidence : float
        Frames whose best vote share is below this are flagged unknown.
    seed : int
        Seeds the vocabularies (and the approximate index).
    n_iter : int
        Maximum Lloyd iterations per vocabulary (default 1; :mod:`topomap.region_vocabularies`).
    search : {"exact", "approx"}
        How the nearest word is found (:mod:`topomap.kernels.index`); default approx.
    n_probe : int
        Cells scanned per query descriptor with ``search="approx"``. Corridor (6k words in
        78 cells): 8 lost 4.5 points against exact search, 16 none.
    workers : int or None
        Threads fitting regions (default: CPU count); the words do not depend on it.

    Attributes
    ----------
    vocabularies_ : RegionVocabularies
        What :meth:`fit` built or the map held; the arrays below are its fields.
    words_ : (K, D) uint8 or float32
        All regions' words, grouped by region (ascending id).
    word_regions_ : (K,) int64
        Region id owning each word.
    region_ids_ : (R,) int64
    region_sizes_ : (R,) int64
        ``N_r``, map descriptors per region.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(40, 8)).astype(np.float32)
    >>> x[20:] += 10.0
    >>> bow = RegionBowLocalizer(alpha=0.25).fit(x, np.repeat([2, 7], 20), binary=False)
    >>> bow.words_.shape, np.bincount(bow.word_regions_).tolist()[2::5]
    ((10, 8), [5, 5])
    >>> bow.localize(x[25:30] + 0.01).region
    7
    """

    def __init__(
        self,
        *,
        alpha: float = 0.3,
        min_confidence: float = 0.0,
        seed: int = 0,
        n_iter: int = 1,
        search: str = "approx",
        n_probe: int = 16,
        workers: int | None = None,
    ) -> None:
        self.alpha = alpha
        self.min_confidence = min_confidence
        self.seed = seed
        self.n_iter = n_iter
        self.search = search
        self.n_probe = n_probe
        self.workers = workers

    def _check_bow_params(self) -> None:
        self._check_params()
        if not 0.0 < self.alpha <= 1.0:
            raise InputError(None, f"alpha must be in (0, 1], got {self.alpha}")
        if int(self.n_iter) < 1:
            raise InputError(None, f"n_iter must be >= 1, got {self.n_iter}")

    def fit(
        self,
        descriptors: np.ndarray,
        regions: np.ndarray,
        binary: bool,
        *,
        paths: np.ndarray | None = None,
        quiet: bool = True,
    ) -> RegionBowLocalizer:
        """Build one vocabulary per region, with this localizer's settings.

        The arguments are those of
        :func:`~topomap.region_vocabularies.fit_region_vocabularies`, which is called with
        this localizer's ``alpha``, ``seed``, ``n_iter`` and ``workers``; returns ``self``.
        """
        self._check_bow_params()
        vocabularies = fit_region_vocabularies(
            descriptors,
            regions,
            binary,
            alpha=float(self.alpha),
            seed=self.seed,
            n_iter=int(self.n_iter),
            paths=paths,
            workers=self.workers,
            quiet=quiet,
        )
        return self._use(vocabularies)

    def _use(self, vocabularies: RegionVocabularies) -> RegionBowLocalizer:
        self.vocabularies_ = vocabularies
        self.words_ = vocabularies.words
        self.word_regions_ = vocabularies.word_regions
        self.region_sizes_ = vocabularies.region_sizes
        self._build(self.words_, self.word_regions_, vocabularies.binary)
        return self

    @classmethod
    def from_vocabularies(
        cls, vocabularies: RegionVocabularies, **params: Any
    ) -> RegionBowLocalizer:
        """A fitted localizer over ``vocabularies``; ``params`` go to ``__init__``."""
        self = cls(**params)
        self._check_bow_params()
        return self._use(vocabularies)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The learned vocabularies' ``(meta, arrays)`` (:meth:`RegionVocabularies.to_arrays`)."""
        self._check_fitted()
        return self.vocabularies_.to_arrays()

    @staticmethod
    def check_layout(arrays: Mapping[str, Shaped]) -> None:
        """:meth:`RegionVocabularies.check_layout`."""
        RegionVocabularies.check_layout(arrays)

    @staticmethod
    def check_arrays(meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        """:meth:`RegionVocabularies.check_arrays`."""
        RegionVocabularies.check_arrays(meta, arrays)

    @classmethod
    def from_arrays(
        cls, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray], **params: Any
    ) -> RegionBowLocalizer:
        """A fitted localizer from :meth:`to_arrays` output; ``params`` go to ``__init__``.

        Raises
        ------
        InputError
            When ``meta`` or the arrays are missing or inconsistent
            (:meth:`RegionVocabularies.check_arrays` lists the checks).
        """
        RegionVocabularies.check_layout(arrays)
        self = cls(**params)
        self._check_bow_params()
        return self._use(RegionVocabularies.from_arrays(meta, arrays))
