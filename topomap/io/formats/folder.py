"""Plain image folders: frames in natural name order, no poses (``fmt="folder"``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from topomap.io.formats.common import (
    NO_SIDECARS,
    Frames,
    SequenceReader,
    Sidecars,
    read_located,
)
from topomap.types import Sequence


def read_image_folder(
    path: Path,
    *,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """A folder of images, in natural name order, without poses.

    ``path`` holds the images, or one image sub-folder (``images/``, ``image_l/``, …).
    Timestamps are the frame index. ``sidecars`` (:class:`~topomap.io.formats.common.Sidecars`),
    else those in the sequence folder (``masks/``, ``depth/``, ``labels.txt``,
    ``classes.json``), are attached.

    Examples
    --------
    >>> from topomap.io.formats.common import write_test_images
    >>> d = write_test_images(["b", "a"])
    >>> s = read_image_folder(d)
    >>> s.names, s.timestamps.tolist(), s.positions
    (('a', 'b'), [0.0, 1.0], None)
    """
    return read_located(
        path,
        lambda root, image_dir, paths: Frames(paths, np.arange(len(paths), dtype=np.float64)),
        sidecars,
    )


#: ``fmt="folder"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    lambda p, o: read_image_folder(p, sidecars=o.sidecars()),
    "folder",
    takes_poses=False,
    description="a folder of images, in natural name order, no poses",
)
