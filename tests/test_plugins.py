"""One conformance test over every entry of every plugin registry.

Readers, detectors, signatures and community backends share one registry type; every
registered entry, built-in or third-party, must meet its family's contract. (Signatures
have a deeper per-entry suite in ``test_signatures.py``: fit, transform, state round trip.)
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from topomap.communities import BACKENDS, detect_communities
from topomap.errors import InputError
from topomap.features import DETECTORS
from topomap.io.sequences import FORMATS, READERS, ReadOptions, SequenceReader
from topomap.registry import Registry
from topomap.signatures import SIGNATURES, Signature, create_signature
from topomap.similarity import WeightedGraph

REGISTRIES: dict[str, Registry] = {
    "readers": READERS,
    "detectors": DETECTORS,
    "signatures": SIGNATURES,
    "community_backends": BACKENDS,
}
ENTRIES = [(family, name) for family, reg in REGISTRIES.items() for name in reg.names()]


# ----------------------------------------------------------------- samples, one per format

N_FRAMES = 3


def _textured(i: int, shape: tuple[int, int] = (48, 64)) -> np.ndarray:
    rng = np.random.default_rng(i)
    img = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    return cv2.GaussianBlur(img, (3, 3), 0)


def _images(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i, n in enumerate(names):
        assert cv2.imwrite(str(folder / f"{n}.png"), _textured(i))


COLD = [f"t{t}.0_x{t}.0_y0.0_a0.0" for t in range(1, N_FRAMES + 1)]
IDENTITY = "1 0 0 0 0 1 0 0 0 0 1 0"


def _sample(fmt: str, root: Path) -> Path:
    """A 3-frame sequence in format ``fmt`` under ``root``; the path to read."""
    if fmt == "topomap":
        _images(root / "images", ["f0", "f1", "f2"])
        (root / "poses.csv").write_text(
            "name,timestamp,x,y,heading\n" + "".join(f"f{i},{i}.0,{i},0,0\n" for i in range(3))
        )
        (root / "manifest.json").write_text('{"format": "topomap-sequence", "version": 1}')
        return root
    if fmt == "folder":
        _images(root, ["a", "b", "c"])
        return root
    if fmt == "cold":
        _images(root, COLD)
        return root
    if fmt == "cold-list":
        _images(root, COLD)
        lst = root / "seq.lst"
        lst.write_text("".join(f"{n}.png CR\n" for n in COLD))
        return lst
    if fmt == "csv":
        _images(root, ["a", "b", "c"])
        (root / "poses.csv").write_text(
            "name,x,y\n" + "".join(f"{n},{i},0\n" for i, n in enumerate("abc"))
        )
        return root
    if fmt == "kitti":
        _images(root / "image_0", ["000000", "000001", "000002"])
        (root / "poses.txt").write_text(f"{IDENTITY}\n" * N_FRAMES)
        return root
    if fmt == "tum":
        _images(root / "rgb", ["1.0", "2.0", "3.0"])
        (root / "rgb.txt").write_text("".join(f"{t}.0 rgb/{t}.0.png\n" for t in (1, 2, 3)))
        (root / "groundtruth.txt").write_text(
            "".join(f"{t}.0 {t} 0 0 0 0 0 1\n" for t in (1, 2, 3))
        )
        return root
    if fmt == "video":
        path = root / "clip.avi"
        root.mkdir(parents=True, exist_ok=True)
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
        for i in range(N_FRAMES):
            writer.write(_textured(i))
        writer.release()
        return path
    if fmt == "euroc":
        cam = root / "mav0" / "cam0"
        _images(cam / "data", [str(10**18 + i * 10**8) for i in range(N_FRAMES)])
        (cam / "data.csv").write_text(
            "#timestamp [ns],filename\n"
            + "".join(f"{10**18 + i * 10**8},{10**18 + i * 10**8}.png\n" for i in range(N_FRAMES))
        )
        return root
    if fmt == "rosbag":
        from topomap.io.formats.rosbag import write_test_bag

        root.mkdir(parents=True, exist_ok=True)
        return write_test_bag(root / "run.bag", frames=N_FRAMES)
    raise AssertionError(f"no sample for reader {fmt!r}: add one here")


# ----------------------------------------------------------------- family contracts


def _check_reader(name: str, reader: SequenceReader, tmp_path: Path) -> None:
    assert isinstance(reader, SequenceReader)
    assert reader.source in ("file", "folder", "any") and reader.description
    if name not in FORMATS:  # a third-party reader: the contract without a sample
        return
    path = _sample(name, tmp_path / name)
    seq = reader.read(path, ReadOptions())
    assert len(seq) == N_FRAMES and len(set(seq.names)) == N_FRAMES
    assert seq.image(0).dtype == np.uint8 and seq.image(0).ndim in (2, 3)
    again = reader.read(path, ReadOptions())
    assert list(again.names) == list(seq.names), "same input -> same sequence"
    if seq.timestamps is not None:
        assert np.all(np.diff(np.asarray(seq.timestamps)) > 0)
    _check_sidecars(reader, path, seq.names, tmp_path / f"{name}-sidecars")


def _check_sidecars(reader: SequenceReader, path: Path, names: tuple, folder: Path) -> None:
    """Labels and masks given through ReadOptions are attached by frame name, or refused.

    (``read_sequence`` refuses them for a format with ``no_sidecars``, before its reader.)
    """
    if reader.no_sidecars:
        return
    folder.mkdir()
    labels = folder / "labels.txt"
    labels.write_text("".join(f"{n} P{i % 2}\n" for i, n in enumerate(names)))
    seq = reader.read(path, ReadOptions(labels=labels))
    assert seq.labels == tuple(f"P{i % 2}" for i in range(len(names)))
    masks = folder / "masks"
    masks.mkdir()
    for n in names:
        assert cv2.imwrite(str(masks / f"{n}.png"), np.zeros((48, 64), np.uint8))
    try:
        seq = reader.read(path, ReadOptions(masks=masks, validate=True))
    except InputError as exc:  # a format without masks says so
        assert "mask" in str(exc)
        return
    assert seq.mask_paths is not None and [p.stem for p in seq.mask_paths] == list(names)


def _check_detector(name: str, factory: Callable, tmp_path: Path) -> None:
    det = factory(n_features=50)
    assert det.name == name and isinstance(det.binary, bool) and det.descriptor_width > 0
    grey = cv2.cvtColor(cv2.resize(_textured(0), (160, 120)), cv2.COLOR_BGR2GRAY)
    xy, resp, size, desc = det.detect(grey)
    n = len(xy)
    assert 0 < n <= 50
    assert xy.shape == (n, 2) and resp.shape == (n,) and size.shape == (n,)
    assert desc.shape == (n, det.descriptor_width)
    assert desc.dtype == (np.uint8 if det.binary else np.float32)
    again = factory(n_features=50).detect(grey)
    assert np.array_equal(again[0], xy) and np.array_equal(again[3], desc), "deterministic"
    blank = det.detect(np.full((120, 160), 128, np.uint8))
    assert len(blank[0]) == 0 and blank[3].shape == (0, det.descriptor_width)


def _check_signature(name: str, factory: Callable, tmp_path: Path) -> None:
    sig = create_signature(name)
    assert isinstance(sig, Signature) and sig.name == name
    assert set(sig.needs) <= {"features", "masks", "depth"}
    if getattr(sig, "frame_local", False):
        # the promise behind distributing it: a frame's row depends on that frame alone
        from topomap.signatures import FrameData, transform_database
        from topomap.sim import example_sequence

        data = FrameData(example_sequence())
        sig.fit(data)
        whole = np.asarray(transform_database(sig, data))
        halves = []
        for index in (np.arange(0, 2), np.arange(2, len(data))):
            feats = None if data.features is None else data.features.subset(index)
            halves.append(
                np.asarray(transform_database(sig, FrameData(data.sequence.subset(index), feats)))
            )
        assert np.array_equal(np.concatenate(halves), whole), "frame_local: rows of chunks"


def _check_backend(name: str, backend: Callable, tmp_path: Path) -> None:
    # two 6-cliques joined by one weak edge: every backend must find them
    edges = [(i, j) for a in (0, 6) for i in range(a, a + 6) for j in range(i + 1, a + 6)]
    edges.append((5, 6))
    w = np.ones(len(edges))
    w[-1] = 0.05
    graph = WeightedGraph(12, np.array(edges, np.int64), w)
    levels = backend(graph, resolution=1.0, seed=0)
    assert isinstance(levels, list) and levels
    assert all(np.asarray(lv).shape == (12,) for lv in levels)
    found = detect_communities(graph, backend=name, seed=0)
    assert found.labels.tolist() == [0] * 6 + [1] * 6
    again = detect_communities(graph, backend=name, seed=0)
    assert np.array_equal(again.labels, found.labels), "same graph + seed -> same partition"


CONTRACTS = {
    "readers": _check_reader,
    "detectors": _check_detector,
    "signatures": _check_signature,
    "community_backends": _check_backend,
}


@pytest.mark.parametrize(("family", "name"), ENTRIES, ids=[f"{f}:{n}" for f, n in ENTRIES])
def test_every_registered_plugin_meets_its_contract(family, name, tmp_path, monkeypatch):
    monkeypatch.setenv("TOPOMAP_CACHE", str(tmp_path / "cache"))  # readers that decode to a cache
    registry = REGISTRIES[family]
    assert registry.family == family and name in registry
    CONTRACTS[family](name, registry.get(name), tmp_path)


def test_every_family_has_its_builtins():
    assert set(FORMATS) <= set(READERS.names())
    assert {"orb", "sift", "dense-sift"} <= set(DETECTORS.names())
    assert {"tfidf-bow", "colour-histogram", "holistic"} <= set(SIGNATURES.names())
    assert {"leiden", "igraph", "dense", "python-louvain", "networkx"} <= set(BACKENDS.names())


def test_unknown_names_get_one_clear_error():
    for family, registry in REGISTRIES.items():
        with pytest.raises(InputError, match=f"unknown {family} 'nope' \\(choices: "):
            registry.get("nope")
