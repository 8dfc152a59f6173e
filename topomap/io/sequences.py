"""Sequence readers: every input format of METHODS.md §0 becomes one :class:`Sequence`.

Formats (``fmt=`` of :func:`read_sequence`; one module each under :mod:`topomap.io.formats`):

``topomap``    the topomap sequence folder of ``docs/FORMATS.md`` (:func:`read_topomap_folder`)
``folder``     images sorted by name, no poses (:func:`read_image_folder`)
``cold``       images named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` (:func:`read_cold_folder`)
``cold-list``  a COLD ``places.lst`` file, poses and labels without images (:func:`read_cold_list`)
``tum``        a TUM trajectory plus images associated by time (:func:`read_tum`)
``kitti``      KITTI ``poses.txt`` (3×4 per line) plus images (:func:`read_kitti`)
``csv``        a ``name,x,y,heading`` CSV plus images matched by name (:func:`read_csv_sequence`)
``video``      a video file plus an optional pose CSV (:func:`read_video`)
``euroc``      a EuRoC / ASL folder: ``mav0/cam0/data.csv``, ground truth (:func:`read_euroc`)
``rosbag``     a ROS 1 ``.bag`` or ROS 2 bag folder: an image topic, odometry (:func:`read_rosbag`)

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

import warnings
from pathlib import Path

from topomap.errors import InputError, TopomapWarning
from topomap.io.formats.cold import (
    looks_like_cold_list,
    parse_cold_name,
    read_cold_folder,
    read_cold_list,
)
from topomap.io.formats.common import (
    ReadOptions,
    SequenceReader,
    Sidecars,
    check_offset,
    first_row_width,
    list_images,
    locate_images,
    natural_key,
)
from topomap.io.formats.csv_poses import PoseTable, read_csv_sequence, read_pose_csv
from topomap.io.formats.euroc import is_euroc, read_euroc
from topomap.io.formats.folder import read_image_folder
from topomap.io.formats.kitti import read_kitti, read_kitti_poses
from topomap.io.formats.rosbag import is_bag, read_rosbag
from topomap.io.formats.topomap_folder import read_topomap_folder
from topomap.io.formats.tum import read_tum, read_tum_trajectory, tum_candidates
from topomap.io.formats.video import VIDEO_SUFFIXES, read_video
from topomap.io.poses import (
    associate,
    heading_from_rotation,
    kitti_to_topomap,
    quaternion_to_rotation,
)
from topomap.registry import Registry
from topomap.types import Sequence

__all__ = [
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
    "read_euroc",
    "read_image_folder",
    "read_kitti",
    "read_kitti_poses",
    "read_pose_csv",
    "read_rosbag",
    "read_sequence",
    "read_topomap_folder",
    "read_tum",
    "read_tum_trajectory",
    "read_video",
]

FORMATS = (
    "topomap",
    "folder",
    "cold",
    "cold-list",
    "tum",
    "kitti",
    "csv",
    "video",
    "rosbag",
    "euroc",
)
POSE_FORMATS = ("auto", "csv", "kitti", "tum")

# name -> SequenceReader; the built-ins (the READER of each topomap.io.formats module) are
# registered by topomap.plugins
READERS: Registry[SequenceReader] = Registry("readers")


# --------------------------------------------------------------------------- dispatch


def detect_format(path: Path, *, poses: Path | None = None, pose_format: str = "auto") -> str:
    """The ``fmt`` that :func:`read_sequence` would use for ``path``; rules in this order.

    0. a ROS 1 ``.bag`` file or a ROS 2 bag folder (``metadata.yaml``) -> ``rosbag``.
    A file:
      1. a video suffix (``.mp4``, ``.avi``, …) -> ``video``;
      2. ``.lst``, or lines ``<COLD file name> <label>`` -> ``cold-list``.
    A folder:
      3. ``mav0/cam0/data.csv`` (EuRoC / ASL layout) -> ``euroc``;
      4. ``manifest.json``, or ``poses.csv`` with an ``images/`` folder -> ``topomap``;
      5. an explicit ``poses`` file -> its format (``pose_format``, or sniffed: a CSV header,
         12 numbers per line = KITTI, 8 = TUM);
      6. ``poses.txt`` of 12 numbers per line -> ``kitti``;
      7. ``groundtruth.txt``, or the one ``*.txt`` of 8 numbers per line -> ``tum``;
      8. ``poses.csv`` beside the images -> ``csv``;
      9. every image named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` -> ``cold``;
      10. images (directly or in one image sub-folder) -> ``folder``.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["t1_x0_y0_a0"])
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
    if is_bag(path):
        return "rosbag"
    if path.is_file():
        if path.suffix.lower() in VIDEO_SUFFIXES:
            return "video"
        if path.suffix.lower() == ".lst" or looks_like_cold_list(path):
            return "cold-list"
        raise InputError(
            path,
            "cannot tell the format of this file (a video, or a COLD .lst label list, is read "
            "directly; for a pose file pass the image folder and poses=this file)",
        )
    if is_euroc(path):
        return "euroc"
    root, image_dir = locate_images(path)
    if (root / "manifest.json").is_file() or (
        (root / "poses.csv").is_file() and (root / "images").is_dir()
    ):
        return "topomap"
    if poses is not None:
        return pose_format if pose_format != "auto" else _sniff_pose_format(Path(poses))
    kitti = root / "poses.txt"
    if kitti.is_file() and first_row_width(kitti) == 12:
        return "kitti"
    if (root / "groundtruth.txt").is_file() or tum_candidates(root):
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
    time_offset: float = 0.0,
    unmatched: str = "error",
    validate: bool = False,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    pose_frame: str | None = None,
    base_frame: str | None = None,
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
        Image-to-pose association by time (TUM, EuRoC, ROS bags), see :func:`read_tum`.
    time_offset : float
        Seconds added to the pose times before that association: the offset of the camera's
        clock from the odometry's. Formats that match poses to frames by name or order
        (CSV, KITTI, ...) ignore it, with a :class:`~topomap.errors.TopomapWarning` when
        it is not 0.
    validate : bool
        Check every image, mask and depth file up front (existence and a decodable header)
        instead of when it is first read.
    image_topic, pose_topic, pose_frame, base_frame : str or None
        ROS bags: the topics (and ``/tf`` frames) to read
        (:func:`~topomap.io.formats.rosbag.read_rosbag`).

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["t1_x0_y0_a0", "t2_x1_y0_a0"], suffix=".jpeg", shape=(4, 4, 3))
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
        time_offset=check_offset(time_offset),
        unmatched=unmatched,
        validate=validate,
        image_topic=image_topic,
        pose_topic=pose_topic,
        pose_frame=pose_frame,
        base_frame=base_frame,
    )
    if poses is not None and not reader.takes_poses:
        raise InputError(poses, f"fmt {fmt!r} takes no pose file (use fmt='csv', 'kitti' or 'tum')")
    if reader.no_sidecars and options.sidecars().given():
        raise InputError(path, reader.no_sidecars)
    if reader.source == "folder" and not path.is_dir():
        raise InputError(path, f"fmt {fmt!r} reads a folder, this is a file")
    if options.time_offset != 0 and not reader.times_poses:
        warnings.warn(
            f"{path}: time_offset {options.time_offset:g} s has no effect: fmt {fmt!r} does not "
            "match poses to frames by time",
            TopomapWarning,
            stacklevel=2,
        )
    return reader.read(path, options)


def _sniff_pose_format(path: Path) -> str:
    if not path.is_file():
        raise InputError(path, "pose file does not exist")
    width = first_row_width(path)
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
