"""Property: a map file edited in any way loads as a valid map or fails with one clear line.

Edits: flipped bytes; array values changed and re-signed; dtypes and shapes changed and
re-signed; members added, listed or not; members or arrays dropped; manifest entries
replaced by arbitrary JSON. Whatever the edit, ``load_map`` either raises a one-line
:class:`MapFileError` naming the file, or returns a map that is valid: it saves and loads
again to the same bytes, and the operations that crashed on crafted files run.
"""

from __future__ import annotations

import io
import itertools
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from zipcraft import RawMember, manifest, members, npy, npy_raw, raw_zip, resign, zip_bytes

from topomap.errors import MapFileError
from topomap.io.mapfile import load_map, save_map
from topomap.localize import RegionBowLocalizer
from topomap.types import FeatureSet


@pytest.fixture(scope="module")
def base_maps(tmp_path_factory) -> dict[str, dict[str, bytes]]:
    """Members of two small valid maps: the default (vocabulary, features, per-region
    vocabularies) and one with a plugin signature's stored state."""
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map
    from topomap.sim import simulate

    d = tmp_path_factory.mktemp("hostile")
    seq = read_sequence(simulate(d / "w", frames=300, width=96, height=72, quiet=True))
    default = build_map(seq, MapConfig(levels=2, n_features=60), quiet=True)
    plugin = build_map(
        seq,
        MapConfig(
            n_features=60,
            signature="semantic-pruned-bow",
            signature_params=(("levels", 2), ("n_features", 60)),
        ),
        quiet=True,
    )
    assert default.n_regions >= 2 and len(default.transitions) >= 1
    out = {}
    for name, topo in (("default", default), ("plugin", plugin)):
        path = save_map(topo, d / f"{name}.map")
        _exercise(load_map(path), d)  # the unedited maps load
        out[name] = members(path)
    assert out["plugin"].keys() >= {"sigstate_kept_ids.npy", "sigstate_vocabulary/idf.npy"}
    return out


_counter = itertools.count()
# 300 cases take ~6 s; raise it to hunt longer (4000 ran clean in ~70 s)
_EXAMPLES = int(os.environ.get("TOPOMAP_HOSTILE_EXAMPLES", "300"))

_INT_EDGES = [-(2**63), -(2**31), -1, 0, 1, 2, 3, 299, 300, 301, 2**31, 2**62]
_FLOAT_EDGES = [np.nan, np.inf, -np.inf, 0.0, -1.0, 1e30, 1e-30]
_DTYPES = ["i1", "i2", "i4", "i8", "u1", "u4", "u8", "f2", "f4", "f8", "?", ">i8", ">f4",
           "c8", "U2", "O", "struct"]  # fmt: skip
_NEW_NAMES = ["junk", "vocab_centres_9", "vocab_extra", "rv_extra", "sigstate_x",
              "sigstate_vocabulary/centres_9", "feat_sizes", "positions", "headings"]  # fmt: skip
_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=5),
    lambda kids: (
        st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=5), kids, max_size=3)
    ),
    max_leaves=6,
)


def _array(items: dict[str, bytes], name: str) -> np.ndarray:
    return np.load(io.BytesIO(items[f"{name}.npy"]), allow_pickle=False)


def _values(draw, dtype: np.dtype, k: int) -> list:
    if dtype.kind == "b":
        return draw(st.lists(st.booleans(), min_size=k, max_size=k))
    if dtype.kind == "f":
        return draw(st.lists(st.sampled_from(_FLOAT_EDGES) | st.floats(-1e6, 1e6), min_size=k,
                             max_size=k))  # fmt: skip
    info = np.iinfo(dtype)
    edges = [v for v in _INT_EDGES if info.min <= v <= info.max]
    ints = st.sampled_from(edges) | st.integers(int(info.min), int(info.max))
    return draw(st.lists(ints, min_size=k, max_size=k))


def _retyped(a: np.ndarray, code: str) -> bytes:
    if code == "O":
        return npy_raw("|O", a.shape, b"\0" * (8 * a.size))
    if code == "struct":
        return npy(np.zeros(a.shape, [("x", "<i4")]))
    with np.errstate(all="ignore"):
        return npy(a.astype(code))


def _reshaped(a: np.ndarray, how: str) -> np.ndarray:
    flat = a.reshape(-1)
    return {
        "shorter": a[:-1],
        "longer": np.concatenate([a, a[:1]]) if a.ndim else a,
        "flat": flat,
        "column": flat[:, None],
        "wrapped": a[None],
        "empty": a[:0] if a.ndim else flat[:0],
        "scalar": flat[:1].reshape(()) if flat.size else flat,
    }[how]


