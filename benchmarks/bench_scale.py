"""Scale: how the map build grows with the number of frames (stage seconds, memory, map size, ARI).

Two series of ``freiburg`` runs (ORB f = 300, ``MapConfig()`` defaults; ``--knn`` sets the
k of the default's kNN graph):

* ``traverses``: traverses 0, 1, ..., k-1 of the 1600-frame route joined into one sequence,
  N = 1600 k frames (a size is rounded to the nearest multiple of 1600). Traverse k's
  timestamps are k days later and every traverse's odometry starts at the same true pose, so
  the joined odometry is one frame. ``--conditions`` is cycled over the traverses (default
  ``cloudy`` for all: the size is the only thing that changes).
* ``rate``: one traverse (traverse 0, the first condition) rendered at N frames, a higher
  frame rate of the same route (1600 frames: about 5 Hz; 8000: 25 Hz).

Per size: the frames; the wall seconds of each mapping stage (vocabulary+bow, graph,
communities, temporal, merge, region_vocabularies) with the features given; the extraction
seconds (the first, uncached extraction of the sequences, recorded in ``WORK/extraction.json``
so a re-run that reads the feature cache still reports it); the mapping stages' total and its
ratio to extraction; the peak resident memory of the build's own process (a fresh spawned
process per build: features read from the cache, the build, the map written); the map file's
size; the ARI of the regions against the place labels; regions against places. Where N <=
``--dense-max``, also the ARI (and seconds, memory) of a build on the complete graph
(``graph="dense"``): ``--dense bow`` (default) is the ``bow`` preset (bag-of-words
communities, resolution 1.0, one run of the NumPy ``dense`` Louvain); ``--dense dense`` is
``MapConfig(graph="dense")`` with every other setting the default's (its colour-histogram
weights at resolution 0.2, chosen for the kNN graph, give one region). Then the growth
exponent of every stage, of the mapping total, of the peak memory and of the map size: the
slope of log(value) against log(frames) over the measured sizes (``numpy.polyfit``; 1 is
linear, 2 quadratic), and the same over the two largest sizes only (fixed costs weigh less).

Where the default searched the kNN graph's neighbours approximately (``graph_search="auto"``
from 4000 frames on, ``topomap.similarity.approximate_knn_graph``) and N <= ``--exact-max``,
also a build with ``graph_search="exact"`` (every pair of frames scored): its ARI, seconds, and
the ARI between its regions and the default's ("agreement", 1 = the same map). Every build
also reports the CPU seconds of its stages (every thread of its process), which a loaded
machine moves less than the wall seconds.

``--stream`` (traverses series): each traverse is rendered to a temporary folder, its
features extracted (timed) and stored with its frames, poses and labels in
``WORK/stream/``, and the rendered folder deleted; the builds read those files. 31 traverses
(49,600 frames) then need about 0.7 GB of disk instead of 7.6 GB of PNGs. ``--prepare-only``
renders and extracts without building.

Usage (from the project root)::

    python benchmarks/bench_scale.py [--sizes 1600 3200 8000 16000]
        [--series traverses rate] [--rate-sizes 1600 3200 8000] [--conditions cloudy]
        [--knn 50] [--dense-max 8000] [--dense bow|dense] [--exact-max 16000]
        [--stream] [--prepare-only] [--seed 0]
        [--work /tmp/scale] [--cache WORK/fcache] [--json] [--json-out FILE]

Builds run one after another (one build at a time: the peaks stay the build's own). The
simulated sequences are cached in ``--work`` (about 245 MB of PNGs per 1600 frames: images,
masks, depth) and the features in ``--cache``, so a re-run costs the mapping stages only.
Larger sizes are accepted (``--sizes 49600``: 31 traverses) but need about 7.6 GB of PNGs,
rendering at about 50 frames/s and a kNN graph stage that grows faster than N squared.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from benchcommon import join_sequences

ROUTE = 1600  # frames of one traverse in the traverses series
STAGES = (
    "vocabulary+bow",
    "graph",
    "communities",
    "temporal",
    "merge",
    "region_vocabularies",
)
SHORT = {
    "vocabulary+bow": "voc+bow",
    "graph": "graph",
    "communities": "comm",
    "temporal": "temp",
    "merge": "merge",
    "region_vocabularies": "reg voc",
}


def sim(work: Path, frames: int, traverse: int, condition: str) -> Path:
    """The folder of one simulated traverse, rendered on first use."""
    from topomap.sim import simulate

    out = work / f"fr_{condition}_t{traverse}_f{frames}"
    if not (out / "manifest.json").is_file():
        t = time.perf_counter()
        simulate(
            out, frames=frames, traverse=traverse, condition=condition, overwrite=True, quiet=True
        )
        print(f"rendered {out.name} in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    return out


def streamed(work: Path, traverse: int, condition: str, cache: Path) -> Path:
    """One 1600-frame traverse as a features file of its own (``--stream``): rendered to a
    temporary folder, its features extracted (the extraction timed as in
    :func:`extraction_seconds`), frames, poses, labels and features written to
    ``WORK/stream/<name>.bundle`` and the rendered folder deleted, so 31 traverses (49,600
    frames) need about 0.5 GB of disk instead of 7.6 GB of PNGs. A traverse already rendered
    in ``WORK`` (and extracted into ``cache``) is read from there instead."""
    import shutil

    from topomap.features import CACHE_VERSION, FeatureConfig, extract_features
    from topomap.io.featurecache import save_feature_chunk
    from topomap.io.sequences import read_sequence

    name = f"fr_{condition}_t{traverse}_f{ROUTE}"
    out = work / "stream" / f"{name}.bundle"
    meta = out.with_suffix(".json")
    if out.is_file() and meta.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    record = work / "extraction.json"
    folder = work / name
    rendered_here = not (folder / "manifest.json").is_file()
    if rendered_here:
        folder = work / "stream" / name
        t = time.perf_counter()
        from topomap.sim import simulate

        simulate(
            folder, frames=ROUTE, traverse=traverse, condition=condition, overwrite=True, quiet=True
        )
        print(f"rendered {name} in {time.perf_counter() - t:.0f} s", file=sys.stderr)
    seq = read_sequence(folder)
    if rendered_here:  # no feature cache: the folder goes away
        t = time.perf_counter()
        fs = extract_features(seq, FeatureConfig(), quiet=True)
        times = json.loads(record.read_text()) if record.is_file() else {}
        times[name] = time.perf_counter() - t
        record.write_text(json.dumps(times, indent=1) + "\n")
        print(f"extracted {name} in {times[name]:.0f} s", file=sys.stderr)
    else:
        extraction_seconds(folder, cache, record)
        fs = extract_features(seq, FeatureConfig(), cache_dir=cache, quiet=True)
    save_feature_chunk(out, fs, name, CACHE_VERSION)
    assert seq.positions is not None and seq.headings is not None and seq.labels is not None
    meta.write_text(
        json.dumps(
            {
                "names": list(seq.names),
                "timestamps": seq.timestamps.tolist(),
                "positions": seq.positions.tolist(),
                "headings": seq.headings.tolist(),
                "labels": list(seq.labels),
                "descriptors": len(fs.descriptors),
                "width": int(fs.descriptors.shape[1]),
            }
        )
    )
    if rendered_here:
        shutil.rmtree(folder)
    return out


def load_streamed(path: Path) -> tuple[Any, Any]:
    """The (Sequence, FeatureSet) of a :func:`streamed` traverse (no images behind it)."""
    from topomap.features import CACHE_VERSION
    from topomap.io.featurecache import load_feature_chunk
    from topomap.types import Sequence

    m = json.loads(path.with_suffix(".json").read_text())
    fs = load_feature_chunk(path, path.stem, len(m["names"]), True, m["width"], CACHE_VERSION)
    seq = Sequence(
        names=tuple(m["names"]),
        image_paths=tuple(path.parent / f"{path.stem}-{n}.png" for n in m["names"]),
        timestamps=np.asarray(m["timestamps"], dtype=np.float64),
        positions=np.asarray(m["positions"], dtype=np.float64),
        headings=np.asarray(m["headings"], dtype=np.float64),
        labels=tuple(m["labels"]),
        source=str(path.parent / path.stem),
    )
    return seq, fs


def extraction_seconds(folder: Path, cache: Path, record: Path) -> float:
    """Seconds of the first (uncached) extraction of ``folder``'s features; fills the cache."""
    from topomap.features import FeatureConfig, extract_features
    from topomap.io.sequences import read_sequence

    times: dict[str, float] = json.loads(record.read_text()) if record.is_file() else {}
    seq = read_sequence(folder)
    t = time.perf_counter()
    extract_features(seq, FeatureConfig(), cache_dir=cache, quiet=True)
    dt = time.perf_counter() - t
    if folder.name not in times:
        times[folder.name] = dt
        record.write_text(json.dumps(times, indent=1) + "\n")
        print(f"extracted {folder.name} in {dt:.0f} s", file=sys.stderr)
    return times[folder.name]


