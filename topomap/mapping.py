"""``build_map(sequence, config)``: the whole mapping pipeline of Balaska et al.

features (§1) -> vocabulary-tree TF-IDF BoW (§2) -> similarity graph (§3) -> Louvain (§4)
-> temporal split (§5) -> odometry merge (§6) -> back-merge into regions (§7)
-> region graph, keyframes, per-region vocabularies for localization (§8).
"""

from __future__ import annotations

import platform
import warnings
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from topomap.communities import consensus_communities
from topomap.engine import Engine
from topomap.errors import InputError, TopomapWarning
from topomap.features import MAX_FEATURES, PROJECTIONS, FeatureConfig, extract_features
from topomap.merge import (
    BACK_MERGE_TIES,
    ROBUST_CONTACT,
    ROBUST_SHARE,
    ROBUST_TIES,
    back_merge,
    merge_pieces,
    split_regions,
)
from topomap.region_vocabularies import fit_region_vocabularies
from topomap.signatures import FrameData, create_signature
from topomap.signatures.bow import TfidfBowSignature
from topomap.similarity import (
    approximate_knn_graph,
    context_similarity_matrix,
    dense_graph,
    knn_graph,
    positive_weights,
    temporal_context,
)
from topomap.temporal import delay_switches, refine_boundaries, temporal_split
from topomap.timing import StageTimer, peak_rss_bytes
from topomap.types import FeatureSet, Sequence, TopoMap
from topomap.vocabulary import VocabularyTree

MERGE_METHODS = ("robust", "paper", "distance", "none")
#: ``MapConfig.graph_search``.
GRAPH_SEARCHES = ("auto", "exact", "approximate")
#: ``graph_search="auto"`` searches approximately from this many frames on. Below it the
#: exact graph costs little (1.7 CPU s at 3200 frames against 0.9 s approximate, 16.7 s
#: against 2.7 s at 8000; ``benchmarks/bench_scale.py``) and default builds of a few
#: thousand frames keep the maps they had before the approximate search existed.
APPROXIMATE_FROM = 4000
#: ``MapConfig.projection``: the sequence's own camera, or one of the feature projections.
MAP_PROJECTIONS = ("auto", *PROJECTIONS)


#: Seeds are NumPy seeds of 32 bits.
MAX_SEED = 2**32 - 1
# bounds that keep every size the pipeline derives from the options representable (the
# vocabulary has at most branching ** levels words, OpenCV takes C ints)
_INT_LIMITS = (
    ("n_features", 1, MAX_FEATURES),
    ("branching", 2, 1024),
    ("levels", 1, 16),
    ("vocabulary_descriptors", 1, 2**31 - 1),
    ("knn", 1, 100_000),
    ("temporal_tolerance", 0, 2**31 - 1),
)


