"""Helpers shared by the built-in signatures: features, masks and depth read once per call.

Everything read from a :class:`~topomap.signatures.base.FrameData` is memoised in its
``cache`` dict, so two signatures on the same frames (a fusion, a re-ranker) decode masks
and extract features once.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.spatial.distance import cdist

from topomap.errors import InputError
from topomap.features import FeatureConfig, extract_features, make_detector
from topomap.progress import progress
from topomap.signatures.base import FrameData
from topomap.types import FeatureSet

#: Class names treated as "no label" (BoSW/BoSVW exclude them, Flores §4.1).
UNLABELLED_NAMES = frozenset({"unlabelled", "unlabeled", "void", "unknown", "background"})


def frame_features(
    data: FrameData, detector: str, n_features: int, *, who: str, quiet: bool = True
) -> FeatureSet:
    """The local features of ``data``: the caller's when given, else extracted (and memoised).

    Caller-supplied features must be of the signature's kind (binary or float), otherwise
    a fitted vocabulary would be applied to descriptors it has never seen. Extracted features
    follow the sequence's camera (:attr:`~topomap.types.Sequence.projection`): panoramas are
    detected with the seam wrapped and the poles left out.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> fs = frame_features(data, "orb", 100, who="demo")
    >>> len(fs), fs.binary, fs.descriptors.shape[1]
    (6, True, 32)
    >>> frame_features(data, "orb", 100, who="demo") is fs  # extracted once per FrameData
    True
    """
    config = FeatureConfig(detector, n_features, data.sequence.projection)
    probe = extract_kind(config)
    if data.features is not None:
        fs = data.features
        if len(fs) != len(data):
            raise InputError(
                data.sequence.source or None,
                f"signature {who!r}: {len(fs)} feature frames for {len(data)} frames",
            )
        if fs.binary != probe[0] or fs.descriptors.shape[1] != probe[1]:
            kind = "binary" if fs.binary else "float"
            raise InputError(
                data.sequence.source or None,
                f"signature {who!r} is configured for {detector!r} descriptors but was given "
                f"{kind} descriptors of width {fs.descriptors.shape[1]}",
            )
        return fs
    key = ("features", detector, n_features, config.projection)
    if key not in data.cache:
        data.cache[key] = extract_features(data.sequence, config, quiet=quiet)
    return data.cache[key]


def extract_kind(config: FeatureConfig) -> tuple[bool, int]:
    """(binary, descriptor width) of a detector configuration.

    Examples
    --------
    >>> extract_kind(FeatureConfig("orb")), extract_kind(FeatureConfig("sift"))
    ((True, 32), (False, 128))
    """
    det = make_detector(config)
    return det.binary, det.descriptor_width


def _per_frame(
    data: FrameData, what: str, read: Callable[[int], np.ndarray], *, who: str, quiet: bool
) -> list[np.ndarray]:
    """``read(i)`` of every frame, once per ``data`` (``what``: the need and the cache key)."""
    data.require(what, who=who)
    if what not in data.cache:
        n = len(data.sequence)
        data.cache[what] = [read(i) for i in progress(range(n), desc=what, quiet=quiet)]
    return data.cache[what]


def frame_masks(data: FrameData, *, who: str, quiet: bool = True) -> list[np.ndarray]:
    """The (H, W) int32 semantic masks of every frame (clear error when there are none).

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> masks = frame_masks(data, who="demo")
    >>> len(masks), masks[0].shape, masks[0].dtype
    (6, (120, 160), dtype('int32'))
    """
    return _per_frame(data, "masks", data.sequence.mask, who=who, quiet=quiet)


def frame_depths(data: FrameData, *, who: str, quiet: bool = True) -> list[np.ndarray]:
    """The (H, W) float32 depth maps in metres of every frame (clear error when absent).

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> depths = frame_depths(data, who="demo")
    >>> len(depths), depths[0].dtype, bool(depths[0].max() > 1.0)
    (6, dtype('float32'), True)
    """
    return _per_frame(data, "depth", data.sequence.depth, who=who, quiet=quiet)


def image_rows(
    data: FrameData,
    encode: Callable[[np.ndarray], np.ndarray],
    width: int,
    *,
    desc: str,
    quiet: bool = True,
) -> np.ndarray:
    """(N, width) float32: ``encode`` of every frame's image, one (flattened) row each.

    Examples
    --------
    >>> from topomap.sim import example_sequence
    >>> data = FrameData(example_sequence())  # six frames of the synthetic world
    >>> image_rows(data, lambda im: im.mean(axis=(0, 1)), 3, desc="means").shape
    (6, 3)
    """
    seq = data.sequence
    out = np.empty((len(seq), width), dtype=np.float32)  # filled row by row: one copy
    for i in progress(range(len(seq)), desc=desc, total=len(seq), quiet=quiet):
        row = np.asarray(encode(seq.image(i)), dtype=np.float32).reshape(-1)
        if row.shape != (width,):
            raise InputError(
                seq.source or None, f"{desc}: frame {i} gave {row.size} values, not {width}"
            )
        out[i] = row
    return out


def check_choice(what: str, value: str, choices: tuple[str, ...]) -> None:
    """Refuse a parameter ``value`` not among ``choices`` (``what``: how the message names it).

    Examples
    --------
    >>> check_choice("metric", "l1", ("l1", "cosine"))
    >>> check_choice("metric", "l2", ("l1", "cosine"))
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: metric must be 'l1' or 'cosine', got 'l2'
    >>> check_choice("variant", "x", ("a", "b", "c"))
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: variant must be one of ('a', 'b', 'c'), got 'x'
    """
    if value not in choices:
        allowed = f"{choices[0]!r} or {choices[1]!r}" if len(choices) == 2 else f"one of {choices}"
        raise InputError(None, f"{what} must be {allowed}, got {value!r}")


def unpack_descriptors(desc: np.ndarray, binary: bool) -> np.ndarray:
    """(M, D) float32 descriptors: binary ones unpacked to 0/1 bits (M, 8 * bytes).

    Binary descriptors have no mean in Hamming space; their bit vectors do (a class mean is
    then the per-bit frequency), which is how BoSW/BoSVW treat ORB (Flores §4).

    Examples
    --------
    >>> unpack_descriptors(np.array([[1, 128]], np.uint8), True).astype(int).tolist()
    [[0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0]]
    """
    if binary:
        return np.unpackbits(np.asarray(desc, np.uint8), axis=1).astype(np.float32)
    return np.asarray(desc, np.float32)


def keypoint_classes(keypoints: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(K,) int32 class id under each keypoint (x, y), rounded and clipped into the mask.

    Examples
    --------
    >>> m = np.array([[1, 2], [3, 4]], np.int32)
    >>> keypoint_classes(np.array([[0.2, 0.1], [1.0, 1.4], [9.0, -3.0]]), m).tolist()
    [1, 4, 2]
    """
    h, w = mask.shape
    if len(keypoints) == 0:
        return np.zeros(0, np.int32)
    x = np.clip(np.rint(keypoints[:, 0]).astype(np.int64), 0, w - 1)
    y = np.clip(np.rint(keypoints[:, 1]).astype(np.int64), 0, h - 1)
    return mask[y, x].astype(np.int32)


