"""Map files: save/load a :class:`~topomap.types.TopoMap` (JSON + .npy bundle), export.

A map file is data, not code: a zip with ``manifest.json`` (format name, version, config,
frame names, checksums) and plain ``.npy`` arrays, written atomically. :func:`load_map`
trusts nothing in it: the checksums catch accidents, and every array's dtype, shape and
values are checked against the others before any library touches them, so a truncated,
tampered or crafted file gives a one-line :class:`~topomap.errors.MapFileError`, never a
crash, a memory blow-up or a wrong map. The format is described in ``docs/FORMATS.md``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import scipy.sparse as sp

from topomap.errors import InputError, MapFileError
from topomap.io.bundle import (
    ArrayHeader,
    BundleLimits,
    clip,
    load_bundle,
    save_bundle,
)
from topomap.io.checks import (
    Shaped,
    check_csr,
    check_finite,
    check_offsets,
    check_range,
    check_shape,
    meta_int,
)
from topomap.io.outputs import write_output
from topomap.region_vocabularies import ARRAY_NAMES, RegionVocabularies
from topomap.types import FeatureSet, TopoMap
from topomap.vocabulary import VocabularyTree

MAP_KIND = "topomap-map"
MAP_VERSION = 1

# the manifest's map entries (older maps may lack the optional ones)
_REQUIRED_META = frozenset(("names", "modularity", "config", "versions"))
_META_KEYS = _REQUIRED_META | {
    "labels",
    "source",
    "features_binary",
    "vocabulary",
    "signature_state",
    "image_size",
    "sessions",
}
# the arrays: fixed names, then groups by prefix (a fitted object's own arrays)
_REQUIRED_ARRAYS = (
    "timestamps",
    "communities",
    "pieces",
    "piece_groups",
    "regions",
    "keyframes",
    "transitions",
    "sig_data",
    "sig_indices",
    "sig_indptr",
    "sig_shape",
)
_FEATURE_ARRAYS = ("feat_keypoints", "feat_responses", "feat_descriptors", "feat_offsets")
_FIXED_ARRAYS = frozenset(
    (*_REQUIRED_ARRAYS, *_FEATURE_ARRAYS, "feat_sizes", "positions", "headings")
)
_PREFIXES = {"vocab": "vocab_", "rv": "rv_", "sigstate": "sigstate_"}
# what localization hands to OpenCV from the config: a bounded positive integer
_MAX_FEATURES_PER_FRAME = 1 << 20
# topomap.features.PROJECTIONS, not imported: loading a map needs no OpenCV
_PROJECTIONS = ("perspective", "equirect")
_MAX_IMAGE_SIDE = 1 << 16
_T = TypeVar("_T")


def save_map(topo: TopoMap, path: str | Path) -> Path:
    """Write ``topo`` to ``path`` atomically; same map -> same bytes.

    Examples
    --------
    See :func:`load_map`.
    """
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "timestamps": topo.timestamps,
        "communities": topo.communities,
        "pieces": topo.pieces,
        "piece_groups": topo.piece_groups,
        "regions": topo.regions,
        "keyframes": topo.keyframes,
        "transitions": topo.transitions,
    }
    if topo.positions is not None:
        arrays["positions"] = topo.positions
    if topo.headings is not None:
        arrays["headings"] = topo.headings
    sig = sp.csr_matrix(topo.signatures)
    sig.sort_indices()
    arrays.update(
        sig_data=sig.data.astype(np.float32),
        sig_indices=sig.indices.astype(np.int64),
        sig_indptr=sig.indptr.astype(np.int64),
        sig_shape=np.array(sig.shape, dtype=np.int64),
    )
    if topo.features is not None:
        f = topo.features
        arrays.update(
            feat_keypoints=f.keypoints,
            feat_responses=f.responses,
            feat_descriptors=f.descriptors,
            feat_offsets=f.offsets,
        )
        if f.sizes is not None:
            arrays["feat_sizes"] = f.sizes
    vocab_meta = None
    if topo.vocabulary is not None:
        vocab_meta, vocab_arrays = topo.vocabulary.to_arrays()
        arrays.update({f"vocab_{k}": v for k, v in vocab_arrays.items()})
    if topo.region_vocabularies is not None:
        arrays.update(_rv_file_arrays(*topo.region_vocabularies.to_arrays()))
    state_meta = None
    if topo.signature_state is not None:
        state_meta, state_arrays = topo.signature_state
        arrays.update({f"sigstate_{k}": np.asarray(v) for k, v in state_arrays.items()})
    meta: dict[str, Any] = {
        "names": list(topo.names),
        "labels": None if topo.labels is None else list(topo.labels),
        "modularity": topo.modularity,
        "config": topo.config,
        "versions": topo.versions,
        "source": topo.source,
        "features_binary": None if topo.features is None else topo.features.binary,
        "vocabulary": vocab_meta,
        "signature_state": state_meta,
    }
    if topo.image_size is not None:
        meta["image_size"] = [int(v) for v in topo.image_size]
    if topo.sessions:  # a map built in one batch stores none (the bytes of such maps stay)
        meta["sessions"] = [dict(x) for x in topo.sessions]
    save_bundle(path, kind=MAP_KIND, version=MAP_VERSION, meta=meta, arrays=arrays)
    return path


def load_map(path: str | Path, *, limits: BundleLimits | None = None) -> TopoMap:
    """Read a map written by :func:`save_map`, trusting nothing in the file.

    The bundle layer (:func:`topomap.io.bundle.load_bundle`) checks the zip, the sizes
    against ``limits``, the ``.npy`` headers and the checksums: the manifest's CRC-32 and
    the SHA-256 of every array it lists. Those catch accidents (a flipped
    bit, a truncated copy) but not a crafted file, whose author recomputes them; so the
    map's own rules are checked too, before any library sees an array:

    * from the headers, before any array is read: the manifest's entries and their types;
      exactly the arrays of the format (anything else is refused); every array's dtype and
      shape against the number of frames, regions, pieces, descriptors and the others;
    * from the values: ids in range (regions, pieces, groups, communities, keyframes, the
      region graph's edges), each keyframe a frame of its region, the signatures'
      canonical CSR structure (row pointers from 0 to nnz, column indices in range and
      increasing within rows), feature offsets, finite floats; the vocabulary tree, the
      per-region vocabularies and a signature's stored state by their own checks.

    Parameters
    ----------
    path : str or Path
    limits : BundleLimits, optional
        Size limits of the file (default :class:`~topomap.io.bundle.BundleLimits`: 4 GiB).

    Raises
    ------
    MapFileError
        One line naming the file and the problem: missing, truncated, altered, oversized,
        of another version, or inconsistent (``"inconsistent map file: ..."``).

    Examples
    --------
    >>> import tempfile
    >>> from topomap.mapping import build_map, MapConfig
    >>> from topomap.sim import simulate
    >>> from topomap.io.sequences import read_sequence
    >>> d = Path(tempfile.mkdtemp())
    >>> m = build_map(read_sequence(simulate(d / "w", frames=80, quiet=True)),
    ...               MapConfig(levels=3), quiet=True)
    >>> m2 = load_map(save_map(m, d / "w.topomap"))
    >>> bool((m2.regions == m.regions).all())
    True
    """
    path = Path(path)

    def layout(meta: dict[str, Any], headers: Mapping[str, ArrayHeader]) -> None:
        _guard(path, _check_layout, meta, headers)

    meta, arrays = load_bundle(
        path, kind=MAP_KIND, version=MAP_VERSION, limits=limits, check=layout
    )
    return _guard(path, _assemble, path, meta, arrays)


def _guard(path: Path, fn: Callable[..., _T], *args: Any) -> _T:
    """``fn(*args)`` with every refusal turned into one :class:`MapFileError` naming ``path``."""
    try:
        return fn(*args)
    except MapFileError as exc:
        if exc.path is None:
            raise MapFileError(path, f"inconsistent map file: {exc.problem}") from None
        raise
    except InputError as exc:
        raise MapFileError(path, f"inconsistent map file: {exc.problem}") from None
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        raise MapFileError(path, f"inconsistent map file: malformed entry ({clip(exc)})") from None


def _check_meta(meta: dict[str, Any]) -> int:
    """Refuse the manifest's map entries unless each has its type; the number of frames."""
    extra = set(meta) - _META_KEYS
    missing = _REQUIRED_META - set(meta)
    if extra or missing:
        raise InputError(None, f"unknown entries {sorted(extra)} / missing {sorted(missing)}")
    names = meta["names"]
    if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
        raise InputError(None, "names must be a list of strings")
    n = len(names)
    labels = meta.get("labels")
    if labels is not None and (
        not isinstance(labels, list) or not all(isinstance(x, str) for x in labels)
    ):
        raise InputError(None, "labels must be null or a list of strings")
    if labels is not None and len(labels) != n:
        raise InputError(None, f"{len(labels)} labels for {n} frames")
    m = meta["modularity"]
    if isinstance(m, bool) or not isinstance(m, (int, float)):
        raise InputError(None, f"modularity must be a number, got {clip(m)}")
    config, versions = meta["config"], meta["versions"]
    if not isinstance(config, dict):
        raise InputError(None, "config must be an object")
    if "detector" in config and not isinstance(config["detector"], str):
        raise InputError(None, "config detector must be a string")
    if "n_features" in config:
        meta_int(config, "n_features", 1, _MAX_FEATURES_PER_FRAME, what="config")
    if "projection" in config and config["projection"] not in _PROJECTIONS:
        got = clip(config["projection"])
        raise InputError(None, f"config projection must be 'perspective' or 'equirect', got {got}")
    if not isinstance(versions, dict) or not all(isinstance(v, str) for v in versions.values()):
        raise InputError(None, "versions must be an object of strings")
    if not isinstance(meta.get("source", ""), str):
        raise InputError(None, "source must be a string")
    for key in ("vocabulary", "signature_state"):
        if meta.get(key) is not None and not isinstance(meta[key], dict):
            raise InputError(None, f"{key} must be null or an object")
    if meta.get("features_binary") is not None and not isinstance(meta["features_binary"], bool):
        raise InputError(None, "features_binary must be null, true or false")
    size = meta.get("image_size")
    if size is not None:
        if not isinstance(size, list) or len(size) != 2:
            raise InputError(None, "image_size must be null or [width, height]")
        for key, v in zip(("width", "height"), size, strict=True):
            meta_int({key: v}, key, 1, _MAX_IMAGE_SIDE, what="image_size")
    if meta.get("sessions") is not None:
        _check_sessions(meta["sessions"], n)
    return n


_SESSION_KEYS = frozenset(("source", "start", "frames", "t0", "t1", "alignment"))
_ALIGNMENT_KEYS = frozenset(("theta", "translation", "matches", "inliers", "rms"))


def _number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))


