"""ROS 1 ``.bag`` files and ROS 2 bag folders (``.db3`` / ``.mcap``), read with ``rosbags``.

No ROS install is needed: `rosbags <https://gitlab.com/ternaris/rosbags>`_ is pure Python.

- **Images**: ``sensor_msgs/Image`` (``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``,
  ``mono16``, ``8UC1``, ``8UC3``) and ``sensor_msgs/CompressedImage`` (JPEG / PNG). With one
  image topic in the bag it is used; with several, ``image_topic`` must name one (the error
  lists them). Frame times are the messages' header stamps (the recording times when every
  stamp is zero); frames are named ``000000``, ``000001``, ... in bag order.
- **Poses**: ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` or
  ``geometry_msgs/PoseWithCovarianceStamped`` (``pose_topic``; taken automatically when the
  bag has exactly one such topic), or the ``pose_frame`` -> ``base_frame`` transforms of
  ``/tf`` (``tf2_msgs/TFMessage``; default ``odom`` -> ``base_link``, used when the bag has no
  pose topic; a chain such as ``odom -> base_footprint -> base_link``, on ``/tf`` and
  ``/tf_static``, is composed: the moving link's stamps, every other link's transform nearest
  in time, :func:`compose_chain`). Each frame gets the pose nearest in time, at most
  ``max_time_diff`` seconds away; heading = yaw of the pose's x axis.
- The decoded frames are written once as PNG files to a cache folder
  (``frames_dir``, default ``$TOPOMAP_CACHE/bags/<key>`` keyed by the bag's path, size,
  modification time and topic), so features, the viewer and every later run read plain images.

Examples
--------
>>> import tempfile
>>> from topomap.io.formats.rosbag import write_test_bag
>>> d = Path(tempfile.mkdtemp())
>>> bag = write_test_bag(d / "run.bag", frames=3)
>>> [(t.name, t.msgtype, t.count) for t in inspect_bag(bag).topics]
[('/camera/image_raw', 'sensor_msgs/msg/Image', 3), ('/odom', 'nav_msgs/msg/Odometry', 3)]
>>> seq = read_rosbag(bag, frames_dir=d / "frames")
>>> len(seq), seq.positions[:, 0].tolist(), seq.image(0).shape
(3, [0.0, 0.5, 1.0], (120, 160, 3))
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.featurecache import default_cache_dir
from topomap.io.formats.common import (
    NO_SIDECARS,
    ReadOptions,
    SequenceReader,
    Sidecars,
    assemble,
    check_increasing,
    check_offset,
    check_unmatched,
    match_times,
)
from topomap.io.images import imdecode
from topomap.io.poses import associate, heading_from_rotation, quaternion_to_rotation
from topomap.types import Sequence

__all__ = [
    "IMAGE_TYPES",
    "POSE_TYPES",
    "READER",
    "TF_TYPE",
    "BagInfo",
    "TopicInfo",
    "compose_chain",
    "inspect_bag",
    "is_bag",
    "read_rosbag",
    "tf_chain",
    "write_test_bag",
]

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
TF_TYPE = "tf2_msgs/msg/TFMessage"
# channels of the raw image encodings read, and whether they are RGB-ordered
_ENCODINGS = {
    "rgb8": (3, True),
    "bgr8": (3, False),
    "rgba8": (4, True),
    "bgra8": (4, False),
    "mono8": (1, False),
    "8uc1": (1, False),
    "8uc3": (3, False),
    "mono16": (1, False),
    "16uc1": (1, False),
}
_FRAMES_VERSION = 1


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, message type, message count, mean rate (Hz, None if < 2)."""

    name: str
    msgtype: str
    count: int
    rate: float | None


