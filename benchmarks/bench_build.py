"""Map building on a 3000-frame synthetic world (ORB, f = 300): time per stage and memory.

Prints, for the presets ``default`` (colour-histogram communities on a 50-NN graph, consensus
of 8 Leiden runs; also with igraph's multilevel Louvain), ``bow`` (bag-of-words communities on
the complete graph, NumPy ``dense`` Louvain) and ``fast`` (bag-of-words on a 20-NN graph), the
seconds of every stage, the process's peak resident memory, and two ratios to the extraction
time: the mapping stages (vocabulary and BoW, graph, communities, temporal split, merge; goals
<= 0.5 for the complete graph, <= 0.25 for kNN graphs) and the per-region vocabularies that BoW
localization needs, a stage of their own (goal <= 0.15). Then BoW transform ms per image with
the vocabulary tree and its ratio to a flat brute-force nearest-word search over the same
number of words.

    python benchmarks/bench_build.py [--frames 3000] [--world DIR]

Each mode runs in its own process so the peak memory figures do not mix.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _world(frames: int, world: Path | None) -> Path:
    from topomap.sim import simulate

    if world is not None and (world / "manifest.json").is_file():
        return world
    out = world or Path(tempfile.mkdtemp(prefix="topomap-bench-")) / f"world{frames}"
    t = time.perf_counter()
    simulate(out, frames=frames, seed=0, quiet=True)
    print(f"rendered {frames} frames in {time.perf_counter() - t:.0f} s -> {out}")
    return out


def run_mode(world: Path, mode: str) -> dict:
    """Build once in this process; timings and peak memory.

    ``mode`` is a preset name, or "preset/backend" for that preset with another community
    backend.
    """
    import dataclasses

    from topomap.io.sequences import read_sequence
    from topomap.mapping import PRESETS, build_map_timed

    seq = read_sequence(world)
    preset, _, backend = mode.partition("/")
    config = PRESETS[preset]
    if backend:
        config = dataclasses.replace(config, backend=backend)
    res = build_map_timed(seq, config, cache_dir=None, quiet=True)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "mode": mode,
        "graph": config.graph,
        "timings": res.timings,
        "peak_mb": peak_mb,
        "regions": res.map.n_regions,
    }


def bow_ratio(world: Path, n_images: int = 20) -> None:
    from topomap.features import extract_features
    from topomap.io.sequences import read_sequence
    from topomap.vocabulary import VocabularyTree, flat_words

    seq = read_sequence(world)
    f = extract_features(seq, quiet=True)
    voc = VocabularyTree(10, 5, seed=0).fit(f.descriptors, f.offsets)
    t = time.perf_counter()
    voc.transform(f.descriptors, f.offsets)
    tree_ms = 1000 * (time.perf_counter() - t) / len(seq)
    leaves = voc.level_centres_[-1]
    rows = f.descriptors[: f.offsets[n_images]]
    t = time.perf_counter()
    flat_words(rows, leaves, f.binary)
    flat_ms = 1000 * (time.perf_counter() - t) / n_images
    print(
        f"\nBoW transform: tree {tree_ms:.3f} ms/image ({voc.n_words_} words); flat brute force "
        f"{flat_ms:.1f} ms/image (same words, measured on {n_images} images); "
        f"flat / tree = {flat_ms / tree_ms:.0f}x"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--world", type=Path, help="an existing synthetic sequence folder")
    ap.add_argument("--mode", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mode:  # child process
        print(json.dumps(run_mode(args.world, args.mode)))
        return
    world = _world(args.frames, args.world)
    results = []
    # "dense" is topomap's NumPy Louvain for complete graphs
    for mode in ("default", "default/igraph", "bow", "fast"):
        out = subprocess.run(
            [sys.executable, __file__, "--world", str(world), "--mode", mode],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
    stages = list(results[0]["timings"])
    print(f"\n{'stage':<22}" + "".join(f"{r['mode']:>16}" for r in results))
    for s in stages:
        print(f"{s:<22}" + "".join(f"{r['timings'].get(s, 0):>16.2f}" for r in results))
    goals = {"dense": 0.5, "knn": 0.25}
    for r in results:
        t = r["timings"]
        mapping = sum(v for k, v in t.items() if k not in ("features", "region_vocabularies"))
        vocabularies = t.get("region_vocabularies", 0.0)
        print(
            f"{r['mode']}: mapping stages / extraction = {mapping / t['features']:.2f} "
            f"(goal <= {goals[r['graph']]}); per-region vocabularies / "
            f"extraction = {vocabularies / t['features']:.2f} (goal <= 0.15); "
            f"peak memory {r['peak_mb']:.0f} MB; {r['regions']} regions"
        )
    bow_ratio(world)


if __name__ == "__main__":
    main()
