"""Pose CSV files (``name,x,y,heading``, optional ``timestamp``, ``z``) and folders with them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    Frames,
    SequenceReader,
    Sidecars,
    check_increasing,
    parse_number,
    read_located,
)
from topomap.io.labels import frame_name
from topomap.io.tables import read_csv_rows
from topomap.types import Sequence

_CSV_COLUMNS = ("name", "timestamp", "x", "y", "z", "heading")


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
    rows = read_csv_rows(path, what="pose file", comments=True)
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
            values[r, k] = parse_number(row[col[c]], path, f"line {ln}: {c}")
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


def poses_by_name(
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
        check_increasing(
            timestamps,
            table.path,
            lambda i: f"line {table.lines[order[i]]} (frame {names[i]!r})",
            order="frame (image name)",
        )
    headings = None if table.headings is None else table.headings[order]
    return timestamps, table.positions[order], headings


def read_csv_sequence(
    path: Path,
    poses: Path | None = None,
    *,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """Images plus a pose CSV (``name,x,y,heading``, optional ``timestamp``, ``z``) by name.

    ``poses`` defaults to ``poses.csv`` in the sequence folder. Every image needs a row and
    every row an image. Without a ``timestamp`` column timestamps are the frame index.
    ``sidecars``: as :func:`~topomap.io.formats.folder.read_image_folder`.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["a", "b"])
    >>> _ = (d / "poses.csv").write_text("name,x,y,heading\\nb.png,1,1,0\\na.png,0,0,0\\n")
    >>> read_csv_sequence(d).positions[:, 0].tolist()
    [0.0, 1.0]
    """

    def frames_of(root: Path, image_dir: Path, paths: list[Path]) -> Frames:
        pose_file = Path(poses) if poses is not None else root / "poses.csv"
        return Frames(paths, *poses_by_name(read_pose_csv(pose_file), paths))

    return read_located(path, frames_of, sidecars)


#: ``fmt="csv"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_csv_sequence(p, o.poses, sidecars=o.sidecars()),
    "folder",
    takes_poses=True,
    description="images with poses.csv (name, timestamp, x, y, z, heading)",
)