def _whole(v: object) -> bool:
    """An integer, or an integral float (JSON round trips), but not a bool or a string."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        return False
    return bool(np.isfinite(v)) and float(v).is_integer()


@dataclass(frozen=True)
class MapConfig:
    """Every parameter of the mapping pipeline (docs/METHODS.md); ``PRESETS["paper"]`` is the paper.

    Attributes
    ----------
    detector, n_features : str, int
        Local features (§1): a registered detector, ``orb`` (default), ``sift``,
        ``dense-sift`` (``akaze`` where OpenCV has it); f = 300 strongest.
    projection : str
        The images' projection for the local features (§1a): ``auto`` (default: the
        sequence's own camera, :attr:`topomap.types.Sequence.projection`; ``equirect`` for
        the panoramas of ``topomap simulate --camera equirect``, else ``perspective``),
        ``perspective`` (the images as they are) or ``equirect`` (360 x 180 degree
        panoramas: detected with the seam wrapped round, no keypoint in the top and bottom
        eighth of the rows, :func:`topomap.features.detect_equirect`). A map records the
        projection its features were extracted in, and only when it is ``equirect``: maps of
        perspective images are the same files as before the option existed.
    branching, levels : int
        Vocabulary tree K = 10, L = 5 (§2).
    vocabulary_descriptors : int
        Training sample size of the vocabulary (seeded).
    vocabulary_node_sample : int
        Tree nodes with more training rows than this fit their K centres on a seeded sample
        of this many, then assign all rows (``VocabularyTree(node_sample=...)``); 0 fits
        every node on all its rows, as DBoW2 does (the ``paper`` preset). 3000-frame world:
        fit 3.4 -> 2.0 s, mean descriptor-to-word Hamming distance +0.3 %.
    graph : str
        The community graph (§3): ``knn`` (default: each frame keeps its ``knn`` most
        similar frames, symmetrised; memory O(N k)) or ``dense`` (complete graph, paper
        parity).
    graph_search : str
        How the ``knn`` graph finds each frame's neighbours: ``auto`` (default: ``exact``
        below :data:`APPROXIMATE_FROM` frames, ``approximate`` from there on when the
        community signature declares a distance, as ``colour-histogram`` does), ``exact``
        (every pair of frames scored: O(N^2)) or ``approximate`` (candidates from an HNSW
        search by the signature's distance, scored exactly:
        :func:`topomap.similarity.approximate_knn_graph`; 99.9 % of the exact graph's edges at
        16,000 frames). A map records the search its build ran, and only when it is
        ``approximate``: maps built by the exact search are the same files as before the
        option existed.
    knn : int
        Neighbours per frame in ``knn`` mode. Default 50, with ``resolution`` 0.2 chosen on
        random buildings (world seeds 0-39: k 40 / 50 / 70 at resolution 0.2 gave mean ARI
        0.783 / 0.805 / 0.806, resolution 0.15 / 0.2 / 0.25 at k 50 0.798 / 0.805 / 0.782;
        ``benchmarks/bench_buildings.py``).
    knn_path : float
        Metres of odometry path the ``knn`` neighbours should at least span (not in the paper;
        0 = off, the default): the graph's k is ``max(knn, ceil(knn_path / spacing))``, with
        ``spacing`` the mean distance between consecutive frames along the odometry path
        (:func:`knn_for`), so a run recorded at a higher frame rate keeps neighbours over the
        same length of path. 2.78 m is what k = 50 spans on the densest training building at
        its default 1600 frames (random building, world seed 5: 0.0557 m per frame); at 25 Hz
        on ``freiburg`` it gives k = 226 and ARI 0.910 against 0.624 at k = 50
        (BENCHMARKS "Scale"). Without poses k is ``knn``. Stored in a map only when > 0.
    context : int
        Temporal context (not in the paper; 0 = paper): each frame's signature is summed over
        the ``context`` frames either side before the similarity, so one frame's few visual
        words are joined by its neighbours' (``topomap.similarity.temporal_context``). The
        stored signatures stay per frame. Default 2 (chosen over 2, 3, 4, 6 on three synthetic
        runs x 4 seeds, ``benchmarks/bench_synthetic_map.py``).
    backend : str
        Community backend: ``leiden`` (default; igraph's Leiden on the modularity objective),
        ``igraph`` (C multilevel Louvain), ``python-louvain``, ``networkx``, ``dense`` (NumPy
        Louvain for complete graphs) (§4). Leiden won on the training buildings (world seeds
        0-39, ``benchmarks/bench_buildings.py --set backend=...``): mean ARI 0.826 against
        igraph's 0.805, 10th percentile 0.584 against 0.528, and a third of the time.
    resolution : float
        Louvain resolution gamma (default 0.2 for the colour-histogram kNN graph, whose
        weights are spread over (0, 1]: coarse communities, one per kind of place rather than
        one per view; the paper's dense bag-of-words graph uses 1).
    boundary : float
        Door-passage refinement (not in the paper; 0 = paper), metres of travelled path:
        frames this close to a community switch take the community of the nearest settled
        frame in odometry (``topomap.temporal.refine_boundaries``), so pieces stop straddling
        doors. Needs poses; skipped with ``merge="none"``. Default 0.75 after the camera
        ``lead`` (chosen with it on world seeds 0-39: lead 0.6 / 0.7 / 0.8 x boundary 0.5 /
        0.75 / 1.0 gave mean ARI 0.831-0.854, best at 0.7 / 0.75 with the 10th percentile
        0.701; without the lead 1.25 stays best).
    lead : float
        Camera lead (not in the paper; 0 = paper), metres of travelled path: every community
        switch is first moved this far along the path (``topomap.temporal.delay_switches``),
        because a camera looking ahead sees the next place before the robot crosses into it;
        the boundary refinement then settles the rest. Needs poses; skipped with
        ``merge="none"``. Default 0.7, the median lead of the Louvain switches measured on the
        training buildings (world seeds 0-39). Not applied to ``equirect`` panoramas, whose
        switches do not lead (median 0.00 m on two training buildings).
    temporal_tolerance : int
        Interruptions of at most this many frames do not split a community (§5; 0 = paper).
    merge : str
        ``robust`` (default), ``paper`` (centroids, single linkage, inconsistency cut),
        ``distance`` (centroids, distance cut in metres) or ``none`` (no odometry: regions are
        the Louvain communities' back-merged pieces; for sequences without poses) (§6).
    threshold : float
        Inconsistency coefficient threshold r (paper 0.78).
    linkage : str
        Agglomerative linkage for ``paper``/``distance``.
    merge_distance : float
        Cut in metres for ``merge="distance"``.
    back_merge_share : float
        Back-merge (§7) overlap share s in [0, 1]: a community and a group are joined only
        where their overlap is at least s of either, so a few stray frames of a community
        cannot join two rooms (``topomap.merge.back_merge``). Default 0.25
        (:data:`topomap.merge.ROBUST_SHARE`, chosen on random buildings); 0 is the paper's
        union of "same group" and "same community" (the ``paper`` preset).
    back_merge_ties : str
        ``overlap`` (default, :data:`topomap.merge.ROBUST_TIES`): a group ties to the
        community holding most of its frames, and to another holding ``back_merge_share`` of
        them only where that bridge joins two sides whose paths lie along each other (both
        directions of a corridor), not sides that meet at a door (a room and the corridor);
        ``any``: to every community holding ``back_merge_share`` of its frames, so a group
        split between two communities always bridges them; ``largest``: to the largest only,
        which keeps rooms apart but can cut a corridor by direction of travel
        (``topomap.merge.back_merge`` has the figures). Maps saved before ``overlap`` read
        back as ``any``.
    region_contact : float
        Metres: after the back-merge, a region is split into the parts whose frames neither
        come this close nor follow each other in time (``topomap.merge.split_regions``):
        rooms that share a community only because they look alike come apart. Default 1.0
        (:data:`topomap.merge.ROBUST_CONTACT`); 0 = no split (the paper). Robust merge only.
    region_vocabulary_alpha : float
        alpha of the per-region vocabularies (k = alpha N_r, §8); 0 = do not build them.
    keep_features : bool
        Store the map's local features (needed for feature-voting localization).
    signature : str
        Node descriptor: ``tfidf-bow`` (default: the vocabulary tree above, Balaska's S) or
        any registered signature (``topomap.signatures.SIGNATURES``), whose similarity is
        mapped onto (0, 1] for the graph weights.
    signature_params : tuple of (str, value)
        Parameters of a non-default signature, as ``(name, value)`` pairs.
    community_signature : str
        The descriptor whose similarity graph Louvain partitions into communities (§4):
        ``colour-histogram`` (default, topomap's: a joint HSV histogram of the whole frame,
        the same from every viewing direction in one room, so a community gathers a place's
        frames rather than one view of it) or any registered signature; empty: the node
        descriptor ``signature`` itself (Balaska: the bag of words; the ``paper`` preset).
        ``graph``, ``knn``, ``context``, ``backend`` and ``resolution`` configure this graph.
    consensus : int
        Louvain runs per round of consensus clustering
        (``topomap.communities.consensus_communities``): the communities no longer depend on
        one seed's node order. 1 = a single run (the paper). Default 8 (world seeds 0-9, two
        seeds each: mean ARI 0.847 -> 0.883, seed-to-seed difference 0.073 -> 0.004).
    seed : int
        Every random choice of the build flows from it.
    """

    detector: str = "orb"
    n_features: int = 300
    projection: str = "auto"
    branching: int = 10
    levels: int = 5
    vocabulary_descriptors: int = 200_000
    vocabulary_node_sample: int = 5000
    graph: str = "knn"
    graph_search: str = "auto"
    knn: int = 50
    knn_path: float = 0.0
    context: int = 2
    backend: str = "leiden"
    resolution: float = 0.2
    boundary: float = 0.75
    lead: float = 0.7
    temporal_tolerance: int = 0
    merge: str = "robust"
    threshold: float = 0.78
    linkage: str = "single"
    merge_distance: float = 2.0
    back_merge_share: float = ROBUST_SHARE
    back_merge_ties: str = ROBUST_TIES
    region_contact: float = ROBUST_CONTACT
    region_vocabulary_alpha: float = 0.3
    keep_features: bool = True
    signature: str = "tfidf-bow"
    signature_params: tuple = ()
    community_signature: str = "colour-histogram"
    consensus: int = 8
    seed: int = 0

    def __post_init__(self) -> None:
        if not _whole(self.seed) or not 0 <= self.seed <= MAX_SEED:
            raise InputError(
                None, f"seed must be a whole number in [0, {MAX_SEED}], got {self.seed}"
            )
        object.__setattr__(self, "seed", int(self.seed))
        for name, lo, hi in _INT_LIMITS:
            v = getattr(self, name)
            if not _whole(v) or not lo <= v <= hi:
                raise InputError(None, f"{name} must be a whole number in [{lo}, {hi}], got {v}")
        if not isinstance(self.projection, str) or self.projection not in MAP_PROJECTIONS:
            raise InputError(
                None,
                f"projection must be 'auto', 'perspective' or 'equirect', got {self.projection!r}",
            )
        if self.graph not in ("dense", "knn"):
            raise InputError(None, f"graph must be 'dense' or 'knn', got {self.graph!r}")
        if self.graph_search not in GRAPH_SEARCHES:
            raise InputError(
                None, f"graph_search must be one of {GRAPH_SEARCHES}, got {self.graph_search!r}"
            )
        if self.merge not in MERGE_METHODS:
            raise InputError(None, f"merge must be one of {MERGE_METHODS}, got {self.merge!r}")
        if not _whole(self.context) or self.context < 0:
            raise InputError(None, f"context must be a whole number >= 0, got {self.context}")
        object.__setattr__(self, "context", int(self.context))  # 2.0 from JSON -> 2
        if not (np.isfinite(self.boundary) and self.boundary >= 0):
            raise InputError(None, f"boundary must be >= 0 metres, got {self.boundary}")
        if not (np.isfinite(self.knn_path) and self.knn_path >= 0):
            raise InputError(None, f"knn_path must be >= 0 metres, got {self.knn_path}")
        if not (np.isfinite(self.lead) and self.lead >= 0):
            raise InputError(None, f"lead must be >= 0 metres, got {self.lead}")
        if self.back_merge_ties not in BACK_MERGE_TIES:
            raise InputError(
                None,
                f"back_merge_ties must be one of {BACK_MERGE_TIES}, got {self.back_merge_ties!r}",
            )
        n = self.vocabulary_node_sample
        if not _whole(n) or n < 0 or 0 < n < self.branching:
            raise InputError(
                None,
                f"vocabulary_node_sample must be 0 (all rows) or a whole number >= branching "
                f"({self.branching}), got {n}",
            )
        object.__setattr__(self, "vocabulary_node_sample", int(n))
        if self.knn < 1:
            raise InputError(None, f"knn must be >= 1, got {self.knn}")
        if not (np.isfinite(self.region_contact) and self.region_contact >= 0):
            raise InputError(None, f"region_contact must be >= 0 metres, got {self.region_contact}")
        if not _whole(self.consensus) or self.consensus < 1:
            raise InputError(None, f"consensus must be a whole number >= 1, got {self.consensus}")
        object.__setattr__(self, "consensus", int(self.consensus))
        if not 0.0 <= self.back_merge_share <= 1.0:
            raise InputError(
                None, f"back_merge_share must be in [0, 1], got {self.back_merge_share}"
            )
        if not 0.0 <= self.region_vocabulary_alpha <= 1.0:
            raise InputError(None, "region_vocabulary_alpha must be in [0, 1]")

    def to_dict(self) -> dict[str, Any]:
        """JSON-native dict (what maps store); :meth:`from_dict` inverts it.

        ``projection`` is left out when it is ``perspective`` and ``graph_search`` when it is
        ``exact`` (what a map without them means), so maps of perspective images built by
        the exact search keep the bytes they had before the fields existed.

        Examples
        --------
        >>> "projection" in MapConfig(projection="perspective").to_dict()
        False
        >>> MapConfig(projection="equirect").to_dict()["projection"]
        'equirect'
        >>> "graph_search" in MapConfig(graph_search="exact").to_dict()
        False
        """
        d = asdict(self)
        d["signature_params"] = [list(p) for p in self.signature_params]
        if self.projection == "perspective":
            del d["projection"]
        if self.graph_search == "exact":
            del d["graph_search"]
        if self.knn_path == 0:
            del d["knn_path"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MapConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise InputError(None, f"unknown map config keys: {sorted(unknown)}")
        d = dict(d)
        # maps written before these fields existed ran the pipeline of that time
        d.setdefault("community_signature", "")
        d.setdefault("consensus", 1)
        d.setdefault("region_contact", 0.0)
        d.setdefault("lead", 0.0)
        d.setdefault("back_merge_ties", "any")
        d.setdefault("projection", "perspective")
        d.setdefault("graph_search", "exact")
        d.setdefault("knn_path", 0.0)
        if "signature_params" in d:
            d["signature_params"] = tuple(tuple(p) for p in d["signature_params"])
        return cls(**d)

    @property
    def feature_config(self) -> FeatureConfig:
        """The local-feature settings (``projection="auto"`` counts as ``perspective`` here:
        :meth:`for_sequence` first gives a sequence's own)."""
        projection = "perspective" if self.projection == "auto" else self.projection
        return FeatureConfig(
            detector=self.detector, n_features=self.n_features, projection=projection
        )

    def for_sequence(self, seq: Sequence) -> MapConfig:
        """This config with ``projection="auto"`` replaced by the sequence's camera projection.

        Examples
        --------
        >>> from pathlib import Path
        >>> pano = Sequence(("f0",), (Path("f0.png"),), np.zeros(1), projection="equirect")
        >>> MapConfig().for_sequence(pano).projection
        'equirect'
        >>> MapConfig(projection="perspective").for_sequence(pano).projection
        'perspective'
        """
        if self.projection != "auto":
            return self
        return replace(self, projection=seq.projection)


#: Named presets; ``paper`` is Balaska's procedure exactly (python-louvain, paper merge).
PRESETS: dict[str, MapConfig] = {
    "default": MapConfig(),
    "paper": MapConfig(
        vocabulary_node_sample=0,
        community_signature="",
        graph="dense",
        resolution=1.0,
        backend="python-louvain",
        context=0,
        boundary=0.0,
        lead=0.0,
        merge="paper",
        threshold=0.78,
        back_merge_share=0.0,
        region_contact=0.0,
        consensus=1,
    ),
    # one run of the NumPy Louvain: on the complete graph a consensus of 8 igraph runs takes
    # 88 s at 3000 frames (benchmarks/bench_build.py), one dense-backend run about 2 s
    "bow": MapConfig(
        community_signature="", graph="dense", resolution=1.0, backend="dense", consensus=1
    ),
    "fast": MapConfig(
        community_signature="", graph="knn", knn=20, resolution=1.0, backend="igraph"
    ),
}


@dataclass(frozen=True)
class BuildResult:
    """A map, the wall-clock seconds of each stage, the raw Louvain communities (N,) int64
    before boundary refinement (the map keeps the refined ones), the CPU seconds of each stage
    (every thread of the process), and the build's sizes: ``frames``, ``descriptors``,
    ``edges`` (of the community graph), ``regions`` and ``peak_rss_bytes`` (the process's peak
    resident memory so far)."""

    map: TopoMap
    timings: dict[str, float] = field(default_factory=dict)
    louvain: np.ndarray | None = None
    cpu_timings: dict[str, float] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)


def library_versions() -> dict[str, str]:
    """Versions of topomap and the libraries whose output the map depends on."""
    import cv2
    import igraph
    import networkx
    import scipy
    import sklearn

    import topomap

    return {
        "topomap": topomap.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "opencv": cv2.__version__,
        "igraph": igraph.__version__,
        "networkx": networkx.__version__,
        "scikit-learn": sklearn.__version__,
    }


def region_transitions(regions: np.ndarray) -> np.ndarray:
    """(T, 3) int64 ``(a, b, count)``, a < b: direct passages between regions in the sequence.

    Examples
    --------
    >>> region_transitions(np.array([0, 0, 1, 1, 0, 2, 2])).tolist()
    [[0, 1, 2], [0, 2, 1]]
    """
    regions = np.asarray(regions)
    change = np.flatnonzero(regions[1:] != regions[:-1])
    if change.size == 0:
        return np.zeros((0, 3), np.int64)
    a, b = regions[change], regions[change + 1]
    pairs = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)
    uniq, counts = np.unique(pairs, axis=0, return_counts=True)
    return np.column_stack([uniq, counts]).astype(np.int64)


def region_keyframes(regions: np.ndarray, signatures: sp.csr_matrix | np.ndarray) -> np.ndarray:
    """(R,) int64: per region, the frame whose signature is closest to the region's mean.

    Ties go to the earliest frame; empty signatures never win over non-empty ones.
    """
    n_regions = int(regions.max()) + 1 if regions.size else 0
    member = sp.csr_matrix(
        (np.ones(len(regions)), (regions, np.arange(len(regions)))), shape=(n_regions, len(regions))
    )
    mean = member @ signatures  # (R, W) sums: same argmax as the mean
    score = np.asarray((sp.csr_matrix(signatures) @ sp.csr_matrix(mean).T).todense())
    score = score[np.arange(len(regions)), regions]
    out = np.empty(n_regions, dtype=np.int64)
    for r in range(n_regions):
        frames = np.flatnonzero(regions == r)
        out[r] = frames[int(np.argmax(score[frames]))]
    return out


def _bow_signature(config: MapConfig, quiet: bool) -> TfidfBowSignature:
    """The default node descriptor: TF-IDF BoW with the config's tree, ``signature_params``
    overriding (``levels=3`` there is the same as ``levels=3`` in the config)."""
    params: dict[str, Any] = {
        "detector": config.feature_config.detector,
        "n_features": config.feature_config.n_features,
        "branching": config.branching,
        "levels": config.levels,
        "seed": config.seed,
        "max_descriptors": config.vocabulary_descriptors,
        "node_sample": config.vocabulary_node_sample or None,
        **dict(config.signature_params),
        "quiet": quiet,
    }
    try:
        sig = create_signature("tfidf-bow", **params)
    except TypeError as exc:
        raise InputError(None, f"signature 'tfidf-bow': {exc}") from None
    assert isinstance(sig, TfidfBowSignature)
    return sig


def _plugin_signature(
    seq: Sequence,
    features: FeatureSet,
    name: str,
    params: dict[str, Any],
    quiet: bool,
    engine: Engine | None = None,
) -> tuple[Any, Any, tuple[dict, dict]]:
    """Fit a registered signature on the mapping frames: (vectors, score fn, stored state)."""
    from topomap.signatures import (
        FrameData,
        create_signature,
        signature_to_arrays,
        transform_frames,
    )

    try:
        sig = create_signature(name, **params)
    except TypeError as exc:
        raise InputError(None, f"signature {name!r}: {exc}") from None
    data = FrameData(seq, features)
    sig.fit(data)
    vectors = transform_frames(sig, data, engine)
    return vectors, sig.similarity, signature_to_arrays(sig)


def knn_for(config: MapConfig, positions: np.ndarray | None) -> int:
    """The k of the ``knn`` graph: ``config.knn``, raised to span ``config.knn_path`` metres.

    Examples
    --------
    >>> path = np.c_[np.arange(100) * 0.01, np.zeros(100), np.zeros(100)]  # 1 cm per frame
    >>> knn_for(MapConfig(), path), knn_for(MapConfig(knn_path=2.78), path)
    (50, 278)
    >>> knn_for(MapConfig(knn_path=2.78), 10 * path)  # 10 cm per frame: 28 < 50
    50
    """
    if config.knn_path == 0 or positions is None or len(positions) < 2:
        return config.knn
    steps = np.linalg.norm(np.diff(np.asarray(positions, dtype=np.float64), axis=0), axis=1)
    spacing = float(steps.mean())
    if spacing <= 0:
        return config.knn
    return max(config.knn, min(int(np.ceil(config.knn_path / spacing)), 100_000))


def graph_search_for(config: MapConfig, n_frames: int, metric: str | None) -> str:
    """The search a ``knn`` graph of ``n_frames`` frames runs: ``exact`` or ``approximate``.

    ``metric``: the distance the graph's signature declares (``neighbour_metric``), or None.

    Examples
    --------
    >>> graph_search_for(MapConfig(), 1600, "l1"), graph_search_for(MapConfig(), 50_000, "l1")
    ('exact', 'approximate')
    >>> graph_search_for(MapConfig(), 50_000, None)  # no distance to search by
    'exact'
    """
    if config.graph != "knn" or config.graph_search == "exact":
        return "exact"
    if metric is None:
        if config.graph_search == "approximate":
            raise InputError(
                None,
                "graph_search='approximate' needs a community signature that declares a "
                "distance (colour-histogram does); use graph_search='exact' or 'auto'",
            )
        return "exact"
    if config.graph_search == "auto" and n_frames < APPROXIMATE_FROM:
        return "exact"
    return "approximate"


def _plugin_context(signatures: Any, config: MapConfig, name: str) -> Any:
    """A plugin signature's vectors averaged over the temporal context window."""
    if config.context == 0:
        return signatures
    kind = getattr(signatures, "dtype", None)
    if getattr(signatures, "ndim", 0) != 2 or kind is None or kind.kind not in "fiub":
        raise InputError(
            None,
            f"signature {name!r} gives no (N, D) numeric vectors to average over a "
            "temporal context; build with context=0 (--context 0)",
        )
    # the window mean keeps each signature's own normalisation (histograms stay histograms)
    return temporal_context(signatures, config.context, normalise=False)


def _plugin_graph(
    vectors: Any, score: Any, config: MapConfig, name: str
) -> tuple[Any, np.ndarray | None, str]:
    """The similarity graph of a plugin signature's vectors (and the dense matrix, if any),
    and the search that found its neighbours."""
    in_context = _plugin_context(vectors, config, name)
    # ``score`` is the signature's bound ``similarity``: the distance it declares, if any
    metric = getattr(getattr(score, "__self__", None), "neighbour_metric", None)
    search = graph_search_for(config, in_context.shape[0], metric)
    if search == "approximate":
        assert metric is not None  # graph_search_for searches by a declared distance only
        graph = approximate_knn_graph(
            np.asarray(in_context), config.knn, score, metric=metric, seed=config.seed
        )
        return graph, None, search
    if config.graph == "knn":
        return knn_graph(in_context, k=config.knn, similarity=score), None, search
    s = score(in_context, in_context)
    off = ~np.eye(len(s), dtype=bool)
    similarity = np.zeros_like(s, dtype=np.float32)
    similarity[off] = positive_weights(s[off])
    return dense_graph(similarity), similarity, search


def _check_sequence(seq: Sequence, config: MapConfig) -> None:
    if len(seq) == 0:
        raise InputError(seq.source or None, "the sequence has no frames")
    if config.merge != "none" and seq.positions is None:
        raise InputError(
            seq.source or None,
            "odometry merge needs poses and this sequence has none; "
            "give a poses file, or build a similarity-only map with merge='none' (--merge none)",
        )
    if seq.positions is not None and not np.all(np.isfinite(seq.positions)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(seq.positions), axis=1))[0])
        raise InputError(seq.source or None, f"frame {seq.names[bad]}: pose is NaN or infinite")