@dataclass(frozen=True)
class BagInfo:
    """What :func:`inspect_bag` found."""

    path: Path
    duration: float
    topics: tuple[TopicInfo, ...]

    def table(self) -> str:
        """The topics as a text table (``topomap inspect``)."""
        width = max([len(t.name) for t in self.topics] + [5])
        tw = max([len(t.msgtype) for t in self.topics] + [4])
        lines = [f"{self.path}: {len(self.topics)} topics, {self.duration:.1f} s"]
        lines.append(f"{'topic':<{width}}  {'type':<{tw}}  {'count':>7}  {'rate':>8}")
        for t in self.topics:
            rate = f"{t.rate:.1f} Hz" if t.rate is not None else "-"
            lines.append(f"{t.name:<{width}}  {t.msgtype:<{tw}}  {t.count:>7}  {rate:>8}")
        return "\n".join(lines)


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file, or a ROS 2 bag folder (``metadata.yaml``)."""
    path = Path(path)
    if path.is_file():
        return path.suffix.lower() == ".bag"
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _reader(path: Path) -> Any:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # a dependency of topomap; only a broken install lacks it
        raise InputError(path, "reading ROS bags needs the 'rosbags' package") from None
    if not is_bag(path):
        raise InputError(path, "not a ROS bag (a .bag file, or a folder with metadata.yaml)")
    try:
        reader = AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types per storage format
        raise InputError(path, f"cannot open the bag ({type(exc).__name__}: {exc})") from None
    return reader


def inspect_bag(path: str | Path) -> BagInfo:
    """Topics, types, message counts and rates of a bag."""
    path = Path(path)
    reader = _reader(path)
    try:
        times: dict[str, list[int]] = {}
        for con, t, _ in reader.messages():
            times.setdefault(con.topic, []).append(t)
        topics = []
        for con in sorted(reader.connections, key=lambda c: c.topic):
            ts = times.get(con.topic, [])
            span = (max(ts) - min(ts)) / 1e9 if len(ts) > 1 else 0.0
            rate = (len(ts) - 1) / span if span > 0 else None
            topics.append(TopicInfo(con.topic, con.msgtype, len(ts), rate))
        return BagInfo(path, reader.duration / 1e9, tuple(topics))
    finally:
        reader.close()


def _pick(reader: Any, path: Path, wanted: str | None, types: tuple[str, ...], what: str) -> Any:
    """The connection of topic ``wanted``, or the only one of ``types`` (None if none)."""
    cons = [c for c in reader.connections if c.msgtype in types]
    if wanted is not None:
        hit = [c for c in reader.connections if c.topic == wanted]
        if not hit:
            have = ", ".join(sorted(c.topic for c in cons)) or "none"
            raise InputError(path, f"no topic {wanted!r} (the {what} topics: {have})")
        if hit[0].msgtype not in types:
            raise InputError(
                path, f"topic {wanted!r} is {hit[0].msgtype}, not an {what} ({', '.join(types)})"
            )
        return hit[0]
    topics = sorted({c.topic for c in cons})
    if len(topics) > 1:
        flag = "--image-topic" if what == "image" else "--pose-topic"
        raise InputError(
            path, f"{len(topics)} {what} topics ({', '.join(topics)}): choose one with {flag}"
        )
    return cons[0] if cons else None


def _stamp(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _decode(msg: Any, msgtype: str, path: Path, i: int) -> np.ndarray:
    """(H, W, 3) uint8 BGR of image message ``i``."""
    data = np.asarray(msg.data, dtype=np.uint8)
    if msgtype.endswith("CompressedImage"):
        img = imdecode(data)
        if img is None:
            raise InputError(path, f"image message {i}: cannot decode its {msg.format!r} data")
        return img
    enc = str(msg.encoding).lower()
    if enc not in _ENCODINGS:
        raise InputError(
            path,
            f"image message {i}: encoding {msg.encoding!r} is not read "
            f"(supported: {', '.join(sorted(_ENCODINGS))})",
        )
    ch, rgb = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    wide = enc in ("mono16", "16uc1")
    row = w * ch * (2 if wide else 1)
    if h <= 0 or w <= 0 or step < row or len(data) < h * step:
        raise InputError(path, f"image message {i}: {len(data)} bytes for {w} x {h} {enc}")
    rows = data[: h * step].reshape(h, step)[:, :row]
    if wide:
        big = bool(msg.is_bigendian)
        img16 = np.ascontiguousarray(rows).view(">u2" if big else "<u2").reshape(h, w)
        return cv2.cvtColor((img16 >> 8).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    img = np.ascontiguousarray(rows).reshape(h, w, ch)
    if ch == 1:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if ch == 4:
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR if rgb else cv2.COLOR_BGRA2BGR)
    return cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if rgb else img


def _bag_key(path: Path, topic: str) -> str:
    h = hashlib.sha256(f"{_FRAMES_VERSION}|{topic}".encode())
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    for f in files:
        if f.is_file():
            st = f.stat()
            h.update(os.fsencode(f.resolve()) + f"|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:32]


def _write_frames(images: Iterator[np.ndarray], folder: Path) -> list[Path]:
    """Write the frames as PNG into ``folder`` (all or nothing: built aside, then renamed)."""
    if (folder / "done").is_file():
        return sorted(folder.glob("*.png"))
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    try:
        for i, img in enumerate(images):
            if not cv2.imwrite(str(tmp / f"{i:06d}.png"), img):
                raise InputError(tmp, f"cannot write frame {i}")
        (tmp / "done").write_text("ok\n")
        if folder.exists():  # an unfinished earlier run
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(folder.glob("*.png"))


def read_rosbag(
    path: str | Path,
    *,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    pose_frame: str | None = None,
    base_frame: str | None = None,
    max_time_diff: float = 0.05,
    time_offset: float = 0.0,
    unmatched: str = "error",
    frames_dir: Path | None = None,
    sidecars: Sidecars = NO_SIDECARS,
) -> Sequence:
    """Read the frames (and poses) of a ROS 1 or ROS 2 bag (module docstring).

    Parameters
    ----------
    path : path
        A ``.bag`` file or a ROS 2 bag folder.
    image_topic, pose_topic : str or None
        Topics to read; None: the bag's only image / pose topic (no poses when it has none).
        ``pose_topic`` may name a ``tf2_msgs/TFMessage`` topic (``/tf``).
    pose_frame, base_frame : str or None
        The transform read from ``/tf`` (parent and child frame; default ``odom`` and
        ``base_link``), directly or through a chain of frames. Given, they must be found.
    max_time_diff : float
        Seconds between a frame and the pose given to it, at most.
    time_offset : float
        Seconds added to the pose stamps before the association (camera-to-odometry clock
        offset).
    unmatched : {"error", "drop"}
        Frames without a pose that close: an error naming the first, or left out.
    frames_dir : path or None
        Where the decoded frames go (default: a cache folder keyed by the bag).
    sidecars : Sidecars
        A ``<frame name> <label>`` file (frame names ``000000``, ...), and whether to check
        every decoded frame file up front (:class:`~topomap.io.formats.common.Sidecars`);
        masks and depth are not read from bags.
    """
    path = Path(path)
    if sidecars.masks is not None or sidecars.depth is not None:
        raise InputError(path, "masks and depth are not read from bags")
    check_unmatched(unmatched)
    reader = _reader(path)
    try:
        img_con = _pick(reader, path, image_topic, IMAGE_TYPES, "image")
        if img_con is None:
            have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
            raise InputError(
                path, f"no image topic (sensor_msgs/Image or CompressedImage; topics: {have})"
            )
        tf_cons = [c for c in reader.connections if c.msgtype == TF_TYPE]
        wanted_tf = pose_topic is not None and any(c.topic == pose_topic for c in tf_cons)
        pose_con = None if wanted_tf else _pick(reader, path, pose_topic, POSE_TYPES, "pose")
        use_tf = wanted_tf or (pose_con is None and bool(tf_cons))
        if wanted_tf:
            tf_cons = [c for c in tf_cons if c.topic == pose_topic]
        if (pose_frame is not None or base_frame is not None) and not tf_cons:
            raise InputError(path, f"--pose-frame / --base-frame need a {TF_TYPE} topic (/tf)")
        stamps: list[int] = []
        recorded: list[int] = []

        def frames() -> Iterator[np.ndarray]:
            for i, (con, t, raw) in enumerate(reader.messages(connections=[img_con])):
                msg = reader.deserialize(raw, con.msgtype)
                stamps.append(_stamp(msg))
                recorded.append(t)
                yield _decode(msg, con.msgtype, path, i)

        folder = (
            Path(frames_dir)
            if frames_dir is not None
            else (default_cache_dir() / "bags" / _bag_key(path, img_con.topic))
        )
        done = (folder / "done").is_file()
        paths = _write_frames(frames(), folder)
        if done:  # frames from an earlier run: read the stamps without decoding
            for con, t, raw in reader.messages(connections=[img_con]):
                stamps.append(_stamp(reader.deserialize(raw, con.msgtype)))
                recorded.append(t)
        if len(paths) != len(stamps):
            raise InputError(folder, f"{len(paths)} frame files for {len(stamps)} image messages")
        use = stamps if all(s > 0 for s in stamps) else recorded
        times = np.asarray(use, dtype=np.float64) / 1e9
        check_increasing(times, path, lambda i: f"image message {i}")
        positions = headings = None
        keep = np.arange(len(times))
        pt: list[int] = []
        xyz: list[list[float]] = []
        quat: list[list[float]] = []
        pose_name = ""
        if pose_con is not None:
            pose_name = pose_con.topic
            for con, _, raw in reader.messages(connections=[pose_con]):
                msg = reader.deserialize(raw, con.msgtype)
                pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
                pt.append(_stamp(msg))
                xyz.append([pose.position.x, pose.position.y, pose.position.z])
                o = pose.orientation
                quat.append([o.x, o.y, o.z, o.w])
            if not pt:
                raise InputError(path, f"pose topic {pose_con.topic!r} has no messages")
        elif use_tf:
            parent = (pose_frame or "odom").strip("/")
            child = (base_frame or "base_link").strip("/")
            pose_name = f"{tf_cons[0].topic} ({parent} -> {child})"
            links: dict[tuple[str, str], list[tuple[int, list[float], list[float]]]] = {}
            for con, _, raw in reader.messages(connections=tf_cons):
                for tr in reader.deserialize(raw, con.msgtype).transforms:
                    pair = (tr.header.frame_id.strip("/"), tr.child_frame_id.strip("/"))
                    v, q = tr.transform.translation, tr.transform.rotation
                    links.setdefault(pair, []).append(
                        (_stamp(tr), [v.x, v.y, v.z], [q.x, q.y, q.z, q.w])
                    )
            seen = set(links)
            chain = tf_chain(seen, parent, child)
            if chain is not None:
                try:
                    pt, xyz, quat = compose_chain([links[pair] for pair in chain])
                except ValueError as exc:
                    raise InputError(path, f"{pose_name}: {exc}") from None
                if len(chain) > 1:
                    pose_name += " via " + " -> ".join(a for a, _ in chain[1:])
            explicit = wanted_tf or pose_frame is not None or base_frame is not None
            if not pt and explicit:
                pairs = ", ".join(f"{a} -> {b}" for a, b in sorted(seen)) or "none"
                raise InputError(
                    path,
                    f"no {parent} -> {child} transform on {tf_cons[0].topic} (transforms: "
                    f"{pairs}; choose with --pose-frame / --base-frame)",
                )
        if pt:
            order = np.argsort(pt, kind="stable")
            ref = np.asarray(pt, dtype=np.float64)[order] / 1e9 + check_offset(time_offset)
            keep, index = match_times(
                times,
                ref,
                max_time_diff,
                unmatched,
                path,
                lambda i, dt, lost: (
                    f"frame {i:06d}: no pose within {max_time_diff} s on "
                    f"{pose_name} (nearest {dt:.3f} s; unmatched='drop' leaves "
                    f"such frames out)"
                ),
                f"no frame has a pose within {max_time_diff} s",
            )
            sel = order[index]
            positions = np.asarray(xyz, dtype=np.float64)[sel]
            q = np.asarray(quat, dtype=np.float64)[sel]
            if (np.linalg.norm(q, axis=1) < 1e-9).any():
                raise InputError(path, f"a pose on {pose_name} has a zero quaternion")
            headings = heading_from_rotation(quaternion_to_rotation(q), "x")
    finally:
        reader.close()
    return assemble(
        root=None,
        source=path,
        image_paths=[paths[i] for i in keep],
        timestamps=times[keep],
        positions=positions,
        headings=headings,
        sidecars=sidecars,
    )


def tf_chain(pairs: set[tuple[str, str]], parent: str, child: str) -> list[tuple[str, str]] | None:
    """The links (parent, child) from ``parent`` down to ``child`` in a transform tree.

    Each frame has one parent in a tf tree; the chain is found by walking up from ``child``.
    None when ``child`` does not descend from ``parent`` (or the tree has a cycle).

    Examples
    --------
    >>> tf_chain({("odom", "base_footprint"), ("base_footprint", "base_link"),
    ...           ("map", "odom")}, "odom", "base_link")
    [('odom', 'base_footprint'), ('base_footprint', 'base_link')]
    >>> tf_chain({("odom", "base_link")}, "map", "base_link") is None
    True
    """
    if (parent, child) in pairs:
        return [(parent, child)]
    up = {c: p for p, c in sorted(pairs)}
    chain: list[tuple[str, str]] = []
    node = child
    while node != parent:
        if node not in up or len(chain) > len(pairs):
            return None
        chain.append((up[node], node))
        node = up[node]
    return chain[::-1]


def compose_chain(
    links: list[list[tuple[int, list[float], list[float]]]],
) -> tuple[list[int], list[list[float]], list[list[float]]]:
    """Stamped transforms of a chain of links, composed parent to child.

    ``links[k]`` holds the (stamp ns, translation xyz, quaternion xyzw) samples of link k. The
    stamps are those of the link with the most samples (the moving one, e.g.
    ``odom -> base_footprint``); every other link contributes its sample nearest in time (a
    static link its only one).

    Examples
    --------
    >>> moving = [(1, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]), (2, [2.0, 0.0, 0.0], [0, 0, 0, 1])]
    >>> mount = [(0, [0.0, 0.5, 0.0], [0.0, 0.0, 0.0, 1.0])]
    >>> t, xyz, q = compose_chain([moving, mount])
    >>> t, [[round(v, 6) for v in p] for p in xyz]
    ([1, 2], [[1.0, 0.5, 0.0], [2.0, 0.5, 0.0]])
    """
    from scipy.spatial.transform import Rotation

    if len(links) == 1:
        samples = links[0]
        return [s[0] for s in samples], [s[1] for s in samples], [s[2] for s in samples]
    ref = max(range(len(links)), key=lambda k: len(links[k]))
    stamps = [s[0] for s in links[ref]]
    pos = np.zeros((len(stamps), 3))
    rot = Rotation.identity(len(stamps))
    for samples in links:
        order = sorted(range(len(samples)), key=lambda i: samples[i][0])
        st = np.array([samples[i][0] for i in order], np.float64) / 1e9
        near, _ = associate(np.asarray(stamps, np.float64) / 1e9, st, np.inf)
        pick = [order[i] for i in near]
        t = np.array([samples[i][1] for i in pick], np.float64)
        q = np.array([samples[i][2] for i in pick], np.float64)
        if (np.linalg.norm(q, axis=1) < 1e-9).any():
            raise ValueError("a transform of the chain has a zero quaternion")
        pos = pos + rot.apply(t)
        rot = rot * Rotation.from_quat(q)
    return stamps, pos.tolist(), rot.as_quat().tolist()


def write_test_bag(
    path: Path, *, frames: int = 3, ros2: bool = False, compressed: bool = False
) -> Path:
    """A small bag for examples and tests: a textured camera topic and odometry along x.

    ``frames`` 160 x 120 images on ``/camera/image_raw`` (``rgb8``, or JPEG on
    ``/camera/image_raw/compressed``) at 2 Hz, and ``nav_msgs/Odometry`` on ``/odom`` moving
    0.5 m per frame along x. ROS 1 (``.bag`` file) or ROS 2 (a folder).
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    types = store.types
    header_t, time_t = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    serialize = store.serialize_cdr if ros2 else store.serialize_ros1

    def header(i: int) -> Any:
        stamp = time_t(sec=1 + i // 2, nanosec=(i % 2) * 500_000_000)
        if ros2:
            return header_t(stamp=stamp, frame_id="camera")
        return header_t(seq=i, stamp=stamp, frame_id="camera")

    if ros2:
        from rosbags.rosbag2 import Writer as Writer2

        writer: Any = Writer2(path, version=9)
    else:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(path)
    rng = np.random.default_rng(0)
    with writer:
        img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        topic = "/camera/image_raw/compressed" if compressed else "/camera/image_raw"
        cam = writer.add_connection(topic, img_type, typestore=store)
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        for i in range(frames):
            t = (1 + i // 2) * 1_000_000_000 + (i % 2) * 500_000_000
            rgb = cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), (3, 3), 0)
            if compressed:
                _, buf = cv2.imencode(".jpg", rgb)
                msg = types[img_type](header=header(i), format="jpeg", data=buf.ravel())
            else:
                msg = types[img_type](
                    header=header(i),
                    height=120,
                    width=160,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=160 * 3,
                    data=cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB).ravel(),
                )
            writer.write(cam, t, serialize(msg, img_type))
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.5 * i, y=0.0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            cov = np.zeros(36, np.float64)
            od = types["nav_msgs/msg/Odometry"](
                header=header(i),
                child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=types["geometry_msgs/msg/Twist"](
                        linear=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                    ),
                    covariance=cov,
                ),
            )
            writer.write(odom, t, serialize(od, "nav_msgs/msg/Odometry"))
    return Path(path)


def _read(path: Path, o: ReadOptions) -> Sequence:
    return read_rosbag(
        path,
        image_topic=o.image_topic,
        pose_topic=o.pose_topic,
        pose_frame=o.pose_frame,
        base_frame=o.base_frame,
        max_time_diff=o.max_time_diff,
        time_offset=o.time_offset,
        unmatched=o.unmatched,
        sidecars=o.sidecars(),
    )


#: ``fmt="rosbag"`` of :func:`topomap.io.sequences.read_sequence`
READER = SequenceReader(
    _read,
    "any",
    takes_poses=False,
    times_poses=True,
    description="ROS 1 .bag file or ROS 2 bag folder (images, odometry / pose topics)",
)
