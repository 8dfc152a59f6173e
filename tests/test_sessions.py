"""Multi-session maps: alignment, extend, vocabulary reuse, sessions in map files."""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections import Counter
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

from topomap.cli import main
from topomap.errors import InputError, MapFileError
from topomap.io.mapfile import load_map, read_vocabulary, save_map, save_vocabulary
from topomap.io.sequences import read_sequence
from topomap.mapping import MapConfig, build_map
from topomap.region_vocabularies import RegionVocabularies
from topomap.sessions import (
    Alignment,
    ExtendConfig,
    add_words,
    align_poses,
    extend_map,
    map_sessions,
    match_frames,
    merge_maps,
    rigid_fit,
    session_transitions,
)
from topomap.sim import simulate
from topomap.sim.plan import freiburg_plan
from topomap.sim.trajectory import plan_trajectory

CONFIG = MapConfig(levels=3)
MOVE = Alignment(0.6, (4.0, -2.5))  # the new session's odometry frame, seen from the map's


def _inverse(a: Alignment) -> Alignment:
    back = Alignment(-a.theta, (0.0, 0.0))
    t = -back.apply_xy(np.array([a.translation]))[0]
    return Alignment(-a.theta, (float(t[0]), float(t[1])))


# -- alignment --------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_rigid_fit_recovers_any_transform(seed):
    rng = np.random.default_rng(seed)
    theta = float(rng.uniform(-np.pi, np.pi))
    t = rng.uniform(-50, 50, 2)
    src = rng.uniform(-10, 10, (8, 2))
    dst = Alignment(theta, (float(t[0]), float(t[1]))).apply_xy(src)
    got_theta, got_t = rigid_fit(src, dst)
    assert np.isclose(np.cos(got_theta - theta), 1.0)
    np.testing.assert_allclose(got_t, t, atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_align_poses_ignores_wrong_matches(seed):
    rng = np.random.default_rng(seed)
    src = np.cumsum(rng.normal(0, 0.3, (300, 2)), axis=0)  # a wandering path
    true = Alignment(float(rng.uniform(-3, 3)), (float(rng.uniform(-9, 9)), 3.0))
    cand = np.full((300, 3, 2), np.nan)
    cand[:, 1] = true.apply_xy(src) + rng.normal(0, 0.1, (300, 2))  # right, but not first
    cand[:, 0] = true.apply_xy(src) + rng.normal(0, 0.1, (300, 2))
    wrong = rng.random(300) < 0.3
    cand[wrong, 0] = rng.uniform(-30, 30, (int(wrong.sum()), 2))  # 30 % wrong best matches
    a = align_poses(src, cand, seed=seed)
    assert abs(np.angle(np.exp(1j * (a.theta - true.theta)))) < 0.01
    np.testing.assert_allclose(a.translation, true.translation, atol=0.05)
    assert a.inliers >= 280 and a.rms < 0.2  # the refinement found the right candidates


def test_align_poses_needs_two_matches():
    with pytest.raises(InputError, match="at least 2"):
        align_poses(np.zeros((3, 2)), np.full((3, 1, 2), np.nan))


def test_alignment_dict_round_trip_and_headings():
    a = Alignment(0.5, (1.0, 2.0), 10, 8, 0.3)
    assert Alignment.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    pos, hd = a.apply(np.zeros((1, 3)), np.array([3.0]))
    assert pos[0].tolist() == [1.0, 2.0, 0.0]
    assert np.isclose(hd[0], 3.5 - 2 * np.pi)  # wrapped to (-pi, pi]


# -- small exact cases ------------------------------------------------------------------------


def test_session_transitions_never_cross_sessions():
    regions = np.array([0, 0, 1, 2, 2, 0])
    assert session_transitions(regions, [0]).tolist() == [[0, 1, 1], [0, 2, 1], [1, 2, 1]]
    # sessions [0, 0, 1] and [2, 2, 0]: the 1 -> 2 step is the gap between them
    assert session_transitions(regions, [0, 3]).tolist() == [[0, 1, 1], [0, 2, 1]]


def test_match_frames_votes_by_similarity_mass():
    db = sp.csr_matrix(np.eye(5, dtype=np.float32))
    q = sp.csr_matrix(np.array([[0.1, 0.5, 0.5, 0.7, 0.0], [0, 0, 0, 0, 0]], np.float32))
    top, region, share, best = match_frames(q, db, np.array([0, 0, 0, 1, 1]), k=3)
    assert top.tolist()[0] == [3, 1, 2]  # most similar first, ties by index
    assert region.tolist() == [0, -1]  # 0.5 + 0.5 against 0.7; an empty frame votes for none
    assert np.isclose(share[0], 1.0 / 1.7) and share[1] == 0.0
    assert np.isclose(best[0], 0.7) and best[1] == 0.0


def test_match_frames_blocks_give_the_same_answer():
    rng = np.random.default_rng(0)
    db = sp.csr_matrix(rng.random((40, 12)).astype(np.float32))
    q = sp.csr_matrix(rng.random((25, 12)).astype(np.float32))
    regions = rng.integers(0, 4, 40)
    one = match_frames(q, db, regions, k=4)
    blocked = match_frames(q, db, regions, k=4, block=7)
    for a, b in zip(one, blocked, strict=True):
        np.testing.assert_array_equal(a, b)


def test_add_words_keeps_old_words_first():
    old = RegionVocabularies(
        np.arange(6, dtype=np.uint8).reshape(3, 2), np.array([0, 0, 1]), np.array([0, 1]),
        np.array([4, 2]), True,
    )  # fmt: skip
    added = RegionVocabularies(
        np.full((2, 2), 9, np.uint8), np.array([0, 2]), np.array([0, 2]), np.array([3, 3]), True
    )
    out = add_words(old, added)
    assert out.word_regions.tolist() == [0, 0, 0, 1, 2]
    assert out.words[:, 0].tolist() == [0, 2, 9, 4, 9]
    assert out.region_sizes.tolist() == [7, 2, 3]


def test_simulated_run_can_skip_a_room():
    plan = freiburg_plan()
    full = plan_trajectory(plan, 400, seed=0)
    skipped = plan_trajectory(plan, 400, seed=0, skip=("KT",))
    assert "KT" in set(full.labels) and "KT" not in set(skipped.labels)
    assert "KT" not in {v.lstrip("-") for v in skipped.route}
    with pytest.raises(ValueError, match="cannot skip"):
        plan_trajectory(plan, 400, skip=("XX",))


# -- end to end on the synthetic world ---------------------------------------------------------


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("sessions")
    first = read_sequence(simulate(root / "a", frames=240, quiet=True))
    second = read_sequence(
        simulate(root / "b", frames=240, traverse=1, condition="sunny", quiet=True)
    )
    pos, hd = MOVE.apply(second.positions, second.headings)
    moved = replace(second, positions=pos, headings=hd)
    topo = build_map(first, CONFIG, quiet=True)
    return SimpleNamespace(root=root, first=first, second=second, moved=moved, topo=topo)


def test_extend_aligns_and_keeps_the_map(world):
    res = extend_map(world.topo, world.moved, quiet=True)
    m = res.map
    assert len(m) == len(world.first) + len(world.second)
    assert (
        m.regions[: len(world.topo)].tolist() == world.topo.regions.tolist()
    )  # nothing relabelled
    # the fitted transform undoes MOVE (within the odometry drift of the two runs)
    back = _inverse(MOVE)
    est = res.alignment.apply_xy(world.moved.positions[:, :2])
    ideal = back.apply_xy(world.moved.positions[:, :2])
    assert np.sqrt(np.mean(np.sum((est - ideal) ** 2, axis=1))) < 1.0
    # the world.second run's frames land in the regions of their places as often as the map's own
    # frames are in the region of theirs (the region's majority place in the world.first run)
    labels0 = np.array(world.first.labels)
    place = {
        r: Counter(labels0[world.topo.regions == r]).most_common(1)[0][0]
        for r in np.unique(world.topo.regions)
    }
    own = np.mean([place[r] == lab for r, lab in zip(world.topo.regions, labels0, strict=True)])
    new = m.regions[len(world.topo) :]
    hits = [place.get(int(r)) == lab for r, lab in zip(new, world.second.labels, strict=True)]
    assert np.mean(hits) >= own - 0.1
    sessions = map_sessions(m)
    assert [(s["start"], s["frames"]) for s in sessions] == [(0, 240), (240, 240)]
    assert sessions[1]["alignment"]["inliers"] == res.alignment.inliers
    # per-region vocabularies cover every descriptor, old and new
    assert int(m.region_vocabularies.region_sizes.sum()) == len(m.features.descriptors)


def test_extend_is_deterministic_and_round_trips(world, tmp_path):
    a = save_map(extend_map(world.topo, world.moved, quiet=True).map, tmp_path / "a.topomap")
    b = save_map(extend_map(world.topo, world.moved, quiet=True).map, tmp_path / "b.topomap")
    assert a.read_bytes() == b.read_bytes()
    back = load_map(a)
    assert map_sessions(back)[1]["alignment"] == map_sessions(load_map(b))[1]["alignment"]
    # a map extended twice keeps both sessions
    again = extend_map(back, world.moved, quiet=True).map
    assert [s["start"] for s in map_sessions(again)] == [0, 240, 480]


def test_extend_refuses_an_unrecognised_session(world, tmp_path):
    import cv2

    blank = tmp_path / "blank"
    (blank / "images").mkdir(parents=True)
    rows = ["name,timestamp,x,y,heading"]
    for i in range(30):
        cv2.imwrite(str(blank / "images" / f"{i:04d}.png"), np.zeros((240, 320, 3), np.uint8))
        rows.append(f"{i:04d},{i * 0.2:.1f},{i * 0.1:.1f},0,0")
    (blank / "poses.csv").write_text("\n".join(rows) + "\n")
    seq = read_sequence(blank, poses=blank / "poses.csv")
    with pytest.raises(InputError, match="cannot align the session"):
        extend_map(world.topo, seq, quiet=True)


def test_extend_refuses_maps_it_cannot_extend(world):
    with pytest.raises(InputError, match="without its features"):
        extend_map(replace(world.topo, features=None), world.moved, quiet=True)
    with pytest.raises(InputError, match="no poses"):
        extend_map(world.topo, replace(world.moved, positions=None, headings=None), quiet=True)
    with pytest.raises(InputError, match="tfidf-bow"):
        extend_map(replace(world.topo, vocabulary=None), world.moved, quiet=True)
    with pytest.raises(InputError, match="max_distance"):
        ExtendConfig(max_distance=0.0)
    from topomap.features import FeatureConfig, extract_features

    sift = extract_features(world.moved, FeatureConfig(detector="sift", n_features=50), quiet=True)
    with pytest.raises(InputError, match="not of the map's detector"):
        extend_map(world.topo, world.moved, features=sift, quiet=True)


def test_new_room_becomes_a_new_region(tmp_path):
    """A mapping run that never enters the kitchen, then a run that does."""
    without = read_sequence(simulate(tmp_path / "a", frames=400, skip=("KT",), quiet=True))
    full = read_sequence(simulate(tmp_path / "b", frames=400, traverse=1, quiet=True))
    topo = build_map(without, MapConfig(), quiet=True)  # the default tree: novelty needs its words
    res = extend_map(topo, full, quiet=True)
    new = np.asarray(res.map.regions[len(topo) :])
    kitchen = np.array([lab == "KT" for lab in full.labels])
    assert res.new_regions, "the kitchen should become a region of its own"
    assert np.isin(new[kitchen], res.new_regions).mean() >= 0.9
    # and the region graph links the new region to the corridor
    edges = {(int(a), int(b)) for a, b, _ in res.map.transitions}
    corridor = {int(r) for r, lab in zip(topo.regions, without.labels, strict=True) if lab == "CR"}
    assert any((min(r, c), max(r, c)) in edges for r in res.new_regions for c in corridor)


# -- vocabulary reuse -------------------------------------------------------------------------


def test_build_with_a_given_vocabulary_gives_the_same_vectors(world, tmp_path):
    again = build_map(world.first, CONFIG, vocabulary=world.topo.vocabulary, quiet=True)
    assert (again.signatures != world.topo.signatures).nnz == 0
    assert again.regions.tolist() == world.topo.regions.tolist()
    # a vocabulary file gives the same tree; the map's config records its shape
    path = tmp_path / "v.voc"
    save_vocabulary(world.topo.vocabulary, path)
    other = build_map(
        world.second, MapConfig(levels=5), vocabulary=read_vocabulary(path), quiet=True
    )
    assert (
        other.config["levels"] == 3 and other.vocabulary.n_words_ == world.topo.vocabulary.n_words_
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"detector": "sift"}, "trained on binary descriptors of width 32"),
        ({"signature": "thumbnail"}, "tfidf-bow"),
    ],
)
def test_given_vocabulary_must_fit_the_detector_and_signature(world, change, match):
    with pytest.raises(InputError, match=match):
        build_map(
            world.first, replace(CONFIG, **change), vocabulary=world.topo.vocabulary, quiet=True
        )


