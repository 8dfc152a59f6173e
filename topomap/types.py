"""Data types shared by every stage: frozen dataclasses with documented array shapes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from topomap.errors import InputError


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

    def __post_init__(self) -> None:
        n = len(self.names)
        where = self.source or None
        if self.video_path is None and len(self.image_paths) != n:
            raise InputError(where, f"{len(self.image_paths)} images for {n} frame names")
        checks: list[tuple[str, object]] = [
            ("timestamps", self.timestamps),
            ("positions", self.positions),
            ("headings", self.headings),
            ("mask_paths", self.mask_paths),
            ("depth_paths", self.depth_paths),
            ("labels", self.labels),
        ]
        for what, value in checks:
            if value is not None and len(value) != n:  # type: ignore[arg-type]
                raise InputError(where, f"{len(value)} {what} for {n} frames")  # type: ignore[arg-type]
        if self.positions is not None and np.shape(self.positions) != (n, 3):
            raise InputError(where, f"positions must be (N, 3), got {np.shape(self.positions)}")

    def __len__(self) -> int:
        return len(self.names)

    @property
    def has_poses(self) -> bool:
        return self.positions is not None

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` as an (H, W, 3) uint8 BGR array (OpenCV order)."""
        from topomap.io.images import read_frame

        return read_frame(self, i)

    def mask(self, i: int) -> np.ndarray:
        """Semantic mask of frame ``i``: (H, W) int32 class ids."""
        from topomap.io.images import read_mask

        return read_mask(self, i)

    def depth(self, i: int) -> np.ndarray:
        """Depth of frame ``i``: (H, W) float32 metres (0 = no reading)."""
        from topomap.io.images import read_depth

        return read_depth(self, i)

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
    """

    keypoints: np.ndarray
    responses: np.ndarray
    descriptors: np.ndarray
    offsets: np.ndarray
    binary: bool
    sizes: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.offsets) - 1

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
