"""Mapping on many procedural buildings: does the default pipeline hold in buildings it has
never seen?

For each world seed: simulate the random building of that seed (``topomap simulate
--building random --world-seed S``), build its map with the default configuration, and score
the regions against the place labels. Prints one row per building (ARI, NMI, mean and max
mis-clustered %, regions vs places, and the purity of each pipeline stage: Louvain
communities, merge groups, regions — the share of frames whose cluster's majority place is
theirs), then the distribution: median and 10th-percentile ARI, the share of buildings with
ARI >= 0.8 and mean mis-clustered <= 10 %, the worst building.

Sequences are simulated once into ``--work`` (reused when their manifest matches) and
features are cached there, so a re-run with another pipeline costs only the mapping stages.

Usage (from the project root)::

    python benchmarks/bench_buildings.py --buildings 30 --first-seed 1000 [--frames 1600]
        [--condition cloudy] [--traverse 0] [--seed 0] [--work /tmp/buildings]
        [--set key=value ...] [--dump DIR] [--camera perspective|equirect] [--json]

With ``--localize K``, each map is also used to localize every K-th frame of a later run
(traverse ``--traverse + 1`` under ``--query-condition``, night by default) by feature voting
and by BoW voting; reported: % of queries localized in a region whose majority place is
theirs (the regions' places are those of the map's frames).

World seeds below 1000 are the training set (choose constants there); 1000 and above are
held out. ``--set`` overrides a :class:`~topomap.mapping.MapConfig` field (e.g.
``--set backend=dense``); ``--dump DIR`` writes each build's stages (raw Louvain
communities, refined communities, odometry, headings, timestamps, labels, regions) as
``DIR/world<S>.npz`` for stage-level studies.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np

from topomap.evaluation import clustering_report
from topomap.io.sequences import read_sequence
from topomap.mapping import MapConfig, build_map_timed


def purity(clusters: np.ndarray, labels: np.ndarray) -> float:
    """Share of frames whose cluster's majority label is their own."""
    good = 0
    for c in np.unique(clusters):
        _, counts = np.unique(labels[clusters == c], return_counts=True)
        good += int(counts.max())
    return good / len(labels)


def simulated(
    work: Path,
    world_seed: int,
    args: argparse.Namespace,
    condition: str | None = None,
    traverse: int | None = None,
) -> Path:
    """The sequence folder of this building and run, simulated unless already there."""
    from topomap.sim import build_world, simulate, trajectory

    condition = condition or args.condition
    traverse = args.traverse if traverse is None else traverse
    out = work / f"world{world_seed}_{condition}_t{traverse}_s{args.seed}_f{args.frames}"
    if args.camera != "perspective":
        out = out.with_name(out.name + f"_{args.camera}")
    manifest = out / "manifest.json"
    if manifest.is_file():
        m = json.loads(manifest.read_text())
        world = build_world(world_seed, "random")
        run = trajectory(world, args.frames, seed=args.seed, traverse=traverse)
        same = (
            m.get("frames") == args.frames
            and m["params"].get("plan") == json.loads(json.dumps(world.plan.to_dict()))
            and m["params"].get("styles")
            == json.loads(json.dumps({k: asdict(v) for k, v in world.styles.items()}))
            and m["params"]["route"] == list(run.route)
            and m["params"]["duration_s"] == round(run.duration, 6)
            and m["params"]["camera"].get("projection", "perspective") == args.camera
        )
        if same:  # the same building, run and simulator: reuse it
            return out
    return simulate(
        out,
        frames=args.frames,
        condition=condition,
        traverse=traverse,
        seed=args.seed,
        world_seed=world_seed,
        building="random",
        camera=args.camera,
        overwrite=True,
        quiet=True,
    )


def _value(field_type: object, text: str) -> object:
    if field_type in (int, "int"):
        return int(text)
    if field_type in (float, "float"):
        return float(text)
    if field_type in (bool, "bool"):
        return text.lower() in ("1", "true", "yes")
    return text