def _check_sessions(sessions: object, n: int) -> None:
    """Sessions: a list of objects covering the frames in order, each with its alignment."""
    if not isinstance(sessions, list) or not sessions:
        raise InputError(None, "sessions must be a non-empty list")
    start = 0
    for i, x in enumerate(sessions):
        if not isinstance(x, dict) or set(x) != _SESSION_KEYS:
            raise InputError(None, f"session {i} must be an object of {sorted(_SESSION_KEYS)}")
        if not isinstance(x["source"], str):
            raise InputError(None, f"session {i}: source must be a string")
        meta_int(x, "start", start, start, what=f"session {i}")
        meta_int(x, "frames", 1, n - start, what=f"session {i}")
        if not (_number(x["t0"]) and _number(x["t1"])):
            raise InputError(None, f"session {i}: t0 and t1 must be finite numbers")
        a = x["alignment"]
        if not isinstance(a, dict) or set(a) != _ALIGNMENT_KEYS:
            raise InputError(None, f"session {i}: alignment must have {sorted(_ALIGNMENT_KEYS)}")
        t = a["translation"]
        if not (isinstance(t, list) and len(t) == 2 and all(_number(v) for v in t)):
            raise InputError(None, f"session {i}: alignment translation must be [x, y]")
        if not (_number(a["theta"]) and _number(a["rms"])):
            raise InputError(None, f"session {i}: alignment theta and rms must be numbers")
        meta_int(a, "matches", 0, n, what=f"session {i} alignment")
        meta_int(a, "inliers", 0, n, what=f"session {i} alignment")
        start += int(x["frames"])
    if start != n:
        raise InputError(None, f"the sessions cover {start} frames of {n}")


