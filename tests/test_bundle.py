"""Array bundles: round trip, determinism, atomic write, tampering, no pickle."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from topomap.errors import MapFileError
from topomap.io.bundle import load_bundle, save_bundle


def test_round_trip_and_same_bytes(tmp_path):
    arrays = {"a": np.arange(5, dtype=np.int64), "b": np.eye(3, dtype=np.float32)}
    save_bundle(tmp_path / "x", kind="k", version=1, meta={"n": [1, 2]}, arrays=arrays)
    save_bundle(tmp_path / "y", kind="k", version=1, meta={"n": [1, 2]}, arrays=arrays)
    assert (tmp_path / "x").read_bytes() == (tmp_path / "y").read_bytes()
    meta, out = load_bundle(tmp_path / "x", kind="k", version=1)
    assert meta == {"n": [1, 2]} and np.array_equal(out["b"], arrays["b"])
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left


def test_wrong_kind_version_and_truncation(tmp_path):
    p = tmp_path / "x"
    save_bundle(p, kind="k", version=1, meta={}, arrays={"a": np.zeros(100)})
    with pytest.raises(MapFileError, match="not a topomap other file"):
        load_bundle(p, kind="other", version=1)
    with pytest.raises(MapFileError, match="version 1; this topomap reads version 2"):
        load_bundle(p, kind="k", version=2)
    p.write_bytes(p.read_bytes()[:-30])
    with pytest.raises(MapFileError, match="unreadable or truncated"):
        load_bundle(p, kind="k", version=1)
    with pytest.raises(MapFileError, match="no such file"):
        load_bundle(tmp_path / "missing", kind="k", version=1)


def test_tampered_array_fails_checksum(tmp_path):
    p = tmp_path / "x"
    save_bundle(p, kind="k", version=1, meta={}, arrays={"a": np.zeros(10)})
    with zipfile.ZipFile(p) as zf:
        items = {n: zf.read(n) for n in zf.namelist()}
    data = bytearray(items["a.npy"])
    data[-1] ^= 0xFF
    items["a.npy"] = bytes(data)
    with zipfile.ZipFile(p, "w") as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    with pytest.raises(MapFileError, match="checksum"):
        load_bundle(p, kind="k", version=1)


def test_object_arrays_refused(tmp_path):
    with pytest.raises(TypeError, match="pickle"):
        save_bundle(tmp_path / "x", kind="k", version=1, meta={}, arrays={"a": np.array([{}])})
