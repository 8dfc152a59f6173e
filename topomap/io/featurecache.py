"""The feature cache's files: one array bundle per chunk of frames (no pickle).

:func:`topomap.features.extract_features` keys a chunk by its frames and settings; a file
that is damaged, or holds another chunk, is refused here with an :class:`InputError`, and the
features are computed again.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.bundle import load_bundle, save_bundle
from topomap.types import FeatureSet

__all__ = ["default_cache_dir", "load_feature_chunk", "save_feature_chunk"]


def default_cache_dir() -> Path:
    """``$TOPOMAP_CACHE`` or ``$XDG_CACHE_HOME/topomap`` (``~/.cache/topomap``): the cache of
    features and of frames decoded from ROS bags."""
    if os.environ.get("TOPOMAP_CACHE"):
        return Path(os.environ["TOPOMAP_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "topomap"


def save_feature_chunk(path: Path, fs: FeatureSet, key: str, version: int) -> None:
    """Write one chunk of features under its cache ``key`` (private to the user)."""
    sizes = fs.image_sizes if fs.image_sizes is not None else np.zeros((len(fs), 2), np.int64)
    save_bundle(
        path,
        kind="topomap-features",
        version=version,
        meta={"binary": fs.binary, "key": key, "frames": len(fs)},
        arrays={
            "keypoints": fs.keypoints,
            "responses": fs.responses,
            "descriptors": fs.descriptors,
            "offsets": fs.offsets,
            "sizes": fs.sizes if fs.sizes is not None else np.zeros(len(fs.responses), np.float32),
            "histograms": fs.histograms
            if fs.histograms is not None
            else np.zeros((len(fs), 0), np.float32),
            "image_sizes": np.asarray(sizes, np.int64),
        },
        private=True,
    )


def load_feature_chunk(
    path: Path, key: str, n_frames: int, binary: bool, width: int, version: int
) -> FeatureSet:
    """A cached chunk, checked to be the one asked for and consistent (else InputError).

    ``binary`` and ``width``: the descriptors the detector gives (kind and row width);
    ``version``: the cache version the caller writes.
    """
    meta, a = load_bundle(path, kind="topomap-features", version=version)
    if meta.get("key") != key:
        raise InputError(path, "it was saved under another key")
    if meta.get("frames") != n_frames:
        raise InputError(path, f"it holds {meta.get('frames')!r} frames, expected {n_frames}")
    if meta.get("binary") is not binary:
        raise InputError(path, "its descriptor kind is not the detector's")
    off, desc = a["offsets"], a["descriptors"]
    m = len(desc)
    dtype = np.uint8 if binary else np.float32
    checks = [
        (off.shape == (n_frames + 1,) and off.dtype == np.int64, "offsets"),
        (bool(off.size) and off[0] == 0 and off[-1] == m and bool(np.all(np.diff(off) >= 0)),
         "offset values"),
        (desc.ndim == 2 and desc.shape[1] == width and desc.dtype == dtype,
         "descriptors"),
        (a["keypoints"].shape == (m, 2) and a["keypoints"].dtype == np.float32, "keypoints"),
        (a["responses"].shape == (m,) and a["sizes"].shape == (m,), "responses or sizes"),
        (a["histograms"].ndim == 2 and len(a["histograms"]) == n_frames, "histograms"),
        (a["image_sizes"].shape == (n_frames, 2) and bool(np.all(a["image_sizes"] > 0)),
         "image sizes"),
    ]  # fmt: skip
    for ok, what in checks:
        if not ok:
            raise InputError(path, f"its {what} do not fit {n_frames} frames")
    return FeatureSet(
        keypoints=a["keypoints"],
        responses=a["responses"].astype(np.float32, copy=False),
        descriptors=desc,
        offsets=off,
        binary=bool(meta["binary"]),
        sizes=a["sizes"].astype(np.float32, copy=False),
        histograms=a["histograms"] if a["histograms"].shape[1] else None,
        image_sizes=a["image_sizes"],
    )