def _with_vocabulary(config: MapConfig, vocabulary: VocabularyTree) -> MapConfig:
    """The config a build with the given tree runs: its shape recorded, tfidf-bow required."""
    scoring = dict(config.signature_params).get("scoring", "balaska")
    if config.signature != "tfidf-bow" or scoring != "balaska":
        raise InputError(
            None,
            "a given vocabulary is the tfidf-bow node descriptor's; this build uses "
            f"signature {config.signature!r}" + (f" (scoring {scoring!r})" if scoring else ""),
        )
    if not hasattr(vocabulary, "idf_"):
        raise InputError(None, "the given vocabulary is not fitted")
    return replace(config, branching=int(vocabulary.branching), levels=int(vocabulary.levels))


def _check_vocabulary_fits(vocabulary: VocabularyTree, features: FeatureSet, seq: Sequence) -> None:
    width = features.descriptors.shape[1]
    if vocabulary.binary_ != features.binary or vocabulary.n_features_in_ != width:
        kind = {True: "binary", False: "float"}
        raise InputError(
            seq.source or None,
            f"the vocabulary was trained on {kind[vocabulary.binary_]} descriptors of width "
            f"{vocabulary.n_features_in_}, this build's detector gives "
            f"{kind[features.binary]} descriptors of width {width}: use the detector the "
            "vocabulary was trained with (--detector)",
        )


