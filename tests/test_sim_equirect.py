"""The 360-degree camera: equirectangular panoramas from the simulator, through the pipeline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from topomap.io.sequences import read_sequence
from topomap.localize import MapLocalizer
from topomap.mapping import MapConfig, build_map
from topomap.sim import build_world, simulate
from topomap.sim.render import Camera, Renderer


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(build_world(0), Camera(width=256, height=128, projection="equirect"))


def test_camera_projection_is_checked_and_recorded():
    with pytest.raises(ValueError, match="projection"):
        Camera(projection="fisheye")
    assert "projection" not in Camera().as_dict()  # perspective records stay as they were
    assert Camera(projection="equirect").as_dict()["projection"] == "equirect"
    assert np.isclose(Camera(width=640, projection="equirect").focal, 640 / (2 * np.pi))


@pytest.mark.parametrize("k", [16, 64, 128])
def test_turning_the_robot_rolls_the_panorama(renderer: Renderer, k: int):
    """A yaw of 2 pi k / W is a circular shift of k columns (to the right: turning left)."""
    a = renderer.render((9.0, 1.1, 0.3), "cloudy", noise_seed=None)
    b = renderer.render((9.0, 1.1, 0.3 + 2 * np.pi * k / 256), "cloudy", noise_seed=None)
    rolled = np.roll(a.rgb, k, axis=1).astype(int)
    assert np.abs(rolled - b.rgb.astype(int)).mean() < 1.0
    assert (np.roll(a.mask, k, axis=1) == b.mask).mean() > 0.999
    np.testing.assert_allclose(np.roll(a.depth, k, axis=1), b.depth, atol=1e-3)


def test_panorama_sees_all_round(renderer: Renderer):
    v = renderer.render((9.0, 1.1, 0.0), "cloudy")
    assert v.rgb.shape == (128, 256, 3) and v.mask.shape == v.depth.shape == (128, 256)
    # the corridor runs east-west: far readings ahead (centre) and behind (the edges), near
    # walls to the sides; the top rows see the ceiling, the bottom rows the floor, both near
    horizon = v.depth[64]
    assert horizon[128] > 3 * horizon[64] and horizon[2] > 3 * horizon[192]
    assert v.depth[2].max() < 5.0 and v.depth[-3].max() < 5.0


def test_equirect_sequence_builds_and_localizes_under_any_yaw(tmp_path):
    out = simulate(tmp_path / "pano", frames=400, camera="equirect", quiet=True)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["params"]["camera"]["projection"] == "equirect"
    seq = read_sequence(out)
    assert seq.image(0).shape == (320, 640, 3) and seq.mask(0).shape == (320, 640)
    topo = build_map(seq, MapConfig(levels=3), quiet=True)
    assert topo.n_regions >= 2
    loc = MapLocalizer(topo, method="bow")
    frames = range(5, 400, 66)
    for i in frames:
        image = seq.image(i)
        base = loc.localize_image(image).region
        # the same place seen with the robot turned: the same region
        turned = [loc.localize_image(np.roll(image, k, axis=1)).region for k in (80, 320, 555)]
        assert turned == [base] * 3, (i, base, turned)