def _joined(parts: list[Any]) -> Any:
    """One Sequence of consecutive traverses (frame names prefixed by their traverse)."""
    if len(parts) == 1:
        return parts[0]
    return join_sequences(parts, "+".join(Path(p.source).name for p in parts), prefix=True)


def config_of(variant: str, knn: int = 0, seed: int = 0) -> Any:
    """``default`` (kNN graph; ``knn`` > 0 overrides its k), ``exact`` (the default with
    ``graph_search="exact"``: every pair of frames scored), ``bow`` (the ``bow`` preset:
    bag-of-words communities on the complete graph) or ``dense`` (the default with
    ``graph="dense"``, all else unchanged)."""
    from topomap.mapping import PRESETS, MapConfig

    if variant == "dense":
        config = replace(MapConfig(), graph="dense")
    elif variant == "exact":
        config = replace(MapConfig(), graph_search="exact", knn=knn or MapConfig().knn)
    elif variant == "default" and knn > 0:
        config = replace(MapConfig(), knn=knn)
    else:
        config = PRESETS[variant]
    return replace(config, seed=seed)


def build_worker(
    folders: list[str], cache: str, variant: str, out: str, knn: int = 0, seed: int = 0
) -> dict[str, Any]:
    """Build one map in this (fresh) process: features from the cache, build, save, score."""
    from topomap.evaluation import clustering_report
    from topomap.features import FeatureConfig, concatenate, extract_features
    from topomap.io.mapfile import save_map
    from topomap.io.sequences import read_sequence
    from topomap.mapping import build_map_timed
    from topomap.timing import peak_rss_bytes

    t = time.perf_counter()
    if all(f.endswith(".bundle") for f in folders):  # --stream: features without images
        loaded = [load_streamed(Path(f)) for f in folders]
        parts, feats = [p for p, _ in loaded], [f for _, f in loaded]
    else:
        parts = [read_sequence(Path(f)) for f in folders]
        feats = [
            extract_features(p, FeatureConfig(), cache_dir=Path(cache), quiet=True) for p in parts
        ]
    seq = _joined(parts)
    features = concatenate(feats) if len(feats) > 1 else feats[0]
    load_s = time.perf_counter() - t
    del feats
    res = build_map_timed(seq, config_of(variant, knn, seed), features=features, quiet=True)
    del features
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    save_map(res.map, path)
    save_s = time.perf_counter() - t
    labels = list(seq.labels or ())
    return {
        "frames": len(seq),
        "stages": {k: res.timings.get(k, 0.0) for k in STAGES},
        "cpu_stages": {k: res.cpu_timings.get(k, 0.0) for k in STAGES},
        "mapping_s": sum(res.timings.get(k, 0.0) for k in STAGES),
        "load_s": load_s,
        "save_s": save_s,
        "descriptors": res.stats["descriptors"],
        "edges": res.stats["edges"],
        "build_peak_rss_bytes": res.stats["peak_rss_bytes"],
        "peak_rss_bytes": peak_rss_bytes(),
        "map_bytes": path.stat().st_size,
        "ari": clustering_report(res.map.regions, labels).ari,
        "regions": res.map.n_regions,
        "places": len(set(labels)),
        "graph_search": res.map.config.get("graph_search", "exact"),
        "region_labels": res.map.regions.tolist(),
    }


