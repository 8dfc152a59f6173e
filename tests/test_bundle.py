"""Array bundles: round trip, determinism, atomic write, tampering, no pickle."""

from __future__ import annotations

import json
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from zipcraft import RawMember, members, npy, npy_raw, raw_zip, resign, write_members

from topomap.errors import MapFileError
from topomap.io.bundle import BundleLimits, load_bundle, save_bundle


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


# ----------------------------------------------------------------------------- hostile files


def _bundle(tmp_path, arrays=None, meta=None, name="x"):
    arrays = {"a": np.arange(10, dtype=np.int64)} if arrays is None else arrays
    p = tmp_path / name
    save_bundle(p, kind="k", version=1, meta={} if meta is None else meta, arrays=arrays)
    return p


def _load(p, **kw):
    return load_bundle(p, kind="k", version=1, **kw)


def test_members_outside_the_format_are_refused(tmp_path):
    p = _bundle(tmp_path)
    items = members(p)
    write_members(tmp_path / "extra", {**items, "notes.txt": b"hello"})
    with pytest.raises(MapFileError, match=r"unexpected member 'notes\.txt'"):
        _load(tmp_path / "extra")
    write_members(tmp_path / "unlisted", {**items, "b.npy": npy(np.zeros(3))})
    with pytest.raises(MapFileError, match=r"'b\.npy' \(not in the manifest\)"):
        _load(tmp_path / "unlisted")
    twice = [RawMember.stored(n, b) for n, b in items.items()] + [
        RawMember.stored("a.npy", items["a.npy"])
    ]
    (tmp_path / "twice").write_bytes(raw_zip(twice))
    with pytest.raises(MapFileError, match="appears twice"):
        _load(tmp_path / "twice")


def test_size_limits_are_checked_before_reading(tmp_path):
    p = _bundle(tmp_path, arrays={"a": np.zeros(1000), "b": np.zeros(1000)})
    with pytest.raises(MapFileError, match=r"'a\.npy' declares 8128 bytes, over the limit of 8000"):
        _load(p, limits=BundleLimits(max_member_bytes=8000))
    with pytest.raises(MapFileError, match=r"members add up to .* over the limit of 16000"):
        _load(p, limits=BundleLimits(max_total_bytes=16000))
    with pytest.raises(MapFileError, match=r"'manifest\.json' declares .* over the limit of 10"):
        _load(p, limits=BundleLimits(max_manifest_bytes=10))
    # deflated far beyond what real arrays do
    items = members(p)
    with zipfile.ZipFile(tmp_path / "deflated", "w", zipfile.ZIP_DEFLATED) as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    assert _load(tmp_path / "deflated")[1]["a"].shape == (1000,)  # ratio ~100: fine
    with pytest.raises(MapFileError, match=r"'a\.npy' inflates .* zip bomb"):
        _load(tmp_path / "deflated", limits=BundleLimits(max_ratio=10, ratio_exempt_bytes=100))
    with pytest.raises(ValueError, match="positive"):
        BundleLimits(max_total_bytes=0)


def test_members_that_lie_about_their_size(tmp_path):
    p = _bundle(tmp_path)
    items = members(p)
    good = {n: RawMember.stored(n, b) for n, b in items.items()}
    a = good["a.npy"]
    # the directory promises more bytes than the member holds
    for bad in (
        RawMember("a.npy", a.payload, a.size + 8, a.crc),  # stored, two sizes
        RawMember("a.npy", zlib.compress(a.payload)[2:-4], a.size + 8, a.crc, zipfile.ZIP_DEFLATED),
        RawMember("a.npy", zlib.compress(a.payload)[2:-4], a.size - 8, a.crc, zipfile.ZIP_DEFLATED),
    ):
        (tmp_path / "lie").write_bytes(raw_zip([good["manifest.json"], bad]))
        with pytest.raises(MapFileError, match=r"lie: "):
            _load(tmp_path / "lie")
    # a bit flipped in the manifest: its CRC-32 catches it
    m = good["manifest.json"]
    flipped = bytes([m.payload[0] ^ 1]) + m.payload[1:]
    (tmp_path / "crc").write_bytes(raw_zip([RawMember("manifest.json", flipped, m.size, m.crc), a]))
    with pytest.raises(MapFileError, match="CRC"):
        _load(tmp_path / "crc")
    # two directory records sharing one payload (how non-recursive zip bombs multiply)
    p2 = _bundle(tmp_path, arrays={"a": np.zeros(3), "b": np.zeros(3)}, name="two")
    entries = [RawMember.stored(n, b) for n, b in members(p2).items()]
    (tmp_path / "overlap").write_bytes(raw_zip(entries, alias={2: 1}))
    with pytest.raises(MapFileError, match=r"member 'a\.npy' overlaps the next one"):
        _load(tmp_path / "overlap")
    # an unsupported compression method
    with zipfile.ZipFile(tmp_path / "bz", "w", zipfile.ZIP_BZIP2) as zf:
        for n, b in items.items():
            zf.writestr(n, b)
    with pytest.raises(MapFileError, match="compression method 12"):
        _load(tmp_path / "bz")