@st.composite
def hostile_files(draw, base: dict[str, dict[str, bytes]]) -> tuple[str, bytes]:
    """(what was done, the file's bytes)."""
    items = dict(base[draw(st.sampled_from(sorted(base)))])
    names = sorted(manifest(items)["arrays"])
    kind = draw(st.sampled_from(["flip", "values", "dtype", "shape", "add", "drop", "meta"]))
    if kind == "flip":
        raw = bytearray(zip_bytes(items))
        for _ in range(draw(st.integers(1, 4))):
            raw[draw(st.integers(0, len(raw) - 1))] ^= draw(st.integers(1, 255))
        return kind, bytes(raw)
    if kind in ("values", "dtype", "shape"):
        name = draw(st.sampled_from(names))
        a = _array(items, name)
        if kind == "values":
            if a.size == 0:
                return kind, zip_bytes(items)
            k = draw(st.integers(1, 3))
            flat = a.reshape(-1).copy()
            at = draw(st.lists(st.integers(0, a.size - 1), min_size=k, max_size=k))
            with np.errstate(all="ignore"):
                flat[at] = np.array(_values(draw, a.dtype, k)).astype(a.dtype)
            blob = npy(flat.reshape(a.shape))
            what = f"values {name}[{at}]"
        elif kind == "dtype":
            code = draw(st.sampled_from(_DTYPES))
            blob, what = _retyped(a, code), f"dtype {name} -> {code}"
        else:
            how = draw(st.sampled_from(["shorter", "longer", "flat", "column", "wrapped",
                                        "empty", "scalar"]))  # fmt: skip
            blob, what = npy(_reshaped(a, how)), f"shape {name} {how}"
        return what, zip_bytes(resign(items, name, blob))
    if kind == "add":
        name = draw(st.sampled_from(_NEW_NAMES))
        blob = npy(np.zeros(draw(st.integers(0, 5)), draw(st.sampled_from(["i8", "f4", "u1"]))))
        how = draw(st.sampled_from(["listed", "unlisted", "other", "duplicate"]))
        if how == "listed":
            return f"add listed {name}", zip_bytes(resign(items, name, blob))
        if how == "unlisted":
            return f"add unlisted {name}", zip_bytes({**items, f"{name}.npy": blob})
        if how == "other":
            return "add notes.txt", zip_bytes({**items, "notes.txt": b"x"})
        dup = draw(st.sampled_from(sorted(items)))
        raw = [RawMember.stored(n, b) for n, b in items.items()] + [RawMember.stored(dup, blob)]
        return f"duplicate {dup}", raw_zip(raw)
    if kind == "drop":
        name = draw(st.sampled_from(names))
        if draw(st.booleans()):
            return f"drop array {name}", zip_bytes(resign(items, name, None))
        rest = {n: b for n, b in items.items() if n != f"{name}.npy"}
        return f"drop member {name}", zip_bytes(rest)
    man = manifest(items)
    meta = man["meta"]
    keys = [
        *sorted(meta),
        "vocabulary.levels",
        "vocabulary.binary",
        "config.n_features",
        "config.projection",
        "new",
    ]
    key = draw(st.sampled_from(keys))
    value = draw(_json)
    if "." in key:
        outer, inner = key.split(".")
        if isinstance(meta.get(outer), dict):
            meta[outer] = {**meta[outer], inner: value}
    elif draw(st.booleans()) and key in meta:
        del meta[key]
    else:
        meta[key] = value
    items["manifest.json"] = json.dumps(man).encode()
    return f"meta {key} = {value!r}"[:200], zip_bytes(items)


def _exercise(topo, tmp: Path) -> None:
    """What a valid map must survive: a save/load round trip and the operations that crashed."""
    again = load_map(save_map(topo, tmp / "a.map"))
    save_map(again, tmp / "b.map")
    assert (tmp / "a.map").read_bytes() == (tmp / "b.map").read_bytes()
    topo.region_graph()
    topo.region_positions()
    (topo.signatures @ topo.signatures.T).sum()
    f = topo.features
    if f is not None and topo.vocabulary is not None:
        topo.vocabulary.transform(f.descriptors, f.offsets)
    if topo.region_vocabularies is not None and f is not None:
        loc = RegionBowLocalizer.from_vocabularies(topo.region_vocabularies, search="exact")
        few = FeatureSet(
            keypoints=f.keypoints[: f.offsets[3]],
            responses=f.responses[: f.offsets[3]],
            descriptors=f.descriptors[: f.offsets[3]],
            offsets=f.offsets[:4],
            binary=f.binary,
        )
        loc.localize_many(few)
    if topo.signature_state is not None:
        from topomap.signatures import signature_from_arrays

        signature_from_arrays(*topo.signature_state)


@settings(
    max_examples=_EXAMPLES,
    deadline=None,
    derandomize=_EXAMPLES == 300,  # CI: the same 300 cases every run
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(data=st.data())
def test_any_edit_gives_a_clear_error_or_a_valid_map(base_maps, tmp_path_factory, data):
    what, raw = data.draw(hostile_files(base_maps))
    tmp = tmp_path_factory.mktemp("case", numbered=True)
    path = tmp / f"case{next(_counter)}.map"
    path.write_bytes(raw)
    try:
        topo = load_map(path)
    except MapFileError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and "\n" not in msg, (what, msg)
        event(f"refused: {what.split()[0]}")
        return
    event(f"loaded: {what.split()[0]}")
    _exercise(topo, tmp)
