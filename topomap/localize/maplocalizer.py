"""Localize query frames in a saved map: features with the map's own settings, then voting."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from topomap.engine import Engine
from topomap.errors import InputError, TopomapWarning
from topomap.localize.results import Localization
from topomap.localize.voting import FeatureVotingLocalizer, RegionBowLocalizer
from topomap.types import FeatureSet, Sequence, TopoMap

__all__ = ["MapLocalizer", "warn_size_mismatch"]


def warn_size_mismatch(
    map_size: tuple[int, int] | None, query_sizes: np.ndarray | None, where: str | None = None
) -> bool:
    """Warn when query frames of ``query_sizes`` ((N, 2) width, height) differ from ``map_size``.

    Returns whether it warned; nothing is known (no warning) when either is None.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     warn_size_mismatch((320, 240), np.array([[160, 120], [320, 240]]), "q")
    True
    >>> str(caught[0].message).split(";")[0]
    "q: 1 of 2 query frames are not 320 x 240 like the map's (e.g. 160 x 120)"
    """
    if map_size is None or query_sizes is None or len(query_sizes) == 0:
        return False
    sizes = np.asarray(query_sizes).reshape(-1, 2)
    off = np.flatnonzero(np.any(sizes != np.asarray(map_size), axis=1))
    if not off.size:
        return False
    w, h = (int(v) for v in sizes[off[0]])
    prefix = f"{where}: " if where else ""
    warnings.warn(
        f"{prefix}{off.size} of {len(sizes)} query frames are not {map_size[0]} x {map_size[1]} "
        f"like the map's (e.g. {w} x {h}); localization is less accurate across image sizes",
        TopomapWarning,
        stacklevel=3,
    )
    return True


class MapLocalizer:
    """Localize query frames in a saved :class:`~topomap.types.TopoMap` (localization-only mode).

    The map is only read: features of query frames are extracted with the map's own detector
    settings and matched against the map's features (feature voting) or its per-region
    vocabularies (BoW voting). Frames can be streamed one at a time (:meth:`localize_image`)
    or a whole sequence at once (:meth:`localize_sequence`).

    Parameters
    ----------
    topo : TopoMap
    method : {"feature", "bow"}
        Feature voting (nearest map descriptor votes) or per-region BoW voting.
    search : {"exact", "approx"} or None
        Exact brute force or the inverted-file approximate index; None: each method's
        default (exact for feature voting, approx for BoW voting).
    ratio : float or None
        Lowe ratio test for feature voting.
    min_confidence : float
        Vote share below which a frame is flagged unknown ("not in the map").
    seed : int

    Examples
    --------
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import example_sequence
    >>> seq = example_sequence(frames=60, width=320, height=240)
    >>> topo = build_map(seq, MapConfig(levels=2), quiet=True)
    >>> loc = MapLocalizer(topo, method="feature").localize_image(seq.image(10))
    >>> bool(loc.region == topo.regions[10])
    True
    """

    def __init__(
        self,
        topo: TopoMap,
        *,
        method: str = "feature",
        search: str | None = None,
        ratio: float | None = None,
        min_confidence: float = 0.0,
        seed: int = 0,
    ) -> None:
        from topomap.features import FeatureConfig

        self.topo = topo
        self.method = method
        self.feature_config = FeatureConfig(
            detector=str(topo.config.get("detector", "orb")),
            n_features=int(topo.config.get("n_features", 300)),
            projection=str(topo.config.get("projection", "perspective")),
        )
        if method == "feature":
            if topo.features is None:
                raise InputError(
                    topo.source or None,
                    "this map was built without its features (keep_features=False): "
                    "feature voting needs them; use --method bow",
                )
            f = topo.features
            self._localizer: FeatureVotingLocalizer | RegionBowLocalizer = FeatureVotingLocalizer(
                search=search or "exact", ratio=ratio, min_confidence=min_confidence, seed=seed
            ).fit(f.descriptors, topo.regions[f.frame_of_row()], f.binary)
        elif method == "bow":
            if topo.region_vocabularies is None:
                raise InputError(
                    topo.source or None,
                    "this map has no per-region vocabularies (built with "
                    "region_vocabulary_alpha=0): BoW voting needs them; rebuild the map with "
                    "--region-vocabulary-alpha 0.3, or use --method feature",
                )
            self._localizer = RegionBowLocalizer.from_vocabularies(
                topo.region_vocabularies,
                min_confidence=min_confidence,
                seed=seed,
                search=search or "approx",
            )
        else:
            raise InputError(None, f"method must be 'feature' or 'bow', got {method!r}")
        self.search = self._localizer.search
        # built now, not by the first frame: streamed frames all take the same time
        self._localizer.build_index()

    def localize_features(self, features: FeatureSet, *, quiet: bool = True) -> list[Localization]:
        """One :class:`Localization` per frame of ``features``."""
        return self._localizer.localize_many(features, quiet=quiet)

    def localize_image(self, image: np.ndarray) -> Localization:
        """Localize one frame given as an (H, W[, 3]) uint8 image (a robot's streamed frame).

        The same result as :meth:`localize_sequence` gives for that frame; the frame goes
        straight to the voting, without the colour histogram of map building.
        """
        from topomap.features import extract_image

        feats = extract_image(image, self.feature_config, histogram=False)
        return self._localizer.localize(feats.descriptors)

    def localize_sequence(
        self,
        seq: Sequence,
        *,
        cache_dir: Path | None = None,
        quiet: bool = False,
        engine: Engine | None = None,
    ) -> list[Localization]:
        """Localize every frame of ``seq`` (features extracted, optionally cached).

        Warns (:class:`~topomap.errors.TopomapWarning`) when the query frames are not the
        size of the map's: local features depend on scale, and such queries localize worse.
        A distributed ``engine`` (:class:`topomap.engine.DaskEngine`, ``topomap localize
        --workers N``) extracts the features on its workers (chunks of frames, the same
        features); the voting runs here.
        """
        from topomap.features import extract_features

        feats = extract_features(
            seq, self.feature_config, cache_dir=cache_dir, quiet=quiet, engine=engine
        )
        warn_size_mismatch(self.topo.image_size, feats.image_sizes, seq.source or None)
        return self.localize_features(feats, quiet=quiet)
