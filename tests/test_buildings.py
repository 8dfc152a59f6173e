"""Procedural buildings (topomap.sim.buildings, topomap.sim.routes): valid plans, valid routes,
determinism, and the embedded building unchanged."""

from __future__ import annotations

import json
from collections import Counter
from itertools import combinations
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
import pytest

from topomap.errors import InputError
from topomap.sim import simulate
from topomap.sim.buildings import KINDS, building_styles, random_plan
from topomap.sim.plan import Door, FloorPlan, Room
from topomap.sim.routes import plan_route
from topomap.sim.trajectory import plan_trajectory

SEEDS = range(24)  # world seeds of the property tests


@pytest.fixture(scope="module")
def plans() -> dict[int, FloorPlan]:
    return {s: random_plan(s) for s in SEEDS}


def _surfaces(plan: FloorPlan) -> tuple[np.ndarray, np.ndarray]:
    """End points (S, 2) of every surface standing on the floor."""
    segs = [s for s in plan.segments() if s.z0 < 0.5]
    return np.array([s.a for s in segs]), np.array([s.b for s in segs])


def _clearance(plan: FloorPlan, xy: np.ndarray, surfaces=None) -> np.ndarray:
    """(N,) distance of each point to the nearest surface standing on the floor."""
    a, b = surfaces if surfaces is not None else _surfaces(plan)
    e = b - a
    p = xy[:, None, :]
    t = np.clip(((p - a) * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
    return np.hypot(*(a + t[..., None] * e - p).transpose(2, 0, 1)).min(axis=1)


def _in_free_space(plan: FloorPlan, x: float, y: float) -> bool:
    """Inside a room rectangle, or in a door's gap."""
    if any(r.contains(x, y) for r in plan.rooms):
        return True
    t2 = plan.wall_thickness / 2 + 1e-6
    for d in plan.doors:
        along, across = (x - d.x, y - d.y) if d.axis == "y" else (y - d.y, x - d.x)
        if abs(along) <= d.width / 2 and abs(across) <= t2:
            return True
    return False


# ---- the plans ---------------------------------------------------------------------------------


def test_plans_have_5_to_15_places_of_many_kinds(plans) -> None:
    kinds = Counter()
    for plan in plans.values():
        assert 5 <= len(plan.labels) <= 15
        assert plan.labels[0] == "CR" and plan.name == "random"
        kinds.update({r.kind for r in plan.rooms})
    assert kinds["corridor"] == len(plans)
    assert len(kinds) >= 9  # the corridor and at least 8 kinds of room, over these buildings
    assert set(kinds) <= {"corridor", *KINDS}


def test_corridors_come_in_every_shape_and_length(plans) -> None:
    shapes = Counter()
    for plan in plans.values():
        arms = [r for r in plan.rooms if r.kind == "corridor"]
        assert {r.place_label for r in arms} == {"CR"}
        openings = [
            d for d in plan.doors if not d.frame and all(x.startswith("CR") for x in d.rooms)
        ]
        # arms meet through full-width, frameless openings; a loop has as many as arms
        assert len(openings) in (len(arms) - 1, len(arms))
        length = sum(max(r.x1 - r.x0, r.y1 - r.y0) for r in arms)
        assert 10.0 - 1e-9 <= length <= 75.0
        shapes[(len(arms), len(openings) == len(arms))] += 1
    assert shapes[(1, False)] and shapes[(2, False)] and shapes[(4, True)]  # straight, L/T, loop


def test_rooms_do_not_overlap_and_sizes_follow_their_kind(plans) -> None:
    for plan in plans.values():
        t = plan.wall_thickness
        for a, b in combinations(plan.rooms, 2):
            apart = (
                a.x1 + t <= b.x0 + 1e-6
                or b.x1 + t <= a.x0 + 1e-6
                or a.y1 + t <= b.y0 + 1e-6
                or b.y1 + t <= a.y0 + 1e-6
            )
            assert apart, (plan.name, a.label, b.label)
        for r in plan.rooms:
            if r.kind == "corridor":
                assert 1.8 - 1e-9 <= min(r.size) <= 2.6 + 1e-9
                continue
            w, d = sorted(r.size)
            k = KINDS[r.kind]
            lo = min(k.width[0], k.depth[0])
            assert w >= lo - 1e-9 and d <= max(k.width[1], k.depth[1]) + 1e-9
            if r.kind == "hall":
                assert w >= 8.0 and d >= 10.0


def _in_wall(d: Door, r: Room, t: float) -> bool:
    """The opening lies in one of ``r``'s walls, within its length."""
    if d.axis == "y":
        face = min(abs(d.y - (r.y1 + t / 2)), abs(d.y - (r.y0 - t / 2)))
        return face < 1e-6 and r.x0 - 1e-6 <= d.x - d.width / 2 <= d.x + d.width / 2 <= r.x1 + 1e-6
    face = min(abs(d.x - (r.x1 + t / 2)), abs(d.x - (r.x0 - t / 2)))
    return face < 1e-6 and r.y0 - 1e-6 <= d.y - d.width / 2 <= d.y + d.width / 2 <= r.y1 + 1e-6


def test_doors_sit_in_both_walls_and_connect_every_place(plans) -> None:
    two_doors = 0
    for plan in plans.values():
        g = nx.Graph()
        g.add_nodes_from(r.label for r in plan.rooms)
        doors_of: Counter = Counter()
        for d in plan.doors:
            for label in d.rooms:
                assert _in_wall(d, plan.room(label), plan.wall_thickness), (d, label)
                doors_of[label] += 1
            g.add_edge(*d.rooms)
        assert nx.is_connected(g)
        corridor_doors: Counter = Counter()
        for d in plan.doors:
            if d.rooms[0].startswith("CR") and not d.rooms[1].startswith("CR"):
                corridor_doors[d.rooms[1]] += 1
        for r in plan.rooms:
            if r.kind != "corridor":
                assert doors_of[r.label] in (1, 2, 3), r.label  # 2-3: a room with one behind it
                assert corridor_doors[r.label] <= 2
        two_doors += sum(n == 2 for n in corridor_doors.values())
    assert two_doors >= 3  # rooms with two doors onto the corridor exist


def test_furniture_stands_in_its_room_clear_of_the_loop(plans) -> None:
    for plan in plans.values():
        for b in plan.boxes:
            r = plan.room(b.room)
            assert r.x0 - 1e-9 <= b.x0 < b.x1 <= r.x1 + 1e-9
            assert r.y0 - 1e-9 <= b.y0 < b.y1 <= r.y1 + 1e-9
            (x0, y0), _, (x1, y1), _ = r.tour
            # the loop rectangle keeps at least 0.5 m from every piece of furniture
            dx = max(b.x0 - x1, x0 - b.x1, 0.0)
            dy = max(b.y0 - y1, y0 - b.y1, 0.0)
            assert max(dx, dy) >= 0.5 - 1e-9, (b, r.tour)


def test_plan_json_round_trip_and_determinism(plans) -> None:
    for s, plan in plans.items():
        text = json.dumps(plan.to_dict())
        assert FloorPlan.from_dict(json.loads(text)) == plan
        assert random_plan(s) == plan
    assert len({json.dumps(p.to_dict()) for p in plans.values()}) == len(plans)
    assert building_styles(3) == building_styles(3) != building_styles(4)
    with pytest.raises(ValueError, match="world seed"):
        random_plan(-1)


# ---- the routes --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runs(plans):
    """Run 0 of each building, its path kept 0.3 m clear of every surface as ``simulate``
    keeps it (jittered paths that come closer are drawn again with less jitter)."""
    out = {}
    for s, p in plans.items():
        surfaces = _surfaces(p)

        def clearance(x: float, y: float, plan: FloorPlan = p, ab=surfaces) -> float:
            return float(_clearance(plan, np.array([[x, y]]), ab)[0])

        out[s] = plan_trajectory(p, 3000, seed=0, traverse=0, clearance_fn=clearance)
    return out


def test_route_visits_every_place_and_revisits_some(plans, runs) -> None:
    for s, plan in plans.items():
        run = runs[s]
        assert set(run.labels) == set(plan.labels)
        visits = [v.lstrip("-") for v in run.route]
        assert set(visits) == set(plan.labels) - {"CR"}
        assert len(visits) > len(set(visits))  # at least one room visited twice


def test_labels_match_positions_and_no_frame_is_in_a_wall(plans, runs) -> None:
    for s, plan in plans.items():
        run = runs[s]
        xy = run.poses[:, :2]
        assert _clearance(plan, xy).min() >= 0.25, s
        for (x, y), label in zip(xy, run.labels, strict=True):
            assert _in_free_space(plan, x, y), (s, x, y)
            assert plan.place_at(x, y) == label
            inside = [r.place_label for r in plan.rooms if r.contains(x, y)]
            if inside:
                assert label == inside[0]


def test_every_corridor_arm_is_driven_both_ways(plans, runs) -> None:
    for s, plan in plans.items():
        run = runs[s]
        for r in plan.rooms:
            if r.kind != "corridor":
                continue
            inside = np.array([r.contains(x, y) for x, y in run.poses[:, :2]])
            axis = 0 if r.x1 - r.x0 >= r.y1 - r.y0 else 1
            step = np.diff(run.poses[:, axis])[inside[1:] & inside[:-1]]
            assert (step > 0.005).sum() > 10 and (step < -0.005).sum() > 10, (s, r.label)


def test_traverses_take_other_routes(plans) -> None:
    differ = 0
    for plan in list(plans.values())[:8]:
        a = plan_trajectory(plan, 500, seed=0, traverse=0)
        b = plan_trajectory(plan, 500, seed=0, traverse=1)
        assert set(a.labels) == set(b.labels)
        differ += a.route != b.route
    assert differ >= 6


def test_route_is_deterministic(plans) -> None:
    plan = plans[5]
    p1, v1 = plan_route(plan, np.random.default_rng(7))
    p2, v2 = plan_route(plan, np.random.default_rng(7))
    np.testing.assert_array_equal(p1, p2)
    assert v1 == v2
    r1 = plan_trajectory(plan, 200, seed=4, traverse=2)
    r2 = plan_trajectory(plan, 200, seed=4, traverse=2)
    np.testing.assert_array_equal(r1.poses, r2.poses)
    np.testing.assert_array_equal(r1.odometry, r2.odometry)


# ---- on disk -----------------------------------------------------------------------------------


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*.*"))}


def test_simulate_random_building_records_its_plan_same_bytes(tmp_path) -> None:
    kw = {"frames": 8, "width": 48, "height": 36, "quiet": True, "building": "random"}
    a = simulate(tmp_path / "a", world_seed=11, **kw)
    b = simulate(tmp_path / "b", world_seed=11, **kw)
    assert _files(a) == _files(b)
    manifest = json.loads((a / "manifest.json").read_text())
    assert manifest["building"] == "random" and manifest["world_seed"] == 11
    plan = FloorPlan.from_dict(manifest["params"]["plan"])
    assert plan == random_plan(11)
    assert set(manifest["params"]["places"]) == set(plan.labels)
    labels = [line.split()[1] for line in (a / "labels.txt").read_text().splitlines()]
    assert set(labels) <= set(plan.labels)
    with pytest.raises(InputError, match="building"):
        simulate(
            tmp_path / "c", building="castle", **{k: v for k, v in kw.items() if k != "building"}
        )


def test_freiburg_building_unchanged(tmp_path) -> None:
    """The embedded building gives what it gave before procedural buildings existed."""
    out = simulate(
        tmp_path / "f",
        frames=6,
        width=64,
        height=48,
        seed=3,
        traverse=1,
        world_seed=2,
        condition="night",
        quiet=True,
    )
    manifest = json.loads((out / "manifest.json").read_text())
    assert "building" not in manifest and "plan" not in manifest["params"]
    assert manifest["params"]["route"] == ["1PO", "2PO", "KT", "PA", "-2PO", "ST"]
    labels = [line.split()[1] for line in (out / "labels.txt").read_text().splitlines()]
    assert labels == ["CR", "2PO", "KT", "CR", "CR", "CR"]
    rows = (out / "gt_poses.csv").read_text().splitlines()[1:]
    poses = np.array([[float(v) for v in r.split(",")[1:]] for r in rows])
    np.testing.assert_allclose(
        poses,
        [
            [86400.000000, 0.800000, 1.100000, 0.000000],
            [86466.530335, 8.899208, -2.175011, -1.670355],
            [86532.940554, 10.876768, 3.043929, -3.063062],
            [86599.577247, 13.527697, 1.082585, 3.066011],
            [86665.929551, 3.214049, 1.100000, 3.141593],
            [86732.519939, 4.652717, 1.100000, -0.000000],
        ],
        atol=2e-6,
    )
    masks = [
        [0, 1354, 647, 303, 326, 16, 219, 170, 37],
        [23, 1314, 43, 0, 0, 288, 382, 1022, 0],
        [0, 1969, 0, 0, 240, 0, 430, 433, 0],
        [0, 1219, 641, 296, 236, 20, 385, 238, 37],
        [0, 1699, 318, 0, 144, 380, 196, 335, 0],
        [0, 1027, 659, 303, 628, 25, 133, 260, 37],
    ]
    means = [92.929, 85.164, 87.116, 92.845, 79.357, 91.114]
    for i in range(6):
        mask = cv2.imread(str(out / "masks" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        counts = np.bincount(mask.ravel(), minlength=9)
        # a pixel or two may flip class at an edge on another CPU's float rounding
        assert np.abs(counts - masks[i]).sum() <= 8, (i, counts.tolist())
        img = cv2.imread(str(out / "images" / f"{i:06d}.png"))
        assert abs(float(img.mean()) - means[i]) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize(("world_seed", "floor"), [(3, 0.79), (5, 0.71)])
def test_random_buildings_end_to_end(tmp_path, world_seed, floor) -> None:
    """Two procedural buildings, simulated at 800 frames and mapped with the defaults.

    Measured: world 3 (loop corridor, 6 places) ARI 0.901, 5 regions (without the camera
    lead: 0.839, 6 regions); world 5 (T corridor, 5 places) ARI 0.759, 3 regions (a room
    behind another shares its region). The floors leave a margin of about 0.05 for float
    differences between machines.
    """
    from topomap.evaluation import clustering_report
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map

    seq = read_sequence(
        simulate(tmp_path / "w", frames=800, world_seed=world_seed, building="random", quiet=True)
    )
    m = build_map(seq, MapConfig(region_vocabulary_alpha=0.0), quiet=True)
    r = clustering_report(m.regions, seq.labels)
    print(r.table())
    assert r.ari >= floor
    assert r.mean_misclustered_pct <= 10.0
    assert r.n_regions >= 3