_DONE: dict[tuple[str, ...], dict[str, Any]] = {}


def run_build(
    folders: list[Path], cache: Path, variant: str, out: Path, knn: int = 0, seed: int = 0
) -> dict[str, Any]:
    """:func:`build_worker` in a spawned process of its own (its peak memory is the build's);
    a build both series share runs once."""
    key = (variant, str(knn), str(seed), *map(str, folders))
    if key not in _DONE:
        _DONE[key] = _spawned(folders, cache, variant, out, knn, seed)
    return dict(_DONE[key])


def _spawned(
    folders: list[Path], cache: Path, variant: str, out: Path, knn: int, seed: int
) -> dict[str, Any]:
    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        fut = pool.submit(
            build_worker, [str(f) for f in folders], str(cache), variant, str(out), knn, seed
        )
        return fut.result()


def exponent(frames: list[int], values: list[float]) -> float:
    """Slope of log(value) against log(frames); NaN with fewer than two sizes."""
    if len(frames) < 2:
        return float("nan")
    v = np.maximum(np.asarray(values, dtype=float), 1e-6)
    return float(np.polyfit(np.log(frames), np.log(v), 1)[0])


def series_rows(
    name: str, sizes: list[int], conditions: list[str], args: argparse.Namespace
) -> list[dict[str, Any]]:
    from topomap.evaluation import clustering_report

    work: Path = args.work
    cache: Path = args.cache
    record = work / "extraction.json"
    rows = []
    for size in sizes:
        if name == "traverses" and args.stream:
            k = max(1, round(size / ROUTE))
            conds = [conditions[i % len(conditions)] for i in range(k)]
            folders = [streamed(work, i, c, cache) for i, c in enumerate(conds)]
            times = json.loads(record.read_text())
            extraction = sum(times[f.stem] for f in folders)
        elif name == "traverses":
            k = max(1, round(size / ROUTE))
            folders = [sim(work, ROUTE, i, conditions[i % len(conditions)]) for i in range(k)]
            extraction = sum(extraction_seconds(f, cache, record) for f in folders)
        else:
            folders = [sim(work, size, 0, conditions[0])]
            extraction = sum(extraction_seconds(f, cache, record) for f in folders)
        if args.prepare_only:
            continue
        tag = f"{name}_{len(folders)}x{folders[0].name}"
        row: dict[str, Any] = {"series": name, "extraction_s": extraction}
        t = time.perf_counter()
        knn = (f"_k{args.knn}" if args.knn else "") + (f"_s{args.seed}" if args.seed else "")
        row.update(
            run_build(
                folders,
                cache,
                "default",
                work / "maps" / f"{tag}{knn}.topomap",
                args.knn,
                args.seed,
            )
        )
        regions = row.pop("region_labels")
        row["ratio"] = row["mapping_s"] / extraction
        print(
            f"{name} {row['frames']}: mapping {row['mapping_s']:.1f} s, ARI {row['ari']:.3f} "
            f"({time.perf_counter() - t:.0f} s)",
            file=sys.stderr,
        )
        if row["frames"] <= args.exact_max and row["graph_search"] != "exact":
            t = time.perf_counter()
            exact = run_build(
                folders,
                cache,
                "exact",
                work / "maps" / f"{tag}{knn}_exact.topomap",
                args.knn,
                args.seed,
            )
            row["exact"] = {
                k: exact[k] for k in ("ari", "regions", "mapping_s", "peak_rss_bytes", "stages")
            }
            # how alike the two maps are, whatever the places
            row["exact"]["agreement"] = clustering_report(regions, exact["region_labels"]).ari
            print(
                f"{name} {row['frames']} exact: mapping {exact['mapping_s']:.1f} s, "
                f"ARI {exact['ari']:.3f}, agreement {row['exact']['agreement']:.3f} "
                f"({time.perf_counter() - t:.0f} s)",
                file=sys.stderr,
            )
        if row["frames"] <= args.dense_max:
            t = time.perf_counter()
            dense = run_build(
                folders,
                cache,
                args.dense,
                work / "maps" / f"{tag}_{args.dense}{knn}.topomap",
                seed=args.seed,
            )
            row["dense"] = {
                k: dense[k] for k in ("ari", "regions", "mapping_s", "peak_rss_bytes", "stages")
            }
            print(
                f"{name} {row['frames']} {args.dense}: mapping {dense['mapping_s']:.1f} s, "
                f"ARI {dense['ari']:.3f} ({time.perf_counter() - t:.0f} s)",
                file=sys.stderr,
            )
        rows.append(row)
        if args.json_out is not None:  # what is done so far, should a later size fail
            args.json_out.write_text(json.dumps({"partial": {name: rows}}, indent=1) + "\n")
    return rows


