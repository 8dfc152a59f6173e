"""Decoding frames, masks and depth maps with errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from topomap.errors import InputError

if TYPE_CHECKING:
    from topomap.types import Sequence


def imread(path: Path, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """``cv2.imread`` that raises :class:`InputError` naming ``path`` instead of returning None."""
    if not Path(path).is_file():
        raise InputError(path, "image file is missing")
    img = cv2.imread(str(path), flags)
    if img is None or img.size == 0:
        raise InputError(path, "not a readable image (corrupt or unsupported format)")
    return img


def read_frame(seq: Sequence, i: int) -> np.ndarray:
    """Frame ``i`` of ``seq`` as (H, W, 3) uint8 BGR."""
    if seq.video_path is not None:
        cap = cv2.VideoCapture(str(seq.video_path))
        try:
            cap.set(cv2.CAP_PROP_POS_FRAMES, i)
            ok, img = cap.read()
        finally:
            cap.release()
        if not ok:
            raise InputError(seq.video_path, f"cannot decode frame {i}")
        return img
    img = imread(seq.image_paths[i], cv2.IMREAD_COLOR)
    return img


def read_mask(seq: Sequence, i: int) -> np.ndarray:
    """Semantic mask ``i``: (H, W) int32 class ids."""
    if seq.mask_paths is None:
        raise InputError(seq.source or None, "this sequence has no semantic masks (masks/ folder)")
    path = seq.mask_paths[i]
    m = imread(path, cv2.IMREAD_UNCHANGED)
    if m.ndim != 2:
        raise InputError(path, f"a mask must be a single-channel image of class ids, got {m.shape}")
    return m.astype(np.int32)


def read_depth(seq: Sequence, i: int) -> np.ndarray:
    """Depth map ``i``: (H, W) float32 metres (0 = no reading)."""
    if seq.depth_paths is None:
        raise InputError(seq.source or None, "this sequence has no depth maps (depth/ folder)")
    path = seq.depth_paths[i]
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(path, f"unreadable depth array ({exc})") from None
        if d.ndim != 2:
            raise InputError(path, f"depth must be 2-D, got shape {d.shape}")
        return d.astype(np.float32)
    d = imread(path, cv2.IMREAD_UNCHANGED)
    if d.ndim != 2:
        raise InputError(path, f"a depth PNG must be single-channel, got {d.shape}")
    return d.astype(np.float32) / np.float32(seq.depth_scale)
