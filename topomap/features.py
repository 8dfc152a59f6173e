"""Local features (METHODS.md §1): OpenCV detectors, the f strongest keypoints by response.

ORB (binary, Hamming) is the fast default; SIFT (float, L2) stands in for the paper's SURF,
which is patented and absent from PyPI's OpenCV. AKAZE registers when the installed OpenCV
has it. Extraction runs over frames in a thread pool (OpenCV releases the GIL), or one chunk
of frames per task on the workers of a distributed engine (:mod:`topomap.engine`; each
worker reads its chunk's images from their paths), and is cached on disk in chunks keyed by a
hash of the detector config and the image files, so a re-run skips finished work.

Equirectangular panoramas (``FeatureConfig(projection="equirect")``, :func:`detect_equirect`)
are detected on the image wrapped round by :data:`SEAM_BAND` columns on each side, so a
feature on the seam is found once, with its whole neighbourhood; keypoints in the
:data:`POLE_FRACTION` of rows at the top and at the bottom, where the projection stretches
the sphere most, are dropped.

The cache is a convenience, never a source of truth: a chunk's key covers each image file's
resolved path, size, modification time, device and inode (a video's, with the frame
range), and the chunk records its key and frame count, both checked on load with the shape
of every array. A chunk that fails a check is recomputed and rewritten; a cache folder that
cannot be read or written gives one :class:`~topomap.errors.TopomapWarning` and the run
goes on without it.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from topomap.engine import Engine
from topomap.errors import InputError, TopomapWarning
from topomap.io.featurecache import default_cache_dir as default_cache_dir  # re-exported
from topomap.io.featurecache import load_feature_chunk, save_feature_chunk
from topomap.io.frames import ImageFiles, VideoFrames
from topomap.progress import progress
from topomap.registry import Registry
from topomap.types import FeatureSet, Sequence

#: Most keypoints kept per image (OpenCV counts them in C ints; a frame holds far fewer).
MAX_FEATURES = 1 << 20
#: Smallest image side features are extracted from (OpenCV's pyramids fail below it).
MIN_IMAGE_SIDE = 16
#: Bump when extraction changes in a way that invalidates cached features.
CACHE_VERSION = 3
#: Hue, saturation and value bins of the colour histogram computed with the features.
COLOUR_BINS = (12, 4, 4)
_CHUNK = 128
#: Detectors that cap their own output are asked for this many times f candidates.
CANDIDATE_FACTOR = 2
#: Image projections the features know: a pinhole image, or a 360 x 180 degree
#: equirectangular panorama (column = yaw over the full width, row = elevation).
PROJECTIONS = ("perspective", "equirect")
#: Panoramas: the share of the rows at the top, and the same at the bottom, where keypoints are
#: dropped. 1/8 leaves out elevations beyond +-67.5 degrees, where a pixel row spans 1/cos(67.5)
#: = 2.6 times its width on the sphere at the equator.
POLE_FRACTION = 0.125
#: Panoramas: columns of the image's other end added on each side before detection. ORB keeps
#: keypoints 31 pixels from the border of each of its 8 pyramid levels (scale 1.2), 31 x 1.2^7
#: = 111.1 pixels of the full image at the coarsest: 112 columns let every level reach the seam.
SEAM_BAND = 112


@dataclass(frozen=True)
class FeatureConfig:
    """Which detector and how many keypoints.

    Attributes
    ----------
    detector : str
        A name in :data:`DETECTORS` (``orb``, ``sift``, ``akaze`` where available).
    n_features : int
        f, the number of strongest keypoints kept per image (Balaska: 300).
    projection : str
        ``"perspective"`` (default: the image as it is) or ``"equirect"`` (a 360 x 180 degree
        panorama: the seam wrapped and the pole rows left out, :func:`detect_equirect`).

    Examples
    --------
    >>> FeatureConfig("sift", 500)
    FeatureConfig(detector='sift', n_features=500, projection='perspective')
    >>> FeatureConfig(n_features=0)
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: n_features must be a whole number in [1, 1048576], got 0
    >>> FeatureConfig(projection="fisheye")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: projection must be 'perspective' or 'equirect', got 'fisheye'
    """

    detector: str = "orb"
    n_features: int = 300
    projection: str = "perspective"

    def __post_init__(self) -> None:
        if not isinstance(self.projection, str) or self.projection not in PROJECTIONS:
            raise InputError(
                None, f"projection must be 'perspective' or 'equirect', got {self.projection!r}"
            )
        f = self.n_features
        if (
            isinstance(f, bool)
            or not isinstance(f, (int, np.integer))
            or not 1 <= f <= MAX_FEATURES
        ):
            raise InputError(
                None, f"n_features must be a whole number in [1, {MAX_FEATURES}], got {f}"
            )


class Detector(Protocol):
    """A local-feature detector plugin.

    ``detect(grey)`` returns keypoints (K, 2) float32, responses (K,), sizes (K,) and
    descriptors (K, D) (uint8 packed bits when ``binary``, else float32), at most ``n_features``.
    A detector whose ``accepts_mask`` is True also takes ``detect(grey, mask=...)``: keypoints
    only on the mask's non-zero pixels, the ``n_features`` strongest of those (panoramas use
    it, :func:`detect_equirect`; other detectors are filtered after detection).
    """

    name: str
    binary: bool
    descriptor_width: int

    def detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...


# name -> factory(n_features=...) of a Detector; built-ins: topomap.plugins
DETECTORS: Registry[Callable[..., Detector]] = Registry("detectors")


class OpenCVDetector:
    """Wraps an OpenCV ``Feature2D`` factory and keeps the ``n_features`` strongest keypoints.

    Keypoints are ordered by decreasing response (ties by position), so the top-f cut and
    the descriptor order are deterministic. With a ``mask`` the keypoints whose pixel (the
    keypoint's coordinates rounded) is zero in it are dropped before the cut; the engine of
    ``masked_factory`` (default: ``factory``) runs then, for OpenCV detectors that cap their
    keypoints before they apply the mask (SIFT).

    Examples
    --------
    >>> img = (np.random.default_rng(0).random((120, 160)) * 255).astype(np.uint8)
    >>> xy, response, size, desc = orb(20).detect(img)
    >>> xy.shape, desc.shape, bool(np.all(np.diff(response) <= 0))  # strongest first
    ((20, 2), (20, 32), True)
    """

    accepts_mask = True

    def __init__(
        self,
        name: str,
        factory: Callable[[], cv2.Feature2D],
        *,
        binary: bool,
        descriptor_width: int,
        n_features: int,
        masked_factory: Callable[[], cv2.Feature2D] | None = None,
    ) -> None:
        self.name = name
        self.binary = binary
        self.descriptor_width = descriptor_width
        self.n_features = n_features
        self._factory = factory
        self._masked_factory = masked_factory or factory
        self._engine: cv2.Feature2D | None = None
        self._masked_engine: cv2.Feature2D | None = None

    def detect(
        self, grey: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        # one engine per detector instance; callers give each thread its own instance
        if mask is None:
            if self._engine is None:
                self._engine = self._factory()
            kps, desc = self._engine.detectAndCompute(grey, None)
        else:
            if self._masked_engine is None:
                self._masked_engine = self._masked_factory()
            kps, desc = self._masked_engine.detectAndCompute(grey, mask)
        dtype = np.uint8 if self.binary else np.float32
        if desc is None or len(kps) == 0:
            empty = np.zeros((0, 2), np.float32)
            return (
                empty,
                np.zeros(0, np.float32),
                np.zeros(0, np.float32),
                np.zeros((0, self.descriptor_width), dtype),
            )
        # KeyPoint.convert reads the positions in C++: 3x faster than a comprehension over
        # the ~540 ORB candidates of a 320 x 240 frame (0.28 -> 0.09 ms), the same floats
        xy = np.asarray(cv2.KeyPoint.convert(kps), dtype=np.float32).reshape(-1, 2)
        resp = np.fromiter((k.response for k in kps), np.float32, len(kps))
        size = np.fromiter((k.size for k in kps), np.float32, len(kps))
        if mask is not None:  # OpenCV masks each pyramid level resized: check the full image
            inside = mask_at(mask, xy) > 0
            xy, resp, size, desc = xy[inside], resp[inside], size[inside], desc[inside]
        order = np.lexsort((xy[:, 0], xy[:, 1], -resp))[: self.n_features]
        return xy[order], resp[order], size[order], np.ascontiguousarray(desc[order], dtype=dtype)


def orb(n_features: int = 300) -> Detector:
    """ORB, 256-bit binary descriptors (32 bytes), Hamming distance."""
    # ORB spreads nfeatures over its pyramid levels, so ORB(f) is not the f strongest:
    # ask for CANDIDATE_FACTOR * f candidates and cut by response
    return OpenCVDetector(
        "orb",
        lambda: cv2.ORB.create(nfeatures=CANDIDATE_FACTOR * n_features),
        binary=True,
        descriptor_width=32,
        n_features=n_features,
    )


def sift(n_features: int = 300) -> Detector:
    """SIFT, 128-D float descriptors, L2 distance (the float stand-in for SURF).

    Examples
    --------
    >>> img = (np.random.default_rng(0).random((120, 160)) * 255).astype(np.uint8)
    >>> xy, response, size, desc = sift(10).detect(img)
    >>> len(xy), desc.dtype, desc.shape[1]
    (10, dtype('float32'), 128)
    """
    return OpenCVDetector(
        "sift",
        lambda: cv2.SIFT.create(nfeatures=n_features),
        binary=False,
        descriptor_width=128,
        n_features=n_features,
        # OpenCV's SIFT keeps its f best before it applies a mask: with a mask, keep every
        # keypoint, and the cut after the mask takes the f strongest inside it
        masked_factory=cv2.SIFT.create,
    )


def akaze(n_features: int = 300) -> Detector:
    """AKAZE, 486-bit binary MLDB descriptors (61 bytes), Hamming distance.

    Registered only where the OpenCV build has AKAZE in its main module (OpenCV 5 has not).
    """
    create: Callable[[], cv2.Feature2D] = getattr(cv2, "AKAZE_create")  # noqa: B009
    return OpenCVDetector(
        "akaze",
        create,
        binary=True,
        descriptor_width=61,
        n_features=n_features,
    )


def make_detector(config: FeatureConfig) -> Detector:
    """Instantiate the detector of ``config``.

    Examples
    --------
    >>> det = make_detector(FeatureConfig("sift", 50))
    >>> det.name, det.binary, det.descriptor_width
    ('sift', False, 128)
    """
    return DETECTORS.get(config.detector)(n_features=config.n_features)


def mask_at(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``mask`` at the pixel of each keypoint (x, y): its coordinates rounded, clipped inside.

    OpenCV puts pixel i's centre at coordinate i, so pixel i holds [i - 0.5, i + 0.5).

    Examples
    --------
    >>> m = np.array([[0, 1, 2]], np.uint8)
    >>> mask_at(m, np.array([[0.49, 0.0], [0.5, 0.0], [2.4, 0.0], [7.0, -3.0]])).tolist()
    [0, 1, 2, 2]
    """
    h, w = mask.shape[:2]
    px = np.clip(np.floor(xy[:, 0] + 0.5).astype(np.int64), 0, w - 1)
    py = np.clip(np.floor(xy[:, 1] + 0.5).astype(np.int64), 0, h - 1)
    return mask[py, px]


def pole_rows(height: int, fraction: float = POLE_FRACTION) -> int:
    """Rows at the top, and as many at the bottom, of a panorama where no keypoint is kept.

    Examples
    --------
    >>> pole_rows(320), pole_rows(160), pole_rows(320, 0.0)
    (40, 20, 0)
    """
    if not 0.0 <= fraction < 0.5:
        raise InputError(None, f"pole fraction must be in [0, 0.5), got {fraction}")
    return int(np.floor(fraction * height + 0.5))


def detect_equirect(
    detector: Detector,
    grey: np.ndarray,
    *,
    band: int = SEAM_BAND,
    pole_fraction: float = POLE_FRACTION,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``detector.detect`` on an equirectangular panorama: the seam wrapped, the poles left out.

    The (H, W) image is padded circularly with ``band`` columns of its other end on each side
    (at most W), so a keypoint near the seam is detected and described with its whole
    neighbourhood. Only keypoints whose pixel (coordinates rounded) lies in one of the W
    original columns and outside the :func:`pole_rows` at the top and the bottom are kept, and
    their x is shifted back: every place on the circle belongs to exactly one copy, so a
    feature on the seam is found once, at x in [-0.5, W - 0.5). Detectors that take a mask
    (``accepts_mask``) spend their whole ``n_features`` budget inside the kept region;
    others detect on the padded image and are filtered afterwards.

    Parameters
    ----------
    detector : Detector
    grey : (H, W) uint8
    band : int
        Columns wrapped round on each side (:data:`SEAM_BAND`).
    pole_fraction : float
        Share of the rows dropped at the top and at the bottom (:data:`POLE_FRACTION`).

    Returns
    -------
    keypoints, responses, sizes, descriptors
        As ``detector.detect``, strongest first.

    Examples
    --------
    A bright block whose left edge lies on the seam (columns W - 1 and 0 meet there): its two
    left corners are found once each, at x = 0, where the image as it is finds nothing.

    >>> import cv2
    >>> img = np.full((160, 320), 60, np.uint8)
    >>> img[80:120, 160:200] = 220
    >>> img = np.roll(cv2.GaussianBlur(img, (5, 5), 1.0), -161, axis=1)  # left edge at x = 0
    >>> def seam(xy):  # keypoints within 4 pixels of the seam, sorted by row
    ...     return sorted(map(tuple, xy[(xy[:, 0] < 4) | (xy[:, 0] > 316)].tolist()))
    >>> seam(detect_equirect(orb(50), img)[0]), seam(orb(50).detect(img)[0])
    ([(0.0, 81.0), (0.0, 118.0)], [])
    >>> xy = detect_equirect(orb(300), img)[0]
    >>> bool(np.all((xy[:, 1] >= 20) & (xy[:, 1] < 140)))  # 20 pole rows dropped at each end
    True
    """
    if band < 0:
        raise InputError(None, f"the seam band must be >= 0 columns, got {band}")
    h, w = grey.shape[:2]
    b = min(int(band), w)
    top = pole_rows(h, pole_fraction)
    padded = np.ascontiguousarray(grey[:, np.arange(-b, w + b) % w])
    keep = np.zeros(padded.shape[:2], np.uint8)
    keep[top : h - top, b : b + w] = 255
    if getattr(detector, "accepts_mask", False):
        detect_masked: Callable[..., tuple[np.ndarray, ...]] = detector.detect
        xy, resp, size, desc = detect_masked(padded, mask=keep)
    else:
        xy, resp, size, desc = detector.detect(padded)
    inside = mask_at(keep, xy) > 0 if len(xy) else np.zeros(0, bool)
    xy = xy[inside].copy()
    xy[:, 0] -= b
    return xy, resp[inside], size[inside], desc[inside]


def detect_frame(
    detector: Detector, grey: np.ndarray, projection: str = "perspective"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The keypoints of one grey image in ``projection`` (:data:`PROJECTIONS`).

    Examples
    --------
    >>> img = (np.random.default_rng(0).random((160, 320)) * 255).astype(np.uint8)
    >>> flat, pano = detect_frame(orb(50), img), detect_frame(orb(50), img, "equirect")
    >>> len(flat[0]), len(pano[0]), bool(pano[0][:, 1].min() >= 20)
    (50, 50, True)
    """
    if projection == "equirect":
        return detect_equirect(detector, grey)
    if projection != "perspective":
        raise InputError(
            None, f"projection must be 'perspective' or 'equirect', got {projection!r}"
        )
    return detector.detect(grey)


def to_grey(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grey image from a BGR, BGRA or grey array.

    Examples
    --------
    >>> red = np.zeros((2, 3, 3), np.uint8); red[..., 2] = 255
    >>> to_grey(red).tolist()  # OpenCV's luma of pure red: 0.299 x 255
    [[76, 76, 76], [76, 76, 76]]
    """
    if image.ndim == 2:
        return image if image.dtype == np.uint8 else cv2.convertScaleAbs(image)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise InputError(None, f"an image must be (H, W) or (H, W, 3), got shape {image.shape}")


def hsv_histogram(image: np.ndarray, bins: tuple[int, int, int] = COLOUR_BINS) -> np.ndarray:
    """(prod(bins),) float32 joint HSV histogram of ``image`` (BGR or grey), summing to 1.

    Hue covers OpenCV's 0-180, saturation and value 0-256, each cut into equal bins. A grey
    image has no hue or saturation: all its mass falls in the value bins of hue 0.

    Examples
    --------
    >>> red = np.zeros((4, 4, 3), np.uint8); red[...] = (0, 0, 255)
    >>> h = hsv_histogram(red, (6, 2, 2))
    >>> h.shape, float(h.sum()), int(np.argmax(h))  # hue bin 0, high saturation and value
    ((24,), 1.0, 3)
    """
    if len(bins) != 3 or any(not isinstance(b, (int, np.integer)) or b < 1 for b in bins):
        raise InputError(None, f"histogram bins must be three positive integers, got {bins}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        bgr = cv2.cvtColor(to_grey(image.reshape(image.shape[:2])), cv2.COLOR_GRAY2BGR)
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        bgr = image[..., :3] if image.dtype == np.uint8 else cv2.convertScaleAbs(image[..., :3])
    else:
        raise InputError(None, f"an image must be (H, W) or (H, W, 3), got shape {image.shape}")
    hsv = cv2.cvtColor(np.ascontiguousarray(bgr), cv2.COLOR_BGR2HSV)
    hist = cv2.calcHist([hsv], [0, 1, 2], None, list(bins), [0, 180, 0, 256, 0, 256]).ravel()
    total = float(hist.sum())
    return (hist / total if total > 0 else hist).astype(np.float32)


def extract_image(
    image: np.ndarray, config: FeatureConfig = FeatureConfig(), *, histogram: bool = True
) -> FeatureSet:
    """Features of one image (a one-frame :class:`FeatureSet`).

    ``histogram=False`` leaves out the colour histogram (``histograms`` is None), which
    localization does not use (0.7 ms of a 320 x 240 frame).

    Examples
    --------
    >>> import numpy as np
    >>> img = (np.random.default_rng(0).random((120, 160)) * 255).astype(np.uint8)
    >>> fs = extract_image(img)
    >>> fs.descriptors.dtype, fs.descriptors.shape[1], len(fs)
    (dtype('uint8'), 32, 1)
    >>> extract_image(img, histogram=False).histograms is None
    True
    """
    det = make_detector(config)
    _check_size(image)
    hist = hsv_histogram(image)[None] if histogram else None
    found = detect_frame(det, to_grey(image), config.projection)
    return _stack([found], det.binary, det.descriptor_width, hist)


def _stack(
    results: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
    binary: bool,
    width: int,
    histograms: np.ndarray | None = None,
) -> FeatureSet:
    counts = np.array([len(r[1]) for r in results], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    dtype = np.uint8 if binary else np.float32
    if results:
        kps = np.concatenate([r[0] for r in results]).astype(np.float32).reshape(-1, 2)
        resp = np.concatenate([r[1] for r in results]).astype(np.float32)
        sizes: np.ndarray = np.concatenate([r[2] for r in results]).astype(np.float32)
        desc = np.concatenate([r[3] for r in results]).astype(dtype).reshape(-1, width)
    else:
        kps, resp, sizes = np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros(0)
        desc = np.zeros((0, width), dtype)
    return FeatureSet(
        keypoints=kps,
        responses=resp,
        descriptors=desc,
        offsets=offsets,
        binary=binary,
        sizes=sizes.astype(np.float32),
        histograms=histograms,
    )


def concatenate(parts: list[FeatureSet]) -> FeatureSet:
    """Join feature sets of consecutive frame ranges into one.

    Examples
    --------
    >>> img = (np.random.default_rng(0).random((120, 160)) * 255).astype(np.uint8)
    >>> a = extract_image(img, FeatureConfig(n_features=10))
    >>> b = extract_image(img[::-1].copy(), FeatureConfig(n_features=20))
    >>> both = concatenate([a, b])
    >>> len(both), both.offsets.tolist(), both.descriptors.shape
    (2, [0, 10, 30], (30, 32))
    """
    if not parts:
        raise InputError(None, "no feature sets to concatenate")
    offsets = [np.zeros(1, np.int64)]
    base = 0
    for p in parts:
        offsets.append(p.offsets[1:] + base)
        base += int(p.offsets[-1])
    return FeatureSet(
        keypoints=np.concatenate([p.keypoints for p in parts]),
        responses=np.concatenate([p.responses for p in parts]),
        descriptors=np.concatenate([p.descriptors for p in parts]),
        offsets=np.concatenate(offsets),
        binary=parts[0].binary,
        sizes=np.concatenate(
            [p.sizes if p.sizes is not None else np.zeros(len(p.responses)) for p in parts]
        ).astype(np.float32),
        histograms=(
            np.concatenate([p.histograms for p in parts])
            if all(p.histograms is not None for p in parts)
            else None
        ),
        image_sizes=(
            np.concatenate([p.image_sizes for p in parts])
            if all(p.image_sizes is not None for p in parts)
            else None
        ),
    )


def _chunk_key(seq: Sequence, config: FeatureConfig, start: int, stop: int) -> str:
    """Hash of detector config, OpenCV version and the chunk's frames.

    Each image file counts by resolved path (as bytes: any name works), size, modification
    time, device and inode; a video by the same and the frame range. The frame count is
    part of the key.
    """
    h = hashlib.sha256()
    settings = asdict(config)
    if config.projection == "perspective":  # the keys of perspective features stay as they were
        del settings["projection"]
    h.update(json.dumps([CACHE_VERSION, cv2.__version__, settings, stop - start]).encode())
    files = [seq.video_path] if seq.video_path is not None else seq.image_paths[start:stop]
    for p in files:
        try:
            st = p.stat()
            real = os.fsencode(p.resolve())
        except OSError:
            raise InputError(p, "image file is missing") from None
        h.update(real + f"|{st.st_size}|{st.st_mtime_ns}|{st.st_dev}|{st.st_ino}\n".encode())
    if seq.video_path is not None:
        h.update(f"{start}:{stop}".encode())
    return h.hexdigest()[:32]


def _check_size(image: np.ndarray, where: Path | None = None, frame: str = "") -> None:
    """Refuse an image too small for the detectors (InputError naming the file and frame)."""
    h, w = image.shape[:2]
    if min(h, w) < MIN_IMAGE_SIDE:
        raise InputError(
            where,
            f"{frame}image is {w} x {h} pixels; features need at least "
            f"{MIN_IMAGE_SIDE} x {MIN_IMAGE_SIDE}",
        )


@dataclass(frozen=True)
class FrameRange:
    """Where frames ``start .. stop - 1`` of a sequence are read from: what a worker gets.

    Attributes
    ----------
    image_paths : tuple of Path
        The range's image files (empty for a video).
    start, stop : int
        The range in the sequence (for messages and video seeks).
    video_path : Path or None
        The sequence's video, read from ``start``.
    n_frames : int
        Frames of the whole video (0 for image files).
    """

    image_paths: tuple[Path, ...]
    start: int
    stop: int
    video_path: Path | None = None
    n_frames: int = 0

    @classmethod
    def of(cls, seq: Sequence, start: int, stop: int) -> FrameRange:
        """Frames ``start .. stop - 1`` of ``seq``.

        Examples
        --------
        >>> seq = Sequence(("a", "b", "c"), tuple(Path(f"{n}.png") for n in "abc"), np.arange(3.0))
        >>> FrameRange.of(seq, 1, 3).image_paths
        (PosixPath('b.png'), PosixPath('c.png'))
        """
        if seq.video_path is not None:
            return cls((), start, stop, Path(seq.video_path), len(seq))
        return cls(tuple(seq.image_paths[start:stop]), start, stop)

    def images(self) -> list[np.ndarray]:
        """The range's images, decoded, each checked to be large enough for features."""
        if self.video_path is not None:
            frames = VideoFrames(self.video_path, self.n_frames).iter_range(self.start, self.stop)
        else:
            frames = ImageFiles(self.image_paths).iter_range(0, len(self.image_paths))
        images = list(frames)
        for j, img in enumerate(images):
            if self.video_path is not None:
                _check_size(img, self.video_path, f"frame {self.start + j}: ")
            else:
                _check_size(img, self.image_paths[j])
        return images


def extract_range(
    frames: FrameRange,
    config: FeatureConfig,
    *,
    detectors: list[Detector] | None = None,
    pool: ThreadPoolExecutor | None = None,
) -> FeatureSet:
    """Features of one range of frames (one chunk of :func:`extract_features`).

    The images are read here, from ``frames``' files: a worker of a distributed build reads
    them itself. ``detectors`` (one per thread of ``pool``) share the work of the range
    out; without them one detector runs them in turn. Same result either way.

    Examples
    --------
    >>> import tempfile, cv2
    >>> d = Path(tempfile.mkdtemp())
    >>> img = (np.random.default_rng(0).random((120, 160)) * 255).astype(np.uint8)
    >>> _ = cv2.imwrite(str(d / "0.png"), img)
    >>> fs = extract_range(FrameRange((d / "0.png",), 0, 1), FeatureConfig(n_features=50))
    >>> len(fs), fs.descriptors.shape, fs.image_sizes.tolist()
    (1, (50, 32), [[160, 120]])
    """
    if detectors is None:
        detectors = [make_detector(config)]
    det0 = detectors[0]
    images = frames.images()
    greys = [to_grey(img) for img in images]
    # the colour histograms of the map's communities, while the images are decoded
    hists = np.array([hsv_histogram(img) for img in images], np.float32)
    sizes = np.array([(img.shape[1], img.shape[0]) for img in images], np.int64)
    del images
    if pool is not None and len(detectors) > 1:
        results = _run_slotted(pool, detectors, greys, config.projection)
    else:
        results = [detect_frame(det0, g, config.projection) for g in greys]
    part = _stack(results, det0.binary, det0.descriptor_width, hists)
    return _with_sizes(part, sizes.reshape(-1, 2))


def _extract_task(frames: FrameRange, config: FeatureConfig) -> FeatureSet:
    """:func:`extract_range` with a detector of its own (a task of a distributed build)."""
    # the cluster's parallelism is its tasks: OpenCV's own threads in every worker only
    # compete with the other workers (measured 1.3x slower); the features do not change
    cv2.setNumThreads(1)
    return extract_range(frames, config)


def extract_features(
    seq: Sequence,
    config: FeatureConfig = FeatureConfig(),
    *,
    cache_dir: Path | None = None,
    workers: int | None = None,
    quiet: bool = False,
    engine: Engine | None = None,
) -> FeatureSet:
    """Features of every frame of ``seq``, in frame order.

    Parameters
    ----------
    seq : Sequence
    config : FeatureConfig
    cache_dir : Path or None
        Folder for cached chunks (:func:`default_cache_dir` is a good choice); None: no cache.
    workers : int or None
        Threads (default: CPU count).
    quiet : bool
        No progress bar.
    engine : Engine or None
        A distributed engine (:class:`topomap.engine.DaskEngine`) extracts the chunks the
        cache does not hold on its workers, one task per chunk of frames; the workers read
        the images from their paths. None (or a local engine): threads of this process.

    Returns
    -------
    FeatureSet
        Same result whatever ``workers`` or ``engine`` and whether it came from the cache.

    Examples
    --------
    >>> import tempfile
    >>> from topomap.io.sequences import read_sequence
    >>> from topomap.sim import simulate
    >>> d = Path(tempfile.mkdtemp())
    >>> seq = read_sequence(simulate(d / "w", frames=4, width=160, height=120, quiet=True))
    >>> config = FeatureConfig(n_features=100)
    >>> fs = extract_features(seq, config, cache_dir=d / "cache", quiet=True)
    >>> len(fs), int(fs.offsets[1]), fs.histograms.shape, fs.image_sizes[0].tolist()
    (4, 100, (4, 192), [160, 120])
    >>> len(list((d / "cache" / "features").iterdir()))  # one chunk of up to 128 frames
    1
    >>> again = extract_features(seq, config, cache_dir=d / "cache", quiet=True)  # cached
    >>> bool((again.descriptors == fs.descriptors).all())
    True
    """
    det0 = make_detector(config)
    n = len(seq)
    workers = workers or os.cpu_count() or 1
    if n == 0:
        return _stack([], det0.binary, det0.descriptor_width)
    chunks = [(s, min(s + _CHUNK, n)) for s in range(0, n, _CHUNK)]
    cache = _Cache(Path(cache_dir), det0) if cache_dir is not None else None
    if engine is not None and engine.distributed:
        return _extract_on(engine, seq, config, chunks, cache, quiet)
    # per-thread detectors: OpenCV Feature2D objects are not safe to share across threads
    detectors = [make_detector(config) for _ in range(workers)]
    parts: list[FeatureSet] = []
    bar = progress(chunks, desc=f"features ({config.detector})", total=len(chunks), quiet=quiet)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for start, stop in bar:
            key = None
            if cache is not None and cache.enabled:
                key = _chunk_key(seq, config, start, stop)
                cached = cache.load(key, stop - start)
                if cached is not None:
                    parts.append(cached)
                    continue
            part = extract_range(
                FrameRange.of(seq, start, stop),
                config,
                detectors=detectors,
                pool=pool if workers > 1 else None,
            )
            if cache is not None and key is not None:
                cache.save(key, part)
            parts.append(part)
    return concatenate(parts)


def _extract_on(
    engine: Engine,
    seq: Sequence,
    config: FeatureConfig,
    chunks: list[tuple[int, int]],
    cache: _Cache | None,
    quiet: bool,
) -> FeatureSet:
    """:func:`extract_features` with the uncached chunks extracted by ``engine``'s workers."""
    parts: list[FeatureSet | None] = [None] * len(chunks)
    keys: list[str | None] = [None] * len(chunks)
    for i, (start, stop) in enumerate(chunks):
        if cache is not None and cache.enabled:
            key = keys[i] = _chunk_key(seq, config, start, stop)
            parts[i] = cache.load(key, stop - start)
    todo = [i for i, p in enumerate(parts) if p is None]
    where = seq.absolute()  # workers may run in another folder
    done = engine.map(
        _extract_task,
        [FrameRange.of(where, *chunks[i]) for i in todo],
        shared={"config": config},
        desc=f"features ({config.detector})",
        quiet=quiet,
    )
    for i, part in zip(todo, done, strict=True):
        saved = keys[i]
        if cache is not None and saved is not None:
            cache.save(saved, part)
        parts[i] = part
    return concatenate([p for p in parts if p is not None])


def _with_sizes(fs: FeatureSet, sizes: np.ndarray) -> FeatureSet:
    from dataclasses import replace

    return replace(fs, image_sizes=sizes)


class _Cache:
    """The chunk files under ``root/features``; warns once and turns itself off on errors."""

    def __init__(self, root: Path, detector: Detector) -> None:
        self.folder = root / "features"
        self.detector = detector
        self.enabled = True

    def _off(self, exc: BaseException) -> None:
        self.enabled = False
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        warnings.warn(
            f"feature cache {self.folder}: {reason}; continuing without the cache",
            TopomapWarning,
            stacklevel=3,
        )

    def load(self, key: str, n_frames: int) -> FeatureSet | None:
        path = self.folder / f"{key}.bundle"
        try:
            if not path.is_file():
                return None
        except OSError as exc:  # e.g. a name too long, a folder that cannot be searched
            self._off(exc)
            return None
        try:
            fs = load_feature_chunk(
                path,
                key,
                n_frames,
                self.detector.binary,
                self.detector.descriptor_width,
                CACHE_VERSION,
            )
        except (InputError, OSError, ValueError, KeyError, TypeError, MemoryError) as exc:
            # a damaged, stale or misplaced entry is recomputed (and rewritten), never trusted
            reason = exc.problem if isinstance(exc, InputError) else exc
            warnings.warn(
                f"feature cache entry {path} is not valid ({reason}); recomputing it",
                TopomapWarning,
                stacklevel=3,
            )
            return None
        return fs

    def save(self, key: str, fs: FeatureSet) -> None:
        if not self.enabled:
            return
        try:
            save_feature_chunk(self.folder / f"{key}.bundle", fs, key, CACHE_VERSION)
        except (InputError, OSError) as exc:
            self._off(exc)


def _run_slotted(
    pool: ThreadPoolExecutor,
    detectors: list[Detector],
    greys: list[np.ndarray],
    projection: str = "perspective",
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Detect on ``greys`` with one task per detector, each handling every w-th image."""
    w = len(detectors)

    def run(slot: int) -> list[tuple[int, tuple]]:
        det = detectors[slot]
        return [(j, detect_frame(det, greys[j], projection)) for j in range(slot, len(greys), w)]

    out: list = [None] * len(greys)
    for fut in [pool.submit(run, s) for s in range(w)]:
        for j, r in fut.result():
            out[j] = r
    return out
