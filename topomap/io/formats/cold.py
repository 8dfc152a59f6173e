"""COLD: images named ``t<time>_x<x>_y<y>_a<heading>`` and ``places.lst`` label lists."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from topomap.errors import InputError
from topomap.io.formats.common import (
    NO_SIDECARS,
    Frames,
    SequenceReader,
    Sidecars,
    assemble,
    check_finite,
    check_increasing,
    planar,
    read_located,
)
from topomap.io.labels import frame_name, read_label_lines
from topomap.io.tables import first_text_line
from topomap.types import Sequence

_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


_COLD_RE = re.compile(rf"t({_FLOAT})_x({_FLOAT})_y({_FLOAT})_a({_FLOAT})")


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


def looks_like_cold_list(path: Path) -> bool:
    line = first_text_line(path)
    if line is None:
        return False
    fields = line.rsplit(None, 1)
    return len(fields) == 2 and parse_cold_name(fields[0]) is not None


def read_cold_folder(
    path: Path,
    *,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """Images named ``t<time>_x<x>_y<y>_a<heading>.<ext>`` (COLD): poses from the names.

    Frames are ordered by the time in their names. Positions are (x, y, 0); labels come from
    ``sidecars.labels``, else ``labels.txt`` or COLD's ``places.lst`` in the sequence folder
    when present (``sidecars``: as :func:`~topomap.io.formats.folder.read_image_folder`).

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(
    ...     ["t2.5_x1_y-2_a0.5", "t10_x3_y4_a-1e-1"], suffix=".jpeg", shape=(4, 4, 3))
    >>> s = read_cold_folder(d)
    >>> s.timestamps.tolist(), s.positions.tolist(), s.headings.tolist()
    ([2.5, 10.0], [[1.0, -2.0, 0.0], [3.0, 4.0, 0.0]], [0.5, -0.1])
    """

    def frames_of(root: Path, image_dir: Path, paths: list[Path]) -> Frames:
        parsed = []
        for p in paths:
            pose = parse_cold_name(p.name)
            if pose is None:
                raise InputError(
                    p,
                    "not a COLD file name t<time>_x<x>_y<y>_a<heading>.<ext> (fmt='folder' "
                    "reads the folder without poses)",
                )
            parsed.append(pose)
        values = np.array(parsed, dtype=np.float64)
        order = np.argsort(values[:, 0], kind="stable")
        paths = [paths[i] for i in order]
        values = values[order]
        check_finite(values, image_dir, lambda i: f"file {paths[i].name}")
        check_increasing(values[:, 0], image_dir, lambda i: f"file {paths[i].name}")
        return Frames(paths, values[:, 0], planar(values[:, 1], values[:, 2]), values[:, 3])

    return read_located(path, frames_of, sidecars)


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
    check_finite(values, path, lambda i: f"line {entries[i][2]}")
    check_increasing(values[:, 0], path, lambda i: f"line {entries[i][2]}")
    return assemble(
        root=None,
        source=path,
        image_paths=[image_dir / name for name, _, _ in entries],
        timestamps=values[:, 0],
        positions=planar(values[:, 1], values[:, 2]),
        headings=values[:, 3],
        label_values=tuple(label for _, label, _ in entries),
    )


#: ``fmt="cold"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_cold_folder(p, sidecars=o.sidecars()),
    "folder",
    takes_poses=False,
    description="COLD images named t<time>_x<x>_y<y>_a<heading>",
)


#: ``fmt="cold-list"`` of :func:`topomap.io.sequences.read_sequence`
LIST_READER = SequenceReader(
    lambda p, o: read_cold_list(p),
    "file",
    takes_poses=False,
    no_sidecars="a COLD list has its own labels and no images for masks/depth",
    description="a COLD .lst file: <image name> <label> per line",
)