def test_cli_vocabulary_extend_round_trip(world, tmp_path, capsys):
    m = tmp_path / "m.topomap"
    save_map(world.topo, m)
    digest = hashlib.sha256(m.read_bytes()).hexdigest()
    voc = tmp_path / "m.voc"
    assert main(["vocabulary", "export", str(m), "-o", str(voc), "-q"]) == 0
    assert read_vocabulary(voc).n_words_ == world.topo.vocabulary.n_words_
    m2 = tmp_path / "m2.topomap"
    assert main(["build", str(world.root / "a"), "-o", str(m2), "--levels", "3", "-q",
                 "--vocabulary", str(voc), "--no-cache"]) == 0  # fmt: skip
    assert (load_map(m2).signatures != world.topo.signatures).nnz == 0
    out = tmp_path / "x.topomap"
    assert main(["extend", str(m), str(world.root / "b"), "-o", str(out), "-q", "--no-cache"]) == 0
    assert "session 2" in capsys.readouterr().out
    assert hashlib.sha256(m.read_bytes()).hexdigest() == digest  # the input map is untouched
    assert len(map_sessions(load_map(out))) == 2
    # extend never writes over its input
    assert main(["extend", str(m), str(world.root / "b"), "-o", str(m), "-q"]) == 1
    assert "extend: error" in capsys.readouterr().err
    assert hashlib.sha256(m.read_bytes()).hexdigest() == digest
    voc2 = tmp_path / "t.voc"
    assert main(["vocabulary", "train", str(world.root / "a"), "-o", str(voc2), "--levels", "2",
                 "-q", "--no-cache"]) == 0  # fmt: skip
    assert read_vocabulary(voc2).levels == 2
    with pytest.raises(MapFileError, match="is a folder, not a vocabulary or map file"):
        read_vocabulary(world.root / "a")


