"""Sequence readers: every input format of METHODS.md §0 becomes one :class:`Sequence`.

Formats (``fmt=`` of :func:`read_sequence`, one reader function each):

``topomap``    the topomap sequence folder of ``docs/FORMATS.md`` (:func:`read_topomap_folder`)
``folder``     images sorted by name, no poses (:func:`read_image_folder`)
``cold``       images named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` (:func:`read_cold_folder`)
``cold-list``  a COLD ``places.lst`` file, poses and labels without images (:func:`read_cold_list`)
``tum``        a TUM trajectory plus images associated by time (:func:`read_tum`)
``kitti``      KITTI ``poses.txt`` (3×4 per line) plus images (:func:`read_kitti`)
``csv``        a ``name,x,y,heading`` CSV plus images matched by name (:func:`read_csv_sequence`)
``video``      a video file plus an optional pose CSV (:func:`read_video`)

Conventions
-----------
* **Frame order**: images sort by name in natural order (``2 < 10``); COLD and TUM frames sort
  by time. Frame names are file names without their image extension.
* **Positions** are (x, y, z) metres with the ground plane x/y and z up, **headings** radians
  counter-clockwise from +x (seen from above). Planar sources get z = 0.
* **KITTI** camera frames are x right, y down, z forward: topomap takes x = tx, y = tz,
  z = −ty (a right-handed, z-up frame) and the heading of the camera's forward (z) axis in
  that plane, so the identity pose faces +y (heading π/2) and the car drives along +y.
* **TUM** trajectories are taken as given (a z-up world, as TUM RGB-D ground truth is); the
  heading is the yaw of the body x axis (``forward_axis="x"``), or of the z axis for camera
  optical frames (``forward_axis="z"``, the viewing direction of TUM RGB-D ground truth).
  Images get the pose nearest in time, at most ``max_time_diff`` = 0.02 s away (the TUM
  benchmark's ``associate.py`` default).
* **Sidecars** found in the sequence folder (the folder given, or the parent when an image
  sub-folder such as ``images/`` is given): ``masks/`` and ``depth/`` (same stem as the image),
  ``labels.txt`` (or COLD's ``places.lst``) and ``classes.json``.
* Images are decoded on demand (:mod:`topomap.io.images`); a missing or corrupt image raises
  :class:`~topomap.errors.InputError` when read, or up front with ``validate=True``.
* Arrays of the returned sequence are read-only: stages build new arrays, never edit these.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO, TypedDict, overload

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.images import cv_path, imdecode
from topomap.io.labels import IMAGE_SUFFIXES, frame_name, labels_for, read_label_lines
from topomap.io.poses import (
    associate,
    heading_from_rotation,
    kitti_to_topomap,
    quaternion_to_rotation,
)
from topomap.registry import Registry
from topomap.types import Sequence

__all__ = [
    "BUILTIN_READERS",
    "FORMATS",
    "POSE_FORMATS",
    "READERS",
    "VIDEO_SUFFIXES",
    "PoseTable",
    "ReadOptions",
    "SequenceReader",
    "Sidecars",
    "associate",
    "detect_format",
    "heading_from_rotation",
    "kitti_to_topomap",
    "list_images",
    "natural_key",
    "parse_cold_name",
    "quaternion_to_rotation",
    "read_cold_folder",
    "read_cold_list",
    "read_csv_sequence",
    "read_image_folder",
    "read_kitti",
    "read_kitti_poses",
    "read_pose_csv",
    "read_sequence",
    "read_topomap_folder",
    "read_tum",
    "read_tum_trajectory",
    "read_video",
]

FORMATS = ("topomap", "folder", "cold", "cold-list", "tum", "kitti", "csv", "video")
POSE_FORMATS = ("auto", "csv", "kitti", "tum")
VIDEO_SUFFIXES = frozenset(
    {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".mjpeg"}
)

_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_COLD_RE = re.compile(rf"t({_FLOAT})_x({_FLOAT})_y({_FLOAT})_a({_FLOAT})")
# Sub-folders that hold the frames in common layouts, in order of preference: topomap, KITTI
# stereo left (this repo's sample, then the official grey / colour left), TUM, COLD.
_IMAGE_DIRS = ("images", "image_l", "image_0", "image_2", "rgb", "std_cam")
_SIDECAR_DIRS = frozenset({"masks", "depth"})
# Lossy formats would silently change class ids and depth values.
_LOSSY = frozenset({".jpg", ".jpeg", ".webp"})
_CSV_COLUMNS = ("name", "timestamp", "x", "y", "z", "heading")


# --------------------------------------------------------------------------- small helpers


def natural_key(name: str) -> tuple:
    """Sort key that orders digit runs by value: ``img2`` before ``img10``.

    Examples
    --------
    >>> sorted(["f10.png", "f2.png", "f1.png"], key=natural_key)
    ['f1.png', 'f2.png', 'f10.png']
    """
    parts = re.split(r"(\d+)", name)
    # Even positions are text, odd positions digits, so element types always line up; the
    # raw name breaks ties such as "01" vs "1" deterministically.
    return (tuple(int(p) if i % 2 else p.lower() for i, p in enumerate(parts)), name)


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder`` (hidden files skipped), in natural name order.

    Raises
    ------
    InputError
        The folder does not exist or holds no image.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("10", "2"):
    ...     _ = cv2.imwrite(str(d / f"{n}.png"), np.zeros((4, 4), np.uint8))
    >>> [p.name for p in list_images(d)]
    ['2.png', '10.png']
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "image folder does not exist")
    paths = _scan_images(folder)
    if not paths:
        raise InputError(folder, f"no images in the folder (looked for {_suffix_list()})")
    return paths


def parse_cold_name(name: str) -> tuple[float, float, float, float] | None:
    """(timestamp, x, y, heading) from a COLD file name, or None when it is not one.

    Examples
    --------
    >>> parse_cold_name("t1152886489.631946_x-0.2_y1e-3_a0.000639.jpeg")
    (1152886489.631946, -0.2, 0.001, 0.000639)
    >>> parse_cold_name("000001.png") is None
    True
    """
    m = _COLD_RE.fullmatch(frame_name(name))
    if m is None:
        return None
    t, x, y, a = (float(g) for g in m.groups())
    return t, x, y, a


# --------------------------------------------------------------------------- pose files


@dataclass(frozen=True)
class PoseTable:
    """Rows of a pose CSV (:func:`read_pose_csv`), in file order.

    Attributes
    ----------
    path : Path
    lines : tuple of int, length N
        Line number of each row in the file (for error messages).
    positions : (N, 3) float64
        z = 0 when the file has no ``z`` column.
    names : tuple of str or None
        Frame names (image extension removed) when the file has a ``name`` column.
    timestamps, headings : (N,) float64 or None
        When the file has the column.
    """

    path: Path
    lines: tuple[int, ...]
    positions: np.ndarray
    names: tuple[str, ...] | None = None
    timestamps: np.ndarray | None = None
    headings: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.lines)


def read_pose_csv(path: Path, *, require_name: bool = True) -> PoseTable:
    """Read a pose CSV: a header row then one row per frame.

    Columns: ``name`` (required unless ``require_name=False``), ``x``, ``y`` (required),
    ``timestamp``, ``z``, ``heading`` (optional); metres, seconds, radians. Other columns are
    refused rather than ignored, so a misspelt ``heading`` cannot silently vanish. Blank lines
    and lines starting with ``#`` are skipped.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "poses.csv"
    >>> _ = p.write_text("name,x,y,heading\\na.png,1,2,0.5\\nb,3,4,-1e-1\\n")
    >>> t = read_pose_csv(p)
    >>> t.names, t.positions.tolist(), t.headings.tolist(), t.timestamps
    (('a', 'b'), [[1.0, 2.0, 0.0], [3.0, 4.0, 0.0]], [0.5, -0.1], None)
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "pose file does not exist")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = _csv_rows(fh)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(path, f"cannot read CSV ({exc})") from None
    if not rows:
        raise InputError(path, "empty pose file (expected a header such as 'name,x,y,heading')")
    header, header_line = rows[0]
    columns = [c.strip().lower() for c in header]
    unknown = [c for c in columns if c not in _CSV_COLUMNS]
    if unknown:
        raise InputError(
            path,
            f"line {header_line}: unknown column(s) {unknown} in the header "
            f"(accepted: {', '.join(_CSV_COLUMNS)}; the first line must be the header)",
        )
    if len(set(columns)) != len(columns):
        raise InputError(path, f"line {header_line}: a column is repeated in {columns}")
    required = ["x", "y"] + (["name"] if require_name else [])
    missing = [c for c in required if c not in columns]
    if missing:
        raise InputError(path, f"line {header_line}: header lacks column(s) {missing}")
    data = rows[1:]
    if not data:
        raise InputError(path, "header but no pose rows")
    col = {c: i for i, c in enumerate(columns)}
    numeric = [c for c in ("timestamp", "x", "y", "z", "heading") if c in col]
    values = np.empty((len(data), len(numeric)), dtype=np.float64)
    names: list[str] = []
    first_line: dict[str, int] = {}
    for r, (row, ln) in enumerate(data):
        if len(row) != len(columns):
            raise InputError(path, f"line {ln}: {len(row)} fields, the header has {len(columns)}")
        for k, c in enumerate(numeric):
            values[r, k] = _number(row[col[c]], path, f"line {ln}: {c}")
        if "name" in col:
            name = frame_name(row[col["name"]].strip())
            if not name:
                raise InputError(path, f"line {ln}: empty name")
            if name in first_line:
                raise InputError(path, f"line {ln}: frame {name!r} repeats line {first_line[name]}")
            first_line[name] = ln
            names.append(name)

    def column(c: str) -> np.ndarray | None:
        return values[:, numeric.index(c)].copy() if c in numeric else None

    z = column("z")
    x, y = column("x"), column("y")
    assert x is not None and y is not None  # required columns, checked with the header
    positions = np.stack([x, y, np.zeros(len(data)) if z is None else z], 1)
    return PoseTable(
        path=path,
        lines=tuple(ln for _, ln in data),
        positions=positions,
        names=tuple(names) if "name" in col else None,
        timestamps=column("timestamp"),
        headings=column("heading"),
    )


