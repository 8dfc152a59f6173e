"""Local features of equirectangular panoramas: the seam wrapped, the pole rows left out."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest
from zipcraft import members, write_members

from topomap.errors import InputError, MapFileError
from topomap.features import (
    DETECTORS,
    POLE_FRACTION,
    FeatureConfig,
    OpenCVDetector,
    detect_equirect,
    extract_features,
    extract_image,
    orb,
    pole_rows,
)
from topomap.io.mapfile import load_map, save_map
from topomap.io.sequences import read_sequence
from topomap.localize import MapLocalizer
from topomap.mapping import MapConfig, build_map
from topomap.sim import simulate

W, H = 320, 160


def _one_level_orb(n: int = 2000) -> OpenCVDetector:
    """ORB without its pyramid: a keypoint is a pixel, so shifts are exact."""
    return OpenCVDetector(
        "orb-1",
        lambda: cv2.ORB.create(nfeatures=2 * n, nlevels=1),
        binary=True,
        descriptor_width=32,
        n_features=n,
    )


def _block(shift: int) -> np.ndarray:
    """A blurred bright block (columns 160-199, rows 80-119) rolled ``shift`` columns."""
    img = np.full((H, W), 60, np.uint8)
    img[80:120, 160:200] = 220
    return np.roll(cv2.GaussianBlur(img, (5, 5), 1.0), shift, axis=1)


def _texture(seed: int = 0, h: int = H, w: int = W) -> np.ndarray:
    """A smooth random panorama that wraps round (periodic low-frequency noise + grain)."""
    rng = np.random.default_rng(seed)
    coarse = rng.random((h // 8, w // 8)) * 255
    big = cv2.resize(np.tile(coarse, (1, 3)), (3 * w, h), interpolation=cv2.INTER_CUBIC)
    img = np.clip(big[:, w : 2 * w], 0, 255).astype(np.uint8)  # the middle copy: periodic
    return cv2.add(img, (rng.random((h, w)) * 40).astype(np.uint8))


def _on_circle(xy: np.ndarray) -> np.ndarray:
    """Keypoints as (x mod W, y), sorted, for comparing sets."""
    pts = np.round(np.column_stack([np.mod(xy[:, 0], W), xy[:, 1]]), 3)
    return pts[np.lexsort((pts[:, 0], pts[:, 1]))]


@pytest.mark.parametrize("shift", [-161, -160, -199, -200, -180, 130, 120])
def test_a_corner_on_the_seam_is_found_once_where_it_is(shift):
    """The block's four corners, wherever the seam cuts it, each found once and in place."""
    det = _one_level_orb()
    inside = det.detect(_block(0))[0]  # the block in the middle: 4 corners
    assert len(inside) == 4
    pano = detect_equirect(det, _block(shift))
    np.testing.assert_allclose(
        _on_circle(pano[0]), _on_circle(inside + np.array([shift, 0])), atol=1e-3
    )
    assert bool(np.all((pano[0][:, 0] >= -0.5) & (pano[0][:, 0] < W - 0.5)))
    # the same descriptors: a corner on the seam is described with its whole neighbourhood
    order = np.lexsort((np.mod(pano[0][:, 0] - shift, W), pano[0][:, 1]))
    ref = np.lexsort((inside[:, 0], inside[:, 1]))
    assert np.array_equal(pano[3][order], det.detect(_block(0))[3][ref])
    # the image as it is loses the corners near its left and right edges
    assert len(det.detect(_block(shift))[0]) < 4


def test_default_orb_finds_a_seam_corner_once_at_the_seam():
    """With ORB's pyramid too: the block's left edge on the seam, one keypoint per corner."""

    def seam(xy: np.ndarray) -> list:
        return sorted(map(tuple, xy[(xy[:, 0] < 4) | (xy[:, 0] > W - 4)].tolist()))

    assert seam(detect_equirect(orb(50), _block(-161))[0]) == [(0.0, 81.0), (0.0, 118.0)]
    assert seam(orb(50).detect(_block(-161))[0]) == []