def config_from(sets: list[str], seed: int) -> MapConfig:
    types = {f.name: f.type for f in fields(MapConfig)}
    overrides = {}
    for item in sets:
        key, _, text = item.partition("=")
        if key not in types:
            raise SystemExit(f"--set {item}: MapConfig has no field {key!r}")
        overrides[key] = _value(types[key], text)
    return replace(MapConfig(seed=seed), **overrides)


def run_building(world_seed: int, args: argparse.Namespace, config: MapConfig) -> dict:
    t0 = time.perf_counter()
    path = simulated(Path(args.work), world_seed, args)
    t_sim = time.perf_counter() - t0
    seq = read_sequence(path)
    labels = np.asarray(seq.labels)
    result = build_map_timed(seq, config, cache_dir=Path(args.work) / "fcache", quiet=True)
    m = result.map
    r = clustering_report(m.regions, labels)
    groups = m.piece_groups[m.pieces]
    manifest = json.loads((path / "manifest.json").read_text())
    row = {
        "world_seed": world_seed,
        "frames": len(seq),
        "route_m": manifest["params"]["path_length_m"],
        "rate_hz": manifest["params"]["frame_rate_hz"],
        "places": r.n_places,
        "regions": r.n_regions,
        "ari": r.ari,
        "nmi": r.nmi,
        "mean_mis": r.mean_misclustered_pct,
        "max_mis": r.max_misclustered_pct,
        "worst_place": max(r.places, key=lambda p: p.misclustered_pct).place,
        "purity_louvain": purity(result.louvain, labels),
        "purity_communities": purity(m.communities, labels),
        "purity_groups": purity(groups, labels),
        "purity_regions": purity(m.regions, labels),
        "n_communities": int(np.unique(m.communities).size),
        "n_pieces": int(m.pieces.max()) + 1,
        "simulate_s": t_sim,
        "timings_s": result.timings,
    }
    if args.localize:
        row.update(localized(m, labels, world_seed, args))
    if args.dump:
        dump = Path(args.dump)
        dump.mkdir(parents=True, exist_ok=True)
        np.savez(
            dump / f"world{world_seed}.npz",
            communities=result.louvain,
            refined=m.communities,
            pieces=m.pieces,
            piece_groups=m.piece_groups,
            regions=m.regions,
            positions=np.asarray(seq.positions),
            headings=np.asarray(seq.headings),
            timestamps=np.asarray(seq.timestamps),
            labels=labels.astype(str),
        )
    return row


def localized(topo, labels: np.ndarray, world_seed: int, args: argparse.Namespace) -> dict:
    """% of a later run's frames localized in a region of their place, by both methods."""
    from topomap.features import extract_features
    from topomap.localize import MapLocalizer, localization_accuracy, regions_to_places

    path = simulated(Path(args.work), world_seed, args, args.query_condition, args.traverse + 1)
    query = read_sequence(path)
    query = query.subset(np.arange(0, len(query), args.localize))
    places = regions_to_places(topo.regions, labels)
    out = {}
    methods = (("feature", {"method": "feature", "search": "approx"}), ("bow", {"method": "bow"}))
    for name, kw in methods:
        loc = MapLocalizer(topo, **kw)
        feats = extract_features(
            query, loc.feature_config, cache_dir=Path(args.work) / "fcache", quiet=True
        )
        pred = np.array([r.region for r in loc.localize_features(feats)])
        out[f"loc_{name}"] = localization_accuracy(pred, query.labels, places).overall
    return out