def _groups(names: Iterable[str]) -> dict[str, dict[str, str]]:
    """Array names by group, ``{group: {name without prefix: name}}``: ``frame`` (the fixed
    names) and the ``vocab``, ``rv`` and ``sigstate`` groups; any other name is refused."""
    out: dict[str, dict[str, str]] = {"frame": {}, "vocab": {}, "rv": {}, "sigstate": {}}
    for name in names:
        for group, prefix in _PREFIXES.items():
            if name.startswith(prefix):
                out[group][name[len(prefix) :]] = name
                break
        else:
            if name not in _FIXED_ARRAYS:
                raise InputError(None, f"unexpected array {clip(name)} (not part of the format)")
            out["frame"][name] = name
    return out


def _check_layout(meta: dict[str, Any], a: Mapping[str, Shaped]) -> None:
    """Every rule that shapes and dtypes alone decide: run on the headers, before reading."""
    n = _check_meta(meta)
    g = _groups(a)
    missing = sorted(set(_REQUIRED_ARRAYS) - set(g["frame"]))
    if missing:
        raise InputError(None, f"array {missing[0]!r} is missing")
    for key in ("timestamps", "headings"):
        if key in a:
            check_shape(a[key], key, "float", (n,))
    if "positions" in a:
        check_shape(a["positions"], "positions", "float", (n, 3))
    for key in ("communities", "pieces", "regions"):
        check_shape(a[key], key, "int", (n,))
    for key in ("piece_groups", "keyframes"):
        check_shape(a[key], key, "int", (None,))
    check_shape(a["transitions"], "transitions", "int", (None, 3))
    check_shape(a["sig_shape"], "sig_shape", "int", (2,))
    check_shape(a["sig_indptr"], "sig_indptr", "int", (n + 1,))
    check_shape(a["sig_indices"], "sig_indices", "int", (None,))
    check_shape(a["sig_data"], "sig_data", np.float32, tuple(a["sig_indices"].shape))

    feats = [k for k in _FEATURE_ARRAYS if k in a]
    binary = meta.get("features_binary")
    if feats:
        if len(feats) != len(_FEATURE_ARRAYS):
            absent = sorted(set(_FEATURE_ARRAYS) - set(feats))
            raise InputError(None, f"array {absent[0]!r} is missing")
        if binary is None:
            raise InputError(None, "features_binary must be true or false with features")
        desc = a["feat_descriptors"]
        check_shape(desc, "feat_descriptors", np.uint8 if binary else np.float32, (None, None))
        m, d = desc.shape
        if d == 0:
            raise InputError(None, "feat_descriptors have width 0")
        check_shape(a["feat_keypoints"], "feat_keypoints", "float", (m, 2))
        check_shape(a["feat_responses"], "feat_responses", "float", (m,))
        check_shape(a["feat_offsets"], "feat_offsets", "int", (n + 1,))
        if "feat_sizes" in a:
            check_shape(a["feat_sizes"], "feat_sizes", "float", (m,))
    elif "feat_sizes" in a:
        raise InputError(None, "feat_sizes without the other feature arrays")

    vocab_meta = meta.get("vocabulary")
    if vocab_meta is not None:
        VocabularyTree.check_layout(vocab_meta, {k: a[v] for k, v in g["vocab"].items()})
    elif g["vocab"]:
        raise InputError(None, "vocabulary arrays without vocabulary parameters")
    if g["rv"]:
        _, rv = _rv_state({k: a[v] for k, v in g["rv"].items()})
        RegionVocabularies.check_layout(rv)
        map_desc = a.get("feat_descriptors")
        if map_desc is not None and (
            rv["words"].dtype != map_desc.dtype or rv["words"].shape[1] != map_desc.shape[1]
        ):
            raise InputError(None, "per-region vocabularies do not match the map's descriptors")
    if g["sigstate"] and meta.get("signature_state") is None:
        raise InputError(None, "signature state arrays without signature state parameters")


