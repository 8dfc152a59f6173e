"""Map files: round trip, determinism, tampering, export."""

from __future__ import annotations

import json
import zipfile

import networkx as nx
import numpy as np
import pytest

from topomap.errors import MapFileError
from topomap.io.mapfile import export_map, load_map, save_map


def _rewrite(path, name, transform):
    with zipfile.ZipFile(path) as zf:
        items = {n: zf.read(n) for n in zf.namelist()}
    items[name] = transform(items[name])
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in items.items():
            zf.writestr(n, b)


def test_round_trip(small_map, tmp_path):
    topo = small_map
    p = save_map(topo, tmp_path / "m.topomap")
    back = load_map(p)
    for key in ("communities", "pieces", "piece_groups", "regions", "keyframes", "transitions"):
        assert np.array_equal(getattr(back, key), getattr(topo, key)), key
    assert back.names == topo.names and back.config == topo.config
    assert (back.signatures != topo.signatures).nnz == 0
    assert np.array_equal(back.features.descriptors, topo.features.descriptors)
    assert back.vocabulary.n_words_ == topo.vocabulary.n_words_
    # saving the loaded map gives the same bytes
    save_map(back, tmp_path / "again.topomap")
    assert (tmp_path / "again.topomap").read_bytes() == p.read_bytes()


def test_truncated_and_tampered(small_map, tmp_path):
    p = save_map(small_map, tmp_path / "m.topomap")
    data = p.read_bytes()
    (tmp_path / "cut.topomap").write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFileError, match=r"cut\.topomap"):
        load_map(tmp_path / "cut.topomap")

    _rewrite(p, "regions.npy", lambda b: b[:-8] + b"\x07" * 8)
    with pytest.raises(MapFileError, match="checksum"):
        load_map(p)


def test_consistent_checksum_but_wrong_shapes(small_map, tmp_path):
    """An edit that also fixes the checksums is still caught by the consistency checks."""
    p = save_map(small_map, tmp_path / "m.topomap")

    def drop_name(b):
        man = json.loads(b)
        man["meta"]["names"] = man["meta"]["names"][:-1]
        return json.dumps(man).encode()

    _rewrite(p, "manifest.json", drop_name)
    with pytest.raises(MapFileError, match="inconsistent map file"):
        load_map(p)


def test_not_a_map(tmp_path):
    (tmp_path / "x.topomap").write_text("hello")
    with pytest.raises(MapFileError, match="unreadable or truncated"):
        load_map(tmp_path / "x.topomap")


def test_export(small_map, tmp_path):
    g = nx.read_graphml(export_map(small_map, tmp_path / "m.graphml", "graphml"))
    assert g.number_of_nodes() == small_map.n_regions
    assert g.number_of_edges() == len(small_map.transitions)
    doc = json.loads(export_map(small_map, tmp_path / "m.json", "json").read_text())
    assert len(doc["frames"]) == len(small_map)
    assert {f["region"] for f in doc["frames"]} == set(range(small_map.n_regions))
    with pytest.raises(MapFileError, match="unknown export format"):
        export_map(small_map, tmp_path / "m.x", "xml")
