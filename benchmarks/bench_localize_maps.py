"""Localization through real maps: synthetic cross-condition and Corridor.

1. Synthetic world (default 3000 frames): map from the cloudy traverse 0;
   queries = every ``--query-step``-th frame of traverse 1 under sunny and night, and of the
   map's own frames (sanity). Methods: exact feature voting (the reference), BoW voting with
   its default search (approximate index over the words) and BoW voting with exact search.
   Per method: ms/query (``localize_features``, methods interleaved in rounds so that a busy
   machine slows all alike), % correct per place (regions mapped to places by the majority
   of their frames) and % in the region of the map frame nearest to the query's true
   position. Then, per query set, BoW (default) against exact feature voting: the speed
   ratio and the share of its accuracy kept (acceptance: >= 5x and >= 98%).
2. Corridor (real, ``../shared/data/corridor``): a similarity-only map of ``ref/`` (no
   odometry: ``merge="none"``), then ``query/`` localized; reported: the fraction of queries
   whose region contains one of their ground-truth ref frames.

    python benchmarks/bench_localize_maps.py [--frames 3000] [--query-step 12] [--work DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from benchcommon import interleaved_batches

from topomap.datasets import shared_data_dir
from topomap.features import extract_features
from topomap.io.sequences import read_sequence
from topomap.localize import MapLocalizer, localization_accuracy, regions_to_places
from topomap.mapping import PRESETS, MapConfig, build_map_timed
from topomap.types import FeatureSet

# name -> MapLocalizer keyword arguments; the first is the reference of the ratios
METHODS = {
    "feature exact": {"method": "feature", "search": "exact"},
    "bow (default)": {"method": "bow"},
    "bow exact": {"method": "bow", "search": "exact"},
}


def _world(work: Path, name: str, frames: int, **kw) -> Path:
    from topomap.sim import simulate

    out = work / name
    if not (out / "manifest.json").is_file():
        simulate(out, frames=frames, quiet=True, **kw)
    return out


def timed(
    locs: dict[str, MapLocalizer], feats: FeatureSet, rounds: int = 4
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Predicted regions and ms/query of every method, interleaved in ``rounds`` slices."""
    results, ms, _ = interleaved_batches(locs, feats, rounds)
    return {name: np.array([r.region for r in res]) for name, res in results.items()}, ms


def synthetic(work: Path, frames: int, step: int) -> None:
    seq = read_sequence(_world(work, "map_cloudy", frames))
    built = build_map_timed(seq, MapConfig(), quiet=True)
    topo = built.map
    t = built.timings
    print(
        f"map: {len(seq)} frames -> {topo.n_regions} regions ({sum(t.values()):.0f} s; "
        f"region vocabularies {t['region_vocabularies']:.1f} s, features {t['features']:.1f} s)"
    )
    places = regions_to_places(topo.regions, seq.labels)
    map_true = read_sequence(work / "map_cloudy", poses=work / "map_cloudy" / "gt_poses.csv")
    every = np.arange(0, frames, step)
    queries = {
        "own frames": seq.subset(every),
        "sunny t1": read_sequence(
            _world(work, "q_sunny", frames, traverse=1, condition="sunny")
        ).subset(every),
        "night t1": read_sequence(
            _world(work, "q_night", frames, traverse=1, condition="night")
        ).subset(every),
    }
    locs = {}
    for name, kw in METHODS.items():
        t0 = time.perf_counter()
        locs[name] = MapLocalizer(topo, **kw)
        print(f"{name:<15} search={locs[name].search:<7} ready in {time.perf_counter() - t0:.1f} s")
    ref, bow = list(METHODS)[:2]
    summary = []
    for qname, q in queries.items():
        feats = extract_features(q, locs[ref].feature_config, quiet=True)
        preds, ms = timed(locs, feats)
        # independent of how well the map's regions match the places: the region of the
        # map frame nearest to the query's true position
        qtrue = read_sequence(Path(q.source), poses=Path(q.source) / "gt_poses.csv")
        qpos = qtrue.positions[np.isin(qtrue.names, q.names)][:, :2]
        d = np.linalg.norm(qpos[:, None] - map_true.positions[None, :, :2], axis=2)
        nearest = topo.regions[np.argmin(d, axis=1)]
        print(f"\n{qname} ({len(q)} queries)")
        print(f"  {'method':<15}{'ms/query':>10}{'% of places':>13}{'% nearest':>11}  per place")
        acc = {}
        for name, pred in preds.items():
            score = localization_accuracy(pred, q.labels, places)
            agree = 100 * np.mean(pred == nearest)
            acc[name] = (score.overall, agree)
            per = "  ".join(f"{p} {v:.0f}" for p, v in score.per_place.items())
            print(f"  {name:<15}{ms[name]:>10.1f}{score.overall:>13.1f}{agree:>11.1f}  {per}")
        summary.append((qname, ms[ref], ms[bow], acc[ref], acc[bow]))
    print(f"\n{bow} vs {ref} (acceptance: >= 5x faster, >= 98% of its accuracy)")
    print(
        f"  {'queries':<12}{'ms feature':>11}{'ms bow':>8}{'speed':>8}"
        f"{'% places f / b':>17}{'kept':>8}{'% nearest f / b':>18}{'kept':>8}"
    )
    for qname, ms_f, ms_b, (pf, nf), (pb, nb) in summary:
        print(
            f"  {qname:<12}{ms_f:>11.1f}{ms_b:>8.1f}{ms_f / ms_b:>7.1f}x"
            f"{pf:>9.1f} / {pb:<5.1f}{100 * pb / max(pf, 1e-9):>7.1f}%"
            f"{nf:>10.1f} / {nb:<5.1f}{100 * nb / max(nf, 1e-9):>7.1f}%"
        )


def corridor() -> None:
    data = shared_data_dir()
    if data is None:
        print("corridor: ../shared/data absent, skipped")
        return
    from topomap.io.retrieval_files import read_frame_ground_truth

    ref = read_sequence(data / "corridor/ref")
    query = read_sequence(data / "corridor/query")
    truth = read_frame_ground_truth(data / "corridor/ground_truth.csv")
    # without odometry the bag-of-words communities: colour-histogram ones are coarse by
    # design and rely on the odometry merge to tell places apart (a single region here)
    config = replace(PRESETS["bow"], merge="none", levels=4)
    topo = build_map_timed(ref, config, quiet=True).map
    sizes = np.bincount(topo.regions) / len(topo.regions)
    # chance: a region drawn with probability = its share of frames holds a true ref
    chance = np.mean(
        [sum(sizes[r] for r in np.unique(topo.regions[truth[i]])) for i in range(len(query))]
    )
    print(
        f"\ncorridor: similarity-only map of ref/: {topo.n_regions} regions "
        f"(chance level {100 * chance:.1f}%)"
    )
    for name, kw in METHODS.items():
        res = MapLocalizer(topo, **kw).localize_sequence(query, quiet=True)
        hits = [
            r.region >= 0 and np.isin(truth[i], np.flatnonzero(topo.regions == r.region)).any()
            for i, r in enumerate(res)
        ]
        share = 100 * np.mean(hits)
        print(f"{name:<15} {share:.1f}% of queries land in a region holding a true ref")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--work", type=Path, help="keep rendered worlds here (default: temp dir)")
    ap.add_argument("--query-step", type=int, default=12, help="localize every k-th frame")
    ap.add_argument("--no-corridor", action="store_true", help="skip the Corridor part")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="topomap-loc-"))
    synthetic(work, args.frames, args.query_step)
    if not args.no_corridor:
        corridor()


if __name__ == "__main__":
    main()