def _assemble(path: Path, meta: dict[str, Any], a: dict[str, np.ndarray]) -> TopoMap:
    """The map from the arrays read, once every rule on their values holds."""
    _check_layout(meta, a)
    names = tuple(meta["names"])
    n = len(names)
    g = _groups(a)
    for key in ("timestamps", "positions", "headings", "sig_data"):
        if key in a:
            check_finite(a[key], key)

    n_regions, n_pieces = len(a["keyframes"]), len(a["piece_groups"])
    check_range(a["regions"], "regions", 0, n_regions)
    check_range(a["pieces"], "pieces", 0, n_pieces)
    check_range(a["piece_groups"], "piece_groups", 0, n_pieces)
    check_range(a["communities"], "communities", 0, n)
    check_range(a["keyframes"], "keyframes", 0, n)
    regions = a["regions"].astype(np.int64, copy=False)
    keyframes = a["keyframes"].astype(np.int64, copy=False)
    if not np.array_equal(regions[keyframes], np.arange(n_regions)):
        raise InputError(None, "a keyframe is not a frame of its region")
    transitions = a["transitions"].astype(np.int64, copy=False)
    check_range(transitions[:, :2], "transitions", 0, n_regions)
    check_range(transitions[:, 2], "transition counts", 1, n)
    if (transitions[:, 0] >= transitions[:, 1]).any():
        raise InputError(None, "transitions must be (a, b, count) with a < b")
    pairs = transitions[:, 0] * n_regions + transitions[:, 1]
    if len(np.unique(pairs)) != len(pairs):
        raise InputError(None, "a transition appears twice")

    check_range(a["sig_shape"], "sig_shape", 0, 1 << 62)
    shape = (int(a["sig_shape"][0]), int(a["sig_shape"][1]))
    if shape[0] != n:
        raise InputError(None, f"signatures have {shape[0]} rows for {n} frames")
    vocab_meta = meta.get("vocabulary")
    if vocab_meta is not None and meta.get("signature_state") is None:
        if shape[1] != vocab_meta["n_words"]:
            raise InputError(
                None, f"signatures have {shape[1]} columns for {vocab_meta['n_words']} words"
            )
    indices = a["sig_indices"].astype(np.int64, copy=False)
    indptr = a["sig_indptr"].astype(np.int64, copy=False)
    check_csr(indptr, indices, shape[1], "signatures")
    signatures = sp.csr_matrix((a["sig_data"], indices, indptr), shape=shape)

    features = None
    if "feat_descriptors" in a:
        desc = a["feat_descriptors"]
        offsets = a["feat_offsets"].astype(np.int64, copy=False)
        check_offsets(offsets, "feat_offsets", len(desc))
        for key in ("feat_keypoints", "feat_responses", "feat_sizes"):
            if key in a:
                check_finite(a[key], key)
        if not meta["features_binary"]:
            check_finite(desc, "feat_descriptors")
        features = FeatureSet(
            keypoints=a["feat_keypoints"],
            responses=a["feat_responses"],
            descriptors=desc,
            offsets=offsets,
            binary=bool(meta["features_binary"]),
            sizes=a.get("feat_sizes"),
        )

    vocabulary = None
    if vocab_meta is not None:
        vocab_arrays = {k: a[v] for k, v in g["vocab"].items()}
        vocabulary = VocabularyTree.from_arrays(vocab_meta, vocab_arrays, path=path)

    region_vocabularies = None
    if g["rv"]:
        rv_meta, rv = _rv_state({k: a[v] for k, v in g["rv"].items()})
        region_vocabularies = RegionVocabularies.from_arrays(rv_meta, rv)
        ids = region_vocabularies.region_ids
        check_range(ids, "per-region vocabulary region ids", 0, n_regions)
        total = int(region_vocabularies.region_sizes.sum())
        if features is not None and total != len(features.descriptors):
            raise InputError(None, "per-region vocabularies do not cover the map's descriptors")

    signature_state = None
    if meta.get("signature_state") is not None:
        state = {k: a[v] for k, v in g["sigstate"].items()}
        _check_signature_state(meta["signature_state"], state)
        signature_state = (dict(meta["signature_state"]), state)

    labels = meta.get("labels")
    size = meta.get("image_size")
    return TopoMap(
        names=names,
        timestamps=a["timestamps"],
        positions=a.get("positions"),
        headings=a.get("headings"),
        communities=a["communities"].astype(np.int64, copy=False),
        pieces=a["pieces"].astype(np.int64, copy=False),
        piece_groups=a["piece_groups"].astype(np.int64, copy=False),
        regions=regions,
        keyframes=keyframes,
        transitions=transitions,
        signatures=signatures,
        features=features,
        vocabulary=vocabulary,
        region_vocabularies=region_vocabularies,
        modularity=float(meta["modularity"]),
        config=dict(meta["config"]),
        versions=dict(meta["versions"]),
        labels=None if labels is None else tuple(labels),
        source=str(meta.get("source", "")),
        signature_state=signature_state,
        image_size=None if size is None else (int(size[0]), int(size[1])),
        sessions=tuple(dict(x) for x in meta.get("sessions") or ()),
    )


