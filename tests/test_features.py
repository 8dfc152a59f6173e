"""Local features: top-f selection, determinism, empty images, caching, real frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from topomap.errors import InputError, TopomapWarning
from topomap.features import (
    CANDIDATE_FACTOR,
    DETECTORS,
    FeatureConfig,
    extract_features,
    extract_image,
)
from topomap.types import Sequence


def _textured(seed: int, shape=(240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = cv2.resize(
        (rng.random((shape[0] // 8, shape[1] // 8)) * 255).astype(np.uint8), shape[::-1]
    )
    return cv2.add(img, (rng.random(shape) * 60).astype(np.uint8))


def _folder(tmp_path, n=5):
    tmp_path.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = tmp_path / f"{i:03d}.png"
        cv2.imwrite(str(p), _textured(i))
        paths.append(p)
    return Sequence(
        names=tuple(p.stem for p in paths),
        image_paths=tuple(paths),
        timestamps=np.arange(n, dtype=float),
        source=str(tmp_path),
    )


@pytest.mark.parametrize("name", list(DETECTORS))
def test_detector_conformance(name):
    """Every registered detector: shapes, dtypes, at most f keypoints, sorted by response."""
    fs = extract_image(_textured(0), FeatureConfig(detector=name, n_features=50))
    k = fs.counts()[0]
    assert 0 < k <= 50
    assert fs.keypoints.shape == (k, 2) and fs.keypoints.dtype == np.float32
    assert fs.descriptors.dtype == (np.uint8 if fs.binary else np.float32)
    assert np.all(np.diff(fs.responses) <= 0), "keypoints must be ordered by response"


def test_top_f_keeps_the_strongest():
    img = _textured(1)
    few = extract_image(img, FeatureConfig(n_features=100))
    assert few.counts()[0] == 100
    # the 100 kept are the strongest of the detector's candidates
    kps = cv2.ORB_create(nfeatures=100 * CANDIDATE_FACTOR).detect(img, None)
    best = np.sort([k.response for k in kps])[::-1][:100]
    assert np.allclose(few.responses, best)


def test_blank_image_has_zero_keypoints():
    for name in DETECTORS:
        fs = extract_image(np.full((120, 160), 128, np.uint8), FeatureConfig(detector=name))
        assert fs.counts().tolist() == [0]
        assert fs.descriptors.shape[0] == 0


def test_parallel_equals_serial_and_cache_reused(tmp_path):
    seq = _folder(tmp_path / "img")
    serial = extract_features(seq, workers=1, quiet=True)
    parallel = extract_features(seq, workers=2, quiet=True, cache_dir=tmp_path / "cache")
    assert np.array_equal(serial.descriptors, parallel.descriptors)
    assert np.array_equal(serial.offsets, parallel.offsets)
    cached = list((tmp_path / "cache").rglob("*.bundle"))
    assert len(cached) == 1
    # a re-run reads the cache instead of detecting again
    again = extract_features(seq, workers=2, quiet=True, cache_dir=tmp_path / "cache")
    assert np.array_equal(again.keypoints, serial.keypoints)
    # another config is another cache entry
    extract_features(seq, FeatureConfig(n_features=100), quiet=True, cache_dir=tmp_path / "cache")
    assert len(list((tmp_path / "cache").rglob("*.bundle"))) == 2


def test_damaged_cache_entry_is_recomputed(tmp_path):
    seq = _folder(tmp_path / "img", n=2)
    ref = extract_features(seq, quiet=True, cache_dir=tmp_path / "cache")
    (entry,) = (tmp_path / "cache").rglob("*.bundle")
    entry.write_bytes(entry.read_bytes()[:100])
    with pytest.warns(TopomapWarning, match="not valid"):
        again = extract_features(seq, quiet=True, cache_dir=tmp_path / "cache")
    assert np.array_equal(ref.descriptors, again.descriptors)


def test_missing_image_is_named(tmp_path):
    seq = _folder(tmp_path / "img", n=3)
    seq.image_paths[1].unlink()
    with pytest.raises(InputError, match=r"001\.png"):
        extract_features(seq, quiet=True)


def test_unknown_detector():
    with pytest.raises(InputError, match="unknown detectors 'surf'"):
        extract_image(np.zeros((10, 10), np.uint8), FeatureConfig(detector="surf"))


def test_real_kitti_frame(shared_data):
    img = cv2.imread(str(shared_data / "kitti_vo/seq_1/image_l/000000.png"))
    fs = extract_image(img)
    assert fs.counts()[0] == 300
