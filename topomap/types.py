"""Data types shared by every stage: frozen dataclasses with documented array shapes."""

from __future__ import annotations

from collections.abc import Sized
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from topomap.errors import InputError

if TYPE_CHECKING:
    from topomap.region_vocabularies import RegionVocabularies
    from topomap.vocabulary import VocabularyTree


@dataclass(frozen=True)
class Sequence:
    """An ordered list of frames (METHODS.md §0), images read on demand.

    Attributes
    ----------
    names : tuple of str, length N
        Frame names (file stems), unique; the key that masks, depth and labels match on.
    image_paths : tuple of Path, length N
        One image per frame. For a video, ``video_path`` is set instead and these are empty.
    timestamps : (N,) float64
        Seconds, strictly increasing (frame index when the source has no clock).
    positions : (N, 3) float64 or None
        x, y, z in metres (z = 0 for planar odometry). None when the source has no poses.
    headings : (N,) float64 or None
        Heading (yaw) in radians, when known.
    mask_paths, depth_paths : tuple of Path or None
        Semantic masks (integer class ids, same size as the image) and depth maps.
    depth_scale : float
        Depth PNG units per metre (1000: millimetres).
    labels : tuple of str or None
        Ground-truth place label per frame (evaluation only, never used to build a map).
    classes : dict int -> str
        Semantic class table of the masks (empty when unknown).
    video_path : Path or None
        Frames come from this video instead of ``image_paths``.
    source : str
        What was read, for messages (a folder or file).
    projection : str
        The camera's projection: ``"perspective"`` (default) or ``"equirect"`` (360 x 180
        degree panoramas; a topomap sequence folder says so in ``manifest.json``, as
        ``topomap simulate --camera equirect`` writes it). ``MapConfig(projection="auto")``,
        the default, extracts panoramas' features with the seam wrapped and the poles left out.
    """

    names: tuple[str, ...]
    image_paths: tuple[Path, ...]
    timestamps: np.ndarray
    positions: np.ndarray | None = None
    headings: np.ndarray | None = None
    mask_paths: tuple[Path, ...] | None = None
    depth_paths: tuple[Path, ...] | None = None
    depth_scale: float = 1000.0
    labels: tuple[str, ...] | None = None
    classes: dict[int, str] = field(default_factory=dict)
    video_path: Path | None = None
    source: str = ""
    projection: str = "perspective"

    def __post_init__(self) -> None:
        n = len(self.names)
        where = self.source or None
        if self.projection not in ("perspective", "equirect"):
            raise InputError(
                where, f"projection must be 'perspective' or 'equirect', got {self.projection!r}"
            )
        if self.video_path is None and len(self.image_paths) != n:
            raise InputError(where, f"{len(self.image_paths)} images for {n} frame names")
        checks: list[tuple[str, Sized | None]] = [
            ("timestamps", self.timestamps),
            ("positions", self.positions),
            ("headings", self.headings),
            ("mask_paths", self.mask_paths),
            ("depth_paths", self.depth_paths),
            ("labels", self.labels),
        ]
        for what, value in checks:
            if value is not None and len(value) != n:
                raise InputError(where, f"{len(value)} {what} for {n} frames")
        if self.positions is not None and np.shape(self.positions) != (n, 3):
            raise InputError(where, f"positions must be (N, 3), got {np.shape(self.positions)}")

    def __len__(self) -> int:
        return len(self.names)

    @property
    def has_poses(self) -> bool:
        return self.positions is not None

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` as an (H, W, 3) uint8 BGR array (OpenCV order)."""
        from topomap.io.frames import frame_source

        return frame_source(self).read(i)

    def mask(self, i: int) -> np.ndarray:
        """Semantic mask of frame ``i``: (H, W) int32 class ids."""
        from topomap.io.images import read_mask

        return read_mask(self, i)

    def depth(self, i: int) -> np.ndarray:
        """Depth of frame ``i``: (H, W) float32 metres (0 = no reading)."""
        from topomap.io.images import read_depth

        return read_depth(self, i)

    def absolute(self) -> Sequence:
        """The same sequence with every file path absolute (what a process started in
        another folder, e.g. a worker of a distributed build, can open).

        Examples
        --------
        >>> seq = Sequence(("a",), (Path("images/a.png"),), np.zeros(1))
        >>> seq.absolute().image_paths[0] == Path.cwd() / "images" / "a.png"
        True
        """

        def whole(paths: tuple[Path, ...] | None) -> tuple[Path, ...] | None:
            return None if paths is None else tuple(Path(p).absolute() for p in paths)

        return replace(
            self,
            image_paths=tuple(Path(p).absolute() for p in self.image_paths),
            mask_paths=whole(self.mask_paths),
            depth_paths=whole(self.depth_paths),
            video_path=None if self.video_path is None else Path(self.video_path).absolute(),
        )

    def subset(self, index: np.ndarray | slice) -> Sequence:
        """A new sequence of the frames ``index`` (in that order)."""
        idx = np.arange(len(self))[index]

        def pick(t: tuple | None) -> tuple | None:
            return None if t is None else tuple(t[i] for i in idx)

        if self.video_path is not None:
            raise InputError(self.source, "cannot take a subset of a video sequence")
        return Sequence(
            names=tuple(self.names[i] for i in idx),
            image_paths=tuple(self.image_paths[i] for i in idx),
            timestamps=self.timestamps[idx],
            positions=None if self.positions is None else self.positions[idx],
            headings=None if self.headings is None else self.headings[idx],
            mask_paths=pick(self.mask_paths),
            depth_paths=pick(self.depth_paths),
            depth_scale=self.depth_scale,
            labels=pick(self.labels),
            classes=dict(self.classes),
            source=self.source,
            projection=self.projection,
        )


@dataclass(frozen=True)
class FeatureSet:
    """Local features of N frames, stored flat (frame i owns rows ``offsets[i]:offsets[i+1]``).

    Attributes
    ----------
    keypoints : (M, 2) float32
        Keypoint x, y in pixels.
    responses : (M,) float32
        Detector response (the top-f selection key).
    descriptors : (M, D) uint8 (binary, packed bits) or float32
    offsets : (N + 1,) int64
        Row ranges per frame; ``offsets[0] == 0``, ``offsets[-1] == M``.
    binary : bool
        True for Hamming descriptors (ORB, AKAZE), False for L2 (SIFT).
    sizes : (M,) float32
        Keypoint diameters in pixels.
    histograms : (N, B) float32 or None
        Each frame's joint HSV colour histogram (:func:`topomap.features.hsv_histogram`,
        :data:`topomap.features.COLOUR_BINS`), L1-normalised, computed in the same pass over
        the images as the local features; None when not computed (map files do not keep it).
    image_sizes : (N, 2) int64 or None
        Each frame's width and height in pixels, recorded by the feature pass; None when not
        known (map files do not keep it).
    """

    keypoints: np.ndarray
    responses: np.ndarray
    descriptors: np.ndarray
    offsets: np.ndarray
    binary: bool
    sizes: np.ndarray | None = None
    histograms: np.ndarray | None = None
    image_sizes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def image_size(self) -> tuple[int, int] | None:
        """The (width, height) shared by every frame; None when unknown or mixed.

        Examples
        --------
        >>> z = np.zeros((0, 2), np.float32)
        >>> fs = FeatureSet(z, z[:, 0], z.astype(np.uint8), np.zeros(3, np.int64), True,
        ...                 image_sizes=np.array([[64, 48], [64, 48]]))
        >>> fs.image_size()
        (64, 48)
        """
        sizes = self.image_sizes
        if sizes is None or len(sizes) == 0 or not np.all(sizes == sizes[0]):
            return None
        return int(sizes[0][0]), int(sizes[0][1])

    def frame(self, i: int) -> np.ndarray:
        """Descriptors of frame ``i``."""
        return self.descriptors[self.offsets[i] : self.offsets[i + 1]]

    def frame_keypoints(self, i: int) -> np.ndarray:
        return self.keypoints[self.offsets[i] : self.offsets[i + 1]]

    def counts(self) -> np.ndarray:
        """(N,) int64 number of features per frame."""
        return np.diff(self.offsets)

    def frame_of_row(self) -> np.ndarray:
        """(M,) int64 frame index of every descriptor row."""
        return np.repeat(np.arange(len(self), dtype=np.int64), self.counts())

    def subset(self, index: np.ndarray) -> FeatureSet:
        """The features of frames ``index`` ((K,) int, in that order).

        Examples
        --------
        >>> z = np.zeros((3, 2), np.float32)
        >>> fs = FeatureSet(z, z[:, 0], np.arange(3, dtype=np.uint8)[:, None], np.array([0, 1, 3]),
        ...                 True)
        >>> sub = fs.subset(np.array([1]))
        >>> sub.offsets.tolist(), sub.descriptors[:, 0].tolist()
        ([0, 2], [1, 2])
        """
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        counts = self.counts()[idx]
        offsets = np.zeros(len(idx) + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        # the rows of every picked frame, in the order of idx
        rows = np.repeat(self.offsets[idx] - offsets[:-1], counts) + np.arange(offsets[-1])
        return FeatureSet(
            keypoints=self.keypoints[rows],
            responses=self.responses[rows],
            descriptors=self.descriptors[rows],
            offsets=offsets,
            binary=self.binary,
            sizes=None if self.sizes is None else self.sizes[rows],
            histograms=None if self.histograms is None else self.histograms[idx],
            image_sizes=None if self.image_sizes is None else self.image_sizes[idx],
        )


@dataclass(frozen=True)
class TopoMap:
    """A topological map: every pipeline stage's frame labels, the regions and their graph.

    The four stages are the paper's Fig. 2 a-d. Frame-level arrays have length N.

    Attributes
    ----------
    names : tuple of str
        Frame names of the mapping sequence.
    timestamps : (N,) float64
    positions : (N, 3) float64 or None
        Odometry used for merging (None: similarity-only map).
    headings : (N,) float64 or None
    communities : (N,) int64
        (a) Louvain communities, with the frames next to each switch refined by odometry
        (``MapConfig.boundary``; exactly Louvain's output when it is 0).
    pieces : (N,) int64
        (b) temporally contiguous pieces of the communities.
    piece_groups : (P,) int64
        (c) agglomerative (odometry) group of each piece; per frame: ``piece_groups[pieces]``.
    regions : (N,) int64
        (d) final regions after the back-merge, numbered 0.. in order of first frame.
    keyframes : (R,) int64
        Representative frame per region (signature closest to the region's mean signature).
    transitions : (T, 3) int64
        Region graph edges ``(a, b, count)`` with a < b: the sequence passes directly from one
        region to the other ``count`` times (either direction).
    signatures : (N, W) scipy.sparse.csr_matrix float32
        L2-normalised node descriptors (TF-IDF BoW by default).
    features : FeatureSet or None
        Map local features, for feature-voting localization.
    vocabulary : VocabularyTree or None
        The BoW vocabulary the signatures were made with.
    region_vocabularies : RegionVocabularies or None
        Per-region vocabularies for BoW-voting localization
        (:class:`~topomap.region_vocabularies.RegionVocabularies`).
    modularity : float
        Of the chosen Louvain level.
    config : dict
        The :class:`topomap.mapping.MapConfig` as a dict.
    versions : dict
        topomap and library versions that built the map.
    labels : tuple of str or None
        Ground-truth labels carried from the sequence, for evaluation and display only.
    source : str
        The sequence the map was built from.
    signature_state : (dict, dict of ndarray) or None
        Fitted state of a non-default node signature (``signature_to_arrays``); None for the
        default TF-IDF BoW, whose state is ``vocabulary``.
    image_size : (int, int) or None
        Width and height in pixels of the mapping frames (None: unknown or mixed); queries
        of another size match the map's features poorly.
    sessions : tuple of dict
        The traverses of a map extended session by session (``topomap.sessions``): source,
        first frame, frame count, time span and the alignment of each session's odometry to
        the map's frame; empty for a map built in one batch (one session).
    """

    names: tuple[str, ...]
    timestamps: np.ndarray
    positions: np.ndarray | None
    headings: np.ndarray | None
    communities: np.ndarray
    pieces: np.ndarray
    piece_groups: np.ndarray
    regions: np.ndarray
    keyframes: np.ndarray
    transitions: np.ndarray
    signatures: object
    features: FeatureSet | None
    vocabulary: VocabularyTree | None
    region_vocabularies: RegionVocabularies | None
    modularity: float
    config: dict
    versions: dict
    labels: tuple[str, ...] | None = None
    source: str = ""
    signature_state: tuple[dict, dict] | None = None
    image_size: tuple[int, int] | None = None
    sessions: tuple[dict, ...] = ()

    def __repr__(self) -> str:
        # a summary: the default dataclass repr would print every array (~100 kB)
        return (
            f"TopoMap({len(self)} frames, {self.n_regions} regions, "
            f"{int(self.communities.max(initial=-1)) + 1} communities, "
            f"{int(self.pieces.max(initial=-1)) + 1} pieces, {len(self.transitions)} edges, "
            f"modularity {self.modularity:.4f}, source={self.source!r})"
        )

    def __len__(self) -> int:
        return len(self.names)

    @property
    def n_regions(self) -> int:
        return len(self.keyframes)

    @property
    def groups(self) -> np.ndarray:
        """(N,) int64 agglomerative group of each frame (stage c)."""
        return self.piece_groups[self.pieces]

    def region_frames(self, region: int) -> np.ndarray:
        """Frame indices of ``region``."""
        return np.flatnonzero(self.regions == region)

    def region_positions(self) -> np.ndarray | None:
        """(R, 3) mean position of each region (None without poses)."""
        if self.positions is None:
            return None
        out = np.zeros((self.n_regions, 3))
        np.add.at(out, self.regions, self.positions)
        return out / np.bincount(self.regions, minlength=self.n_regions)[:, None]

    def region_graph(self):
        """The region graph as a ``networkx.Graph``.

        Nodes are region ids with attributes ``n_frames``, ``keyframe`` (frame index),
        ``keyframe_name``, ``x``, ``y``, ``z`` (mean position, when poses exist); edges carry
        ``weight`` = number of direct transitions.
        """
        import networkx as nx

        g = nx.Graph()
        counts = np.bincount(self.regions, minlength=self.n_regions)
        pos = self.region_positions()
        for r in range(self.n_regions):
            attrs = {
                "n_frames": int(counts[r]),
                "keyframe": int(self.keyframes[r]),
                "keyframe_name": self.names[int(self.keyframes[r])],
            }
            if pos is not None:
                attrs.update(x=float(pos[r, 0]), y=float(pos[r, 1]), z=float(pos[r, 2]))
            g.add_node(r, **attrs)
        t = np.asarray(self.transitions).reshape(-1, 3)
        ends = t[:, :2]
        bad = ends[(ends < 0) | (ends >= self.n_regions)]
        if bad.size:
            # networkx would add the missing end as a node: a region that does not exist
            raise InputError(
                self.source or None,
                f"a transition names region {int(bad[0])} of a map with {self.n_regions} regions",
            )
        for a, b, c in t.tolist():
            g.add_edge(int(a), int(b), weight=int(c))
        return g