def build_map_timed(
    seq: Sequence,
    config: MapConfig = MapConfig(),
    *,
    features: FeatureSet | None = None,
    cache_dir: Path | None = None,
    vocabulary: VocabularyTree | None = None,
    quiet: bool = False,
    engine: Engine | None = None,
) -> BuildResult:
    """:func:`build_map` that also reports the seconds spent in each stage (wall seconds, and
    the CPU seconds of this process: a distributed build's workers are not counted)."""
    _check_sequence(seq, config)
    config = config.for_sequence(seq)  # the map records the projection its features have
    if vocabulary is not None:
        config = _with_vocabulary(config, vocabulary)
    if config.merge == "none" and config.community_signature == "colour-histogram":
        warnings.warn(
            "colour-histogram communities are coarse by design and need the odometry merge to "
            "tell places apart; a map without it is better built with bag-of-words "
            "communities (--preset bow, or --community-signature '')",
            TopomapWarning,
            stacklevel=2,
        )
    timer = StageTimer()
    lap = timer.lap

    if features is None:
        features = extract_features(
            seq, config.feature_config, cache_dir=cache_dir, quiet=quiet, engine=engine
        )
    elif len(features) != len(seq):
        raise InputError(None, f"{len(features)} feature frames for {len(seq)} sequence frames")
    lap("features")

    similarity = None
    vocab = None
    words: np.ndarray | None = None  # every descriptor's word, with the vocabulary tree
    signature_state = None
    own_graph = config.community_signature in ("", config.signature)
    search = "exact"
    # the graph's k (knn_path: a span of odometry path); the map records the config as given
    graph_config = replace(config, knn=knn_for(config, seq.positions))
    bow = _bow_signature(config, quiet) if config.signature == "tfidf-bow" else None
    if bow is not None and bow.scoring == "balaska":
        if vocabulary is not None:  # a given tree: its words and IDF, nothing trained
            _check_vocabulary_fits(vocabulary, features, seq)
            bow.vocabulary_ = vocabulary
            signatures, words = bow.transform_words(FrameData(seq, features), engine=engine)
        else:  # one descent of the tree serves the IDF and the vectors
            signatures, words = bow.fit_transform_words(FrameData(seq, features), engine=engine)
        vocab = bow.vocabulary_
        lap("vocabulary+bow")
        if own_graph and config.graph == "dense":
            similarity = context_similarity_matrix(signatures, config.context)
            graph = dense_graph(similarity)
        elif own_graph:
            search = graph_search_for(config, len(seq), None)  # no distance on the BoW
            graph = knn_graph(signatures, k=graph_config.knn, context=config.context)
    else:
        params = dict(config.signature_params)
        signatures, score, signature_state = _plugin_signature(
            seq, features, config.signature, params, quiet, engine
        )
        lap("signature")
        if own_graph:
            graph, similarity, search = _plugin_graph(
                signatures, score, graph_config, config.signature
            )
    if not own_graph:
        # the communities come from a descriptor of their own (a place, not a view)
        vectors, score, _ = _plugin_signature(
            seq, features, config.community_signature, {}, quiet, engine
        )
        graph, similarity, search = _plugin_graph(
            vectors, score, graph_config, config.community_signature
        )
    config = replace(config, graph_search=search)  # the map records the search it ran
    lap("graph")

    comm = consensus_communities(
        graph,
        backend=config.backend,
        resolution=config.resolution,
        seed=config.seed,
        runs=config.consensus,
    )
    communities = comm.labels
    if config.merge != "none" and seq.positions is not None:
        # a forward camera sees the next place before the robot crosses; a panorama does not
        if config.lead > 0 and config.projection != "equirect":
            communities = delay_switches(communities, seq.positions, lead=config.lead)
        if config.boundary > 0:
            communities = refine_boundaries(communities, seq.positions, distance=config.boundary)
    lap("communities")
    pieces = temporal_split(communities, tolerance=config.temporal_tolerance)
    lap("temporal")
    if config.merge == "none":
        piece_groups = np.arange(int(pieces.max()) + 1, dtype=np.int64)
    else:
        assert seq.positions is not None
        merged = merge_pieces(
            pieces,
            seq.positions,
            method=config.merge,
            threshold=config.threshold,
            linkage=config.linkage,
            distance=config.merge_distance,
            similarity=similarity,
        )
        piece_groups = np.asarray(merged.groups, dtype=np.int64)
    regions = back_merge(
        communities,
        pieces,
        piece_groups,
        share=config.back_merge_share,
        ties=config.back_merge_ties,
        positions=seq.positions,
        contact=config.region_contact if config.region_contact > 0 else ROBUST_CONTACT,
    )
    if config.merge == "robust" and config.region_contact > 0:
        assert seq.positions is not None
        # rooms that share a community only because they look alike come apart again
        regions = split_regions(
            regions, pieces, piece_groups, seq.positions, contact=config.region_contact
        )
    lap("merge")

    keyframes = region_keyframes(regions, signatures)
    transitions = region_transitions(regions)
    region_vocabularies = None
    if config.region_vocabulary_alpha > 0:
        desc_regions = regions[features.frame_of_row()]
        # the map's vocabulary tree already partitions the descriptors: cutting regions
        # along it saves a third of the cost of their vocabularies (region_vocabularies)
        paths = None if vocab is None or words is None else vocab.ancestors(words)
        region_vocabularies = fit_region_vocabularies(
            features.descriptors,
            desc_regions,
            features.binary,
            alpha=config.region_vocabulary_alpha,
            seed=config.seed,
            paths=paths,
            engine=engine,
        )
    lap("region_vocabularies")

    topo = TopoMap(
        names=seq.names,
        timestamps=np.asarray(seq.timestamps, dtype=np.float64),
        positions=seq.positions,
        headings=seq.headings,
        communities=communities,
        pieces=pieces,
        piece_groups=piece_groups,
        regions=regions,
        keyframes=keyframes,
        transitions=transitions,
        signatures=sp.csr_matrix(signatures, dtype=np.float32),
        features=features if config.keep_features else None,
        vocabulary=vocab,
        region_vocabularies=region_vocabularies,
        modularity=comm.modularity,
        config=config.to_dict(),
        versions=library_versions(),
        labels=seq.labels,
        source=seq.source,
        signature_state=signature_state,
        image_size=features.image_size(),
    )
    stats = {
        "frames": len(seq),
        "descriptors": len(features.descriptors),
        "edges": len(graph.edges),
        "regions": topo.n_regions,
        "peak_rss_bytes": peak_rss_bytes(),
    }
    return BuildResult(topo, dict(timer.wall), comm.labels, dict(timer.cpu), stats)


