"""Place-recognition signatures on real and synthetic data: the README's tables.

Corridor (real, ``../shared/data/corridor``): R@1, R@5, R@10, AUC-PR (VPR-Bench), recall at
100% precision and ms/query for every signature that needs no masks.

Synthetic world (``topomap.sim``, masks + depth): a database traverse under one condition,
query traverses under others; R@1 within 1 m and 2 m for every signature, semantic vs plain
BoW, and the two-stage VSA re-ranking next to its base. Then Flores et al.'s measure for the
semantic bags and their neighbours: AR@1 within d = 1, 2, 5 m (the top-1 database frame
closer than d, over all queries) across conditions (database: the first condition, queries:
the others). ``--camera equirect`` runs that table on 360-degree panoramas (640 x 320), whose
features are extracted with the seam wrapped and the poles left out, next to the same
signatures on the panoramas' features taken as perspective images.

Run::

    python benchmarks/bench_signatures.py                  # both parts
    python benchmarks/bench_signatures.py --only corridor  # one part
    python benchmarks/bench_signatures.py --plots out/     # PR curves, distance violins (PNG)
    python benchmarks/bench_signatures.py --only synthetic --camera equirect   # panoramas
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from topomap.datasets import shared_data_dir
from topomap.errors import InputError
from topomap.evaluation.retrieval import (
    RetrievalReport,
    evaluate_retrieval,
    plot_distance_distributions,
    plot_pr_curves,
)
from topomap.io.retrieval_files import read_frame_ground_truth
from topomap.io.sequences import read_sequence
from topomap.retrieval import retrieve
from topomap.signatures import FrameData, create_signature

# (label, signature, params): everything that runs on plain images
CORRIDOR: list[tuple[str, str, dict[str, Any]]] = [
    ("thumbnail (grey 64x32, SAD)", "thumbnail", {}),
    ("hog (160x120, 8px cells, L1)", "hog", {}),
    ("hog (cosine)", "hog", {"metric": "cosine"}),
    ("colour-thumbnail (Lab 16x12, ±1 px)", "colour-thumbnail", {}),
    ("holistic (colour-thumbnail + hog)", "holistic", {}),
    ("tfidf-bow ORB-300 K10 L5", "tfidf-bow", {}),
    ("tfidf-bow ORB-300 K10 L3 (1000 words)", "tfidf-bow", {"levels": 3}),
    ("tfidf-bow SIFT-300 K10 L3", "tfidf-bow", {"detector": "sift", "levels": 3}),
    ("tfidf-bow dense-SIFT-300 K10 L5", "tfidf-bow", {"detector": "dense-sift"}),
]

SEMANTIC = {"vsa-scene", "bosw", "bosvw", "bosvw-star", "semantic-pruned-bow"}

SYNTHETIC: list[tuple[str, str, dict[str, Any]]] = [
    ("thumbnail", "thumbnail", {}),
    ("hog", "hog", {}),
    ("colour-thumbnail", "colour-thumbnail", {}),
    ("holistic", "holistic", {}),
    ("tfidf-bow", "tfidf-bow", {}),
    ("semantic-pruned-bow", "semantic-pruned-bow", {}),
    ("bosw", "bosw", {}),
    ("bosvw (euclidean)", "bosvw", {}),
    ("bosvw (cosine)", "bosvw", {"assignment": "cosine"}),
    ("bosvw-star", "bosvw-star", {}),
    ("vsa-scene SE", "vsa-scene", {"variant": "se"}),
    ("vsa-scene SEB", "vsa-scene", {"variant": "seb"}),
    ("vsa-scene SEBD", "vsa-scene", {"variant": "sebd"}),
    (
        "rerank tfidf-bow + SEBD",
        "rerank",
        {"base": "tfidf-bow", "semantic": "vsa-scene", "semantic_params": {"variant": "sebd"}},
    ),
    (
        "rerank tfidf-bow + SEBD, abs. γ1",
        "rerank",
        {
            "base": "tfidf-bow",
            "semantic": "vsa-scene",
            "semantic_params": {"variant": "sebd"},
            "relative": False,
        },
    ),
    (
        "rerank holistic + SEBD",
        "rerank",
        {"base": "holistic", "semantic": "vsa-scene", "semantic_params": {"variant": "sebd"}},
    ),
    (
        "fusion tfidf-bow + SEBD (α=0.1)",
        "fusion",
        {
            "a": "tfidf-bow",
            "b": "vsa-scene",
            "alpha": 0.1,
            "a_params": {"scoring": "cosine"},
            "b_params": {"variant": "sebd"},
        },
    ),
]


# Flores et al.'s signatures and their neighbours, scored by AR@1 within these distances
AR_LABELS = (
    "tfidf-bow",
    "bosw",
    "bosvw (euclidean)",
    "bosvw (cosine)",
    "bosvw-star",
    "vsa-scene SEB",
    "vsa-scene SEBD",
    "holistic",
)
AR_WITHIN = (1.0, 2.0, 5.0)
# signatures on local features: the ones the seam and pole handling of panoramas changes
LOCAL_FEATURES = {"tfidf-bow", "bosw", "bosvw", "bosvw-star"}


def _row(label: str, r: RetrievalReport, extra: str = "") -> str:
    rec = "  ".join(
        f"{'  n/a' if r.recall_at.get(k) is None else f'{r.recall_at[k]:.3f}'}" for k in (1, 5, 10)
    )
    ms = f"{r.ms_per_query:8.2f}" if r.ms_per_query is not None else "     n/a"
    return f"{label:<40} {rec}  {r.auc_pr:6.3f}  {r.recall_at_100_precision:6.3f}  {ms}{extra}"


def corridor(plots: Path | None) -> dict[str, RetrievalReport]:
    data = shared_data_dir()
    if data is None or not (data / "corridor").is_dir():
        print("corridor: ../shared/data/corridor not found, skipped")
        return {}
    root = data / "corridor"
    db, q = read_sequence(root / "ref"), read_sequence(root / "query")
    truth = read_frame_ground_truth(root / "ground_truth.csv", n_queries=len(q), n_db=len(db))
    print(f"\n## Corridor: {len(db)} reference, {len(q)} query frames (160x120), tolerance ±2")
    print("anchors (VPR-Bench, same data): HOG 0.486, CoHOG 0.631, ORB + 1000-word BoW 0.477,")
    print("                                NetVLAD 0.676, denseVLAD 0.703 (R@1)")
    print(f"{'signature':<40}   R@1    R@5   R@10  AUC-PR  R@100P  ms/query")
    reports: dict[str, RetrievalReport] = {}
    for label, name, params in CORRIDOR:
        m = retrieve(FrameData(db), FrameData(q), name, k=10, **params)
        reports[label] = r = evaluate_retrieval(m, truth=truth)
        print(_row(label, r), flush=True)
    if plots is not None:
        plots.mkdir(parents=True, exist_ok=True)
        p = plot_pr_curves(reports, plots / "corridor_pr.png", title="Corridor")
        print(f"wrote {p}")
    return reports


def _simulate(out: Path, condition: str, traverse: int, frames: int, seed: int, camera: str):
    """Render (or reuse) one run; positions are the true poses, not the drifting odometry."""
    from topomap.sim import simulate

    if not (out / "manifest.json").is_file():
        simulate(
            out,
            frames=frames,
            condition=condition,
            traverse=traverse,
            seed=seed,
            camera=camera,
            quiet=True,
        )
    return read_sequence(out, poses=out / "gt_poses.csv")


def _ar_table(
    ar1: dict[str, dict[str, dict[float, float]]], conditions: list[str], ms: dict[str, float]
) -> None:
    """AR@1 within each distance of AR_WITHIN, per signature and query condition."""
    head = "  ".join(f"{c[:6]:>6} " + " ".join(f"{d:>4g}m" for d in AR_WITHIN) for c in conditions)
    print(f"{'signature':<44} {head}  ms/query")
    for label, per in ar1.items():
        cells = "  ".join(
            f"{'':>6} " + " ".join(f"{per[c][d]:5.3f}" for d in AR_WITHIN) for c in conditions
        )
        print(f"{label:<44} {cells}  {ms[label]:8.2f}", flush=True)


def _run_ar(
    rows: list[tuple[str, str, dict[str, Any]]],
    db: Any,
    queries: dict[str, Any],
    suffix: str = "",
) -> tuple[dict[str, dict[str, dict[float, float]]], dict[str, float]]:
    """AR@1 within AR_WITHIN of each signature of ``rows`` (database ``db``) per query run."""
    db_data = FrameData(db)
    ar1: dict[str, dict[str, dict[float, float]]] = {}
    ms: dict[str, float] = {}
    for label, name, params in rows:
        sig = create_signature(name, **params).fit(db_data)
        times = []
        for c, q in queries.items():
            m = retrieve(db_data, FrameData(q), sig, k=10, fit=False)
            r = evaluate_retrieval(m, radius=1.0, within=AR_WITHIN)
            ar1.setdefault(label + suffix, {})[c] = r.ar1_within
            times.append(m.ms_per_query or 0.0)
        ms[label + suffix] = sum(times) / max(1, len(times))
    return ar1, ms


def synthetic(
    plots: Path | None,
    frames: int,
    conditions: list[str],
    cache: Path | None,
    camera: str = "perspective",
) -> None:
    try:
        from topomap.sim import simulate  # noqa: F401
    except ImportError:
        print("\nsynthetic: topomap.sim.simulate is not available, skipped")
        return
    with tempfile.TemporaryDirectory() as tmp:
        root = cache if cache is not None else Path(tmp)
        tag = "" if camera == "perspective" else f"_{camera}"
        t0 = time.perf_counter()
        db = _simulate(
            root / f"db_{conditions[0]}_{frames}{tag}", conditions[0], 0, frames, 0, camera
        )
        runs = conditions if camera == "perspective" else conditions[1:]  # panoramas: across
        queries = {
            c: _simulate(root / f"q_{c}_{frames}{tag}", c, 1, frames, 1, camera) for c in runs
        }
        took = time.perf_counter() - t0
        if camera == "perspective":
            print(
                f"\n## Synthetic world: database = traverse 0 ({conditions[0]}), {len(db)} frames"
            )
        else:
            size = "x".join(str(v) for v in db.image(0).shape[1::-1])
            print(
                f"\n## Synthetic world, {camera} camera ({size}): database = traverse 0 "
                f"({conditions[0]}), {len(db)} frames"
            )
        print(f"queries = traverse 1 ({frames} frames) under each condition ({took:.0f} s to load)")
        cross = {c: queries[c] for c in conditions[1:]}
        ar_rows = [r for r in SYNTHETIC if r[0] in AR_LABELS]
        if camera != "perspective":
            _flores(db, cross, ar_rows, conditions)
            return
        print("R@1 with true matches = database frames within 1 m / 2 m (true poses)")
        header = "  ".join(f"{c[:6]:>6} 1m {'2m':>5}" for c in conditions)
        print(f"{'signature':<34} {header}  ms/query")
        # one database FrameData shared by every signature (features and masks read once);
        # fresh query FrameData per signature, so ms/query includes feature extraction
        db_data = FrameData(db)
        r1: dict[str, dict[str, tuple[float, float]]] = {}
        ar1: dict[str, dict[str, dict[float, float]]] = {}
        ar_ms: dict[str, float] = {}
        last: dict[str, RetrievalReport] = {}
        for label, name, params in SYNTHETIC:
            cells, ms = [], []
            try:
                sig = create_signature(name, **params).fit(db_data)
                for c in conditions:
                    m = retrieve(db_data, FrameData(queries[c]), sig, k=10, fit=False)
                    a = evaluate_retrieval(m, radius=1.0, within=AR_WITHIN)
                    b = evaluate_retrieval(m, radius=2.0)
                    r1.setdefault(label, {})[c] = (a.recall_at[1] or 0.0, b.recall_at[1] or 0.0)
                    if c in cross and label in AR_LABELS:
                        ar1.setdefault(label, {})[c] = a.ar1_within
                        ar_ms[label] = ar_ms.get(label, 0.0) + (m.ms_per_query or 0.0) / len(cross)
                    cells.append(f"{a.recall_at[1]:9.3f} {b.recall_at[1]:5.3f}")
                    ms.append(m.ms_per_query or 0.0)
                    last[label] = b
            except InputError as exc:
                cells.append(f"error: {exc}")
            print(f"{label:<34} {'  '.join(cells)}  {sum(ms) / max(1, len(ms)):8.2f}", flush=True)

        def line(a: str, b: str) -> None:
            if a in r1 and b in r1:
                parts = ", ".join(f"{c} {r1[a][c][0]:.3f} -> {r1[b][c][0]:.3f}" for c in conditions)
                print(f"  {a} -> {b}: {parts}")

        print("\nsemantic vs plain BoW (R@1 within 1 m):")
        for sem in ("semantic-pruned-bow", "bosw", "bosvw (euclidean)", "bosvw-star"):
            line("tfidf-bow", sem)
        print("two-stage re-ranking vs its base (R@1 within 1 m):")
        line("tfidf-bow", "rerank tfidf-bow + SEBD")
        line("tfidf-bow", "rerank tfidf-bow + SEBD, abs. γ1")
        line("holistic", "rerank holistic + SEBD")
        line("tfidf-bow", "fusion tfidf-bow + SEBD (α=0.1)")
        _ar_header(conditions)
        done = {k: ar1[k] for k in AR_LABELS if k in ar1 and len(ar1[k]) == len(cross)}
        _ar_table(done, list(cross), ar_ms)
        _ordering(done, list(cross))
        if plots is not None and last:
            plots.mkdir(parents=True, exist_ok=True)
            p = plot_distance_distributions(
                last, plots / "synthetic_distances.png", title=f"queries: {conditions[-1]}"
            )
            print(f"wrote {p}")


def _ar_header(conditions: list[str]) -> None:
    print(
        f"\nAR@1 within d metres (Flores et al.: top-1 closer than d, over all queries); "
        f"database {conditions[0]}, queries {' and '.join(conditions[1:])}"
    )


def _flores(
    db: Any, queries: dict[str, Any], rows: list[tuple[str, str, dict[str, Any]]], conditions
) -> None:
    """The AR@1 table on panoramas, and the local-feature signatures without the seam and
    pole handling (the same images read as perspective ones)."""
    _extraction_times(db)
    _ar_header(conditions)
    ar1, ms = _run_ar(rows, db, queries)
    flat = [r for r in rows if r[1] in LOCAL_FEATURES]
    as_flat = {c: replace(q, projection="perspective") for c, q in queries.items()}
    ar1_flat, ms_flat = _run_ar(
        flat, replace(db, projection="perspective"), as_flat, ", as perspective"
    )
    _ar_table({**ar1, **ar1_flat}, list(queries), {**ms, **ms_flat})
    _ordering(ar1, list(queries))


def _extraction_times(seq: Any, rounds: int = 2) -> None:
    """Seconds to extract the ORB features of ``seq`` as a panorama and as perspective images
    (interleaved, best of ``rounds``; one thread, no cache)."""
    from topomap.features import FeatureConfig, extract_features

    best = {"equirect": float("inf"), "perspective": float("inf")}
    for _ in range(rounds):
        for projection in best:
            t0 = time.perf_counter()
            extract_features(seq, FeatureConfig(projection=projection), workers=1, quiet=True)
            best[projection] = min(best[projection], time.perf_counter() - t0)
    e, p = best["equirect"], best["perspective"]
    print(
        f"ORB features of the {len(seq)} database panoramas (one thread): {e:.1f} s with the "
        f"seam wrapped and the poles cut, {p:.1f} s as perspective images ({e / p:.2f}x)"
    )


def _ordering(ar1: dict[str, dict[str, dict[float, float]]], conditions: list[str]) -> None:
    """Flores et al.'s ordering (BoSVW > BoSW, BoSVW* below BoSVW) at each distance."""
    need = ("bosw", "bosvw (euclidean)", "bosvw (cosine)", "bosvw-star")
    if not all(k in ar1 for k in need):
        return
    print("Flores et al.'s ordering (KITTI-360, AR@1 within 20 m: BoSVW Euclidean 50.4 %,")
    print("cosine 49.1 % > BoSVW* 46.5 % > BoSW 20.8 %), here:")

    def yes(x: bool) -> str:
        return "yes" if x else "no"

    for c in conditions:
        for d in AR_WITHIN:
            bosw, euc, cos, star = (ar1[k][c][d] for k in need)
            print(
                f"  {c:<6} {d:g} m: BoSVW > BoSW {yes(max(euc, cos) > bosw)}; BoSVW* < "
                f"BoSVW-E {yes(star < euc)}; Euclidean >= cosine {yes(euc >= cos)}"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--only", choices=("corridor", "synthetic"))
    ap.add_argument("--plots", type=Path, help="folder for PNG figures")
    ap.add_argument("--frames", type=int, default=300, help="synthetic frames per traverse")
    ap.add_argument("--cache", type=Path, help="keep rendered synthetic runs here (reused)")
    ap.add_argument(
        "--conditions", default="cloudy,sunny,night", help="synthetic conditions (first = database)"
    )
    ap.add_argument(
        "--camera",
        choices=("perspective", "equirect"),
        default="perspective",
        help="the synthetic runs' camera (equirect: 640 x 320 panoramas, the AR@1 table only)",
    )
    args = ap.parse_args(argv)
    if args.only in (None, "corridor"):
        corridor(args.plots)
    if args.only in (None, "synthetic"):
        synthetic(args.plots, args.frames, args.conditions.split(","), args.cache, args.camera)
    return 0


if __name__ == "__main__":
    sys.exit(main())