def read_kitti_poses(path: Path) -> np.ndarray:
    """(N, 3, 4) camera-to-world poses of a KITTI ``poses.txt`` (12 numbers per line).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "poses.txt"
    >>> _ = p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0.5 0 1 0 0 0 0 1 2\\n")
    >>> read_kitti_poses(p)[1, :, 3].tolist()
    [0.5, 0.0, 2.0]
    """
    path = Path(path)
    values, lines = _numeric_rows(path, 12, "a KITTI pose (3×4 row-major [R|t], 12 numbers)")
    poses = values.reshape(-1, 3, 4)
    # A line of 12 numbers that is not a rotation is a different file, not a KITTI pose.
    det = np.linalg.det(poses[:, :, :3])
    bad = np.flatnonzero(np.abs(det - 1.0) > 1e-2)
    if bad.size:
        raise InputError(
            path,
            f"line {lines[bad[0]]}: the 3×3 part is not a rotation (determinant "
            f"{det[bad[0]]:.4g}); expected KITTI poses [R|t] row-major",
        )
    return poses


def read_tum_trajectory(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Timestamps (N,), positions (N, 3) and quaternions (N, 4, ``qx qy qz qw``) of a TUM file.

    Lines ``timestamp tx ty tz qx qy qz qw`` (spaces or commas), ``#`` comments. Timestamps
    must be strictly increasing; quaternions are normalised.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "groundtruth.txt"
    >>> _ = p.write_text("# t tx ty tz qx qy qz qw\\n1.0 1 2 3 0 0 0 2\\n")
    >>> t, xyz, q = read_tum_trajectory(p)
    >>> t.tolist(), xyz.tolist(), q.tolist()
    ([1.0], [[1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0, 1.0]])
    """
    path = Path(path)
    values, lines = _numeric_rows(path, 8, "a TUM pose 'timestamp tx ty tz qx qy qz qw'")
    norm = np.linalg.norm(values[:, 4:], axis=1)
    bad = np.flatnonzero(norm < 1e-9)
    if bad.size:
        raise InputError(path, f"line {lines[bad[0]]}: the quaternion is zero")
    times = values[:, 0].copy()
    _check_increasing(times, path, lambda i: f"line {lines[i]}")
    return times, values[:, 1:4].copy(), values[:, 4:] / norm[:, None]


# --------------------------------------------------------------------------- readers


def read_image_folder(
    path: Path,
    *,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    validate: bool = False,
) -> Sequence:
    """A folder of images, in natural name order, without poses.

    ``path`` holds the images, or one image sub-folder (``images/``, ``image_l/``, …).
    Timestamps are the frame index. Sidecars (``masks/``, ``depth/``, ``labels.txt``,
    ``classes.json``) in the sequence folder are attached.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("b", "a"):
    ...     _ = cv2.imwrite(str(d / f"{n}.png"), np.zeros((4, 4), np.uint8))
    >>> s = read_image_folder(d)
    >>> s.names, s.timestamps.tolist(), s.positions
    (('a', 'b'), [0.0, 1.0], None)
    """
    root, image_dir = _locate_images(path)
    paths = list_images(image_dir)
    return _assemble(
        root=root,
        source=Path(path),
        image_paths=paths,
        timestamps=np.arange(len(paths), dtype=np.float64),
        labels=labels,
        masks=masks,
        depth=depth,
        validate=validate,
    )


def read_cold_folder(
    path: Path,
    *,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    validate: bool = False,
) -> Sequence:
    """Images named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` (COLD): poses from the names.

    Frames are ordered by the time in their names. Positions are (x, y, 0); labels come from
    ``labels.txt`` or COLD's ``places.lst`` in the sequence folder when present.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("t2.5_x1_y-2_a0.5", "t10_x3_y4_a-1e-1"):
    ...     _ = cv2.imwrite(str(d / f"{n}.jpeg"), np.zeros((4, 4, 3), np.uint8))
    >>> s = read_cold_folder(d)
    >>> s.timestamps.tolist(), s.positions.tolist(), s.headings.tolist()
    ([2.5, 10.0], [[1.0, -2.0, 0.0], [3.0, 4.0, 0.0]], [0.5, -0.1])
    """
    root, image_dir = _locate_images(path)
    paths = list_images(image_dir)
    parsed = []
    for p in paths:
        pose = parse_cold_name(p.name)
        if pose is None:
            raise InputError(
                p,
                "not a COLD file name t<time>_x<x>_y<y>_a<heading>.<ext> (fmt='folder' reads "
                "the folder without poses)",
            )
        parsed.append(pose)
    values = np.array(parsed, dtype=np.float64)
    order = np.argsort(values[:, 0], kind="stable")
    paths = [paths[i] for i in order]
    values = values[order]
    _check_finite(values, image_dir, lambda i: f"file {paths[i].name}")
    _check_increasing(values[:, 0], image_dir, lambda i: f"file {paths[i].name}")
    return _assemble(
        root=root,
        source=Path(path),
        image_paths=paths,
        timestamps=values[:, 0],
        positions=_planar(values[:, 1], values[:, 2]),
        headings=values[:, 3],
        labels=labels,
        masks=masks,
        depth=depth,
        validate=validate,
    )


def read_cold_list(path: Path, *, images: Path | None = None) -> Sequence:
    """A COLD label list (``places.lst``): ``<COLD file name> <LABEL>`` per line.

    Gives names, timestamps, poses (from the names) and labels in file order, enough for
    trajectory-only evaluation. ``image_paths`` point where the images would be
    (``images`` folder, default the list's folder) but need not exist: reading a frame then
    raises the "image file is missing" :class:`~topomap.errors.InputError`.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "places.lst"
    >>> _ = p.write_text("t1.0_x0.5_y0_a0.jpeg CR-A\\nt1.2_x0.6_y-1e-2_a0.1.jpeg KT-A\\n")
    >>> s = read_cold_list(p)
    >>> s.labels, s.positions[:, :2].tolist(), s.image_paths[0].name
    (('CR-A', 'KT-A'), [[0.5, 0.0], [0.6, -0.01]], 't1.0_x0.5_y0_a0.jpeg')
    """
    path = Path(path)
    # Raw names: the image file names, extension included (frame names drop it below).
    entries = read_label_lines(path, raw_names=True)
    image_dir = path.parent if images is None else Path(images)
    values = np.empty((len(entries), 4), dtype=np.float64)
    for i, (name, _, ln) in enumerate(entries):
        pose = parse_cold_name(name)
        if pose is None:
            raise InputError(
                path, f"line {ln}: {name!r} is not a COLD file name t<time>_x<x>_y<y>_a<heading>"
            )
        values[i] = pose
    _check_finite(values, path, lambda i: f"line {entries[i][2]}")
    _check_increasing(values[:, 0], path, lambda i: f"line {entries[i][2]}")
    return _assemble(
        root=None,
        source=path,
        image_paths=[image_dir / name for name, _, _ in entries],
        timestamps=values[:, 0],
        positions=_planar(values[:, 1], values[:, 2]),
        headings=values[:, 3],
        label_values=tuple(label for _, label, _ in entries),
    )


def read_topomap_folder(
    path: Path,
    *,
    poses: Path | None = None,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    validate: bool = False,
) -> Sequence:
    """The topomap sequence folder of ``docs/FORMATS.md`` (what ``topomap simulate`` writes).

    ``images/`` is required; ``poses.csv`` (or ``poses=``, e.g. ``gt_poses.csv``), ``masks/``,
    ``depth/``, ``labels.txt``, ``classes.json`` and ``manifest.json`` (``depth_scale``) are
    optional. Poses match images by name; without a ``timestamp`` column, or without poses,
    timestamps are the frame index.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / "images").mkdir()
    >>> for n in ("f0", "f1"):
    ...     _ = cv2.imwrite(str(d / "images" / f"{n}.png"), np.zeros((4, 4), np.uint8))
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
        timestamps, positions, headings = _poses_by_name(read_pose_csv(pose_file), paths)
    return _assemble(
        root=root,
        source=root,
        image_paths=paths,
        timestamps=timestamps,
        positions=positions,
        headings=headings,
        labels=labels,
        masks=masks,
        depth=depth,
        depth_scale=meta.get("depth_scale", 1000.0),
        validate=validate,
    )


def read_csv_sequence(
    path: Path,
    poses: Path | None = None,
    *,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    validate: bool = False,
) -> Sequence:
    """Images plus a pose CSV (``name,x,y,heading``, optional ``timestamp``, ``z``) by name.

    ``poses`` defaults to ``poses.csv`` in the sequence folder. Every image needs a row and
    every row an image. Without a ``timestamp`` column timestamps are the frame index.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("a", "b"):
    ...     _ = cv2.imwrite(str(d / f"{n}.png"), np.zeros((4, 4), np.uint8))
    >>> _ = (d / "poses.csv").write_text("name,x,y,heading\\nb.png,1,1,0\\na.png,0,0,0\\n")
    >>> read_csv_sequence(d).positions[:, 0].tolist()
    [0.0, 1.0]
    """
    root, image_dir = _locate_images(path)
    paths = list_images(image_dir)
    pose_file = Path(poses) if poses is not None else root / "poses.csv"
    timestamps, positions, headings = _poses_by_name(read_pose_csv(pose_file), paths)
    return _assemble(
        root=root,
        source=Path(path),
        image_paths=paths,
        timestamps=timestamps,
        positions=positions,
        headings=headings,
        labels=labels,
        masks=masks,
        depth=depth,
        validate=validate,
    )


def read_kitti(
    path: Path,
    poses: Path | None = None,
    *,
    times: Path | None = None,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    validate: bool = False,
) -> Sequence:
    """KITTI odometry: images (sorted) and ``poses.txt`` with one 3×4 pose per image.

    ``path`` is the sequence folder (images in it or in ``image_l/``, ``image_0/``,
    ``image_2/``, …) or the image folder. ``poses`` defaults to ``poses.txt`` in the sequence
    folder; ``times`` (one time per line) to its ``times.txt``, else the frame index.
    Axes: see :func:`kitti_to_topomap` (x = tx, y = tz, z = −ty).

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("000000", "000001"):
    ...     _ = cv2.imwrite(str(d / f"{n}.png"), np.zeros((4, 4), np.uint8))
    >>> _ = (d / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\\n1 0 0 0 0 1 0 0 0 0 1 5\\n")
    >>> read_kitti(d).positions.tolist()
    [[0.0, 0.0, 0.0], [0.0, 5.0, 0.0]]
    """
    root, image_dir = _locate_images(path)
    paths = list_images(image_dir)
    pose_file = Path(poses) if poses is not None else root / "poses.txt"
    if not pose_file.is_file():
        raise InputError(pose_file, "KITTI pose file does not exist")
    transforms = read_kitti_poses(pose_file)
    if len(transforms) != len(paths):
        raise InputError(
            pose_file,
            f"{len(transforms)} poses for {len(paths)} images in {image_dir} (KITTI needs one "
            "pose per image, in name order)",
        )
    positions, headings = kitti_to_topomap(transforms)
    time_file = Path(times) if times is not None else root / "times.txt"
    timestamps = np.arange(len(paths), dtype=np.float64)
    if times is not None or time_file.is_file():
        values, lines = _numeric_rows(time_file, 1, "a time in seconds")
        if len(values) != len(paths):
            raise InputError(time_file, f"{len(values)} times for {len(paths)} images")
        timestamps = values[:, 0].copy()
        _check_increasing(timestamps, time_file, lambda i: f"line {lines[i]}")
    return _assemble(
        root=root,
        source=Path(path),
        image_paths=paths,
        timestamps=timestamps,
        positions=positions,
        headings=headings,
        labels=labels,
        masks=masks,
        depth=depth,
        validate=validate,
    )


def read_tum(
    path: Path,
    trajectory: Path | None = None,
    *,
    max_time_diff: float = 0.02,
    unmatched: str = "error",
    forward_axis: str = "x",
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    depth_scale: float = 5000.0,
    validate: bool = False,
) -> Sequence:
    """A TUM trajectory (``timestamp tx ty tz qx qy qz qw``) and images associated by time.

    Image times come from ``rgb.txt`` (``timestamp filename``, relative to its folder) in the
    sequence folder when present, else from image names that are times (``1305031102.17.png``).
    Each image takes the trajectory pose nearest in time, at most ``max_time_diff`` seconds
    away (0.02 s, TUM ``associate.py``). ``trajectory`` defaults to ``groundtruth.txt``, else
    the one ``*.txt`` of the folder with 8 numbers per line.

    Parameters
    ----------
    unmatched : {"error", "drop"}
        An image with no pose close enough is an error (default), or is left out.
    forward_axis : {"x", "z"}
        Body axis whose direction is the heading: "x" for robot body frames (yaw), "z" for
        camera optical frames (TUM RGB-D ground truth is the colour camera's optical frame).
    depth, depth_scale
        A folder of depth maps named like the images, in ``depth_scale`` units per metre
        (TUM RGB-D: 5000). TUM's own ``depth/`` folder is not attached automatically: its
        maps have their own timestamps, so they do not share the images' names.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("1.00", "2.00"):
    ...     _ = cv2.imwrite(str(d / f"{n}.png"), np.zeros((4, 4), np.uint8))
    >>> _ = (d / "groundtruth.txt").write_text("0.99 1 2 0 0 0 0 1\\n2.01 3 4 0 0 0 1 0\\n")
    >>> s = read_tum(d)
    >>> s.timestamps.tolist(), s.positions[:, :2].tolist(), np.round(s.headings, 6).tolist()
    ([1.0, 2.0], [[1.0, 2.0], [3.0, 4.0]], [0.0, 3.141593])
    """
    if unmatched not in ("error", "drop"):
        raise InputError(None, f"unmatched must be 'error' or 'drop', got {unmatched!r}")
    root, image_dir = _locate_images(path)
    traj_file = Path(trajectory) if trajectory is not None else _find_tum_trajectory(root)
    ref_t, xyz, quats = read_tum_trajectory(traj_file)
    rotations = quaternion_to_rotation(quats)
    rgb_txt = root / "rgb.txt"
    if rgb_txt.is_file():
        img_t, paths, where = _read_rgb_txt(rgb_txt)
        source_of_times = rgb_txt
    else:
        img_t, paths, where = _timestamp_named_images(image_dir)
        source_of_times = image_dir
    _check_increasing(img_t, source_of_times, where)
    index, dt = associate(img_t, ref_t, max_time_diff)
    lost = np.flatnonzero(index < 0)
    if lost.size and unmatched == "error":
        i = lost[0]
        raise InputError(
            traj_file,
            f"no pose within {max_time_diff} s of image {paths[i].name} (t = {img_t[i]!r}, "
            f"nearest pose {dt[i]:.6g} s away); {lost.size} of {len(paths)} images unmatched "
            "(raise max_time_diff, or unmatched='drop' to leave them out)",
        )
    keep = np.flatnonzero(index >= 0)
    if keep.size == 0:
        raise InputError(traj_file, f"no image is within {max_time_diff} s of a pose")
    index = index[keep]
    return _assemble(
        root=root,
        source=Path(path),
        image_paths=[paths[i] for i in keep],
        timestamps=img_t[keep],
        positions=xyz[index],
        headings=heading_from_rotation(rotations[index], forward_axis),
        labels=labels,
        masks=masks,
        depth=depth,
        auto_depth=False,
        depth_scale=depth_scale,
        validate=validate,
    )


def read_video(
    path: Path,
    *,
    poses: Path | None = None,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
) -> Sequence:
    """A video file; frames are named ``frame_000000``, ``frame_000001``, ….

    The file is scanned once (``grab``, no decoding) to count frames exactly. Timestamps are
    the container's frame times (``CAP_PROP_POS_MSEC``), else index / fps, else the index.
    ``poses`` is a CSV with one row per frame: matched by ``name`` when it has that column,
    else in row order; its ``timestamp`` column, when present, replaces the video times (it
    is the robot's clock). ``masks``/``depth``/``labels`` use the frame names.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> p = Path(tempfile.mkdtemp()) / "v.avi"
    >>> w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (32, 24))
    >>> for i in range(3):
    ...     _ = w.write(np.full((24, 32, 3), 60 * i, np.uint8))
    >>> w.release()
    >>> s = read_video(p)
    >>> s.names, s.timestamps.tolist(), s.image(2).shape
    (('frame_000000', 'frame_000001', 'frame_000002'), [0.0, 0.1, 0.2], (24, 32, 3))
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "video file does not exist")
    cap = cv2.VideoCapture(cv_path(path))
    try:
        if not cap.isOpened():
            raise InputError(path, "cannot open the video (not a video, or an unsupported codec)")
        msec = []
        while cap.grab():
            msec.append(cap.get(cv2.CAP_PROP_POS_MSEC))
        fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    n = len(msec)
    if n == 0:
        raise InputError(path, "the video has no decodable frames")
    times = np.round(np.asarray(msec, dtype=np.float64) / 1000.0, 9)
    # Some backends report 0 or the next frame's time: trust the clock only if it is sane.
    if not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        ok_fps = math.isfinite(fps) and fps > 0
        times = np.arange(n, dtype=np.float64) / (fps if ok_fps else 1.0)
    names = tuple(f"frame_{i:06d}" for i in range(n))
    positions = headings = None
    if poses is not None:
        table = read_pose_csv(poses, require_name=False)
        fake_paths = [Path(nm) for nm in names]
        t: np.ndarray | None
        if table.names is not None:
            t, positions, headings = _poses_by_name(table, fake_paths)
        else:
            if len(table) != n:
                raise InputError(table.path, f"{len(table)} pose rows for {n} video frames")
            t, positions, headings = table.timestamps, table.positions, table.headings
            if t is not None:
                _check_increasing(t, table.path, lambda i: f"line {table.lines[i]}")
        if table.timestamps is not None:
            assert t is not None  # the table's own timestamps, or reordered by name
            times = t
    return _assemble(
        root=None,
        source=path,
        image_paths=[],
        names=names,
        timestamps=times,
        positions=positions,
        headings=headings,
        labels=labels,
        masks=masks,
        depth=depth,
        video_path=path,
    )


# --------------------------------------------------------------------------- dispatch


def detect_format(path: Path, *, poses: Path | None = None, pose_format: str = "auto") -> str:
    """The ``fmt`` that :func:`read_sequence` would use for ``path``; rules in this order.

    A file:
      1. a video suffix (``.mp4``, ``.avi``, …) -> ``video``;
      2. ``.lst``, or lines ``<COLD file name> <label>`` -> ``cold-list``.
    A folder:
      3. ``manifest.json``, or ``poses.csv`` with an ``images/`` folder -> ``topomap``;
      4. an explicit ``poses`` file -> its format (``pose_format``, or sniffed: a CSV header,
         12 numbers per line = KITTI, 8 = TUM);
      5. ``poses.txt`` of 12 numbers per line -> ``kitti``;
      6. ``groundtruth.txt``, or the one ``*.txt`` of 8 numbers per line -> ``tum``;
      7. ``poses.csv`` beside the images -> ``csv``;
      8. every image named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` -> ``cold``;
      9. images (directly or in one image sub-folder) -> ``folder``.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = cv2.imwrite(str(d / "t1_x0_y0_a0.png"), np.zeros((4, 4), np.uint8))
    >>> detect_format(d)
    'cold'
    >>> _ = (d / "poses.csv").write_text("name,x,y\\nt1_x0_y0_a0,0,0\\n")
    >>> detect_format(d)
    'csv'
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if pose_format not in POSE_FORMATS:
        raise InputError(None, f"pose_format must be one of {POSE_FORMATS}, got {pose_format!r}")
    if path.is_file():
        if path.suffix.lower() in VIDEO_SUFFIXES:
            return "video"
        if path.suffix.lower() == ".lst" or _looks_like_cold_list(path):
            return "cold-list"
        raise InputError(
            path,
            "cannot tell the format of this file (a video, or a COLD .lst label list, is read "
            "directly; for a pose file pass the image folder and poses=this file)",
        )
    root, image_dir = _locate_images(path)
    if (root / "manifest.json").is_file() or (
        (root / "poses.csv").is_file() and (root / "images").is_dir()
    ):
        return "topomap"
    if poses is not None:
        return pose_format if pose_format != "auto" else _sniff_pose_format(Path(poses))
    kitti = root / "poses.txt"
    if kitti.is_file() and _first_row_width(kitti) == 12:
        return "kitti"
    if (root / "groundtruth.txt").is_file() or _tum_candidates(root):
        return "tum"
    if (root / "poses.csv").is_file():
        return "csv"
    names = [p.name for p in list_images(image_dir)]
    if all(parse_cold_name(n) is not None for n in names):
        return "cold"
    return "folder"


def read_sequence(
    path: Path,
    *,
    fmt: str = "auto",
    poses: Path | None = None,
    labels: Path | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    pose_format: str = "auto",
    max_time_diff: float = 0.02,
    unmatched: str = "error",
    validate: bool = False,
) -> Sequence:
    """Read any supported sequence; ``fmt="auto"`` picks the reader by :func:`detect_format`.

    Parameters
    ----------
    path : Path
        Sequence folder, image folder, video file or COLD ``.lst`` file.
    fmt : str
        ``"auto"`` or one of :data:`FORMATS`.
    poses : Path, optional
        Pose file (CSV, KITTI or TUM, per ``pose_format``) replacing the folder's own.
    labels, masks, depth : Path, optional
        Label file and mask / depth folders replacing the sequence folder's ``labels.txt``,
        ``masks/`` and ``depth/``.
    pose_format : str
        ``"auto"`` (sniff the file) or ``"csv"``, ``"kitti"``, ``"tum"``.
    max_time_diff, unmatched
        TUM image-to-pose association, see :func:`read_tum`.
    validate : bool
        Check every image, mask and depth file up front (existence and a decodable header)
        instead of when it is first read.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("t1_x0_y0_a0", "t2_x1_y0_a0"):
    ...     _ = cv2.imwrite(str(d / f"{n}.jpeg"), np.zeros((4, 4, 3), np.uint8))
    >>> s = read_sequence(d)
    >>> len(s), s.positions[:, 0].tolist()
    (2, [0.0, 1.0])
    """
    path = Path(path)
    known = (*FORMATS, *(n for n in READERS.names() if n not in FORMATS))
    if fmt != "auto" and fmt not in READERS:
        raise InputError(None, f"fmt must be 'auto' or one of {known}, got {fmt!r}")
    if fmt == "auto":
        fmt = detect_format(path, poses=poses, pose_format=pose_format)
    elif poses is not None and pose_format not in ("auto", fmt) and fmt in POSE_FORMATS:
        raise InputError(poses, f"pose_format {pose_format!r} contradicts fmt {fmt!r}")
    if not path.exists():
        raise InputError(path, "does not exist")
    reader = READERS.get(fmt)
    options = ReadOptions(
        poses=poses,
        labels=labels,
        masks=masks,
        depth=depth,
        pose_format=pose_format,
        max_time_diff=max_time_diff,
        unmatched=unmatched,
        validate=validate,
    )
    if poses is not None and not reader.takes_poses:
        raise InputError(poses, f"fmt {fmt!r} takes no pose file (use fmt='csv', 'kitti' or 'tum')")
    if reader.no_sidecars and any(v is not None for v in (labels, masks, depth)):
        raise InputError(path, reader.no_sidecars)
    if reader.source == "folder" and not path.is_dir():
        raise InputError(path, f"fmt {fmt!r} reads a folder, this is a file")
    return reader.read(path, options)


# --------------------------------------------------------------------------- readers


class Sidecars(TypedDict):
    """Label file and mask / depth folders replacing a sequence folder's own."""

    labels: Path | None
    masks: Path | None
    depth: Path | None


@dataclass(frozen=True)
class ReadOptions:
    """What :func:`read_sequence` passes to every reader (parameters as there)."""

    poses: Path | None = None
    labels: Path | None = None
    masks: Path | None = None
    depth: Path | None = None
    pose_format: str = "auto"
    max_time_diff: float = 0.02
    unmatched: str = "error"
    validate: bool = False

    def sidecars(self) -> Sidecars:
        """``labels``, ``masks`` and ``depth`` as keyword arguments."""
        return Sidecars(labels=self.labels, masks=self.masks, depth=self.depth)


@dataclass(frozen=True)
class SequenceReader:
    """One sequence format of :data:`READERS`.

    Attributes
    ----------
    read : callable (path, ReadOptions) -> Sequence
    source : {"file", "folder"}
        What ``path`` must be (checked before ``read`` is called).
    takes_poses : bool
        Whether an explicit pose file (``ReadOptions.poses``) may be given.
    no_sidecars : str
        Non-empty: the format refuses label / mask / depth overrides, for this reason.
    description : str
        One line for ``--help`` and the docs.
    """

    read: Callable[[Path, ReadOptions], Sequence]
    source: str
    takes_poses: bool
    no_sidecars: str = ""
    description: str = ""


def _topomap_root(path: Path) -> Path:
    return path.parent if path.name == "images" and _scan_images(path) else path


# the built-in formats, registered by topomap.plugins (in FORMATS order)
BUILTIN_READERS: dict[str, SequenceReader] = {
    "topomap": SequenceReader(
        lambda p, o: read_topomap_folder(
            _topomap_root(p), poses=o.poses, validate=o.validate, **o.sidecars()
        ),
        "folder",
        takes_poses=True,
        description="topomap sequence folder (what topomap simulate writes)",
    ),
    "folder": SequenceReader(
        lambda p, o: read_image_folder(p, validate=o.validate, **o.sidecars()),
        "folder",
        takes_poses=False,
        description="a folder of images, in natural name order, no poses",
    ),
    "cold": SequenceReader(
        lambda p, o: read_cold_folder(p, validate=o.validate, **o.sidecars()),
        "folder",
        takes_poses=False,
        description="COLD images named t<time>_x<x>_y<y>_a<heading>",
    ),
    "cold-list": SequenceReader(
        lambda p, o: read_cold_list(p),
        "file",
        takes_poses=False,
        no_sidecars="a COLD list has its own labels and no images for masks/depth",
        description="a COLD .lst file: <image name> <label> per line",
    ),
    "tum": SequenceReader(
        lambda p, o: read_tum(
            p,
            o.poses,
            max_time_diff=o.max_time_diff,
            unmatched=o.unmatched,
            validate=o.validate,
            **o.sidecars(),
        ),
        "folder",
        takes_poses=True,
        description="TUM RGB-D layout (rgb.txt / groundtruth.txt, time association)",
    ),
    "kitti": SequenceReader(
        lambda p, o: read_kitti(p, o.poses, validate=o.validate, **o.sidecars()),
        "folder",
        takes_poses=True,
        description="KITTI odometry layout (poses.txt of 3x4 matrices, times.txt)",
    ),
    "csv": SequenceReader(
        lambda p, o: read_csv_sequence(p, o.poses, validate=o.validate, **o.sidecars()),
        "folder",
        takes_poses=True,
        description="images with poses.csv (name, timestamp, x, y, z, heading)",
    ),
    "video": SequenceReader(
        lambda p, o: read_video(p, poses=o.poses, **o.sidecars()),
        "file",
        takes_poses=True,
        description="a video file (every frame; poses from a pose file)",
    ),
}

# name -> SequenceReader; built-ins: topomap.plugins (BUILTIN_READERS)
READERS: Registry[SequenceReader] = Registry("readers")


# --------------------------------------------------------------------------- internals


def _suffix_list() -> str:
    return ", ".join(sorted(IMAGE_SUFFIXES))


def _scan_images(folder: Path) -> list[Path]:
    with os.scandir(folder) as it:
        found = [
            Path(e.path)
            for e in it
            if not e.name.startswith(".")
            and Path(e.name).suffix.lower() in IMAGE_SUFFIXES
            and e.is_file()
        ]
    return sorted(found, key=lambda p: natural_key(p.name))


def _locate_images(path: Path) -> tuple[Path, Path]:
    """(sequence folder, image folder) of a folder given by the user.

    Images directly in ``path`` win; a conventional image sub-folder name given directly
    (``.../images``) makes its parent the sequence folder; otherwise one sub-folder holding
    images (preferring the conventional names) is the image folder.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "folder does not exist")
    if _scan_images(path):
        root = path.parent if path.name in _IMAGE_DIRS else path
        return root, path
    subdirs = sorted(
        (d for d in path.iterdir() if d.is_dir() and d.name not in _SIDECAR_DIRS),
        key=lambda d: natural_key(d.name),
    )
    with_images = [d for d in subdirs if _scan_images(d)]
    for name in _IMAGE_DIRS:
        if any(d.name == name for d in with_images):
            return path, path / name
    if len(with_images) == 1:
        return path, with_images[0]
    if not with_images:
        raise InputError(path, f"no images in the folder or its sub-folders ({_suffix_list()})")
    listed = ", ".join(d.name for d in with_images)
    raise InputError(path, f"several image folders ({listed}): pass the one to read")


def _assemble(
    *,
    root: Path | None,
    source: Path,
    image_paths: list[Path],
    timestamps: np.ndarray,
    names: tuple[str, ...] | None = None,
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
    labels: Path | None = None,
    label_values: tuple[str, ...] | None = None,
    masks: Path | None = None,
    depth: Path | None = None,
    depth_scale: float = 1000.0,
    video_path: Path | None = None,
    validate: bool = False,
    auto_depth: bool = True,
) -> Sequence:
    """Attach sidecars (explicit paths, else found in ``root``), check, build the Sequence."""
    if names is None:
        names = tuple(frame_name(p.name) for p in image_paths)
        seen: dict[str, Path] = {}
        for name, p in zip(names, image_paths, strict=True):
            if name in seen:
                raise InputError(
                    p.parent, f"two files for frame {name!r}: {seen[name].name} and {p.name}"
                )
            seen[name] = p
    if positions is not None:
        _check_finite(positions, source, lambda i: f"frame {names[i]!r}: position")
    if headings is not None:
        _check_finite(headings[:, None], source, lambda i: f"frame {names[i]!r}: heading")

    def sidecar(given: Path | None, default: str) -> Path | None:
        if given is not None:
            return Path(given)
        if root is not None and (root / default).exists():
            return root / default
        return None

    mask_dir = sidecar(masks, "masks")
    depth_dir = sidecar(depth, "depth") if auto_depth or depth is not None else None
    label_file = sidecar(labels, "labels.txt")
    if label_file is None and labels is None:
        label_file = sidecar(None, "places.lst")
    classes_file = sidecar(None, "classes.json")
    mask_paths = None if mask_dir is None else _match_sidecar(mask_dir, names, "mask")
    depth_paths = None if depth_dir is None else _match_sidecar(depth_dir, names, "depth")
    if label_file is not None:
        label_values = labels_for(label_file, names)
    if validate:
        for group, what in ((image_paths, "image"), (mask_paths, "mask"), (depth_paths, "depth")):
            for p in group or ():
                _validate_file(p, what)

    @overload
    def frozen(a: np.ndarray) -> np.ndarray: ...
    @overload
    def frozen(a: None) -> None: ...
    def frozen(a: np.ndarray | None) -> np.ndarray | None:
        if a is None:
            return None
        a = np.array(a, dtype=np.float64)  # a private copy, so read-only cannot leak outward
        a.setflags(write=False)
        return a

    return Sequence(
        names=names,
        image_paths=tuple(image_paths),
        timestamps=frozen(timestamps),
        positions=frozen(positions),
        headings=frozen(headings),
        mask_paths=mask_paths,
        depth_paths=depth_paths,
        depth_scale=float(depth_scale),
        labels=label_values,
        classes={} if classes_file is None else _read_classes(classes_file),
        video_path=video_path,
        source=str(source),
    )


def _match_sidecar(folder: Path, names: tuple[str, ...], what: str) -> tuple[Path, ...]:
    """One ``what`` file per frame name in ``folder`` (same stem as the image)."""
    if not folder.is_dir():
        raise InputError(folder, f"{what} folder does not exist")
    suffixes = IMAGE_SUFFIXES | ({".npy"} if what == "depth" else set())
    index: dict[str, Path] = {}
    with os.scandir(folder) as it:
        for e in it:
            suffix = Path(e.name).suffix.lower()
            if e.name.startswith(".") or suffix not in suffixes:
                continue
            name = frame_name(e.name)
            if name in index:
                raise InputError(
                    folder, f"two {what} files for frame {name!r}: {index[name].name}, {e.name}"
                )
            index[name] = Path(e.path)
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(
            folder,
            f"no {what} for frame {missing[0]!r} (expected {missing[0]}.png; "
            f"{len(missing)} of {len(names)} frames lack one)",
        )
    paths = tuple(index[n] for n in names)
    lossy = [p for p in paths if p.suffix.lower() in _LOSSY]
    if lossy:
        raise InputError(
            lossy[0],
            f"{what} stored in a lossy format: compression changes the values; use PNG",
        )
    return paths


def _validate_file(path: Path, what: str) -> None:
    if not path.is_file():
        raise InputError(path, f"{what} file is missing")
    if path.suffix.lower() == ".npy":
        try:
            np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(path, f"unreadable {what} array ({exc})") from None
    # haveImageReader reads the signature only: a garbage file fails here, a truncated one
    # fails at read time. A name OpenCV cannot take is decoded whole instead.
    elif not _readable_image(path):
        raise InputError(path, f"not a readable {what} image (corrupt or unsupported format)")


def _readable_image(path: Path) -> bool:
    try:
        return cv2.haveImageReader(cv_path(path))
    except InputError:
        try:
            return imdecode(np.fromfile(path, dtype=np.uint8), cv2.IMREAD_UNCHANGED) is not None
        except (OSError, ValueError):
            return False


def _poses_by_name(
    table: PoseTable, paths: list[Path]
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(timestamps, positions, headings) of a pose table reordered to the frames ``paths``."""
    if table.names is None:
        raise InputError(table.path, "needs a 'name' column to match rows to images")
    names = [frame_name(p.name) for p in paths]
    row_of = {n: i for i, n in enumerate(table.names)}
    missing = [n for n in names if n not in row_of]
    if missing:
        raise InputError(
            table.path,
            f"no pose for frame {missing[0]!r} ({len(missing)} of {len(names)} frames lack "
            f"one; {len(table)} pose rows for {len(names)} images)",
        )
    if len(table) != len(names):
        known = set(names)
        extra = [i for i, n in enumerate(table.names) if n not in known]
        raise InputError(
            table.path,
            f"line {table.lines[extra[0]]}: frame {table.names[extra[0]]!r} has no image "
            f"({len(table)} pose rows for {len(names)} images)",
        )
    order = np.array([row_of[n] for n in names], dtype=np.int64)
    if table.timestamps is None:
        timestamps = np.arange(len(names), dtype=np.float64)
    else:
        timestamps = table.timestamps[order]
        _check_increasing(
            timestamps,
            table.path,
            lambda i: f"line {table.lines[order[i]]} (frame {names[i]!r})",
            order="frame (image name)",
        )
    headings = None if table.headings is None else table.headings[order]
    return timestamps, table.positions[order], headings


def _check_finite(values: np.ndarray, path: Path, where: Callable[[int], str]) -> None:
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad.size:
        raise InputError(path, f"{where(bad[0])} has a non-finite value {values[bad[0]].tolist()}")


def _check_increasing(
    t: np.ndarray, path: Path, where: Callable[[int], str], order: str = "file"
) -> None:
    """Timestamps must be finite and strictly increasing: name the first offending row."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(path, f"{where(bad[0])}: timestamp is {t[bad[0]]}")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = back[0] + 1
        now, before = float(t[i]), float(t[i - 1])
        if now == before:
            problem = f"timestamp {now!r} repeats that of {where(i - 1)}"
        else:
            problem = (
                f"timestamp {now!r} goes back from {before!r} of {where(i - 1)} "
                f"(timestamps must be strictly increasing in {order} order)"
            )
        raise InputError(path, f"{where(i)}: {problem}")


def _number(text: str, path: Path, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(path, f"{what} = {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(path, f"{what} is {text.strip()}")
    return value


def _planar(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack([x, y, np.zeros_like(x)], axis=1)


def _csv_rows(fh: TextIO) -> list[tuple[list[str], int]]:
    """Non-blank, non-comment CSV rows with the line number each starts on."""
    reader = csv.reader(fh)
    out = []
    start = 1
    for row in reader:
        if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
            out.append((row, start))
        start = reader.line_num + 1
    return out


def _data_lines(path: Path) -> list[tuple[list[str], int]]:
    """Whitespace- or comma-separated fields of every non-blank, non-``#`` line."""
    if not path.is_file():
        raise InputError(path, "file does not exist")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read ({exc})") from None
    out = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append((line.replace(",", " ").split(), lineno))
    return out


def _numeric_rows(path: Path, width: int, what: str) -> tuple[np.ndarray, list[int]]:
    """(rows, width) floats of a text file of numbers, and each row's line number."""
    rows = _data_lines(path)
    if not rows:
        raise InputError(path, f"no data lines (expected {what} per line)")
    values = np.empty((len(rows), width), dtype=np.float64)
    for r, (fields, ln) in enumerate(rows):
        if len(fields) != width:
            raise InputError(path, f"line {ln}: {len(fields)} fields, expected {what}")
        for k, text in enumerate(fields):
            values[r, k] = _number(text, path, f"line {ln}: value {k + 1}")
    return values, [ln for _, ln in rows]


def _first_row_width(path: Path) -> int | None:
    """Field count of the first data line when it is all numbers, else None (cheap sniff)."""
    try:
        with path.open(encoding="utf-8-sig") as fh:
            for raw in fh:
                line = raw.strip()
                if line and not line.startswith("#"):
                    fields = line.replace(",", " ").split()
                    try:
                        [float(f) for f in fields]
                    except ValueError:
                        return None
                    return len(fields)
    except (OSError, UnicodeDecodeError):
        return None
    return None


def _sniff_pose_format(path: Path) -> str:
    if not path.is_file():
        raise InputError(path, "pose file does not exist")
    width = _first_row_width(path)
    if width == 12:
        return "kitti"
    if width == 8:
        return "tum"
    if width is None and path.suffix.lower() == ".csv":
        return "csv"
    if width is None:
        with path.open(encoding="utf-8-sig", errors="replace") as fh:
            head = fh.readline()
        if "," in head:
            return "csv"
    raise InputError(
        path,
        "cannot tell the pose format (a CSV header 'name,x,y,heading', 12 numbers per line for "
        "KITTI or 8 for TUM); pass pose_format=",
    )


def _tum_candidates(folder: Path) -> list[Path]:
    return [
        p
        for p in sorted(folder.glob("*.txt"))
        if p.name not in ("calib.txt", "poses.txt") and _first_row_width(p) == 8
    ]


def _find_tum_trajectory(root: Path) -> Path:
    gt = root / "groundtruth.txt"
    if gt.is_file():
        return gt
    found = _tum_candidates(root)
    if len(found) == 1:
        return found[0]
    if not found:
        raise InputError(root, "no TUM trajectory (groundtruth.txt, 8 numbers per line)")
    names = ", ".join(p.name for p in found)
    raise InputError(root, f"several TUM trajectories ({names}): pass the one to use")


def _read_rgb_txt(path: Path) -> tuple[np.ndarray, list[Path], Callable[[int], str]]:
    rows = _data_lines(path)
    if not rows:
        raise InputError(path, "no 'timestamp filename' lines")
    times = np.empty(len(rows), dtype=np.float64)
    paths: list[Path] = []
    for r, (fields, ln) in enumerate(rows):
        if len(fields) != 2:
            raise InputError(path, f"line {ln}: expected 'timestamp filename'")
        times[r] = _number(fields[0], path, f"line {ln}: timestamp")
        p = path.parent / fields[1]
        if not p.is_file():
            raise InputError(path, f"line {ln}: image {fields[1]} does not exist")
        paths.append(p)
    return times, paths, lambda i: f"line {rows[i][1]}"


def _timestamp_named_images(folder: Path) -> tuple[np.ndarray, list[Path], Callable[[int], str]]:
    paths = list_images(folder)
    times = np.empty(len(paths), dtype=np.float64)
    for i, p in enumerate(paths):
        try:
            times[i] = float(frame_name(p.name))
        except ValueError:
            raise InputError(
                p, "no rgb.txt beside the images and this name is not a timestamp"
            ) from None
    order = np.argsort(times, kind="stable")
    paths = [paths[i] for i in order]
    return times[order], paths, lambda i: f"file {paths[i].name}"


def _read_manifest(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise InputError(path, "must be a JSON object")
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
    return meta


def _read_classes(path: Path) -> dict[int, str]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise InputError(path, 'must be a JSON object {"<id>": "<class name>"}')
    classes: dict[int, str] = {}
    for key, value in raw.items():
        try:
            cid = int(key)
        except ValueError:
            raise InputError(path, f"class id {key!r} is not an integer") from None
        if not isinstance(value, str):
            raise InputError(path, f"class {key!r}: name must be a string, got {value!r}")
        classes[cid] = value
    return classes


def _looks_like_cold_list(path: Path) -> bool:
    try:
        with path.open(encoding="utf-8-sig") as fh:
            for raw in fh:
                line = raw.strip()
                if line and not line.startswith("#"):
                    fields = line.rsplit(None, 1)
                    return len(fields) == 2 and parse_cold_name(fields[0]) is not None
    except (OSError, UnicodeDecodeError):
        return False
    return False