# A map keeps the per-region vocabularies' one parameter, ``binary``, as the array
# ``rv_binary`` beside their arrays (the layout of format 1), not in the manifest.


def _rv_file_arrays(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The map file's ``rv_`` arrays of the vocabularies' state ``(meta, arrays)``."""
    out = {f"rv_{k}": v for k, v in arrays.items()}
    out["rv_binary"] = np.array(bool(meta["binary"]))
    return out


def _rv_state(stored: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The vocabularies' ``(meta, arrays)`` from a map file's ``rv_`` arrays (prefix removed).

    ``stored`` holds arrays, or headers (before the data is read: the flag's dtype and shape
    are checked, ``meta`` is then empty).
    """
    arrays = dict(stored)
    flag = arrays.pop("binary", None)
    if flag is None:
        missing = [k for k in (*ARRAY_NAMES, "binary") if k not in stored]
        raise InputError(None, f"no per-region vocabularies stored (missing {', '.join(missing)})")
    try:
        check_shape(flag, "binary", "bool")
        if tuple(flag.shape) not in ((), (1,)):  # files hold (1,)
            raise InputError(None, f"binary must be one value, got {flag.shape}")
    except InputError as exc:
        raise InputError(None, f"bad per-region vocabularies: {exc.problem}") from None
    if not isinstance(flag, np.ndarray):
        return {}, arrays
    return {"binary": bool(flag.reshape(-1)[0])}, arrays


def _check_signature_state(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Refuse a stored signature unless it restores and stores back to the very same state.

    The signature's own ``from_arrays`` checks its arrays; storing the restored signature
    again must give the same parameters and the same arrays (names, dtypes, shapes, values),
    so nothing in the file goes unread or is silently reinterpreted.
    """
    from topomap.signatures import signature_from_arrays, signature_to_arrays

    try:
        sig = signature_from_arrays(json.loads(json.dumps(meta)), dict(arrays))
        meta2, arrays2 = signature_to_arrays(sig)
        meta2 = json.loads(json.dumps(meta2))
    except InputError as exc:
        raise InputError(None, f"signature state: {exc.problem}") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
        raise InputError(None, f"signature state cannot be restored ({clip(exc)})") from None
    if meta2 != meta:
        raise InputError(None, "signature state: parameters differ from what the signature stores")
    same = set(arrays2) == set(arrays) and all(
        np.asarray(arrays2[k]).dtype == arrays[k].dtype and np.array_equal(arrays2[k], arrays[k])
        for k in arrays
    )
    if not same:
        raise InputError(None, "signature state: arrays differ from what the signature stores")


# the vocabulary file: one VocabularyTree as an array bundle of its own
VOCABULARY_KIND = "vocabulary"
VOCABULARY_VERSION = 1


def save_vocabulary(vocabulary: VocabularyTree, path: str | Path) -> None:
    """Write ``vocabulary`` as a checksummed array bundle (JSON + ``.npy``, no pickle).

    The same fitted tree always gives the same bytes (:meth:`VocabularyTree.to_arrays`).
    """
    meta, arrays = vocabulary.to_arrays()
    save_bundle(path, kind=VOCABULARY_KIND, version=VOCABULARY_VERSION, meta=meta, arrays=arrays)


def load_vocabulary(path: str | Path, *, limits: BundleLimits | None = None) -> VocabularyTree:
    """Read a vocabulary written by :func:`save_vocabulary`, checking everything first.

    Raises
    ------
    MapFileError
        Missing, truncated, altered or inconsistent file.
    """

    def layout(meta: dict[str, Any], headers: Mapping[str, Shaped]) -> None:
        try:
            VocabularyTree.check_layout(meta, headers)
        except InputError as exc:
            raise MapFileError(path, f"inconsistent vocabulary: {exc.problem}") from None

    meta, arrays = load_bundle(
        path, kind=VOCABULARY_KIND, version=VOCABULARY_VERSION, limits=limits, check=layout
    )
    return VocabularyTree.from_arrays(meta, arrays, path=path)


def read_vocabulary(path: str | Path, *, limits: BundleLimits | None = None) -> VocabularyTree:
    """The vocabulary tree of a vocabulary file or of a map file (the map's own tree).

    Raises
    ------
    MapFileError
        Neither file kind, a damaged file, or a map without a vocabulary tree (a map whose
        node descriptor is not tfidf-bow).
    """
    path = Path(path)
    if path.is_dir():
        raise MapFileError(path, "is a folder, not a vocabulary or map file")
    try:
        return load_vocabulary(path, limits=limits)
    except MapFileError as exc:
        text = str(exc)
        if f"not a topomap {VOCABULARY_KIND} file" not in text or repr(MAP_KIND) not in text:
            raise
    topo = load_map(path, limits=limits)
    if topo.vocabulary is None:
        raise MapFileError(
            path, "this map has no vocabulary tree (its node descriptor is not tfidf-bow)"
        )
    return topo.vocabulary


EXPORT_FORMATS = ("graphml", "json", "tum")
#: version of the JSON export (its schema: ``docs/map-export.schema.json``)
EXPORT_VERSION = 2


def _region_places(topo: TopoMap) -> dict[int, str]:
    """Place label of each region (majority of its frames), when the map carries labels."""
    if topo.labels is None:
        return {}
    from topomap.evaluation.localization import regions_to_places

    return regions_to_places(topo.regions, topo.labels)


def _region_name(r: int, places: dict[int, str]) -> str:
    return f"R{r} {places[r]}" if r in places else f"R{r}"


def regions_path(path: Path) -> Path:
    """The side file of a TUM export: the region of every frame (``traj.txt`` ->
    ``traj_regions.txt``)."""
    return path.with_name(f"{path.stem}_regions.txt")


def export_map(topo: TopoMap, path: str | Path, fmt: str = "graphml") -> Path:
    """Export the region graph (``graphml``), the whole labelling (``json``) or the trajectory
    (``tum``).

    - ``graphml``: the region graph for graph tools; nodes carry ``n_frames``, ``keyframe``,
      ``keyframe_name``, the mean position ``x``, ``y``, ``z`` (with poses), ``name`` and
      ``place`` (the majority label of the region's frames; empty without labels); edges
      ``weight`` = direct transitions.
    - ``json``: per frame its name, time, pose, label and the four stage labels; per region
      its frames, keyframe, mean pose, place and name; the transitions; the build config
      (schema: ``docs/map-export.schema.json``).
    - ``tum``: ``timestamp tx ty tz qx qy qz qw`` per frame (the heading as a rotation about
      z), and a side file :func:`regions_path` with ``timestamp region place`` per frame.

    Files are written by :func:`topomap.io.outputs.write_output` (``-`` is standard output;
    not for ``tum``, which writes two files).

    Examples
    --------
    >>> import tempfile
    >>> from topomap.viz.demo import demo_map
    >>> p = export_map(demo_map(40), Path(tempfile.mkdtemp()) / "m.json", "json")
    >>> doc = json.loads(p.read_text())
    >>> doc["format"], doc["version"], sorted(doc["regions"][0])
    ('topomap-map-export', 2, ['id', 'keyframe', 'mean_position', 'n_frames', 'name', 'place'])
    """
    import networkx as nx

    places = _region_places(topo)
    if fmt == "graphml":
        import io

        g = topo.region_graph()
        for r, attrs in g.nodes(data=True):
            # XML holds no lone surrogates: a name from a non-UTF-8 file name shows its bytes
            attrs["keyframe_name"] = _printable(attrs["keyframe_name"])
            attrs["place"] = _printable(places.get(r, ""))
            attrs["name"] = _printable(_region_name(r, places))
        buf = io.BytesIO()
        nx.write_graphml(g, buf)
        write_output(path, buf.getvalue())
    elif fmt == "json":
        pos = topo.region_positions()

        def pose(i: int) -> dict[str, float | None]:
            if topo.positions is None:
                return {"x": None, "y": None, "z": None, "heading": None}
            x, y, z = (float(v) for v in topo.positions[i])
            h = None if topo.headings is None else float(topo.headings[i])
            return {"x": x, "y": y, "z": z, "heading": h}

        sessions = [dict(x) for x in topo.sessions] or [
            {"source": topo.source, "start": 0, "frames": len(topo)}
        ]
        session_of = np.repeat(np.arange(len(sessions)), [x["frames"] for x in sessions])
        doc = {
            "format": "topomap-map-export",
            "version": EXPORT_VERSION,
            "sessions": sessions,
            "frames": [
                {
                    "name": name,
                    "time": float(topo.timestamps[i]),
                    **pose(i),
                    "label": None if topo.labels is None else topo.labels[i],
                    "community": int(topo.communities[i]),
                    "piece": int(topo.pieces[i]),
                    "group": int(topo.groups[i]),
                    "region": int(topo.regions[i]),
                    "session": int(session_of[i]),
                }
                for i, name in enumerate(topo.names)
            ],
            "regions": [
                {
                    "id": r,
                    "n_frames": int((topo.regions == r).sum()),
                    "keyframe": topo.names[int(topo.keyframes[r])],
                    "mean_position": None if pos is None else pos[r].tolist(),
                    "place": places.get(r),
                    "name": _region_name(r, places),
                }
                for r in range(topo.n_regions)
            ],
            "transitions": [
                {"a": int(a), "b": int(b), "count": int(c)} for a, b, c in topo.transitions
            ],
            "config": topo.config,
            "versions": topo.versions,
        }
        write_output(path, json.dumps(doc, indent=1, sort_keys=True))
    elif fmt == "tum":
        if str(path) == "-":
            raise MapFileError(
                None, "--format tum writes two files (trajectory, regions): give -o FILE"
            )
        if topo.positions is None:
            raise MapFileError(
                topo.source or None, "the map has no poses: nothing to export as TUM"
            )
        half = 0.5 * (np.zeros(len(topo)) if topo.headings is None else topo.headings)
        lines = ["# timestamp tx ty tz qx qy qz qw (topomap map export; yaw about z)"]
        side = ["# timestamp region place"]
        for i in range(len(topo)):
            x, y, z = topo.positions[i]
            t = float(topo.timestamps[i])
            lines.append(
                f"{t:.9f} {x:.6f} {y:.6f} {z:.6f} 0 0 {np.sin(half[i]):.9f} {np.cos(half[i]):.9f}"
            )
            r = int(topo.regions[i])
            side.append(f"{t:.9f} {r} {places.get(r, '-')}")
        write_output(path, "\n".join(lines) + "\n")
        write_output(regions_path(Path(path)), "\n".join(side) + "\n")
    else:
        raise MapFileError(path, f"unknown export format {fmt!r} (graphml, json or tum)")
    return Path(path)


def _printable(name: str) -> str:
    """``name`` with the bytes of a non-UTF-8 file name shown as ``\\xNN`` escapes."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