def summary(rows: list[dict]) -> dict:
    ari = np.array([r["ari"] for r in rows])
    ok = [r["ari"] >= 0.8 and r["mean_mis"] <= 10.0 for r in rows]
    worst = min(rows, key=lambda r: r["ari"])
    return {
        "buildings": len(rows),
        "median_ari": float(np.median(ari)),
        "p10_ari": float(np.percentile(ari, 10)),
        "mean_ari": float(ari.mean()),
        "min_ari": float(ari.min()),
        "share_ari_0.8_mean_10": float(np.mean(ok)),
        "below_0.6": int((ari < 0.6).sum()),
        "worst_world_seed": worst["world_seed"],
        **{
            f"median_{k}": float(np.median([r[k] for r in rows]))
            for k in ("loc_feature", "loc_bow")
            if all(k in r for r in rows)
        },
        "median_purity": {
            k: float(np.median([r[f"purity_{k}"] for r in rows]))
            for k in ("louvain", "communities", "groups", "regions")
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--buildings", type=int, default=10, help="how many buildings")
    ap.add_argument("--first-seed", type=int, default=1000, help="world seed of the first")
    ap.add_argument("--seeds", type=int, nargs="+", help="explicit world seeds instead")
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--condition", default="cloudy")
    ap.add_argument("--traverse", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0, help="run seed (simulation and build)")
    ap.add_argument("--work", default="/tmp/buildings", help="sequences and feature cache")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--dump", help="write each build's stages to DIR/world<S>.npz")
    ap.add_argument("--localize", type=int, metavar="K", help="localize every K-th later frame")
    ap.add_argument("--query-condition", default="night", help="condition of the later run")
    ap.add_argument(
        "--camera",
        choices=["perspective", "equirect"],
        default="perspective",
        help="the simulated camera (equirect: 640 x 320 panoramas)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON document")
    args = ap.parse_args(argv)
    config = config_from(args.set, args.seed)
    seeds = args.seeds or list(range(args.first_seed, args.first_seed + args.buildings))
    rows = []
    t0 = time.perf_counter()
    head = (
        f"{'world':>6}{'route':>7}{'Hz':>5}{'pl':>4}{'reg':>4}{'ARI':>7}{'NMI':>7}"
        f"{'mean%':>7}{'max%':>7} {'worst':<6}{'pur L/C/G/R %':>18}{'build s':>9}"
    )
    if not args.json:
        print(f"default build ({'; '.join(args.set) or 'no overrides'}), seeds {seeds}")
        print(head)
    for s in seeds:
        row = run_building(s, args, config)
        rows.append(row)
        if not args.json:
            pur = "/".join(
                f"{100 * row[f'purity_{k}']:.0f}"
                for k in ("louvain", "communities", "groups", "regions")
            )
            loc = ""
            if args.localize:
                loc = f"  loc f/b {row['loc_feature']:.0f}/{row['loc_bow']:.0f} %"
            print(
                f"{s:>6}{row['route_m']:>7.0f}{row['rate_hz']:>5.1f}{row['places']:>4}"
                f"{row['regions']:>4}{row['ari']:>7.3f}{row['nmi']:>7.3f}{row['mean_mis']:>7.1f}"
                f"{row['max_mis']:>7.1f} {row['worst_place']:<6}{pur:>18}"
                f"{sum(row['timings_s'].values()):>9.1f}{loc}",
                flush=True,
            )
    s = summary(rows)
    if args.json:
        print(json.dumps({"config": config.to_dict(), "rows": rows, "summary": s}, indent=1))
    else:
        print(
            f"\n{s['buildings']} buildings: median ARI {s['median_ari']:.3f}, 10th pct "
            f"{s['p10_ari']:.3f}, min {s['min_ari']:.3f} (world {s['worst_world_seed']}); "
            f"ARI >= 0.8 and mean <= 10 %: {100 * s['share_ari_0.8_mean_10']:.0f} %; "
            f"below 0.6: {s['below_0.6']}; median purity L/C/G/R "
            + "/".join(f"{100 * v:.1f}" for v in s["median_purity"].values())
            + f" ({time.perf_counter() - t0:.0f} s)"
        )
        if "median_loc_bow" in s:
            print(
                f"localization by place, median over buildings: feature "
                f"{s['median_loc_feature']:.1f} %, BoW {s['median_loc_bow']:.1f} %"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
