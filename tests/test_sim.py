"""The synthetic world (topomap.sim): format, determinism, ground truth, motion, conditions."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.sim import (
    CLASSES,
    NO_ODOMETRY_NOISE,
    Camera,
    Renderer,
    build_world,
    simulate,
    trajectory,
)
from topomap.sim.textures import DOOR, FLOOR, WALL

SMALL = {"frames": 6, "width": 64, "height": 48, "quiet": True}


@pytest.fixture(scope="module")
def world():
    return build_world(0)


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(tmp_path_factory.mktemp("sim") / "seq", seed=3, **SMALL)


@pytest.fixture(scope="module")
def run400(world):
    return trajectory(world, 400, seed=0, traverse=0)


def _runs(labels) -> list[tuple[str, int, int]]:
    """(label, first, last) of each maximal run of equal labels."""
    out, start = [], 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((labels[start], start, i - 1))
            start = i
    return out


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["name", "timestamp", "x", "y", "heading"]
    return [r[0] for r in rows[1:]], np.array([[float(v) for v in r[1:]] for r in rows[1:]])


# ---- folder format and determinism ------------------------------------------------------------


def test_folder_has_the_sequence_format(seq: Path, world) -> None:
    names = sorted(p.stem for p in (seq / "images").glob("*.png"))
    assert names == [f"{i:06d}" for i in range(6)]
    for sub in ("masks", "depth"):
        assert sorted(p.stem for p in (seq / sub).glob("*.png")) == names
    img = cv2.imread(str(seq / "images" / "000002.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(seq / "masks" / "000002.png"), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(seq / "depth" / "000002.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert mask.shape == (48, 64) and mask.dtype == np.uint8
    assert depth.shape == (48, 64) and depth.dtype == np.uint16
    manifest = json.loads((seq / "manifest.json").read_text())
    assert manifest["format"] == "topomap-sequence" and manifest["version"] == 1
    assert manifest["depth_scale"] == 1000
    assert (manifest["seed"], manifest["traverse"], manifest["condition"]) == (3, 0, "cloudy")
    assert manifest["params"]["camera"]["width"] == 64
    classes = json.loads((seq / "classes.json").read_text())
    assert classes == {str(k): v for k, v in CLASSES.items()}
    odo_names, odo = _read_csv(seq / "poses.csv")
    gt_names, gt = _read_csv(seq / "gt_poses.csv")
    assert odo_names == gt_names == names
    assert np.all(np.diff(gt[:, 0]) > 0) and np.array_equal(odo[:, 0], gt[:, 0])
    assert np.all(np.abs(gt[:, 3]) <= np.pi + 1e-6)  # 6 decimals in the file
    labels = dict(line.split() for line in (seq / "labels.txt").read_text().splitlines())
    assert list(labels) == names
    for n, (_, x, y, _) in zip(names, gt, strict=True):
        assert labels[n] == world.place_at(x, y)


def test_masks_and_depth_are_consistent(seq: Path) -> None:
    classes = {int(k) for k in json.loads((seq / "classes.json").read_text())}
    for p in sorted((seq / "masks").glob("*.png")):
        mask = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(seq / "depth" / p.name), cv2.IMREAD_UNCHANGED)
        assert set(np.unique(mask).tolist()) <= classes
        assert (mask == WALL).any() and (mask == FLOOR).any()
        assert (depth[mask == WALL] > 0).all()
        assert (depth[mask == FLOOR] > 0).all()
        # the camera is 1 m up and 60 deg wide: nothing is nearer than the robot's clearance
        assert depth[depth > 0].min() > 250


def test_same_seed_same_bytes_other_seed_other_bytes(seq: Path, tmp_path: Path) -> None:
    again = simulate(tmp_path / "again", seed=3, **SMALL)
    other = simulate(tmp_path / "other", seed=4, **SMALL)
    files = sorted(p.relative_to(seq) for p in seq.rglob("*") if p.is_file())
    assert len(files) == 6 * 3 + 5
    for f in files:
        assert (seq / f).read_bytes() == (again / f).read_bytes(), f
    assert (seq / "poses.csv").read_bytes() != (other / "poses.csv").read_bytes()
    assert (seq / "images/000003.png").read_bytes() != (other / "images/000003.png").read_bytes()


def test_bad_arguments_and_existing_folders(tmp_path: Path, seq: Path) -> None:
    with pytest.raises(InputError, match="frames"):
        simulate(tmp_path / "a", frames=1, quiet=True)
    with pytest.raises(InputError, match="unknown condition"):
        simulate(tmp_path / "b", condition="foggy", **SMALL)
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not empty"):
        simulate(other, **SMALL)
    with pytest.raises(InputError, match="not a topomap sequence"):
        simulate(other, overwrite=True, **SMALL)
    assert (other / "notes.txt").read_text() == "keep me"
    target = simulate(tmp_path / "sim", seed=1, **SMALL)
    simulate(target, seed=3, overwrite=True, **SMALL)
    assert (target / "poses.csv").read_bytes() == (seq / "poses.csv").read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


# ---- ground truth, route and motion ---------------------------------------------------------


def test_label_is_the_room_holding_the_true_pose(world, run400) -> None:
    t = world.plan.wall_thickness
    for (x, y, _), lab in zip(run400.poses, run400.labels, strict=True):
        r = world.plan.room(lab)
        assert r.x0 - t <= x <= r.x1 + t and r.y0 - t <= y <= r.y1 + t
        inside = [q.label for q in world.plan.rooms if q.contains(x, y)]
        assert inside in ([], [lab])


def test_every_room_is_visited_and_some_revisited(world, run400) -> None:
    assert set(run400.labels) == set(world.labels)
    visits = [lab for lab, _, _ in _runs(run400.labels)]
    assert visits.count("2PO") >= 2
    assert visits.count("CR") >= 6


def test_rooms_are_traversed_in_both_directions(world, run400) -> None:
    labels = np.array(run400.labels)
    h = run400.poses[:, 2]
    cr = labels == "CR"
    assert (np.cos(h[cr]) > 0.9).mean() > 0.15 and (np.cos(h[cr]) < -0.9).mean() > 0.15
    # the two-person office is driven round clockwise once and anticlockwise once
    cx, cy = world.plan.room("2PO").centre
    turns = []
    for lab, a, b in _runs(run400.labels):
        if lab == "2PO":
            ang = np.unwrap(
                np.arctan2(run400.poses[a : b + 1, 1] - cy, run400.poses[a : b + 1, 0] - cx)
            )
            turns.append(ang[-1] - ang[0])
    assert len(turns) == 2 and turns[0] * turns[1] < 0 and min(abs(t) for t in turns) > 4.0


def test_motion_is_realistic_and_clear_of_walls(world) -> None:
    run = trajectory(world, 1600)
    dt = np.diff(run.timestamps)
    assert (dt > 0).all() and 4.0 < 1 / np.median(dt) < 6.5  # about COLD's 5 Hz
    speed = np.hypot(*np.diff(run.poses[:, :2], axis=0).T) / dt
    assert speed.max() < 0.5 and 0.2 < speed.mean() < 0.45
    turn = np.abs(np.diff(np.unwrap(run.poses[:, 2]))) / dt
    assert turn.max() < 1.0
    assert min(world.clearance(x, y) for x, y in run.poses[::4, :2]) >= 0.3


def test_odometry_drifts_only_with_noise(world) -> None:
    exact = trajectory(world, 300, odometry=NO_ODOMETRY_NOISE)
    assert np.allclose(exact.odometry, exact.poses, atol=1e-9)
    noisy = trajectory(world, 300)
    err = np.hypot(*(noisy.odometry[:, :2] - noisy.poses[:, :2]).T)
    assert err[0] == 0 and 0.05 < err.max() < 5.0
    assert np.array_equal(noisy.poses, exact.poses)  # noise never moves the true path


def test_traverse_1_differs_but_visits_the_same_rooms(world) -> None:
    a = trajectory(world, 400, seed=0, traverse=0)
    b = trajectory(world, 400, seed=0, traverse=1)
    assert [r[0] for r in _runs(a.labels)] == [r[0] for r in _runs(b.labels)]
    assert b.timestamps[0] == pytest.approx(86400.0)
    assert abs(a.duration - b.duration) > 0.5
    assert np.abs(a.poses[:, :2] - b.poses[:, :2]).max() > 0.05
    assert build_world(0) is world  # the building does not depend on the run


# ---- rendering and conditions -------------------------------------------------------------------


def test_depth_is_geometrically_exact(world) -> None:
    cam = Camera(width=64, height=48)
    view = Renderer(world, cam).render((8.0, 1.1, 0.0), "cloudy", noise_seed=None)
    # facing the corridor's east end wall, 9 m away, head on: depth is 9 m across it
    assert np.allclose(view.depth[20:28, 28:36], 9.0, atol=1e-3)
    # bottom row, floor: depth = camera height * focal / (row offset from the horizon)
    r = cam.height - 1
    assert view.mask[r, 32] == FLOOR
    assert view.depth[r, 32] == pytest.approx(cam.height_m * cam.focal / (r + 0.5 - 24), rel=1e-5)


def test_conditions_change_light_not_geometry(world, run400) -> None:
    r = Renderer(world, Camera(width=96, height=72))
    poses = run400.poses[::40]
    stats = {}
    for cond in ("cloudy", "sunny", "night"):
        views = [r.render(p, cond, noise_seed=i) for i, p in enumerate(poses)]
        rgb = np.stack([v.rgb for v in views]).astype(float)
        stats[cond] = (rgb.mean(), rgb[..., 0].mean() / rgb[..., 2].mean())
        if cond == "cloudy":
            ref = views
        else:
            for v, w0 in zip(views, ref, strict=True):
                assert np.array_equal(v.mask, w0.mask) and np.array_equal(v.depth, w0.depth)
                assert np.abs(v.rgb.astype(int) - w0.rgb).mean() > 8
    assert stats["night"][0] < stats["cloudy"][0] - 10
    assert stats["night"][1] > stats["cloudy"][1] + 0.1  # tungsten light is red-heavy
    assert stats["sunny"][1] > stats["cloudy"][1] + 0.05
    assert stats["sunny"][0] > stats["cloudy"][0]


def test_orb_finds_enough_keypoints(world) -> None:
    run = trajectory(world, 1600, seed=2)
    r = Renderer(world)
    orb = cv2.ORB_create(nfeatures=300)
    counts = []
    for i in range(0, 1600, 40):
        grey = cv2.cvtColor(r.render(run.poses[i], "cloudy", noise_seed=i).rgb, cv2.COLOR_RGB2GRAY)
        counts.append(len(orb.detect(grey, None)))
    assert np.mean(np.array(counts) >= 150) >= 0.95, sorted(counts)[:5]


def test_mask_classes_mark_doors_windows_and_furniture(world, run400) -> None:
    r = Renderer(world, Camera(width=80, height=60))
    seen = set()
    for i in range(0, 400, 8):
        seen |= set(np.unique(r.render(run400.poses[i], noise_seed=None).mask).tolist())
    assert seen <= set(CLASSES) and {DOOR, 5, 6, 7, 8} <= seen


def test_plot_world_draws_plan_and_strip(world, tmp_path: Path) -> None:
    from topomap.sim import plot_world

    fig = plot_world(
        world, trajectory(world, 50), camera=Camera(width=48, height=36), path=tmp_path / "w.png"
    )
    assert len(fig.axes) == 6 and (tmp_path / "w.png").stat().st_size > 10_000
