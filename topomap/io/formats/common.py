"""What every sequence reader shares: image lists, sidecars, number parsing, the reader type.

A reader (:class:`SequenceReader`) turns a path and :class:`ReadOptions` into a
:class:`~topomap.types.Sequence`; :func:`assemble` builds that sequence from the frames a
format found (image paths, times, poses), with the sidecars of the sequence folder.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, overload

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.images import cv_path, imdecode
from topomap.io.labels import IMAGE_SUFFIXES, frame_name, labels_for
from topomap.io.poses import associate
from topomap.io.tables import first_text_line, read_json_object, read_text_lines
from topomap.types import Sequence

# Sub-folders that hold the frames in common layouts, in order of preference: topomap, KITTI
# stereo left (this repo's sample, then the official grey / colour left), TUM, COLD.
_IMAGE_DIRS = ("images", "image_l", "image_0", "image_2", "rgb", "std_cam")


_SIDECAR_DIRS = frozenset({"masks", "depth"})


# Lossy formats would silently change class ids and depth values.
_LOSSY = frozenset({".jpg", ".jpeg", ".webp"})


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
    >>> d = write_test_images(["10", "2"])
    >>> [p.name for p in list_images(d)]
    ['2.png', '10.png']
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "image folder does not exist")
    paths = scan_images(folder)
    if not paths:
        raise InputError(folder, f"no images in the folder (looked for {suffix_list()})")
    return paths


def write_test_images(
    names: list[str],
    folder: Path | None = None,
    *,
    sub: str = "",
    suffix: str = ".png",
    shape: tuple[int, ...] = (4, 4),
) -> Path:
    """Black images ``<name><suffix>`` of ``shape`` in ``folder / sub``, for examples and tests.

    ``folder`` defaults to a new temporary folder; returns ``folder``.

    Examples
    --------
    >>> d = write_test_images(["b", "a"], sub="images")
    >>> sorted(p.name for p in (d / "images").iterdir())
    ['a.png', 'b.png']
    """
    folder = Path(tempfile.mkdtemp()) if folder is None else Path(folder)
    target = folder / sub
    target.mkdir(parents=True, exist_ok=True)
    for name in names:
        if not cv2.imwrite(str(target / f"{name}{suffix}"), np.zeros(shape, np.uint8)):
            raise InputError(target / f"{name}{suffix}", "cannot write the image")
    return folder


def suffix_list() -> str:
    return ", ".join(sorted(IMAGE_SUFFIXES))


def scan_images(folder: Path) -> list[Path]:
    with os.scandir(folder) as it:
        found = [
            Path(e.path)
            for e in it
            if not e.name.startswith(".")
            and Path(e.name).suffix.lower() in IMAGE_SUFFIXES
            and e.is_file()
        ]
    return sorted(found, key=lambda p: natural_key(p.name))


def locate_images(path: Path) -> tuple[Path, Path]:
    """(sequence folder, image folder) of a folder given by the user.

    Images directly in ``path`` win; a conventional image sub-folder name given directly
    (``.../images``) makes its parent the sequence folder; otherwise one sub-folder holding
    images (preferring the conventional names) is the image folder.
    """
    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "folder does not exist")
    if scan_images(path):
        root = path.parent if path.name in _IMAGE_DIRS else path
        return root, path
    subdirs = sorted(
        (d for d in path.iterdir() if d.is_dir() and d.name not in _SIDECAR_DIRS),
        key=lambda d: natural_key(d.name),
    )
    with_images = [d for d in subdirs if scan_images(d)]
    for name in _IMAGE_DIRS:
        if any(d.name == name for d in with_images):
            return path, path / name
    if len(with_images) == 1:
        return path, with_images[0]
    if not with_images:
        raise InputError(path, f"no images in the folder or its sub-folders ({suffix_list()})")
    listed = ", ".join(d.name for d in with_images)
    raise InputError(path, f"several image folders ({listed}): pass the one to read")


@dataclass(frozen=True)
class Sidecars:
    """The files a reader attaches beside the frames, replacing a sequence folder's own.

    Every reader of image files takes one (``sidecars=``); :func:`read_sequence
    <topomap.io.sequences.read_sequence>` builds it from its keyword arguments
    (:meth:`ReadOptions.sidecars`).

    Attributes
    ----------
    labels : Path or None
        A ``<frame name> <label>`` file instead of the folder's ``labels.txt`` (or COLD's
        ``places.lst``).
    masks, depth : Path or None
        Folders of semantic masks / depth maps named like the frames, instead of the
        folder's ``masks/`` and ``depth/``.
    validate : bool
        Check every image, mask and depth file up front (existence and a decodable header)
        instead of when it is first read.

    Examples
    --------
    >>> Sidecars(masks=Path("m")).given()
    ('masks',)
    >>> Sidecars(validate=True).given()
    ()
    """

    labels: Path | None = None
    masks: Path | None = None
    depth: Path | None = None
    validate: bool = False

    def given(self) -> tuple[str, ...]:
        """Names of the files given (``labels``, ``masks``, ``depth``), in that order."""
        return tuple(k for k in ("labels", "masks", "depth") if getattr(self, k) is not None)


#: no file given: a reader attaches what it finds in the sequence folder
NO_SIDECARS = Sidecars()


@dataclass(frozen=True)
class ReadOptions:
    """What :func:`read_sequence` passes to every reader (parameters as there)."""

    poses: Path | None = None
    labels: Path | None = None
    masks: Path | None = None
    depth: Path | None = None
    pose_format: str = "auto"
    max_time_diff: float = 0.02
    time_offset: float = 0.0
    unmatched: str = "error"
    validate: bool = False
    image_topic: str | None = None
    pose_topic: str | None = None
    pose_frame: str | None = None
    base_frame: str | None = None

    def sidecars(self) -> Sidecars:
        """``labels``, ``masks``, ``depth`` and ``validate`` as the readers take them."""
        return Sidecars(self.labels, self.masks, self.depth, self.validate)


@dataclass(frozen=True)
class SequenceReader:
    """One sequence format of :data:`READERS`.

    Attributes
    ----------
    read : callable (path, ReadOptions) -> Sequence
    source : {"file", "folder", "any"}
        What ``path`` must be (checked before ``read`` is called).
    takes_poses : bool
        Whether an explicit pose file (``ReadOptions.poses``) may be given.
    no_sidecars : str
        Non-empty: the format refuses label / mask / depth overrides, for this reason.
    description : str
        One line for ``--help`` and the docs.
    times_poses : bool
        Whether frames take their pose by time (``max_time_diff``, ``time_offset`` apply).
    """

    read: Callable[[Path, ReadOptions], Sequence]
    source: str
    takes_poses: bool
    no_sidecars: str = ""
    description: str = ""
    times_poses: bool = False


class Frames(NamedTuple):
    """The frames a format found: image paths in order, their times and poses (or None)."""

    image_paths: list[Path]
    timestamps: np.ndarray
    positions: np.ndarray | None = None
    headings: np.ndarray | None = None


def read_located(
    path: Path,
    frames_of: Callable[[Path, Path, list[Path]], Frames],
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """The sequence of the images :func:`locate_images` finds for ``path``.

    ``frames_of(root, image_dir, paths)`` orders the image paths (natural name order) and
    gives their times and poses; ``sidecars``, else those of ``root``, are attached
    (:func:`assemble`).

    Examples
    --------
    >>> d = write_test_images(["b", "a"])
    >>> s = read_located(d, lambda root, image_dir, paths: Frames(paths, np.array([5.0, 7.0])))
    >>> s.names, s.timestamps.tolist()
    (('a', 'b'), [5.0, 7.0])
    """
    root, image_dir = locate_images(path)
    frames = frames_of(root, image_dir, list_images(image_dir))
    return assemble(
        root=root,
        source=Path(path),
        image_paths=frames.image_paths,
        timestamps=frames.timestamps,
        positions=frames.positions,
        headings=frames.headings,
        sidecars=sidecars,
    )


def check_unmatched(unmatched: str) -> None:
    """Refuse an ``unmatched`` policy (frames without a pose) other than "error" or "drop".

    Examples
    --------
    >>> check_unmatched("drop")
    >>> check_unmatched("keep")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: unmatched must be 'error' or 'drop', got 'keep'
    """
    if unmatched not in ("error", "drop"):
        raise InputError(None, f"unmatched must be 'error' or 'drop', got {unmatched!r}")


def match_times(
    times: np.ndarray,
    reference: np.ndarray,
    max_time_diff: float,
    unmatched: str,
    path: Path,
    lost: Callable[[int, float, int], str],
    empty: str,
) -> tuple[np.ndarray, np.ndarray]:
    """(kept frames, their ``reference`` rows): the pose nearest in time of every frame.

    A frame with no ``reference`` time within ``max_time_diff`` is an error when
    ``unmatched == "error"``, ``lost(frame, gap in seconds, frames unmatched)`` its message
    (about ``path``); with "drop" it is left out, and ``empty`` is the message when no frame is
    left.

    Examples
    --------
    >>> keep, rows = match_times(
    ...     np.array([0.0, 5.0, 1.01]), np.array([0.0, 1.0]), 0.05, "drop", Path("poses.txt"),
    ...     lambda i, dt, n: f"frame {i} is {dt} s away", "no frame has a pose")
    >>> keep.tolist(), rows.tolist()
    ([0, 2], [0, 1])
    >>> _ = match_times(np.array([5.0]), np.array([0.0]), 0.05, "error", Path("poses.txt"),
    ...     lambda i, dt, n: f"frame {i} is {dt} s away", "no frame has a pose")
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: poses.txt: frame 0 is 5.0 s away
    """
    index, dt = associate(times, reference, max_time_diff)
    missing = np.flatnonzero(index < 0)
    if missing.size and unmatched == "error":
        i = int(missing[0])
        raise InputError(path, lost(i, float(dt[i]), int(missing.size)))
    keep = np.flatnonzero(index >= 0)
    if keep.size == 0:
        raise InputError(path, empty)
    return keep, index[keep]


def assemble(
    *,
    root: Path | None,
    source: Path,
    image_paths: list[Path],
    timestamps: np.ndarray,
    names: tuple[str, ...] | None = None,
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
    sidecars: Sidecars = NO_SIDECARS,
    label_values: tuple[str, ...] | None = None,
    depth_scale: float = 1000.0,
    video_path: Path | None = None,
    auto_depth: bool = True,
    projection: str = "perspective",
) -> Sequence:
    """Attach sidecars (``sidecars``, else found in ``root``), check, build the Sequence."""
    labels, masks, depth = sidecars.labels, sidecars.masks, sidecars.depth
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
        check_finite(positions, source, lambda i: f"frame {names[i]!r}: position")
    if headings is not None:
        check_finite(headings[:, None], source, lambda i: f"frame {names[i]!r}: heading")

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
    if sidecars.validate:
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
        classes={} if classes_file is None else read_classes(classes_file),
        video_path=video_path,
        source=str(source),
        projection=projection,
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


def read_classes(path: Path) -> dict[int, str]:
    raw = read_json_object(path, expected='a JSON object {"<id>": "<class name>"}')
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


def check_finite(values: np.ndarray, path: Path, where: Callable[[int], str]) -> None:
    bad = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad.size:
        raise InputError(path, f"{where(bad[0])} has a non-finite value {values[bad[0]].tolist()}")


def check_offset(seconds: float) -> float:
    """A clock offset (``time_offset``) as a float: it must be a finite number of seconds.

    Examples
    --------
    >>> check_offset(-0.5)
    -0.5
    >>> check_offset(float("nan"))
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: time_offset must be a finite number of seconds, got nan
    """
    value = float(seconds)
    if not np.isfinite(value):
        raise InputError(None, f"time_offset must be a finite number of seconds, got {seconds}")
    return value


def check_increasing(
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


def parse_number(text: str, path: Path, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(path, f"{what} = {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(path, f"{what} is {text.strip()}")
    return value


def planar(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack([x, y, np.zeros_like(x)], axis=1)


def data_lines(path: Path) -> list[tuple[list[str], int]]:
    """Whitespace- or comma-separated fields of every non-blank, non-``#`` line."""
    return [(line.replace(",", " ").split(), n) for line, n in read_text_lines(path, what="file")]


def numeric_rows(path: Path, width: int, what: str) -> tuple[np.ndarray, list[int]]:
    """(rows, width) floats of a text file of numbers, and each row's line number."""
    rows = data_lines(path)
    if not rows:
        raise InputError(path, f"no data lines (expected {what} per line)")
    values = np.empty((len(rows), width), dtype=np.float64)
    for r, (fields, ln) in enumerate(rows):
        if len(fields) != width:
            raise InputError(path, f"line {ln}: {len(fields)} fields, expected {what}")
        for k, text in enumerate(fields):
            values[r, k] = parse_number(text, path, f"line {ln}: value {k + 1}")
    return values, [ln for _, ln in rows]


def first_row_width(path: Path) -> int | None:
    """Field count of the first data line when it is all numbers, else None (cheap sniff)."""
    line = first_text_line(path)
    if line is None:
        return None
    fields = line.replace(",", " ").split()
    try:
        [float(f) for f in fields]
    except ValueError:
        return None
    return len(fields)