def exponents(rows: list[dict[str, Any]], top: bool = False) -> dict[str, float]:
    """Growth exponents over every size, or (``top``) over the two largest."""
    if top:
        rows = sorted(rows, key=lambda r: r["frames"])[-2:]
    frames = [r["frames"] for r in rows]
    out = {k: exponent(frames, [r["stages"][k] for r in rows]) for k in STAGES}
    out["mapping"] = exponent(frames, [r["mapping_s"] for r in rows])
    out["extraction"] = exponent(frames, [r["extraction_s"] for r in rows])
    out["peak_rss"] = exponent(frames, [r["peak_rss_bytes"] for r in rows])
    out["map_bytes"] = exponent(frames, [r["map_bytes"] for r in rows])
    dense = [r for r in rows if "dense" in r]
    out["dense_mapping"] = exponent(
        [r["frames"] for r in dense], [r["dense"]["mapping_s"] for r in dense]
    )
    return out


def print_table(
    name: str, rows: list[dict[str, Any]], ex: dict[str, float], top: dict[str, float]
) -> None:
    print(f"\nseries {name}")
    head = (
        f"{'frames':>6} {'extract':>7} "
        + " ".join(f"{SHORT[k]:>7}" for k in STAGES)
        + f" {'mapping':>7} {'/extr':>5} {'peak MB':>7} {'map MB':>6} {'ARI':>5} {'reg/pl':>6}"
        + f" {'dense':>5} {'d reg':>5} {'d s':>6} {'d MB':>6}"
    )
    print(head)
    for r in rows:
        line = (
            f"{r['frames']:>6} {r['extraction_s']:7.1f} "
            + " ".join(f"{r['stages'][k]:7.2f}" for k in STAGES)
            + f" {r['mapping_s']:7.1f} {r['ratio']:5.2f} {r['peak_rss_bytes'] / 2**20:7.0f}"
            + f" {r['map_bytes'] / 2**20:6.1f} {r['ari']:5.3f} "
            + f"{r['regions']:>3}/{r['places']:<2}"
        )
        if "dense" in r:
            d = r["dense"]
            line += (
                f" {d['ari']:5.3f} {d['regions']:>5} {d['mapping_s']:6.1f}"
                f" {d['peak_rss_bytes'] / 2**20:6.0f}"
            )
        if "exact" in r:
            x = r["exact"]
            line += (
                f"  exact: ARI {x['ari']:.3f}, {x['regions']} regions, agreement"
                f" {x['agreement']:.3f}, graph {x['stages']['graph']:.1f} s,"
                f" mapping {x['mapping_s']:.1f} s"
            )
        print(line + f"  [{r['graph_search']}; graph CPU {r['cpu_stages']['graph']:.1f} s]")
    print("CPU seconds of the build's process (every thread), less sensitive to the load:")
    for r in rows:
        cpu = r["cpu_stages"]
        print(
            f"{r['frames']:>6} {'':>7} "
            + " ".join(f"{cpu[k]:7.2f}" for k in STAGES)
            + f" {sum(cpu[k] for k in STAGES):7.1f}"
        )
    frames = [r["frames"] for r in rows]
    cpu_total = [sum(r["cpu_stages"][k] for k in STAGES) for r in rows]
    print(f"exponent of the mapping CPU seconds: {exponent(frames, cpu_total):.2f}")
    for label, e in (("exponent", ex), ("two largest", top)):
        print(
            f"{label:<15} "
            + " ".join(f"{e[k]:7.2f}" for k in STAGES)
            + f" {e['mapping']:7.2f}       {e['peak_rss']:7.2f} {e['map_bytes']:6.2f}"
            + f"   (extraction {e['extraction']:.2f}, dense mapping {e['dense_mapping']:.2f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1600, 3200, 8000, 16000])
    ap.add_argument(
        "--series", nargs="+", choices=("traverses", "rate"), default=["traverses", "rate"]
    )
    ap.add_argument(
        "--rate-sizes", type=int, nargs="+", default=[1600, 3200, 8000], help="rate series"
    )
    ap.add_argument(
        "--conditions", default="cloudy", help="cycled over traverses: cloudy,sunny,night"
    )
    ap.add_argument("--knn", type=int, default=0, help="k of the default's kNN graph (0: 50)")
    ap.add_argument("--seed", type=int, default=0, help="MapConfig.seed of every build")
    ap.add_argument("--dense-max", type=int, default=8000, help="complete graph up to N frames")
    ap.add_argument(
        "--exact-max",
        type=int,
        default=16000,
        help="where the default searched approximately: also the exact kNN graph up to N frames",
    )
    ap.add_argument(
        "--dense",
        choices=("bow", "dense"),
        default="bow",
        help="complete-graph build: the bow preset, or the default with graph='dense'",
    )
    ap.add_argument("--work", type=Path, default=Path("/tmp/scale"))
    ap.add_argument("--cache", type=Path, default=None, help="feature cache (WORK/fcache)")
    ap.add_argument(
        "--stream",
        action="store_true",
        help="traverses series: each traverse rendered, extracted and deleted (features kept)",
    )
    ap.add_argument("--prepare-only", action="store_true", help="render and extract, build no map")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the tables")
    ap.add_argument("--json-out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()
    from topomap.mapping import library_versions

    args.work.mkdir(parents=True, exist_ok=True)
    if args.cache is None:
        args.cache = args.work / "fcache"
    conditions = args.conditions.split(",")
    result: dict[str, Any] = {
        "conditions": conditions,
        "dense": args.dense,
        "knn": args.knn or 50,
        "versions": library_versions(),
        "series": {},
    }
    for name in args.series:
        sizes = args.sizes if name == "traverses" else args.rate_sizes
        rows = series_rows(name, sizes, conditions, args)
        result["series"][name] = {
            "rows": rows,
            "exponents": exponents(rows),
            "exponents_two_largest": exponents(rows, top=True),
        }
    if args.json_out is not None:
        args.json_out.write_text(json.dumps(result, indent=1) + "\n")
    if args.json:
        print(json.dumps(result, indent=1))
        return
    for name, s in result["series"].items():
        print_table(name, s["rows"], s["exponents"], s["exponents_two_largest"])


if __name__ == "__main__":
    main()
