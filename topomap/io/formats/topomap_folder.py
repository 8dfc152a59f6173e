"""The topomap sequence folder of ``docs/FORMATS.md`` (what ``topomap simulate`` writes)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    SequenceReader,
    Sidecars,
    assemble,
    list_images,
    scan_images,
)
from topomap.io.formats.csv_poses import (
    poses_by_name,
    read_pose_csv,
)
from topomap.io.tables import read_json_object
from topomap.types import Sequence


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        return {}
    meta = read_json_object(path)
    if meta.get("format", "topomap-sequence") != "topomap-sequence":
        raise InputError(path, f"format is {meta['format']!r}, expected 'topomap-sequence'")
    version = meta.get("version", 1)
    if version != 1:
        raise InputError(path, f"sequence folder version {version!r}; this topomap reads 1")
    scale = meta.get("depth_scale", 1000.0)
    if (
        isinstance(scale, bool)
        or not isinstance(scale, int | float)
        or not math.isfinite(scale)
        or scale <= 0
    ):
        raise InputError(path, f"depth_scale must be a positive number, got {scale!r}")
    projection_of(path, meta)  # a bad camera record is refused here, with the file named
    return meta


def projection_of(path: Path, meta: dict) -> str:
    """The camera projection a sequence folder's manifest records (``params.camera``).

    ``topomap simulate --camera equirect`` writes ``"projection": "equirect"``; a manifest
    without it (every perspective run) means ``"perspective"``.

    Examples
    --------
    >>> projection_of(Path("m.json"), {"params": {"camera": {"projection": "equirect"}}})
    'equirect'
    >>> projection_of(Path("m.json"), {"seed": 0})
    'perspective'
    >>> projection_of(Path("m.json"), {"params": {"camera": {"projection": "fisheye"}}})
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: m.json: params.camera.projection must be ..., got 'fisheye'
    """
    params = meta.get("params", {})
    camera = params.get("camera", {}) if isinstance(params, dict) else {}
    if not isinstance(camera, dict):
        raise InputError(path, f"params.camera must be an object, got {type(camera).__name__}")
    projection = camera.get("projection", "perspective")
    if projection not in ("perspective", "equirect"):
        raise InputError(
            path,
            f"params.camera.projection must be 'perspective' or 'equirect', got {projection!r}",
        )
    return str(projection)


def topomap_root(path: Path) -> Path:
    return path.parent if path.name == "images" and scan_images(path) else path


def read_topomap_folder(
    path: Path,
    *,
    poses: Path | None = None,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """The topomap sequence folder of ``docs/FORMATS.md`` (what ``topomap simulate`` writes).

    ``images/`` is required; ``poses.csv`` (or ``poses=``, e.g. ``gt_poses.csv``), ``masks/``,
    ``depth/``, ``labels.txt``, ``classes.json`` and ``manifest.json`` (``depth_scale``) are
    optional. Poses match images by name; without a ``timestamp`` column, or without poses,
    timestamps are the frame index. ``sidecars``: as
    :func:`~topomap.io.formats.folder.read_image_folder`.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["f0", "f1"], sub="images")
    >>> _ = (d / "poses.csv").write_text("name,timestamp,x,y,heading\\nf1,1,2,0,0\\nf0,0,0,0,0\\n")
    >>> s = read_topomap_folder(d)
    >>> s.names, s.positions[:, 0].tolist(), s.timestamps.tolist()
    (('f0', 'f1'), [0.0, 2.0], [0.0, 1.0])
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(root, "sequence folder does not exist")
    meta = _read_manifest(root / "manifest.json")
    image_dir = root / "images"
    if not image_dir.is_dir():
        raise InputError(root, "a topomap sequence folder needs an images/ folder")
    paths = list_images(image_dir)
    pose_file = Path(poses) if poses is not None else root / "poses.csv"
    timestamps = np.arange(len(paths), dtype=np.float64)
    positions = headings = None
    if poses is not None or pose_file.is_file():
        timestamps, positions, headings = poses_by_name(read_pose_csv(pose_file), paths)
    return assemble(
        root=root,
        source=root,
        image_paths=paths,
        timestamps=timestamps,
        positions=positions,
        headings=headings,
        sidecars=sidecars,
        depth_scale=meta.get("depth_scale", 1000.0),
        projection=projection_of(root / "manifest.json", meta),
    )


#: ``fmt="topomap"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_topomap_folder(topomap_root(p), poses=o.poses, sidecars=o.sidecars()),
    "folder",
    takes_poses=True,
    description="topomap sequence folder (what topomap simulate writes)",
)