@pytest.mark.parametrize(
    ("blob", "problem"),
    [
        (npy_raw("|O", (2,), b"\0" * 16), "dtype object is not allowed"),
        (npy(np.zeros(2, np.complex64)), "dtype complex64 is not allowed"),
        (npy(np.zeros(2, [("x", "<i4")])), "is not allowed"),
        (npy(np.zeros(2, "<U3")), "dtype <U3 is not allowed"),
        (npy(np.asfortranarray(np.zeros((2, 3)))), "Fortran order"),
        (
            npy_raw("<i8", (1000,), b"\0" * 80),
            r"declares int64 \(1000,\) \(8000 bytes\) but holds 80",
        ),
        (npy_raw("<i8", (-1,), b""), "has shape"),
        (npy_raw("<i8", (2**40, 2**40), b""), "declares int64"),
        (b"\x93NUMPY\x01\x00\xff\xff" + b"{" * 65535, "header"),
        (b"\x93NUMPY\x01\x00\x20\x00{'descr': '<i8', 'shape': ((((((", "unreadable .npy header"),
        (b"\x93NUMPY\x03\x00\x00\x00\x00\x00", "format version 3"),
        (b"PK\x03\x04 not an array", "not a .npy array"),
        (b"", "not a .npy array"),
    ],
)
def test_npy_headers_are_parsed_safely(tmp_path, blob, problem):
    p = _bundle(tmp_path)
    write_members(tmp_path / "bad", resign(members(p), "a", blob))
    with pytest.raises(MapFileError, match=problem):
        _load(tmp_path / "bad")


def test_other_npy_layouts_that_hold_plain_numbers_load(tmp_path):
    p = _bundle(tmp_path)
    big_endian = np.arange(6, dtype=">i4").reshape(2, 3)
    v2 = npy(np.arange(3.0)).replace(b"\x93NUMPY\x01\x00", b"\x93NUMPY\x02\x00", 1)
    v2 = v2[:8] + struct.pack("<I", struct.unpack("<H", v2[8:10])[0]) + v2[10:]
    items = resign(resign(members(p), "a", npy(big_endian)), "b", v2)
    _, out = _load(write_members(tmp_path / "ok", items))
    assert out["a"].dtype == np.dtype("=i4") and out["a"].tolist() == big_endian.tolist()
    assert out["b"].tolist() == [0.0, 1.0, 2.0]


def test_manifest_is_parsed_safely(tmp_path):
    p = _bundle(tmp_path)
    items = members(p)
    man = json.loads(items["manifest.json"])

    def with_manifest(text: bytes) -> Path:
        return write_members(tmp_path / "m", {**items, "manifest.json": text})

    deep = b'{"kind": "k", "version": 1, "meta": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    with pytest.raises(MapFileError, match="nested 100001 levels deep"):
        _load(with_manifest(deep))
    # brackets inside strings do not count; an unterminated string stays linear
    assert _load(with_manifest(json.dumps({**man, "meta": {"s": "[[[[" * 100}}).encode()))
    with pytest.raises(MapFileError, match="not valid JSON"):
        _load(with_manifest(b'{"kind": "k", "s": "' + b'\\"' * 200_000))
    with pytest.raises(MapFileError, match="duplicate key"):
        _load(with_manifest(b'{"kind": "k", "kind": "k"}'))
    for bad, problem in [
        ({**man, "extra": 1}, "unknown manifest entries"),
        ({**man, "meta": []}, "no meta object"),
        ({**man, "arrays": {"a": "00"}}, "no valid SHA-256"),
        ({**man, "arrays": {"../a": "0" * 64}}, "not allowed"),
    ]:
        with pytest.raises(MapFileError, match=problem):
            _load(with_manifest(json.dumps(bad).encode()))


def test_save_refuses_what_load_would(tmp_path):
    with pytest.raises(TypeError, match="complex128 is not allowed"):
        save_bundle(
            tmp_path / "x", kind="k", version=1, meta={}, arrays={"a": np.zeros(2, complex)}
        )
    with pytest.raises(ValueError, match="cannot be stored"):
        save_bundle(tmp_path / "x", kind="k", version=1, meta={}, arrays={"../a": np.zeros(2)})
