"""The viewer bridge and the static figures: every logged entity is read back with rerun's own
reader (``rerun.chunk.RrdReader``) and checked against the map it came from."""

from __future__ import annotations

import os
import sys
from collections import defaultdict
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

os.environ.setdefault("RERUN_TELEMETRY", "false")

from childproc import rerun_home_without_analytics

from topomap.errors import InputError
from topomap.types import FeatureSet, Sequence, TopoMap
from topomap.viz.common import STAGES, runs, stage_labels
from topomap.viz.demo import demo_map
from topomap.viz.tracks import LocalizationTrack, read_localization_csv

# rerun-sdk is a dependency on Python >= 3.11 only (pyproject.toml): only there may it be absent
if sys.version_info < (3, 11):
    pytest.skip("rerun-sdk needs Python >= 3.11", allow_module_level=True)

from rerun.chunk import RrdReader

import topomap.viz.rerun as viz

N = 200
CLASSES = {0: "floor", 1: "wall", 2: "door"}


# ---------------------------------------------------------------- reading an rrd back


@dataclass
class Entity:
    """What an rrd holds for one entity path: rows per timeline and the static components."""

    rows: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    #: component -> its latest static batch (a list of instances; mono components: length 1)
    static: dict[str, list] = field(default_factory=dict)
    #: component -> one batch per logged row, in log order
    temporal: dict[str, list] = field(default_factory=lambda: defaultdict(list))


def read_rrd(path: Path) -> dict[str, Entity]:
    out: dict[str, Entity] = defaultdict(Entity)
    for chunk in RrdReader(path).stream():
        e = out[chunk.entity_path]
        batch = chunk.to_record_batch()
        data = [n for n in batch.schema.names if ":" in n]  # "Archetype:component" columns
        if chunk.is_static:
            for name in data:
                # the latest static value wins, as in the viewer
                e.static[name] = batch.column(name)[batch.num_rows - 1].as_py()
            continue
        for timeline in chunk.timeline_names:
            e.rows[timeline] += chunk.num_rows
        for name in data:
            e.temporal[name] += batch.column(name).to_pylist()
    return dict(out)


# ---------------------------------------------------------------- fixtures


def _features(topo: TopoMap, per_frame: int, seed: int = 0) -> FeatureSet:
    rng = np.random.default_rng(seed)
    n = len(topo)
    m = n * per_frame
    return FeatureSet(
        keypoints=(rng.random((m, 2)) * [64, 48]).astype(np.float32),
        responses=rng.random(m).astype(np.float32),
        descriptors=rng.integers(0, 256, (m, 32), dtype=np.uint8),
        offsets=np.arange(n + 1, dtype=np.int64) * per_frame,
        binary=True,
    )