def labelled_class_ids(classes: dict[int, str], present: np.ndarray) -> np.ndarray:
    """Sorted class ids of ``present`` without the "unlabelled" ones of the class table.

    Examples
    --------
    >>> classes = {0: "unlabelled", 1: "wall", 2: "floor", 3: "Void"}
    >>> labelled_class_ids(classes, np.array([[0, 2], [3, 1]])).tolist()
    [1, 2]
    """
    drop = {cid for cid, name in classes.items() if name.strip().lower() in UNLABELLED_NAMES}
    ids = sorted({int(c) for c in np.unique(present)} - drop)
    return np.array(ids, dtype=np.int64)


def l1_similarity(
    a: np.ndarray, b: np.ndarray, *, block: int = 256, workers: int | None = None
) -> np.ndarray:
    """(Na, Nb) negative mean absolute difference of rows (higher = more similar).

    Computed by SciPy's C ``cityblock`` distance in row blocks (a few MB of temporaries), the
    blocks in ``workers`` threads (default: the CPU count; SciPy releases the GIL). Each block
    is computed alone, so the result does not depend on ``workers``. Two threads on two cores:
    1.6-1.8x faster on 3000 x 3000 rows of 192 bins (0.50-0.63 s against 0.87-0.98 s).

    Examples
    --------
    >>> l1_similarity(np.array([[0.0, 1.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])).tolist()
    [[-0.0, -0.5]]
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise InputError(None, f"signature shapes do not match: {a.shape} vs {b.shape}")
    out = np.empty((len(a), len(b)), dtype=np.float32)
    width = max(1, a.shape[1])

    def rows(s: int) -> None:
        out[s : s + block] = -cdist(a[s : s + block], b, metric="cityblock") / width

    starts = range(0, len(a), block)
    # (os.cpu_count() costs ~40 us: half the time of a one-row call)
    n_threads = 1 if len(starts) == 1 else min(len(starts), workers or os.cpu_count() or 1)
    if n_threads > 1:
        with ThreadPoolExecutor(max_workers=n_threads) as pool:
            list(pool.map(rows, starts))
    else:
        for s in starts:
            rows(s)
    return out


def as_dense(m: np.ndarray) -> np.ndarray:
    """A dense float32 copy-free view when possible (sparse inputs are densified).

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> as_dense(sp.csr_matrix(np.eye(2)))
    array([[1., 0.],
           [0., 1.]], dtype=float32)
    """
    if hasattr(m, "toarray"):
        m = m.toarray()
    return np.asarray(m, dtype=np.float32)
