"""Frame sources: image files and videos read by index or in ranges."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.io.frames import ImageFiles, VideoFrames, frame_source
from topomap.io.sequences import read_sequence


def _video(path, n=6):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for i in range(n):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, : 8 * (i + 1)] = 40 * i  # every frame differs
        writer.write(img)
    writer.release()
    return path


def test_video_frames_by_index_in_any_order_equal_the_sequential_decode(tmp_path):
    seq = read_sequence(_video(tmp_path / "clip.avi"))
    src = frame_source(seq)
    assert isinstance(src, VideoFrames) and len(src) == 6
    assert frame_source(seq) is src, "one shared source per video file"
    ordered = list(src.iter_range(0, 6))
    for i in (3, 0, 1, 1, 5, 2, 4):
        np.testing.assert_array_equal(src.read(i), ordered[i])
        np.testing.assert_array_equal(seq.image(i), ordered[i])
    np.testing.assert_array_equal(list(src.iter_range(2, 4)), ordered[2:4])
    assert len({int(f.sum()) for f in ordered}) == 6


def test_a_frame_past_the_end_is_a_clear_error_and_the_source_recovers(tmp_path):
    src = VideoFrames(_video(tmp_path / "clip.avi"), 6)
    with pytest.raises(InputError, match="cannot decode frame 9"):
        src.read(9)
    assert src.read(0).shape == (48, 64, 3)
    src.close()
    assert src.read(1).shape == (48, 64, 3)  # reopens after close


def test_image_files(tmp_path):
    paths = []
    for i in range(3):
        paths.append(tmp_path / f"{i}.png")
        cv2.imwrite(str(paths[-1]), np.full((5, 7, 3), i, np.uint8))
    src = ImageFiles(tuple(paths))
    assert len(src) == 3 and src.read(2)[0, 0, 0] == 2
    assert [int(f[0, 0, 0]) for f in src.iter_range(1, 3)] == [1, 2]