def test_rolling_a_panorama_rolls_its_keypoints_exactly():
    """Without a pyramid a yaw (a circular column shift) moves every keypoint with it."""
    det, img = _one_level_orb(), _texture()
    ref = detect_equirect(det, img)
    assert len(ref[0]) > 200
    for k in (1, 37, W // 2, W - 3):
        got = detect_equirect(det, np.roll(img, k, axis=1))
        np.testing.assert_allclose(
            _on_circle(got[0]), _on_circle(ref[0] + np.array([k, 0])), atol=1e-3
        )
        np.testing.assert_allclose(np.sort(got[1]), np.sort(ref[1]), rtol=1e-5)


def test_rolling_a_panorama_keeps_most_default_orb_keypoints():
    """With ORB's 8-level pyramid the shift is not a whole pixel at every level: most
    keypoints still move with the image (the image as it is keeps far fewer)."""
    img = _texture(1)

    def kept(detect, k: int) -> float:
        a, b = detect(img)[0], detect(np.roll(img, k, axis=1))[0]
        a = np.column_stack([np.mod(a[:, 0] + k, W), a[:, 1]])
        d = np.abs(a[:, None] - b[None])
        d[..., 0] = np.minimum(d[..., 0], W - d[..., 0])
        return float((np.hypot(d[..., 0], d[..., 1]).min(axis=1) <= 1.0).mean())

    shares = [kept(lambda g: detect_equirect(orb(300), g), k) for k in (40, 160, 250)]
    flat = [kept(orb(300).detect, k) for k in (40, 160, 250)]
    assert min(shares) > 0.7 and max(flat) < min(shares), (shares, flat)


@pytest.mark.parametrize("name", list(DETECTORS))
def test_no_keypoint_in_the_pole_rows_and_the_budget_is_spent_inside(name):
    h, w = 320, 640  # the simulator's panorama size
    img = _texture(2, h, w)
    checker = (np.indices((h, w)).sum(axis=0) // 6 % 2 * 200 + 30).astype(np.uint8)
    for rows in (slice(0, 38), slice(h - 38, h)):  # strong corners in both pole bands
        img[rows] = checker[rows]
    top = pole_rows(h)
    assert top == round(POLE_FRACTION * h) == 40
    fs = extract_image(img, FeatureConfig(name, 300, "equirect"))
    y = np.floor(fs.keypoints[:, 1] + 0.5)
    assert fs.counts()[0] > 0 and bool(np.all((y >= top) & (y < h - top)))
    x = fs.keypoints[:, 0]
    assert bool(np.all((x >= -0.5) & (x < w - 0.5)))
    if name != "dense-sift":  # a detector fills its budget inside the kept rows
        assert fs.counts()[0] == 300
    flat = extract_image(img, FeatureConfig(name, 300))
    assert np.any((flat.keypoints[:, 1] < top - 0.5) | (flat.keypoints[:, 1] >= h - top - 0.5))


def test_a_detector_without_masks_is_filtered_after_detection():
    class Plain:  # a third-party detector: detect(grey) only
        name, binary, descriptor_width = "plain", True, 32

        def __init__(self) -> None:
            self.inner = orb(400)

        def detect(self, grey):
            return self.inner.detect(grey)

    xy = detect_equirect(Plain(), _texture(3))[0]
    assert len(xy) > 0
    assert bool(np.all((xy[:, 0] >= -0.5) & (xy[:, 0] < W - 0.5)))
    assert bool(np.all((xy[:, 1] >= 19.5) & (xy[:, 1] < H - 20.5)))


def test_bad_projection_values_are_one_line_errors():
    for make in (
        lambda: FeatureConfig(projection="fisheye"),
        lambda: MapConfig(projection="fisheye"),
        lambda: MapConfig(projection=None),
    ):
        with pytest.raises(InputError, match="projection must be") as exc:
            make()
        assert len(str(exc.value).splitlines()) == 1
    with pytest.raises(InputError, match="pole fraction"):
        detect_equirect(orb(10), _texture(), pole_fraction=0.5)
    with pytest.raises(InputError, match="seam band"):
        detect_equirect(orb(10), _texture(), band=-1)


def test_panorama_features_are_cached_apart(tmp_path):
    out = simulate(tmp_path / "p", frames=3, width=128, height=64, camera="equirect", quiet=True)
    seq = read_sequence(out)
    a = extract_features(seq, quiet=True, cache_dir=tmp_path / "c")
    b = extract_features(
        seq, FeatureConfig(projection="equirect"), quiet=True, cache_dir=tmp_path / "c"
    )
    assert len(list((tmp_path / "c").rglob("*.bundle"))) == 2
    assert not np.array_equal(a.keypoints, b.keypoints)
    again = extract_features(
        seq, FeatureConfig(projection="equirect"), quiet=True, cache_dir=tmp_path / "c"
    )
    assert np.array_equal(again.keypoints, b.keypoints)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    kw = {"frames": 60, "quiet": True}
    return {
        "pano": read_sequence(
            simulate(root / "pano", camera="equirect", width=256, height=128, **kw)
        ),
        "flat": read_sequence(simulate(root / "flat", width=160, height=120, **kw)),
    }


FAST = MapConfig(levels=2, consensus=1)


def test_a_panorama_sequence_builds_with_panorama_features(runs, tmp_path):
    pano, flat = runs["pano"], runs["flat"]
    assert (pano.projection, flat.projection) == ("equirect", "perspective")
    topo = build_map(pano, FAST, quiet=True)  # projection="auto": the sequence's camera
    assert topo.config["projection"] == "equirect"
    f = topo.features
    assert f is not None and bool(np.all(f.keypoints[:, 1] >= pole_rows(128) - 0.5))
    path = save_map(topo, tmp_path / "pano.topomap")
    loaded = load_map(path)
    assert loaded.config["projection"] == "equirect"
    loc = MapLocalizer(loaded, method="bow")
    assert loc.feature_config == FeatureConfig("orb", 300, "equirect")
    # the features a localizer extracts are the map's
    q = extract_image(pano.image(7), loc.feature_config)
    assert np.array_equal(q.keypoints, f.frame_keypoints(7))
    # perspective: the map records nothing, as before the option
    assert "projection" not in build_map(flat, FAST, quiet=True).config
    off = build_map(pano, MapConfig(levels=2, consensus=1, projection="perspective"), quiet=True)
    assert "projection" not in off.config
    assert MapLocalizer(off, method="bow").feature_config == FeatureConfig("orb", 300)


def test_a_tampered_projection_in_a_map_is_a_one_line_error(runs, tmp_path):
    items = members(save_map(build_map(runs["pano"], FAST, quiet=True), tmp_path / "m.topomap"))
    man = json.loads(items["manifest.json"])
    man["meta"]["config"]["projection"] = "fisheye"
    items["manifest.json"] = json.dumps(man, sort_keys=True).encode()
    with pytest.raises(MapFileError, match="config projection must be") as exc:
        load_map(write_members(tmp_path / "bad.topomap", items))
    assert len(str(exc.value).splitlines()) == 1


def test_a_bad_camera_record_in_a_sequence_manifest_is_named(runs, tmp_path):
    src = runs["flat"].source
    dst = tmp_path / "seq"
    shutil.copytree(src, dst)
    meta = json.loads((dst / "manifest.json").read_text())
    meta["params"]["camera"]["projection"] = "fisheye"
    (dst / "manifest.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"params\.camera\.projection must be") as exc:
        read_sequence(dst)
    assert "manifest.json" in str(exc.value) and len(str(exc.value).splitlines()) == 1


def test_topomap_build_takes_the_projection_from_the_sequence(runs, tmp_path, capsys):
    from topomap.cli import main

    fast = ["--levels", "2", "--consensus", "1", "-q", "--no-cache"]
    pano = str(runs["pano"].source)
    assert main(["build", pano, "-o", str(tmp_path / "a.topomap"), *fast]) == 0
    assert load_map(tmp_path / "a.topomap").config["projection"] == "equirect"
    off = ["--projection", "perspective"]
    assert main(["build", pano, "-o", str(tmp_path / "b.topomap"), *off, *fast]) == 0
    assert "projection" not in load_map(tmp_path / "b.topomap").config
    capsys.readouterr()
    assert main(["build", pano, "--print-config"]) == 0
    assert 'projection = "auto"' in capsys.readouterr().out.splitlines()
    with pytest.raises(SystemExit) as exit_:  # argparse: a usage error
        main(["build", pano, "-o", str(tmp_path / "c"), "--projection", "fisheye"])
    assert exit_.value.code == 2 and "invalid choice: 'fisheye'" in capsys.readouterr().err


def test_extending_a_panorama_map_extracts_panorama_features(runs):
    from topomap.sessions import extend_map

    topo = build_map(runs["pano"], FAST, quiet=True)
    res = extend_map(topo, runs["pano"], quiet=True)
    f = res.map.features
    assert f is not None and len(res.map) == 2 * len(topo)
    new = f.keypoints[f.offsets[len(topo)] :]
    assert len(new) > 0 and bool(np.all(new[:, 1] >= pole_rows(128) - 0.5))
    assert res.map.config["projection"] == "equirect"
