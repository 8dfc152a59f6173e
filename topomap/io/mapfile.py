"""Map files: save/load a :class:`~topomap.types.TopoMap` (JSON + .npy bundle), export.

A map file is data, not code: a zip with ``manifest.json`` (format name, version, config,
frame names, checksums) and plain ``.npy`` arrays, read with ``allow_pickle=False``,
written atomically. Loading checks the checksums and the consistency of every array,
so a truncated or tampered file gives a clear error instead of a wrong map.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from topomap.errors import MapFileError
from topomap.io.bundle import atomic_write_bytes, load_bundle, save_bundle
from topomap.types import FeatureSet, TopoMap

MAP_KIND = "topomap-map"
MAP_VERSION = 1

_FRAME_ARRAYS = ("timestamps", "communities", "pieces", "regions")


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
        arrays.update({f"rv_{k}": v for k, v in topo.region_vocabularies.items()})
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
    save_bundle(path, kind=MAP_KIND, version=MAP_VERSION, meta=meta, arrays=arrays)
    return path


def _fail(path: Path, problem: str) -> MapFileError:
    return MapFileError(path, f"inconsistent map file: {problem}")


def load_map(path: str | Path) -> TopoMap:
    """Read a map written by :func:`save_map`, checking checksums and array consistency.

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
    meta, a = load_bundle(path, kind=MAP_KIND, version=MAP_VERSION)
    try:
        names = tuple(str(n) for n in meta["names"])
        n = len(names)
        for key in _FRAME_ARRAYS:
            if a[key].shape != (n,):
                raise _fail(path, f"{key} has shape {a[key].shape} for {n} frames")
        for key in ("positions", "headings"):
            if key in a and len(a[key]) != n:
                raise _fail(path, f"{key} has {len(a[key])} rows for {n} frames")
        regions, pieces = a["regions"].astype(np.int64), a["pieces"].astype(np.int64)
        n_regions = len(a["keyframes"])
        if n and (regions.min() < 0 or regions.max() >= n_regions):
            raise _fail(path, "region ids out of range")
        if n and (pieces.min() < 0 or pieces.max() >= len(a["piece_groups"])):
            raise _fail(path, "piece ids out of range")
        if n_regions and (a["keyframes"].min() < 0 or a["keyframes"].max() >= n):
            raise _fail(path, "keyframe index out of range")
        shape = tuple(int(s) for s in a["sig_shape"])
        if shape[0] != n:
            raise _fail(path, f"signatures have {shape[0]} rows for {n} frames")
        signatures = sp.csr_matrix((a["sig_data"], a["sig_indices"], a["sig_indptr"]), shape=shape)
        features = None
        if "feat_descriptors" in a:
            offsets = a["feat_offsets"].astype(np.int64)
            if len(offsets) != n + 1 or offsets[-1] != len(a["feat_descriptors"]):
                raise _fail(path, "feature offsets do not match frames and descriptors")
            if np.any(np.diff(offsets) < 0):
                raise _fail(path, "feature offsets decrease")
            features = FeatureSet(
                keypoints=a["feat_keypoints"],
                responses=a["feat_responses"],
                descriptors=a["feat_descriptors"],
                offsets=offsets,
                binary=bool(meta["features_binary"]),
                sizes=a.get("feat_sizes"),
            )
        vocabulary = None
        if meta.get("vocabulary") is not None:
            from topomap.vocabulary import VocabularyTree

            vocab_arrays = {k[6:]: v for k, v in a.items() if k.startswith("vocab_")}
            vocabulary = VocabularyTree.from_arrays(meta["vocabulary"], vocab_arrays)
        region_vocabularies = {k[3:]: v for k, v in a.items() if k.startswith("rv_")} or None
        signature_state = None
        if meta.get("signature_state") is not None:
            state = {k[9:]: v for k, v in a.items() if k.startswith("sigstate_")}
            signature_state = (dict(meta["signature_state"]), state)
        labels = meta.get("labels")
        if labels is not None and len(labels) != n:
            raise _fail(path, f"{len(labels)} labels for {n} frames")
        return TopoMap(
            names=names,
            timestamps=a["timestamps"],
            positions=a.get("positions"),
            headings=a.get("headings"),
            communities=a["communities"].astype(np.int64),
            pieces=pieces,
            piece_groups=a["piece_groups"].astype(np.int64),
            regions=regions,
            keyframes=a["keyframes"].astype(np.int64),
            transitions=a["transitions"].astype(np.int64).reshape(-1, 3),
            signatures=signatures,
            features=features,
            vocabulary=vocabulary,
            region_vocabularies=region_vocabularies,
            modularity=float(meta["modularity"]),
            config=dict(meta["config"]),
            versions=dict(meta["versions"]),
            labels=None if labels is None else tuple(str(x) for x in labels),
            source=str(meta.get("source", "")),
            signature_state=signature_state,
        )
    except MapFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise _fail(path, f"missing or malformed entry ({exc!r})") from None


def export_map(topo: TopoMap, path: str | Path, fmt: str = "graphml") -> Path:
    """Export the region graph (``graphml``) or the whole labelling (``json``).

    JSON holds per-frame names and the four stage labels, the regions (frames, mean pose,
    keyframe) and the transitions; GraphML holds the region graph for graph tools.
    """
    import networkx as nx

    path = Path(path)
    if fmt == "graphml":
        import io

        buf = io.BytesIO()
        nx.write_graphml(topo.region_graph(), buf)
        atomic_write_bytes(path, buf.getvalue())
    elif fmt == "json":
        pos = topo.region_positions()
        doc = {
            "format": "topomap-map-export",
            "version": 1,
            "frames": [
                {
                    "name": name,
                    "community": int(topo.communities[i]),
                    "piece": int(topo.pieces[i]),
                    "group": int(topo.groups[i]),
                    "region": int(topo.regions[i]),
                }
                for i, name in enumerate(topo.names)
            ],
            "regions": [
                {
                    "id": r,
                    "n_frames": int((topo.regions == r).sum()),
                    "keyframe": topo.names[int(topo.keyframes[r])],
                    "mean_position": None if pos is None else pos[r].tolist(),
                }
                for r in range(topo.n_regions)
            ],
            "transitions": [
                {"a": int(a), "b": int(b), "count": int(c)} for a, b, c in topo.transitions
            ],
            "config": topo.config,
            "versions": topo.versions,
        }
        atomic_write_bytes(path, json.dumps(doc, indent=1, sort_keys=True).encode())
    else:
        raise MapFileError(path, f"unknown export format {fmt!r} (graphml or json)")
    return path