def build_map(
    seq: Sequence,
    config: MapConfig = MapConfig(),
    *,
    features: FeatureSet | None = None,
    cache_dir: Path | None = None,
    vocabulary: VocabularyTree | None = None,
    quiet: bool = False,
    engine: Engine | None = None,
) -> TopoMap:
    """Build the topological map of ``seq``.

    Parameters
    ----------
    seq : Sequence
        Frames in order; poses are required unless ``config.merge == "none"``.
    config : MapConfig
    features : FeatureSet or None
        Precomputed features (else extracted, cached in ``cache_dir`` when given).
    cache_dir : Path or None
    vocabulary : VocabularyTree or None
        A trained tree to use as it is (its words and IDF; e.g. another map's
        ``vocabulary``, or :func:`topomap.io.mapfile.load_vocabulary`) instead of training
        one: maps sharing a vocabulary have comparable signatures. The stored config records
        the tree's ``branching`` and ``levels``. Needs the tfidf-bow node descriptor and the
        detector the tree was trained with.
    quiet : bool
        No progress bars.
    engine : Engine or None
        Where the parallel stages run. None: threads of this process. A
        :class:`topomap.engine.DaskEngine` (:func:`topomap.engine.dask_engine` starts a local
        cluster or connects to a scheduler; ``DaskEngine(client)`` wraps a client of your
        own) sends the feature extraction (chunks of frames, read by the workers from their
        paths), the descent of the descriptors through the vocabulary tree, frame-local
        signatures and the per-region vocabularies (one task per region) to its workers.
        The map is the same, byte for byte, as a build without it.

    Returns
    -------
    TopoMap

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> seq = example_sequence(frames=120, width=320, height=240)
    >>> m = build_map(seq, MapConfig(levels=3), quiet=True)
    >>> len(m) == 120 and m.n_regions >= 1
    True
    """
    return build_map_timed(
        seq,
        config,
        features=features,
        cache_dir=cache_dir,
        vocabulary=vocabulary,
        quiet=quiet,
        engine=engine,
    ).map


def with_overrides(config: MapConfig, **overrides: Any) -> MapConfig:
    """``config`` with the non-None ``overrides`` applied (CLI options)."""
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})