@pytest.fixture
def analytics_off(tmp_path_factory: pytest.TempPathFactory, monkeypatch) -> dict[str, str]:
    """A rerun CLI home with analytics disabled, for tests that start the rerun server."""
    env = rerun_home_without_analytics(tmp_path_factory.mktemp("rerun-home"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return env


@pytest.fixture(scope="module")
def topo() -> TopoMap:
    m = demo_map(N, seed=3)
    return replace(m, features=_features(m, per_frame=7))


@pytest.fixture(scope="module")
def sequence(topo: TopoMap, tmp_path_factory: pytest.TempPathFactory) -> Sequence:
    """64x48 frames whose colour follows the place, masks of three classes, depth in mm."""
    root = tmp_path_factory.mktemp("seq")
    imgs, masks, depths = [], [], []
    for i, name in enumerate(topo.names):
        hue = int(topo.regions[i]) * 40
        img = np.full((48, 64, 3), (hue, 200, 220), np.uint8)
        img = cv2.cvtColor(img, cv2.COLOR_HSV2BGR)
        cv2.putText(img, str(i), (4, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
        mask = np.zeros((48, 64), np.uint8)
        mask[:16] = 1
        mask[20:40, 24:40] = 2
        depth = (np.linspace(500, 4000, 64)[None, :] * np.ones((48, 1))).astype(np.uint16)
        for folder, arr, out in (
            ("rgb", img, imgs),
            ("mask", mask, masks),
            ("depth", depth, depths),
        ):
            p = root / folder / f"{name}.png"
            p.parent.mkdir(exist_ok=True)
            cv2.imwrite(str(p), arr)
            out.append(p)
    return Sequence(
        names=topo.names,
        image_paths=tuple(imgs),
        timestamps=topo.timestamps,
        positions=topo.positions,
        mask_paths=tuple(masks),
        depth_paths=tuple(depths),
        classes=dict(CLASSES),
        source=str(root),
    )


@pytest.fixture(scope="module")
def track(topo: TopoMap) -> LocalizationTrack:
    q = 60
    rng = np.random.default_rng(1)
    true = topo.regions[np.linspace(0, N - 1, q).astype(int)]
    predicted = np.where(rng.random(q) < 0.8, true, (true + 1) % topo.n_regions)
    predicted[5] = -1  # no answer
    truth = true.copy()
    truth[7] = -1  # unknown truth
    return LocalizationTrack(
        names=tuple(f"query_{k:03d}" for k in range(q)),
        predicted=predicted,
        confidence=rng.random(q),
        true=truth,
    )


@pytest.fixture(scope="module")
def full_rrd(topo, sequence, track, tmp_path_factory) -> tuple[Path, dict[str, Entity]]:
    walls = np.array([[[-6.0, -4.0], [6.0, -4.0]], [[6.0, -4.0], [6.0, 4.0]]])
    path = viz.save_rrd(
        topo,
        tmp_path_factory.mktemp("rrd") / "map.rrd",
        sequence=sequence,
        localization=track,
        walls=walls,
        max_similarity=64,
        camera_every=50,
    )
    return path, read_rrd(path)


# ---------------------------------------------------------------- the rrd holds the map


def test_world_entities(topo: TopoMap, full_rrd) -> None:
    _, ents = full_rrd
    ctx = ents["/world"].static["AnnotationContext:context"][0]
    assert [c["class_id"] for c in ctx] == list(range(topo.n_regions))

    traj = ents["/world/trajectory"].static
    spans = runs(topo.regions)
    assert len(traj["LineStrips3D:strips"]) == len(spans)
    assert traj["LineStrips3D:class_ids"] == [int(topo.regions[a]) for a, _ in spans]
    # the strips cover every frame and join up where the region changes
    assert sum(len(s) for s in traj["LineStrips3D:strips"]) == N + len(spans) - 1

    frames = ents["/world/frames"].static
    assert len(frames["Points3D:positions"]) == N
    assert frames["Points3D:class_ids"] == topo.regions.tolist()
    assert frames["Points3D:labels"] == list(topo.names)

    robot = ents["/world/robot"]
    assert robot.rows == {"frame": N, "time": N}
    np.testing.assert_allclose(
        np.concatenate(robot.temporal["Points3D:positions"]), topo.positions, atol=1e-5
    )

    assert len(ents["/world/floor"].static["LineStrips3D:strips"]) == 2
    assert len(ents["/world/region_graph/nodes"].static["Points3D:positions"]) == topo.n_regions
    assert len(ents["/world/region_graph/edges"].static["LineStrips3D:strips"]) == len(
        topo.transitions
    )
    assert len(ents["/world/keyframes"].static["Points3D:positions"]) == topo.n_regions


def test_pipeline_stages_are_separate_entities(topo: TopoMap, full_rrd) -> None:
    _, ents = full_rrd
    labels = stage_labels(topo)
    assert len({len(np.unique(v)) for v in labels.values()}) > 1, "stages should differ"
    for key in STAGES:
        e = ents[f"/world/stages/{key}"].static
        assert e["Points3D:class_ids"] == labels[key].tolist()
        assert len(e["Points3D:positions"]) == N
        n_classes = int(labels[key].max()) + 1
        assert len(e["AnnotationContext:context"][0]) == n_classes
        series = ents[f"/labels/{key}"]
        assert series.rows == {"frame": N, "time": N}
        got = np.concatenate(series.temporal["Scalars:scalars"])
        np.testing.assert_array_equal(got, labels[key])


def test_region_graph(topo: TopoMap, full_rrd) -> None:
    _, ents = full_rrd
    g = ents["/region_graph"].static
    assert g["GraphNodes:node_ids"] == [f"R{r}" for r in range(topo.n_regions)]
    assert len(g["GraphNodes:positions"]) == topo.n_regions
    edges = {(e["first"], e["second"]) for e in g["GraphEdges:edges"]}
    assert edges == {(f"R{a}", f"R{b}") for a, b, _ in topo.transitions}
    assert len(g["GraphEdges:edges"]) == len(topo.transitions) == topo.region_graph().size()
    # node positions keep the map's layout (y flipped for the graph view's y-down axes)
    pos = np.array(g["GraphNodes:positions"])
    cen = topo.region_positions()[:, :2]
    assert np.corrcoef(pos[:, 0], cen[:, 0])[0, 1] > 0.99
    assert np.corrcoef(pos[:, 1], -cen[:, 1])[0, 1] > 0.99


def test_similarity_image(topo: TopoMap, full_rrd) -> None:
    _, ents = full_rrd
    fmt = ents["/similarity/matrix"].static["Image:format"][0]
    assert (fmt["width"], fmt["height"]) == (64, 64)
    boxes = ents["/similarity/regions"].static["Boxes2D:half_sizes"]
    kept = topo.regions[np.unique(np.linspace(0, N - 1, 64).round().astype(int))]
    assert len(boxes) == len(runs(kept))


def test_keyframes_with_keypoints_masks_depth(topo: TopoMap, full_rrd) -> None:
    _, ents = full_rrd
    ctx = ents["/keyframes"].static["AnnotationContext:context"][0]
    assert {c["class_id"]: c["class_description"]["info"]["label"] for c in ctx} == CLASSES
    for r in range(topo.n_regions):
        base = f"/keyframes/R{r}"
        assert ents[f"{base}/image"].static["EncodedImage:blob"]
        kp = ents[f"{base}/image/keypoints"].static["Points2D:positions"]
        assert len(kp) == topo.features.counts()[topo.keyframes[r]] == 7
        mask = ents[f"{base}/image/mask"].static["SegmentationImage:format"][0]
        assert (mask["width"], mask["height"]) == (64, 48)
        depth = ents[f"{base}/depth"].static
        assert (depth["DepthImage:format"][0]["width"], depth["DepthImage:meter"][0]) == (64, 1.0)
        assert ents[f"{base}/outline"].static["Boxes2D:half_sizes"] == [[32.0, 24.0]]
        band = ents[f"{base}/caption"].static
        fmt = band["Image:format"][0]
        assert (fmt["width"], fmt["height"]) == (64, 14)  # as wide as the image, above it
        pixels = np.frombuffer(bytes(band["Image:buffer"][0]), np.uint8)
        assert pixels.max() > 200 and pixels.min() < 150  # light text on a dark band
        shift = band["Transform3D:translation"][0]
        assert shift[1] == -14.0
    # camera_every=50: frames 0, 50, 100, 150 on the frame timeline
    assert ents["/camera/image"].rows["frame"] == 4
    assert ents["/camera/image/mask"].rows["frame"] == 4
    assert ents["/camera/depth"].rows["frame"] >= 4


def test_localization_over_time(topo: TopoMap, track: LocalizationTrack, full_rrd) -> None:
    _, ents = full_rrd
    q = len(track)
    for entity in ("region/predicted", "region/true", "confidence", "frame"):
        assert ents[f"/localization/{entity}"].rows == {"query": q}, entity
    pred = np.concatenate(ents["/localization/region/predicted"].temporal["Scalars:scalars"])
    # "no answer" and "unknown truth" are gaps in the plot, not a region -1
    want = np.where(track.predicted < 0, np.nan, track.predicted)
    np.testing.assert_array_equal(pred, want)
    true = np.concatenate(ents["/localization/region/true"].temporal["Scalars:scalars"])
    np.testing.assert_array_equal(true, np.where(track.true < 0, np.nan, track.true))
    conf = np.concatenate(ents["/localization/confidence"].temporal["Scalars:scalars"])
    np.testing.assert_allclose(conf, track.confidence)
    # the 3-D marker skips the frame without an answer
    assert ents["/world/localization"].rows == {"query": q - 1}


def test_blueprint_and_summary(topo: TopoMap, full_rrd) -> None:
    path, ents = full_rrd
    assert RrdReader(path).blueprints(), "default blueprint missing"
    text = ents["/summary"].static["TextDocument:text"][0]
    assert f"| {N} |" in text and "accuracy" in text


def test_map_without_poses_or_sequence(tmp_path: Path) -> None:
    m = replace(demo_map(60), positions=None, headings=None)
    ents = read_rrd(viz.save_rrd(m, tmp_path / "m.rrd"))
    assert not any(k.startswith("/world/") for k in ents)
    assert "GraphNodes:positions" not in ents["/region_graph"].static  # force layout
    assert len(ents["/region_graph"].static["GraphNodes:node_ids"]) == m.n_regions
    assert ents["/labels/d_regions"].rows["frame"] == 60
    assert not any(k.startswith("/keyframes") for k in ents)


def test_large_map_similarity_is_subsampled(tmp_path: Path) -> None:
    m = demo_map(1500)
    ents = read_rrd(viz.save_rrd(m, tmp_path / "m.rrd", max_similarity=300))
    fmt = ents["/similarity/matrix"].static["Image:format"][0]
    assert (fmt["width"], fmt["height"]) == (300, 300)
    assert ents["/world/robot"].rows["frame"] == 1500


def test_log_map_to_a_memory_recording() -> None:
    rec = viz.new_recording()
    mem = rec.memory_recording()
    viz.log_map(demo_map(40), recording=rec)
    rec.flush()
    assert len(mem.drain_as_bytes()) > 1000
    # recording=None means rerun's current recording; with none active, a clear error
    with rec:
        viz.log_map(demo_map(40))
    rec.flush()
    assert len(mem.drain_as_bytes()) > 1000
    with pytest.raises(InputError, match="no rerun recording"):
        viz.log_map(demo_map(40))


def test_bad_inputs(topo: TopoMap, sequence: Sequence, tmp_path: Path) -> None:
    other = replace(sequence, names=tuple(f"x{i}" for i in range(N)))
    with pytest.raises(InputError, match="keyframes"):
        viz.save_rrd(topo, tmp_path / "a.rrd", sequence=other)
    with pytest.raises(InputError, match="camera_every"):
        viz.save_rrd(topo, tmp_path / "b.rrd", camera_every=5)
    with pytest.raises(InputError, match="walls"):
        viz.save_rrd(topo, tmp_path / "c.rrd", walls=np.zeros((3, 2)))
    bad = LocalizationTrack(("q",), np.array([topo.n_regions]), np.array([1.0]))
    with pytest.raises(InputError, match="another map"):
        viz.save_rrd(topo, tmp_path / "d.rrd", localization=bad)
    with pytest.raises(InputError, match="no such recording"):
        viz.serve_rrd(tmp_path / "missing.rrd")


def _listeners(port: int) -> set[str]:
    """Local addresses listening on TCP ``port`` (from /proc/net/tcp{,6})."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                out.add(addr)
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_serve_binds_loopback_only_and_cleans_up(analytics_off) -> None:
    with viz.serve(demo_map(30)) as server:
        server.wait_ready(timeout=30)
        tmp = server.temp_paths[-1]
        assert (tmp / "map.rrd").is_file()
        for port in (server.web_port, server.grpc_port):
            # 0100007F is 127.0.0.1 in /proc's little-endian hex
            assert _listeners(port) == {"0100007F"}, port
        assert server.url.startswith(f"http://127.0.0.1:{server.web_port}/?url=rerun")
    assert server.process.poll() is not None and not tmp.exists()


_SERVE_SCRIPT = """
import argparse, sys
from topomap.viz.commands import register
p = argparse.ArgumentParser()
sub = p.add_subparsers(dest="command", required=True)
def add(name, fn, help_):
    sp = sub.add_parser(name)
    sp.set_defaults(func=fn)
    return sp
register(add)
args = p.parse_args(["view", sys.argv[1], "--serve"])
sys.exit(args.func(args))
"""


def test_cli_serve_stops_its_server_on_sigterm(tmp_path: Path, analytics_off) -> None:
    import signal
    import subprocess
    import sys
    import time

    from topomap.io.mapfile import save_map

    mp = save_map(demo_map(30), tmp_path / "m.topomap")
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.Popen(
        [sys.executable, "-c", _SERVE_SCRIPT, str(mp)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        line = proc.stdout.readline()  # printed once the web viewer answers
        assert "serving on 127.0.0.1" in line, line
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        assert _listeners(port) == {"0100007F"}
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 10
        while _listeners(port) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _listeners(port), "the rerun server outlived topomap view --serve"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def test_no_other_module_imports_rerun() -> None:
    root = Path(__file__).resolve().parents[1] / "topomap"
    offenders = [
        str(p.relative_to(root))
        for p in root.rglob("*.py")
        if p.name != "rerun.py" or p.parent.name != "viz"
        if any(
            line.strip().startswith(("import rerun", "from rerun"))
            for line in p.read_text().splitlines()
        )
    ]
    assert offenders == []


# ---------------------------------------------------------------- a map from the real pipeline


def _textured_sequence(root: Path, n: int = 160) -> Sequence:
    """Frames that slide along one random texture per place: ORB finds plenty of corners."""
    loop = demo_map(n, seed=1)
    rng = np.random.default_rng(0)
    textures = [
        cv2.resize(
            rng.integers(0, 256, (60, 400), dtype=np.uint8),
            (1600, 240),
            interpolation=cv2.INTER_NEAREST,
        )
        for _ in range(4)
    ]
    paths = []
    for i in range(n):
        off = (i * 37) % 1400
        grey = textures[loop.regions[i]][:120, off : off + 160]
        p = root / f"f{i:04d}.png"
        cv2.imwrite(str(p), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
        paths.append(p)
    return Sequence(
        names=tuple(p.stem for p in paths),
        image_paths=tuple(paths),
        timestamps=np.arange(n, dtype=np.float64),
        positions=loop.positions,
        labels=loop.labels,
        source=str(root),
    )


def test_map_built_by_the_pipeline(tmp_path: Path) -> None:
    import topomap.mapping as mapping

    seq = _textured_sequence(tmp_path)
    config = mapping.MapConfig(
        levels=3,
        n_features=150,
        vocabulary_descriptors=20_000,
        merge="distance",
        merge_distance=1.0,
    )
    topo = mapping.build_map(seq, config, quiet=True)
    ents = read_rrd(viz.save_rrd(topo, tmp_path / "m.rrd", sequence=seq))
    assert ents["/world/robot"].rows["frame"] == len(seq)
    assert len(ents["/world/frames"].static["Points3D:positions"]) == len(seq)
    g = ents["/region_graph"].static
    assert len(g["GraphNodes:node_ids"]) == topo.n_regions
    assert len(g.get("GraphEdges:edges", [])) == len(topo.transitions)
    for key, labels in stage_labels(topo).items():
        assert ents[f"/world/stages/{key}"].static["Points3D:class_ids"] == labels.tolist()
    assert topo.features is not None
    for r, k in enumerate(topo.keyframes):
        kp = np.array(ents[f"/keyframes/R{r}/image/keypoints"].static["Points2D:positions"])
        assert len(kp) == topo.features.counts()[k] > 0
        assert kp.min() >= 0 and kp[:, 0].max() < 160 and kp[:, 1].max() < 120
    out = tmp_path / "m.png"
    from topomap.viz.plot import plot_map

    assert plot_map(topo, out).stat().st_size > 10_000


@pytest.mark.slow
def test_synthetic_world_map(tmp_path: Path) -> None:
    """The simulator's world, built and logged with its sequence and floor plan."""
    import topomap.sim as sim
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map
    from topomap.sim.plan import freiburg_plan
    from topomap.viz.plot import walls_from_plan

    seq = read_sequence(sim.simulate(tmp_path / "w", frames=120, quiet=True))
    topo = build_map(seq, MapConfig(levels=3), quiet=True)
    walls = walls_from_plan(freiburg_plan())
    ents = read_rrd(viz.save_rrd(topo, tmp_path / "w.rrd", sequence=seq, walls=walls))
    assert ents["/world/robot"].rows["frame"] == len(seq) == 120
    assert len(ents["/world/floor"].static["LineStrips3D:strips"]) == len(walls)
    assert len(ents["/region_graph"].static["GraphNodes:node_ids"]) == topo.n_regions
    for r in range(topo.n_regions):
        assert ents[f"/keyframes/R{r}/image"].static["EncodedImage:blob"]
        if seq.mask_paths is not None:
            assert f"/keyframes/R{r}/image/mask" in ents
        if seq.depth_paths is not None:
            assert f"/keyframes/R{r}/depth" in ents


# ---------------------------------------------------------------- localization tables


def test_read_localization_csv(tmp_path: Path) -> None:
    p = tmp_path / "loc.csv"
    p.write_text("frame,score,region,gt,timestamp\nq0,0.5,2,2,0.0\nq1,0.25,,1,0.5\n")
    t = read_localization_csv(p)
    assert t.names == ("q0", "q1")
    assert t.predicted.tolist() == [2, -1] and t.true.tolist() == [2, 1]
    assert t.timestamps.tolist() == [0.0, 0.5] and t.accuracy() == 0.5
    p.write_text("name,confidence\nq0,1\n")
    with pytest.raises(InputError, match="predicted"):
        read_localization_csv(p)
    p.write_text("name,predicted,confidence\nq0,x,1\n")
    with pytest.raises(InputError, match="line 2"):
        read_localization_csv(p)
    with pytest.raises(InputError, match="shape"):
        LocalizationTrack(("a",), np.array([1, 2]), np.array([0.5]))


# ---------------------------------------------------------------- static figures


def test_plot_map_and_stages(topo: TopoMap, tmp_path: Path) -> None:
    from topomap.viz.plot import plot_map, plot_stages

    out = plot_map(topo, tmp_path / "map.png", walls=np.array([[[-6, -4], [6, -4]]]))
    img = cv2.imread(str(out))
    assert img.shape[1] > 1000 and img.std() > 20
    # the region colours are on the picture
    from topomap.viz.colors import palette

    rgb = img[..., ::-1].reshape(-1, 3).astype(int)
    for colour in palette(topo.n_regions):
        assert (np.abs(rgb - colour).sum(axis=1) < 30).sum() > 50
    fig = plot_stages(topo)
    assert [ax.get_title().split(":")[0] for ax in fig.axes] == [
        "(a) Louvain communities",
        "(b) temporal pieces",
        "(c) merged groups",
        "(d) final regions",
    ]
    no_poses = replace(topo, positions=None)
    assert plot_map(no_poses, tmp_path / "np.png").stat().st_size > 0


def test_walls_from_plan() -> None:
    import topomap.sim.plan as sim_plan
    from topomap.viz.plot import walls_from_plan

    walls = walls_from_plan(sim_plan.freiburg_plan())
    assert walls.ndim == 3 and walls.shape[1:] == (2, 2) and len(walls) > 20


# ---------------------------------------------------------------- the CLI handlers


def test_cli_view_save_and_plot(topo: TopoMap, track, tmp_path: Path) -> None:
    import argparse

    from topomap.io.mapfile import save_map
    from topomap.viz.commands import register

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name, fn, help_):
        sp = sub.add_parser(name, help=help_)
        sp.set_defaults(func=fn)
        return sp

    register(add)
    mp = save_map(topo, tmp_path / "m.topomap")
    csv = tmp_path / "loc.csv"
    csv.write_text(
        "name,predicted,confidence,true\n"
        + "".join(
            f"{n},{p},{c},{t}\n"
            for n, p, c, t in zip(
                track.names, track.predicted, track.confidence, track.true, strict=True
            )
        )
    )
    args = parser.parse_args(
        ["view", str(mp), "--localization", str(csv), "--save", str(tmp_path / "v.rrd")]
    )
    assert args.func(args) == 0
    ents = read_rrd(tmp_path / "v.rrd")
    assert ents["/localization/confidence"].rows == {"query": len(track)}
    args = parser.parse_args(
        ["plot", str(mp), "-o", str(tmp_path / "p.png"), "--stages", str(tmp_path / "s.png")]
    )
    assert args.func(args) == 0
    assert (tmp_path / "p.png").stat().st_size > 0 and (tmp_path / "s.png").stat().st_size > 0
    with pytest.raises(SystemExit):
        parser.parse_args(["view", str(mp)])  # one of --save/--spawn/--serve is required


def test_rerun_switched_off_by_the_environment_is_a_clear_error(tmp_path, monkeypatch) -> None:
    """With RERUN=off rerun drops every call: saving must fail, not claim success."""
    import subprocess

    from childproc import child_env

    from topomap.io.mapfile import save_map

    m = save_map(demo_map(30), tmp_path / "m.topomap")
    out = tmp_path / "v.rrd"
    env = {**child_env(), "RERUN": "off"}
    run = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "view", str(m), "--save", str(out)],
        capture_output=True, text=True, env=env,
    )  # fmt: skip
    assert run.returncode == 1 and not out.exists()
    assert "rerun is disabled by RERUN='off'" in run.stderr and "Traceback" not in run.stderr


def test_sessions_are_separate_paths(topo: TopoMap, tmp_path: Path) -> None:
    half = len(topo) // 2
    sessions = tuple(
        {"source": s, "start": a, "frames": b - a, "t0": 0.0, "t1": 1.0,
         "alignment": {"theta": 0.0, "translation": [0.0, 0.0], "matches": 0, "inliers": 0,
                       "rms": 0.0}}
        for s, a, b in (("one", 0, half), ("two", half, len(topo)))
    )  # fmt: skip
    ents = read_rrd(viz.save_rrd(replace(topo, sessions=sessions), tmp_path / "s.rrd"))
    assert "/world/trajectory" not in ents
    pos = np.asarray(topo.positions)
    for k, (a, b) in enumerate(((0, half), (half, len(topo)))):
        strips = ents[f"/world/trajectory/session{k}"].static["LineStrips3D:strips"]
        points = np.concatenate([np.asarray(s, np.float64) for s in strips])
        assert len(points) == (b - a) + len(strips) - 1  # runs overlap by one frame, no more
        # every point is a frame of this traverse: no strip crosses the gap between traverses
        assert np.isin(points[:, 0].astype(np.float32), pos[a:b, 0].astype(np.float32)).all()