def test_tampered_sessions_are_refused(world, tmp_path):
    path = save_map(extend_map(world.topo, world.moved, quiet=True).map, tmp_path / "e.topomap")
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    manifest = json.loads(members["manifest.json"])
    manifest["meta"]["sessions"][1]["frames"] = 100
    members["manifest.json"] = json.dumps(manifest).encode()
    bad = tmp_path / "bad.topomap"
    with zipfile.ZipFile(bad, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    with pytest.raises(MapFileError, match="sessions cover"):
        load_map(bad)


def test_export_and_evaluate_know_sessions(world, tmp_path, capsys):
    import jsonschema

    from topomap.io.mapfile import export_map

    path = save_map(extend_map(world.topo, world.moved, quiet=True).map, tmp_path / "e.topomap")
    out = export_map(load_map(path), tmp_path / "e.json", "json")
    doc = json.loads(out.read_text())
    schema = json.loads((Path(__file__).parents[1] / "docs/map-export.schema.json").read_text())
    jsonschema.validate(doc, schema)
    assert [f["session"] for f in doc["frames"]] == [0] * 240 + [1] * 240
    assert doc["sessions"][1]["alignment"]["inliers"] > 0
    # one label file per session, in session order
    a, b = world.root / "a" / "labels.txt", world.root / "b" / "labels.txt"
    assert main(["evaluate", str(path), "--labels", str(a), "--labels", str(b), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_places"] == 7
    assert main(["evaluate", str(path), "--labels", str(a), "--labels", str(a), "--labels",
                 str(b)]) == 2  # fmt: skip
    assert "one per session" in capsys.readouterr().err


def test_merge_maps_keeps_both_maps_regions(world, tmp_path, capsys):
    other = build_map(world.moved, CONFIG, quiet=True)  # the second run, in its own frame
    res = merge_maps(world.topo, other)
    m = res.map
    assert m.regions[: len(world.topo)].tolist() == world.topo.regions.tolist()
    # each region of the second map stays whole: its frames share one merged region
    for r, merged in res.region_map.items():
        assert set(m.regions[len(world.topo) :][other.regions == r].tolist()) == {merged}
    back = _inverse(MOVE)
    est = res.alignment.apply_xy(world.moved.positions[:, :2])
    ideal = back.apply_xy(world.moved.positions[:, :2])
    assert np.sqrt(np.mean(np.sum((est - ideal) ** 2, axis=1))) < 1.0
    assert int(m.region_vocabularies.region_sizes.sum()) == len(m.features.descriptors)
    # the CLI; a map of other features is refused
    a, b = save_map(world.topo, tmp_path / "a.topomap"), save_map(other, tmp_path / "b.topomap")
    out = tmp_path / "c.topomap"
    assert main(["merge-maps", str(a), str(b), "-o", str(out), "-q"]) == 0
    assert len(map_sessions(load_map(out))) == 2
    sift = build_map(world.second, replace(CONFIG, detector="sift", n_features=100), quiet=True)
    with pytest.raises(InputError, match="other features"):
        merge_maps(world.topo, sift)
