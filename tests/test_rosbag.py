"""ROS 1 and ROS 2 bags: images, poses, topic choice, clear errors, the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from childproc import child_env

from topomap.errors import InputError
from topomap.io.formats.rosbag import inspect_bag, read_rosbag, write_test_bag
from topomap.io.sequences import detect_format, read_sequence


@pytest.fixture(params=["ros1", "ros2"])
def bag(request, tmp_path):
    ros2 = request.param == "ros2"
    return write_test_bag(tmp_path / ("run" if ros2 else "run.bag"), frames=6, ros2=ros2)


def test_frames_times_and_poses(bag, tmp_path):
    seq = read_rosbag(bag, frames_dir=tmp_path / "frames")
    assert len(seq) == 6 and seq.names[0] == "000000"
    np.testing.assert_allclose(seq.timestamps, 1.0 + 0.5 * np.arange(6))
    np.testing.assert_allclose(seq.positions[:, 0], 0.5 * np.arange(6))
    np.testing.assert_allclose(seq.headings, 0.0)
    img = seq.image(2)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    # rgb8 messages come out in OpenCV's BGR order: the same pixels as the writer's BGR image
    rng = np.random.default_rng(0)
    import cv2

    frames = [
        cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), (3, 3), 0)
        for _ in range(3)
    ]
    np.testing.assert_array_equal(img, frames[2])


def test_auto_detection_and_the_frames_cache(bag, tmp_path, monkeypatch):
    monkeypatch.setenv("TOPOMAP_CACHE", str(tmp_path / "cache"))
    assert detect_format(bag) == "rosbag"
    first = read_sequence(bag)
    folders = list((tmp_path / "cache" / "bags").iterdir())
    assert len(folders) == 1 and (folders[0] / "done").is_file()
    again = read_sequence(bag)  # decoded once: the second read reuses the frame files
    assert again.image_paths == first.image_paths
    np.testing.assert_array_equal(again.timestamps, first.timestamps)


def test_compressed_images(tmp_path):
    bag = write_test_bag(tmp_path / "c", frames=4, ros2=True, compressed=True)
    seq = read_rosbag(bag, frames_dir=tmp_path / "f")
    assert len(seq) == 4 and seq.image(0).shape == (120, 160, 3)


def test_topics_are_listed(bag):
    info = inspect_bag(bag)
    assert [(t.name, t.count) for t in info.topics] == [("/camera/image_raw", 6), ("/odom", 6)]
    assert info.topics[0].rate == pytest.approx(2.0)
    assert "/odom" in info.table() and "2.0 Hz" in info.table()


def test_several_image_topics_need_a_choice(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "two.bag"
    with Writer(path) as w:
        for topic in ("/left/image", "/right/image"):
            w.add_connection(topic, "sensor_msgs/msg/Image", typestore=store)
    with pytest.raises(InputError, match=r"2 image topics \(/left/image, /right/image\): choose"):
        read_rosbag(path, frames_dir=tmp_path / "f")
    with pytest.raises(InputError, match="no topic '/nope'"):
        read_rosbag(path, image_topic="/nope", frames_dir=tmp_path / "f")


def test_clear_errors(bag, tmp_path):
    with pytest.raises(InputError, match="is nav_msgs/msg/Odometry, not an image"):
        read_rosbag(bag, image_topic="/odom", frames_dir=tmp_path / "f")
    with pytest.raises(InputError, match="frame 000000: no pose within"):
        read_rosbag(bag, max_time_diff=-1.0, frames_dir=tmp_path / "f")
    with pytest.raises(InputError, match="not a ROS bag"):
        read_rosbag(tmp_path, frames_dir=tmp_path / "f")
    with pytest.raises(InputError, match="masks and depth are not read from bags"):
        read_sequence(bag, masks=tmp_path)


def test_unmatched_frames_can_be_dropped(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    src = write_test_bag(tmp_path / "full.bag", frames=6)
    # the same images with odometry for the first three frames only
    store = get_typestore(Stores.ROS1_NOETIC)
    from rosbags.highlevel import AnyReader

    path = tmp_path / "part.bag"
    with AnyReader([src]) as r, Writer(path) as w:
        cons = {
            c.topic: w.add_connection(c.topic, c.msgtype, typestore=store) for c in r.connections
        }
        odom = 0
        for con, t, raw in r.messages():
            if con.topic == "/odom":
                odom += 1
                if odom > 3:
                    continue
            w.write(cons[con.topic], t, raw)
    with pytest.raises(InputError, match="frame 000003: no pose within"):
        read_rosbag(path, frames_dir=tmp_path / "f1", max_time_diff=0.1)
    seq = read_rosbag(path, frames_dir=tmp_path / "f2", max_time_diff=0.1, unmatched="drop")
    assert seq.names == ("000000", "000001", "000002")


def test_cli_inspect_and_build(tmp_path):
    import subprocess
    import sys

    bag = write_test_bag(tmp_path / "run", frames=30, ros2=True, compressed=True)
    env = {**child_env(), "TOPOMAP_CACHE": str(tmp_path / "cache")}
    out = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "inspect", str(bag)],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "/camera/image_raw/compressed" in out.stdout and "CompressedImage" in out.stdout
    build = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "build", str(bag), "-o", str(tmp_path / "m.topomap"),
         "--levels", "2", "-q", "--image-topic", "/camera/image_raw/compressed"],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr
    from topomap.io.mapfile import load_map

    topo = load_map(tmp_path / "m.topomap")
    assert len(topo) == 30 and topo.positions is not None
    bad = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "inspect", str(tmp_path)],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert bad.returncode == 1 and "not a ROS bag" in bad.stderr
    assert "Traceback" not in bad.stderr


def _tf_bag(path, frames=4, yaw=0.0):
    """Images plus /tf with map -> odom (fixed, turned by ``yaw``) and odom -> base_link
    moving along y (ROS 2)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    src = write_test_bag(path.with_name(path.name + "-src"), frames=frames, ros2=True)
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types

    def transform(parent, child, sec, nsec, y, yaw=0.0):
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        qz, qw = np.sin(yaw / 2), np.cos(yaw / 2)
        return T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=y, z=0.0),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw),
            ),
        )

    with AnyReader([src]) as r, Writer(path, version=9) as w:
        cam = next(c for c in r.connections if c.topic == "/camera/image_raw")
        out = w.add_connection(cam.topic, cam.msgtype, typestore=store)
        tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=store)
        for i, (_, t, raw) in enumerate(r.messages(connections=[cam])):
            w.write(out, t, raw)
            sec, nsec = divmod(t, 1_000_000_000)
            msg = T["tf2_msgs/msg/TFMessage"](
                transforms=[
                    transform("map", "odom", sec, nsec, 100.0, yaw),
                    transform("/odom", "base_link", sec, nsec, 0.25 * i),
                ]
            )
            w.write(tf, t, store.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
    return path


def test_poses_from_tf(tmp_path):
    bag = _tf_bag(tmp_path / "tf")
    seq = read_rosbag(bag, frames_dir=tmp_path / "f")  # no pose topic: /tf odom -> base_link
    np.testing.assert_allclose(seq.positions[:, 1], 0.25 * np.arange(4))
    mapped = read_rosbag(bag, pose_frame="map", base_frame="odom", frames_dir=tmp_path / "f")
    np.testing.assert_allclose(mapped.positions[:, 1], 100.0)
    with pytest.raises(InputError, match=r"no odom -> camera transform on /tf \(transforms: "):
        read_rosbag(bag, base_frame="camera", frames_dir=tmp_path / "f")
    # a chain of transforms: map -> odom -> base_link, composed
    chained = read_rosbag(bag, pose_frame="map", frames_dir=tmp_path / "f")
    np.testing.assert_allclose(chained.positions[:, 1], 100.0 + 0.25 * np.arange(4))
    turned = _tf_bag(tmp_path / "tf-turned", yaw=np.pi / 2)
    seq = read_rosbag(turned, pose_frame="map", frames_dir=tmp_path / "t")
    np.testing.assert_allclose(seq.positions[:, 0], -0.25 * np.arange(4), atol=1e-9)
    np.testing.assert_allclose(seq.positions[:, 1], 100.0)
    np.testing.assert_allclose(seq.headings, np.pi / 2)
    plain = write_test_bag(tmp_path / "plain.bag", frames=2)
    with pytest.raises(InputError, match="need a tf2_msgs/msg/TFMessage topic"):
        read_rosbag(plain, pose_frame="odom", frames_dir=tmp_path / "g")
