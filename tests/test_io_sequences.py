"""Sequence readers (topomap.io.sequences) and label files (topomap.io.labels).

Every format on tiny hand-made files with exact values, every bad input as an InputError whose
message names the file, and the real data sets of ../shared/data (skipped when absent).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from topomap.errors import InputError
from topomap.io.labels import frame_name, labels_for, read_labels, write_labels
from topomap.io.sequences import (
    Sidecars,
    associate,
    detect_format,
    kitti_to_topomap,
    list_images,
    natural_key,
    parse_cold_name,
    read_cold_folder,
    read_cold_list,
    read_csv_sequence,
    read_image_folder,
    read_kitti,
    read_kitti_poses,
    read_pose_csv,
    read_sequence,
    read_topomap_folder,
    read_tum,
    read_video,
)

IDENTITY = "1 0 0 0 0 1 0 0 0 0 1 0"


def png(path: Path, value: int = 0, shape: tuple[int, ...] = (6, 8), dtype=np.uint8) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full(shape, value, dtype))
    return path


def images(folder: Path, names: list[str], suffix: str = ".png") -> list[Path]:
    return [png(folder / f"{n}{suffix}", value=10 * i) for i, n in enumerate(names)]


def raises(match: str, path: Path | str | None = None):
    """pytest.raises(InputError) that also checks the message names ``path``."""

    class _Check:
        def __enter__(self):
            self.ctx = pytest.raises(InputError, match=match)
            self.info = self.ctx.__enter__()
            return self.info

        def __exit__(self, *exc):
            out = self.ctx.__exit__(*exc)
            if path is not None:
                assert str(path) in str(self.info.value), str(self.info.value)
            return out

    return _Check()


# --------------------------------------------------------------------------- helpers


def test_natural_sort_orders_numbers_by_value(tmp_path):
    names = ["f10", "f2", "f1", "F3", "f02"]
    assert sorted(names, key=natural_key) == ["f1", "f02", "f2", "F3", "f10"]
    images(tmp_path, ["10", "2", "1"])
    (tmp_path / "notes.txt").write_text("not an image")
    png(tmp_path / ".hidden.png")
    assert [p.name for p in list_images(tmp_path)] == ["1.png", "2.png", "10.png"]


def test_frame_name_strips_only_image_extensions():
    assert frame_name("t1.5_x0_y0_a0.1.jpeg") == "t1.5_x0_y0_a0.1"
    assert frame_name("t1.5_x0_y0_a0.1") == "t1.5_x0_y0_a0.1"
    assert frame_name("dir/a.PNG") == "a"
    assert frame_name("d.npy") == "d"
    assert frame_name(".png") == ".png"


def test_parse_cold_name_exact_values():
    assert parse_cold_name("t1152886489.631946_x0.200554_y-0.000158_a-0.000639.jpeg") == (
        1152886489.631946,
        0.200554,
        -0.000158,
        -0.000639,
    )
    assert parse_cold_name("t1e3_x-2.5E-2_y+3_a.5.png") == (1000.0, -0.025, 3.0, 0.5)
    for bad in ["000001.png", "t1_x2_y3.jpeg", "t1_x2_y3_a4_b5.jpeg", "tnan_x0_y0_a0.jpeg"]:
        assert parse_cold_name(bad) is None


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=4, max_size=4))
def test_parse_cold_name_round_trips_any_float(values):
    t, x, y, a = values
    assert parse_cold_name(f"t{t!r}_x{x!r}_y{y!r}_a{a!r}.jpeg") == (t, x, y, a)


def test_associate_nearest_within_tolerance():
    index, dt = associate(np.array([0.0, 1.04, 1.5, 5.0]), np.array([0.01, 1.0, 2.0]), 0.05)
    assert index.tolist() == [0, 1, -1, -1]
    np.testing.assert_allclose(dt, [0.01, 0.04, 0.5, 3.0])
    index, _ = associate(np.array([-1.0, 0.0, 1.0]), np.array([0.0]), 1.0)
    assert index.tolist() == [0, 0, 0]


# --------------------------------------------------------------------------- plain folder


def test_plain_folder_reads_in_natural_order_without_poses(tmp_path):
    images(tmp_path, ["img10", "img2", "img1"])
    seq = read_sequence(tmp_path)
    assert detect_format(tmp_path) == "folder"
    assert seq.names == ("img1", "img2", "img10")
    assert seq.timestamps.tolist() == [0.0, 1.0, 2.0]
    assert seq.positions is None and seq.headings is None and seq.labels is None
    assert seq.image_paths[2] == tmp_path / "img10.png"
    assert seq.image(1).shape == (6, 8, 3)
    assert seq.source == str(tmp_path)
    with pytest.raises(ValueError):  # arrays are read-only: stages must not edit the input
        seq.timestamps[0] = 5.0


def test_folder_with_image_subfolder_and_sidecars(tmp_path):
    images(tmp_path / "images", ["a", "b"])
    png(tmp_path / "masks" / "a.png", 3)
    png(tmp_path / "masks" / "b.png", 4)
    png(tmp_path / "depth" / "a.png", 2500, dtype=np.uint16)
    np.save(tmp_path / "depth" / "b.npy", np.full((6, 8), 1.5, np.float32))
    (tmp_path / "labels.txt").write_text("a.png kitchen\nb.png hall\n")
    (tmp_path / "classes.json").write_text('{"3": "wall", "4": "floor"}')
    for folder in (tmp_path, tmp_path / "images"):
        seq = read_sequence(folder)
        assert seq.names == ("a", "b")
        assert seq.labels == ("kitchen", "hall")
        assert seq.classes == {3: "wall", 4: "floor"}
        assert seq.mask(1).dtype == np.int32 and int(seq.mask(1)[0, 0]) == 4
        assert float(seq.depth(0)[0, 0]) == pytest.approx(2.5)
        assert float(seq.depth(1)[0, 0]) == pytest.approx(1.5)


def test_explicit_sidecar_paths_replace_the_folders(tmp_path):
    images(tmp_path / "seq", ["a", "b"])
    png(tmp_path / "other_masks" / "a.png", 7)
    png(tmp_path / "other_masks" / "b.png", 8)
    (tmp_path / "lab.txt").write_text("b X\na Y\n")
    seq = read_sequence(
        tmp_path / "seq", masks=tmp_path / "other_masks", labels=tmp_path / "lab.txt"
    )
    assert seq.labels == ("Y", "X")
    assert int(seq.mask(0)[0, 0]) == 7


def test_a_folder_with_two_image_subfolders_is_ambiguous(tmp_path):
    images(tmp_path / "ref", ["0"])
    images(tmp_path / "query", ["0"])
    with raises("several image folders \\(query, ref\\)", tmp_path):
        read_sequence(tmp_path)


# --------------------------------------------------------------------------- topomap folder


def test_topomap_folder_exact_values(tmp_path):
    images(tmp_path / "images", ["f0", "f1", "f2"])
    (tmp_path / "poses.csv").write_text(
        "name,timestamp,x,y,heading,z\n"
        "f2,0.2,2.0,-1.0,3.0,0.5\n"
        "f0,0.0,0.0,0.0,0.0,0.0\n"
        "f1,0.1,1.0,-0.5,1.5,0.25\n"
    )
    (tmp_path / "manifest.json").write_text(
        json.dumps({"format": "topomap-sequence", "version": 1, "depth_scale": 256})
    )
    assert detect_format(tmp_path) == "topomap"
    seq = read_sequence(tmp_path)
    assert seq.names == ("f0", "f1", "f2")
    assert seq.timestamps.tolist() == [0.0, 0.1, 0.2]
    assert seq.positions.tolist() == [[0, 0, 0], [1, -0.5, 0.25], [2, -1, 0.5]]
    assert seq.headings.tolist() == [0.0, 1.5, 3.0]
    assert seq.depth_scale == 256.0


def test_topomap_folder_without_timestamp_column_and_gt_override(tmp_path):
    images(tmp_path / "images", ["a", "b"])
    (tmp_path / "poses.csv").write_text("name,x,y,heading\na,0,0,0\nb,1,0,0\n")
    (tmp_path / "gt_poses.csv").write_text("name,timestamp,x,y,heading\na,5,9,9,0\nb,6,8,8,0\n")
    seq = read_sequence(tmp_path)
    assert seq.timestamps.tolist() == [0.0, 1.0]
    assert seq.positions[:, 0].tolist() == [0.0, 1.0]
    gt = read_sequence(tmp_path, poses=tmp_path / "gt_poses.csv")
    assert gt.timestamps.tolist() == [5.0, 6.0] and gt.positions[:, 0].tolist() == [9.0, 8.0]
    # The images/ folder given directly still reads the whole sequence folder.
    assert read_sequence(tmp_path / "images").positions[:, 0].tolist() == [0.0, 1.0]


def test_topomap_folder_without_poses(tmp_path):
    images(tmp_path / "images", ["a", "b"])
    (tmp_path / "manifest.json").write_text('{"format": "topomap-sequence", "version": 1}')
    seq = read_topomap_folder(tmp_path)
    assert seq.positions is None and seq.timestamps.tolist() == [0.0, 1.0]


@pytest.mark.parametrize(
    ("manifest", "match"),
    [
        ("{not json", "not valid JSON"),
        ('{"format": "other"}', "expected 'topomap-sequence'"),
        ('{"version": 2}', "version 2"),
        ('{"depth_scale": -1}', "depth_scale must be a positive number"),
    ],
)
def test_bad_manifest(tmp_path, manifest, match):
    images(tmp_path / "images", ["a"])
    (tmp_path / "manifest.json").write_text(manifest)
    with raises(match, tmp_path / "manifest.json"):
        read_sequence(tmp_path)


def test_bad_classes_json(tmp_path):
    images(tmp_path, ["a"])
    (tmp_path / "classes.json").write_text('{"wall": "3"}')
    with raises("class id 'wall' is not an integer", tmp_path / "classes.json"):
        read_sequence(tmp_path)


def test_topomap_folder_without_images_folder(tmp_path):
    (tmp_path / "manifest.json").write_text("{}")
    with raises("needs an images/ folder", tmp_path):
        read_topomap_folder(tmp_path)


# --------------------------------------------------------------------------- COLD


def test_cold_folder_orders_by_time_not_name(tmp_path):
    # By name t10.5 sorts before t10.25; by time it is after.
    names = ["t10.5_x1_y-2_a0.5", "t10.25_x-3e-1_y4_a-1E-1", "t9_x0_y0_a0"]
    images(tmp_path / "std_cam", names, ".jpeg")
    (tmp_path / "places.lst").write_text(
        "t9_x0_y0_a0.jpeg CR-A\nt10.25_x-3e-1_y4_a-1E-1.jpeg KT-A\nt10.5_x1_y-2_a0.5.jpeg CR-A\n"
    )
    assert detect_format(tmp_path) == "cold"
    seq = read_sequence(tmp_path)
    assert seq.timestamps.tolist() == [9.0, 10.25, 10.5]
    assert seq.positions.tolist() == [[0, 0, 0], [-0.3, 4, 0], [1, -2, 0]]
    assert seq.headings.tolist() == [0.0, -0.1, 0.5]
    assert seq.labels == ("CR-A", "KT-A", "CR-A")
    assert seq.image_paths[0].name == "t9_x0_y0_a0.jpeg"


def test_cold_folder_with_a_foreign_name_or_repeated_time(tmp_path):
    images(tmp_path / "a", ["t1_x0_y0_a0", "t1_x1_y0_a0"])
    with raises("timestamp 1.0 repeats that of file t1_x", tmp_path / "a"):
        read_cold_folder(tmp_path / "a")
    images(tmp_path / "b", ["t1_x0_y0_a0", "holiday"])
    with raises("not a COLD file name", tmp_path / "b" / "holiday.png"):
        read_cold_folder(tmp_path / "b")
    assert detect_format(tmp_path / "b") == "folder"


def test_cold_list_exact_values_and_missing_images(tmp_path):
    lst = tmp_path / "places.lst"
    lst.write_text(
        "t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg CR-A\n"
        "\n"
        "t1152886489.835959_x-0.200554_y1e-3_a-3.1.jpeg PA-A\n"
    )
    seq = read_sequence(lst)
    assert detect_format(lst) == "cold-list"
    assert seq.names == (
        "t1152886489.631946_x0.200554_y0.000158_a0.000639",
        "t1152886489.835959_x-0.200554_y1e-3_a-3.1",
    )
    assert seq.timestamps.tolist() == [1152886489.631946, 1152886489.835959]
    assert seq.positions.tolist() == [[0.200554, 0.000158, 0.0], [-0.200554, 0.001, 0.0]]
    assert seq.headings.tolist() == [0.000639, -3.1]
    assert seq.labels == ("CR-A", "PA-A")
    assert seq.image_paths[1] == tmp_path / "t1152886489.835959_x-0.200554_y1e-3_a-3.1.jpeg"
    with raises("image file is missing", seq.image_paths[0]):
        seq.image(0)
    other = read_cold_list(lst, images=tmp_path / "std_cam")
    assert other.image_paths[0].parent == tmp_path / "std_cam"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("t1_x0_y0_a0.jpeg\n", "line 1: expected '<name> <label>'"),
        ("t1_x0_y0_a0.jpeg A\nholiday.jpeg B\n", "line 2: 'holiday.jpeg' is not a COLD file"),
        ("t2_x0_y0_a0.jpeg A\nt1_x0_y0_a0.jpeg B\n", "line 2: timestamp 1.0 goes back from 2.0"),
        ("t1_x0_y0_a0.jpeg A\n# c\nt1_x0_y0_a0.jpeg B\n", "line 3: frame .* already .* line 1"),
        ("# only a comment\n", "no '<name> <label>' lines"),
    ],
)
def test_bad_cold_list(tmp_path, text, match):
    lst = tmp_path / "seq.lst"
    lst.write_text(text)
    with raises(match, lst):
        read_sequence(lst)


# --------------------------------------------------------------------------- TUM


def tum_quat(yaw: float) -> str:
    return f"0 0 {math.sin(yaw / 2)!r} {math.cos(yaw / 2)!r}"


def test_tum_with_rgb_txt_nearest_time_and_yaw(tmp_path):
    images(tmp_path / "rgb", ["100.00", "100.10", "100.20"])
    (tmp_path / "rgb.txt").write_text(
        "# color images\n# timestamp filename\n"
        "100.00 rgb/100.00.png\n100.10 rgb/100.10.png\n100.20 rgb/100.20.png\n"
    )
    (tmp_path / "groundtruth.txt").write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        f"99.995 1 2 3 {tum_quat(0.0)}\n"
        f"100.05 9 9 9 {tum_quat(1.0)}\n"
        f"100.11 4 5 6 {tum_quat(math.pi / 2)}\n"
        f"100.19 7 8 9 {tum_quat(-math.pi / 2)}\n"
    )
    assert detect_format(tmp_path) == "tum"
    seq = read_sequence(tmp_path)
    assert seq.names == ("100.00", "100.10", "100.20")
    assert seq.timestamps.tolist() == [100.0, 100.1, 100.2]
    assert seq.positions.tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    np.testing.assert_allclose(seq.headings, [0.0, math.pi / 2, -math.pi / 2], atol=1e-12)
    # Tighter than the 0.01 s gaps: the first unmatched image is named.
    with raises("no pose within 0.005 s of image 100.10.png", tmp_path / "groundtruth.txt"):
        read_sequence(tmp_path, max_time_diff=0.005)
    with pytest.raises(InputError, match=r"\(t = 100\.1, nearest pose") as err:
        read_sequence(tmp_path, max_time_diff=0.005)
    assert "np.float64" not in str(err.value)  # plain numbers in messages, not reprs
    kept = read_sequence(tmp_path, max_time_diff=0.005, unmatched="drop")
    assert kept.names == ("100.00",)


def test_tum_depth_folder_is_not_matched_by_name(tmp_path):
    # TUM RGB-D layout: depth/ maps carry their own timestamps, unlike the rgb/ images.
    images(tmp_path / "rgb", ["1.00"])
    png(tmp_path / "depth" / "1.01.png", 5000, dtype=np.uint16)
    (tmp_path / "rgb.txt").write_text("1.00 rgb/1.00.png\n")
    (tmp_path / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n")
    assert read_sequence(tmp_path).depth_paths is None
    png(tmp_path / "mine" / "1.00.png", 5000, dtype=np.uint16)
    seq = read_tum(tmp_path, sidecars=Sidecars(depth=tmp_path / "mine"))
    assert float(seq.depth(0)[0, 0]) == pytest.approx(1.0)


def test_tum_timestamp_named_images_and_optical_frame_heading(tmp_path):
    images(tmp_path, ["2.5", "1.25"])
    # A camera optical frame looking along world +x: x_cam = -y, y_cam = -z, z_cam = +x.
    optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    q = " ".join(repr(float(v)) for v in Rotation.from_matrix(optical).as_quat())
    (tmp_path / "traj.txt").write_text(f"1.25 0 0 0 {q}\n2.5 1 0 0 {q}\n")
    seq = read_tum(tmp_path)
    assert seq.names == ("1.25", "2.5") and seq.timestamps.tolist() == [1.25, 2.5]
    np.testing.assert_allclose(seq.headings, [-math.pi / 2] * 2, atol=1e-12)
    viewing = read_tum(tmp_path, forward_axis="z")
    np.testing.assert_allclose(viewing.headings, [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("line2", "match"),
    [
        ("2.0 1 2 3 0 0 0", "line 3: 7 fields"),
        ("2.0 1 2 nan 0 0 0 1", "line 3: value 4 is nan"),
        ("2.0 1 2 3 0 0 0 0", "line 3: the quaternion is zero"),
        ("0.5 1 2 3 0 0 0 1", "line 3: timestamp 0.5 goes back from 1.0 of line 2"),
        ("1.0 1 2 3 0 0 0 1", "line 3: timestamp 1.0 repeats that of line 2"),
        ("2.0 1 2 abc 0 0 0 1", "line 3: value 4 = 'abc' is not a number"),
    ],
)
def test_bad_tum_trajectory(tmp_path, line2, match):
    images(tmp_path, ["1.0", "2.0"])
    gt = tmp_path / "groundtruth.txt"
    gt.write_text(f"# header\n1.0 0 0 0 0 0 0 1\n{line2}\n")
    with raises(match, gt):
        read_sequence(tmp_path)


def test_tum_images_need_times(tmp_path):
    images(tmp_path, ["a"])
    (tmp_path / "groundtruth.txt").write_text("1.0 0 0 0 0 0 0 1\n")
    with raises("not a timestamp", tmp_path / "a.png"):
        read_sequence(tmp_path)
    (tmp_path / "rgb.txt").write_text("1.0 missing.png\n")
    with raises("line 1: image missing.png does not exist", tmp_path / "rgb.txt"):
        read_sequence(tmp_path)


# --------------------------------------------------------------------------- KITTI


def kitti_line(rotation: np.ndarray, t: list[float]) -> str:
    return " ".join(repr(float(v)) for v in np.hstack([rotation, np.array(t)[:, None]]).ravel())


def test_kitti_identity_and_quarter_turn(tmp_path):
    images(tmp_path / "image_l", ["000000", "000001", "000002"])
    # A +90° rotation about the camera's y (down) axis: the car turns right, forward = +x_cam.
    right = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    (tmp_path / "poses.txt").write_text(
        f"{IDENTITY}\n{kitti_line(np.eye(3), [0, 0, 4])}\n{kitti_line(right, [1, 2, 3])}"
    )
    (tmp_path / "calib.txt").write_text(IDENTITY + "\n")  # 12 numbers too, never a pose file
    assert detect_format(tmp_path) == "kitti"
    seq = read_sequence(tmp_path)
    assert seq.names == ("000000", "000001", "000002")
    assert seq.timestamps.tolist() == [0.0, 1.0, 2.0]
    # x = tx, y = tz (forward), z = -ty (up).
    assert seq.positions.tolist() == [[0, 0, 0], [0, 4, 0], [1, 3, -2]]
    np.testing.assert_allclose(seq.headings, [math.pi / 2, math.pi / 2, 0.0], atol=1e-12)
    assert read_sequence(tmp_path / "image_l").positions.tolist() == seq.positions.tolist()


def test_kitti_to_topomap_is_a_rotation_of_axes():
    # Driving forward in KITTI (+z) must move +y in topomap and match the heading.
    yaw = 0.3  # about camera y: forward = (sin, 0, cos)
    r = np.array([[math.cos(yaw), 0, math.sin(yaw)], [0, 1, 0], [-math.sin(yaw), 0, math.cos(yaw)]])
    t = r @ np.array([0.0, 0.0, 2.0])
    pos, head = kitti_to_topomap(np.hstack([r, t[:, None]])[None])
    assert math.atan2(pos[0, 1], pos[0, 0]) == pytest.approx(head[0])
    assert head[0] == pytest.approx(math.pi / 2 - yaw)


def test_kitti_times_txt(tmp_path):
    images(tmp_path / "image_0", ["0", "1"])
    (tmp_path / "poses.txt").write_text(f"{IDENTITY}\n{IDENTITY}\n")
    (tmp_path / "times.txt").write_text("0.000000e+00\n1.036e-01\n")
    assert read_kitti(tmp_path).timestamps.tolist() == [0.0, 0.1036]
    (tmp_path / "times.txt").write_text("0.1\n0.1\n")
    with raises("line 2: timestamp 0.1 repeats that of line 1", tmp_path / "times.txt"):
        read_kitti(tmp_path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (f"{IDENTITY}\n", "1 poses for 2 images"),
        (f"{IDENTITY}\n{IDENTITY}\n{IDENTITY}\n", "3 poses for 2 images"),
        (f"{IDENTITY}\n1 0 0 0 0 1 0 0 0 0 1\n", "line 2: 11 fields"),
        (f"{IDENTITY}\n1 0 0 0 0 1 0 0 0 0 1 inf\n", "line 2: value 12 is inf"),
        (f"{IDENTITY}\n\n2 0 0 0 0 1 0 0 0 0 1 0\n", "line 3: the 3×3 part is not a rotation"),
    ],
)
def test_bad_kitti_poses(tmp_path, text, match):
    images(tmp_path / "image_l", ["0", "1"])
    (tmp_path / "poses.txt").write_text(text)
    with raises(match, tmp_path / "poses.txt"):
        read_kitti(tmp_path)


def test_read_kitti_poses_shape(tmp_path):
    p = tmp_path / "p.txt"
    p.write_text(f"{IDENTITY}\n{IDENTITY}\n")
    assert read_kitti_poses(p).shape == (2, 3, 4)


# --------------------------------------------------------------------------- CSV


def test_csv_poses_match_images_by_name(tmp_path):
    images(tmp_path, ["a", "b", "c"], ".jpg")
    (tmp_path / "poses.csv").write_text(
        "Name, X, Y, Heading, Timestamp\nc.jpg,3,0,0.3,30\na.jpg,1,0,0.1,10\nb,2,0,0.2,20\n"
    )
    assert detect_format(tmp_path) == "csv"
    seq = read_sequence(tmp_path)
    assert seq.names == ("a", "b", "c")
    assert seq.positions.tolist() == [[1, 0, 0], [2, 0, 0], [3, 0, 0]]
    assert seq.headings.tolist() == [0.1, 0.2, 0.3]
    assert seq.timestamps.tolist() == [10.0, 20.0, 30.0]


def test_explicit_pose_file_of_each_format(tmp_path):
    images(tmp_path / "imgs", ["0", "1"])
    csv_file = tmp_path / "odo.csv"
    csv_file.write_text("name,x,y\n0,0,0\n1,1,1\n")
    seq = read_sequence(tmp_path / "imgs", poses=csv_file)
    assert seq.positions.tolist() == [[0, 0, 0], [1, 1, 0]] and seq.headings is None
    kitti_file = tmp_path / "k.txt"
    kitti_file.write_text(f"{IDENTITY}\n{kitti_line(np.eye(3), [0, 0, 1])}\n")
    assert read_sequence(tmp_path / "imgs", poses=kitti_file).positions[1].tolist() == [0, 1, 0]
    assert detect_format(tmp_path / "imgs", poses=kitti_file) == "kitti"
    with raises("fmt 'folder' takes no pose file", csv_file):
        read_sequence(tmp_path / "imgs", fmt="folder", poses=csv_file)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name,x,y,heading\na,0,0,0\n", "no pose for frame 'b'"),
        ("name,x,y,heading\na,0,0,0\nb,1,0,0\nzz,2,0,0\n", "line 4: frame 'zz' has no image"),
        ("name,x,y,heading\na,0,0,0\nb,1,nan,0\n", "line 3: y is nan"),
        ("name,x,y,heading\na,0,0,0\nb,1,-inf,0\n", "line 3: y is -inf"),
        ("name,x,y,heading\na,0,0,0\n\nb.png,1,2\n", "line 4: 3 fields, the header has 4"),
        ("name,x,y,heading\na,0,0,0\na.png,1,0,0\n", "line 3: frame 'a' repeats line 2"),
        ("name,x,y,headng\na,0,0,0\nb,1,0,0\n", "unknown column.*headng"),
        ("a,0,0,0\nb,1,0,0\n", "line 1: unknown column.*the first line must be the header"),
        ("name,x,heading\na,0,0\nb,1,0\n", "header lacks column.*'y'"),
        ("name,x,y\na,0,zero\nb,1,0\n", "line 2: y = 'zero' is not a number"),
        (
            "name,timestamp,x,y\na,1.0,0,0\nb,1.0,1,0\n",
            "line 3 \\(frame 'b'\\).* repeats that of line 2",
        ),
        (
            "name,timestamp,x,y\nb,1.0,0,0\na,2.0,1,0\n",
            "line 2 \\(frame 'b'\\).* back from 2.0 of line 3",
        ),
        ("name,x,y,heading\n", "header but no pose rows"),
        ("", "empty pose file"),
    ],
)
def test_bad_pose_csv(tmp_path, text, match):
    images(tmp_path, ["a", "b"])
    (tmp_path / "poses.csv").write_text(text)
    with raises(match, tmp_path / "poses.csv"):
        read_csv_sequence(tmp_path)


def test_read_pose_csv_without_names(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("# odometry\nx,y,z\n1,2,3\n")
    table = read_pose_csv(p, require_name=False)
    assert table.names is None and table.positions.tolist() == [[1, 2, 3]]
    assert table.lines == (3,)
    with raises("header lacks column.*'name'", p):
        read_pose_csv(p)


# --------------------------------------------------------------------------- video


@pytest.fixture
def video(tmp_path) -> Path:
    path = tmp_path / "walk.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (32, 24))
    assert writer.isOpened()
    for i in range(4):
        writer.write(np.full((24, 32, 3), 50 * i, np.uint8))
    writer.release()
    return path


def test_video_frames_names_and_times(video):
    assert detect_format(video) == "video"
    seq = read_sequence(video)
    assert len(seq) == 4 and seq.image_paths == () and seq.video_path == video
    assert seq.names == ("frame_000000", "frame_000001", "frame_000002", "frame_000003")
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.1, 0.2, 0.3])
    assert seq.positions is None
    frame = seq.image(3)
    assert frame.shape == (24, 32, 3) and abs(int(frame.mean()) - 150) <= 3


def test_video_with_pose_csv(video, tmp_path):
    rows = tmp_path / "rows.csv"
    rows.write_text("timestamp,x,y,heading\n" + "".join(f"{i},{i},0,0\n" for i in range(4)))
    seq = read_video(video, poses=rows)
    assert seq.positions[:, 0].tolist() == [0, 1, 2, 3]
    assert seq.timestamps.tolist() == [0, 1, 2, 3]  # the robot clock replaces the video's
    named = tmp_path / "named.csv"
    named.write_text("name,x,y\n" + "".join(f"frame_{3 - i:06d},{3 - i},0\n" for i in range(4)))
    seq = read_sequence(video, poses=named)
    assert seq.positions[:, 0].tolist() == [0, 1, 2, 3]
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.1, 0.2, 0.3])
    short = tmp_path / "short.csv"
    short.write_text("x,y\n0,0\n")
    with raises("1 pose rows for 4 video frames", short):
        read_video(video, poses=short)


def test_unreadable_video(tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video at all" * 10)
    with raises("cannot open the video", bad):
        read_sequence(bad)
    with raises("does not exist", tmp_path / "gone.mp4"):
        read_sequence(tmp_path / "gone.mp4")


# --------------------------------------------------------------------------- masks / depth


def test_missing_mask_names_the_frame(tmp_path):
    images(tmp_path / "images", ["a", "b"])
    png(tmp_path / "masks" / "a.png")
    with raises("no mask for frame 'b' \\(expected b.png; 1 of 2", tmp_path / "masks"):
        read_sequence(tmp_path)


def test_lossy_or_doubled_sidecars_are_refused(tmp_path):
    images(tmp_path / "images", ["a"])
    png(tmp_path / "masks" / "a.jpg")
    with raises("lossy format", tmp_path / "masks" / "a.jpg"):
        read_sequence(tmp_path)
    png(tmp_path / "masks" / "a.png")
    with raises("two mask files for frame 'a'", tmp_path / "masks"):
        read_sequence(tmp_path)


def test_missing_explicit_sidecar_folder(tmp_path):
    images(tmp_path, ["a"])
    with raises("depth folder does not exist", tmp_path / "nodepth"):
        read_sequence(tmp_path, depth=tmp_path / "nodepth")


# --------------------------------------------------------------------------- labels


def test_labels_round_trip_and_strict_matching(tmp_path):
    p = write_labels(tmp_path / "labels.txt", ["a.jpeg", "b"], ["CR-A", "KT"])
    assert read_labels(p) == {"a": "CR-A", "b": "KT"}
    assert labels_for(p, ["b", "a"]) == ("KT", "CR-A")
    with raises("no label for 1 of 3 frames, e.g. 'c'", p):
        labels_for(p, ["a", "b", "c"])
    with raises("line 2: 'b' is not a frame of the sequence", p):
        labels_for(p, ["a"])


@pytest.mark.parametrize(
    ("names", "labels", "match"),
    [
        (["a"], ["x", "y"], "2 labels for 1 names"),
        (["a"], ["two words"], "contains whitespace"),
        (["a"], [""], "is empty"),
        (["#a"], ["x"], "cannot be written"),
        (["a.png", "a"], ["x", "y"], "repeats name 0"),
    ],
)
def test_write_labels_refuses_what_it_cannot_read_back(tmp_path, names, labels, match):
    with raises(match, tmp_path / "l.txt"):
        write_labels(tmp_path / "l.txt", names, labels)


def test_label_file_problems_in_a_sequence(tmp_path):
    images(tmp_path, ["a", "b"])
    lab = tmp_path / "labels.txt"
    lab.write_text("a X\n")
    with raises("no label for 1 of 2 frames, e.g. 'b'", lab):
        read_sequence(tmp_path)
    lab.write_text("a X\nb Y\nc Z\n")
    with raises("line 3: 'c' is not a frame", lab):
        read_sequence(tmp_path)
    lab.write_text("a X\nb\n")
    with raises("line 2: expected '<name> <label>'", lab):
        read_sequence(tmp_path)
    with raises("label file does not exist", tmp_path / "none.txt"):
        read_sequence(tmp_path, labels=tmp_path / "none.txt")


# --------------------------------------------------------------------------- validation


def test_missing_or_empty_inputs(tmp_path):
    with raises("does not exist", tmp_path / "nowhere"):
        read_sequence(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("no images here")
    with raises("no images in the folder", tmp_path / "empty"):
        read_sequence(tmp_path / "empty")
    with raises("image folder does not exist", tmp_path / "nowhere"):
        list_images(tmp_path / "nowhere")
    images(tmp_path / "k", ["0"])
    with raises("KITTI pose file does not exist", tmp_path / "k" / "poses.txt"):
        read_kitti(tmp_path / "k")
    with raises("no TUM trajectory", tmp_path / "k"):
        read_tum(tmp_path / "k")


def test_unreadable_image_fails_at_read_time_or_with_validate(tmp_path):
    images(tmp_path, ["a"])
    (tmp_path / "b.png").write_bytes(b"garbage, not a PNG")
    seq = read_sequence(tmp_path)  # lazy: listing does not decode
    assert seq.image(0).shape == (6, 8, 3)
    with raises("not a readable image", tmp_path / "b.png"):
        seq.image(1)
    with raises("not a readable image image", tmp_path / "b.png"):
        read_sequence(tmp_path, validate=True)


def test_duplicate_frame_names(tmp_path):
    png(tmp_path / "a.png")
    png(tmp_path / "a.jpg")
    with raises("two files for frame 'a'", tmp_path):
        read_sequence(tmp_path)


def test_bad_arguments(tmp_path):
    images(tmp_path, ["a"])
    with pytest.raises(InputError, match="fmt must be"):
        read_sequence(tmp_path, fmt="bogus")
    with pytest.raises(InputError, match="unmatched must be"):
        read_tum(tmp_path, unmatched="maybe")
    note = tmp_path / "notes.txt"
    note.write_text("hello")
    with raises("cannot tell the format of this file", note):
        read_sequence(note)
    with raises("cannot tell the pose format", note):
        read_sequence(tmp_path, poses=note)
    with raises("fmt 'csv' reads a folder", note):
        read_sequence(note, fmt="csv")


def test_read_image_folder_ignores_pose_sidecars(tmp_path):
    images(tmp_path, ["t1_x5_y5_a0"])
    assert read_image_folder(tmp_path).positions is None


# --------------------------------------------------------------------------- real data


def test_corridor_ref_reads_111_frames_in_order(shared_data):
    ref = shared_data / "corridor" / "ref"
    seq = read_sequence(ref)
    assert len(seq) == 111
    assert seq.names == tuple(f"{i:07d}" for i in range(111))
    assert seq.timestamps.tolist() == list(range(111)) and not seq.has_poses
    assert seq.image(110).shape == (120, 160, 3)
    with raises("several image folders", shared_data / "corridor"):
        read_sequence(shared_data / "corridor")


def test_kitti_seq1_reads_51_posed_frames(shared_data):
    seq = read_sequence(shared_data / "kitti_vo" / "seq_1")
    assert len(seq) == 51 and seq.names[0] == "000000" and seq.names[-1] == "000050"
    np.testing.assert_allclose(seq.positions[0], 0.0, atol=1e-9)
    length = np.linalg.norm(np.diff(seq.positions, axis=0), axis=1).sum()
    assert 55.0 < length < 65.0
    # The car drives forward (+y in topomap axes), nearly level.
    assert seq.positions[-1, 1] > 55.0 and abs(seq.positions[-1, 2]) < 3.0
    assert abs(seq.headings[0] - math.pi / 2) < 1e-6


@pytest.mark.parametrize(
    ("name", "frames", "rooms", "metres"),
    [
        ("freiburg_seq1_cloudy1.lst", 1459, 5, 72),
        ("freiburg_seq2_cloudy1.lst", 2146, 8, 97),
        ("freiburg_seq3_cloudy1.lst", 2236, 5, 59),
        ("saarbruecken_seq1_cloudy1.lst", 997, 3, 53),
        ("saarbruecken_seq2_cloudy1.lst", 2815, 8, 157),
    ],
)
def test_cold_lists_match_the_data_readme(shared_data, name, frames, rooms, metres):
    lst = shared_data / "cold_labels" / name
    seq = read_sequence(lst)
    assert len(seq) == frames
    assert len(set(seq.labels)) == rooms
    assert "CR-A" in seq.labels or "CR-B" in seq.labels
    length = np.linalg.norm(np.diff(seq.positions, axis=0), axis=1).sum()
    assert abs(length - metres) < 1.0
    assert np.all(np.diff(seq.timestamps) > 0)
    assert seq.image_paths[0].parent == lst.parent
