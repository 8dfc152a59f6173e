"""Map files: round trip, determinism, tampering, export."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from childproc import child_env
from zipcraft import RawMember, members, npy, npy_raw, raw_zip, resign, write_members, zero_bomb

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
    rv, rv_back = topo.region_vocabularies, back.region_vocabularies
    assert rv_back.binary == rv.binary
    for key in ("words", "word_regions", "region_ids", "region_sizes"):
        assert np.array_equal(getattr(rv_back, key), getattr(rv, key)), key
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


def test_limits_are_configurable(small_map, tmp_path):
    from topomap.io.bundle import BundleLimits

    p = save_map(small_map, tmp_path / "m.topomap")
    with pytest.raises(MapFileError, match=r"m\.topomap: members add up to \d+ bytes, over"):
        load_map(p, limits=BundleLimits(max_total_bytes=4 << 20))
    with pytest.raises(MapFileError, match=r"'feat_descriptors\.npy' declares \d+ bytes, over"):
        load_map(p, limits=BundleLimits(max_member_bytes=1 << 20))
    assert len(load_map(p, limits=BundleLimits(max_total_bytes=64 << 20))) == len(small_map)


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


def test_export_carries_places_poses_and_follows_its_schema(small_map, tmp_path):
    import jsonschema

    from topomap.evaluation import regions_to_places
    from topomap.io.mapfile import regions_path

    assert small_map.labels is not None and small_map.positions is not None
    places = regions_to_places(small_map.regions, small_map.labels)
    schema = json.loads((Path(__file__).parents[1] / "docs/map-export.schema.json").read_text())
    doc = json.loads(export_map(small_map, tmp_path / "m.json", "json").read_text())
    jsonschema.validate(doc, schema)  # raises on any departure from the documented layout
    bad = {**doc, "frames": [{**doc["frames"][0], "region": -1}]}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    f = doc["frames"][7]
    assert f["label"] == small_map.labels[7] and f["time"] == small_map.timestamps[7]
    assert [f["x"], f["y"], f["z"]] == small_map.positions[7].tolist()
    assert [r["place"] for r in doc["regions"]] == [places[r] for r in range(small_map.n_regions)]
    assert doc["regions"][0]["name"] == f"R0 {places[0]}"

    g = nx.read_graphml(export_map(small_map, tmp_path / "m.graphml", "graphml"))
    assert {g.nodes[str(r)]["place"] for r in range(small_map.n_regions)} == set(places.values())

    traj = export_map(small_map, tmp_path / "t.txt", "tum")
    rows = np.loadtxt(traj)
    assert rows.shape == (len(small_map), 8)
    np.testing.assert_allclose(rows[:, 1:4], small_map.positions, atol=1e-6)
    # the quaternion is the heading's rotation about z
    np.testing.assert_allclose(
        np.arctan2(rows[:, 6], rows[:, 7]) * 2, small_map.headings, atol=1e-6
    )
    side = regions_path(traj).read_text().splitlines()[1:]
    assert [int(s.split()[1]) for s in side] == small_map.regions.tolist()
    with pytest.raises(MapFileError, match="writes two files"):
        export_map(small_map, "-", "tum")


# ----------------------------------------------------------------------------- hostile files


def test_resigned_index_past_the_shape_is_refused_not_a_crash(small_map, tmp_path):
    """An index edited past the signatures' width and re-signed in the manifest."""
    p = save_map(small_map, tmp_path / "m.topomap")
    items = members(p)
    idx = np.load(io.BytesIO(items["sig_indices.npy"]))
    n_cols = int(np.load(io.BytesIO(items["sig_shape.npy"]))[1])
    idx[5] = n_cols + 4000
    evil = write_members(tmp_path / "evil.map", resign(items, "sig_indices", npy(idx)))
    with pytest.raises(MapFileError, match=r"evil\.map: inconsistent map file: signatures column"):
        load_map(evil)
    # the command that corrupted memory (free(): invalid next size, or SIGSEGV)
    out = subprocess.run(
        [sys.executable, "-m", "topomap.cli", "plot", str(evil), "-o", str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
        env=child_env(),
        timeout=300,
    )
    assert out.returncode == 1, out.stderr[-2000:]
    assert out.stderr.count("\n") == 1 and "column indices: values must be in [0," in out.stderr


@pytest.mark.parametrize(
    ("name", "edit", "problem"),
    [
        ("regions", lambda a: a + 1000, "regions: values must be in"),
        ("regions", lambda a: a.astype(np.float64), "regions: dtype float64, integers needed"),
        ("pieces", lambda a: -a - 1, "pieces: values must be in"),
        ("piece_groups", lambda a: a + 10**6, "piece_groups: values must be in"),
        ("keyframes", lambda a: a[::-1].copy(), "keyframe is not a frame of its region"),
        ("keyframes", lambda a: a + 10**9, "keyframes: values must be in"),
        ("transitions", lambda a: a[:, ::-1].copy(), "transition"),
        ("transitions", lambda a: a.ravel(), r"transitions: shape \(\d+,\), \(\*, 3\) needed"),
        ("sig_indptr", lambda a: a[::-1].copy(), "row pointers: must run from 0"),
        (
            "sig_indptr",
            lambda a: np.r_[a[:1], a[-1:], a[2:]],
            "row pointers: values must not decrease",
        ),
        ("sig_indices", lambda a: a[::-1].copy(), "increase within each row"),
        ("sig_data", lambda a: np.where(a > 0.5, np.nan, a).astype(a.dtype), "sig_data: NaN"),
        ("sig_data", lambda a: a.astype(np.float64), "sig_data: dtype float64, float32 needed"),
        ("sig_shape", lambda a: a * 2, "signatures have"),
        ("positions", lambda a: a[:-1], r"positions: shape"),
        ("headings", lambda a: np.full_like(a, np.inf), "headings: NaN or infinite"),
        ("feat_offsets", lambda a: a * 2, "feat_offsets: must run from 0"),
        ("feat_descriptors", lambda a: a.astype(np.float32), "feat_descriptors: dtype float32"),
        ("feat_keypoints", lambda a: a[:, :1].copy(), "feat_keypoints: shape"),
        ("vocab_children_2", lambda a: a + 10**6, "vocabulary: level 2 children"),
        ("vocab_children_2", lambda a: a.astype(np.int64), "level 2 children: dtype int64"),
        ("vocab_idf", lambda a: -a, "word weights must be >= 0"),
        ("rv_word_regions", lambda a: a[::-1].copy(), "word_regions must be sorted"),
        ("rv_region_ids", lambda a: a + 1000, "region_ids do not match"),
        ("rv_words", lambda a: a[:, :5].copy(), "do not match the map's descriptors"),
        ("rv_binary", lambda a: a.astype(np.int8), "binary: dtype int8, booleans needed"),
        ("rv_binary", lambda a: np.r_[a, a], "binary must be one value"),
        ("rv_binary", None, r"no per-region vocabularies stored \(missing binary\)"),
        ("rv_words", lambda a: a.view(np.int8), "words dtype int8"),
        ("timestamps", lambda a: a.astype(np.complex128), "complex128 is not allowed"),
        ("timestamps", None, "array 'timestamps' is missing"),
    ],
)
def test_resigned_arrays_are_checked_against_each_other(small_map, tmp_path, name, edit, problem):
    p = save_map(small_map, tmp_path / "m.topomap")
    items = members(p)
    blob = None if edit is None else npy(edit(np.load(io.BytesIO(items[f"{name}.npy"]))))
    write_members(tmp_path / "bad.map", resign(items, name, blob))
    with pytest.raises(MapFileError, match=problem) as err:
        load_map(tmp_path / "bad.map")
    assert "\n" not in str(err.value) and str(err.value).startswith(str(tmp_path / "bad.map"))


def test_arrays_and_entries_outside_the_format_are_refused(small_map, tmp_path):
    p = save_map(small_map, tmp_path / "m.topomap")
    items = members(p)
    for name in ("junk", "vocab_centres_9", "rv_extra", "sigstate_x"):
        write_members(tmp_path / "bad.map", resign(items, name, npy(np.zeros(3))))
        with pytest.raises(MapFileError, match="inconsistent map file"):
            load_map(tmp_path / "bad.map")
    man = json.loads(items["manifest.json"])
    for key, value, problem in [
        ("names", "abc", "names must be a list of strings"),
        ("labels", ["x"], "1 labels for 600 frames"),
        ("modularity", "high", "modularity must be a number"),
        ("config", {"n_features": 10**12}, "n_features must be an integer"),
        ("vocabulary", {**man["meta"]["vocabulary"], "levels": 1000}, "levels must be"),
        ("signature_state", {"signature": "thumbnail", "width": 8}, "signature state"),
        ("evil", 1, r"unknown entries \['evil'\]"),
    ]:
        bad = {**man, "meta": {**man["meta"], key: value}}
        write_members(tmp_path / "bad.map", {**items, "manifest.json": json.dumps(bad).encode()})
        with pytest.raises(MapFileError, match=problem):
            load_map(tmp_path / "bad.map")


_BOMB_CHILD = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # the old loader dies here
from topomap.errors import MapFileError
from topomap.io.mapfile import load_map
for p in sys.argv[1:]:
    try:
        load_map(p)
        print("loaded", p)
    except MapFileError as e:
        print("refused", e)
# VmHWM: this process's own peak (ru_maxrss would count the forked parent's pages)
hwm = [line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")]
print("peak_kib", hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def test_zip_bomb_is_refused_without_inflating_it(small_map, tmp_path):
    """Three 1 GiB members of zeros in a few MB; the loader must never allocate them."""
    p = save_map(small_map, tmp_path / "m.topomap")
    items = members(p)
    size = 1 << 30
    head = npy_raw("|u1", (size - 128,), b"")
    payload, crc, sha = zero_bomb(size, head)
    bombs = [RawMember(f"junk{i}.npy", payload, size, crc, zipfile.ZIP_DEFLATED) for i in range(3)]
    man = json.loads(items["manifest.json"])
    listed = {**man, "arrays": {**man["arrays"], **{f"junk{i}": sha for i in range(3)}}}
    stored = [RawMember.stored(n, b) for n, b in items.items() if n != "manifest.json"]
    cases = {
        # listed in the manifest with valid digests: the old loader inflated and kept them
        "listed.map": [RawMember.stored("manifest.json", json.dumps(listed).encode()), *stored],
        # not listed at all
        "unlisted.map": [RawMember.stored("manifest.json", items["manifest.json"]), *stored],
    }
    for name, entries in cases.items():
        (tmp_path / name).write_bytes(raw_zip(entries + bombs))
    # a member of the format declaring a 1 GiB array, and one declaring its true size whose
    # stream would inflate far beyond it
    ts = items["timestamps.npy"]
    big_ts = npy_raw("<f8", ((size - 128) // 8,), b"")
    payload_ts, crc_ts, _ = zero_bomb(size, big_ts)
    others = [m for m in stored if m.name != "timestamps.npy"]
    manifest = RawMember.stored("manifest.json", items["manifest.json"])
    huge = RawMember("timestamps.npy", payload_ts, size, crc_ts, zipfile.ZIP_DEFLATED)
    lying = RawMember("timestamps.npy", payload_ts, len(ts), crc_ts, zipfile.ZIP_DEFLATED)
    (tmp_path / "huge.map").write_bytes(raw_zip([manifest, huge, *others]))
    (tmp_path / "lying.map").write_bytes(raw_zip([manifest, lying, *others]))
    files = ["listed.map", "unlisted.map", "huge.map", "lying.map"]
    assert all((tmp_path / f).stat().st_size < 16 << 20 for f in files)

    out = subprocess.run(
        [sys.executable, "-c", _BOMB_CHILD, *(str(tmp_path / f) for f in files)],
        capture_output=True,
        text=True,
        env=child_env(),
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["refused"] * 4 + ["peak_kib"], lines
    assert "junk0" in lines[0] and "junk0" in lines[1]
    assert "timestamps" in lines[2] and "timestamps" in lines[3]
    peak_mib = int(lines[-1].split()[1]) / 1024
    assert peak_mib < 400, f"peak RSS {peak_mib:.0f} MiB: the bomb was inflated"
