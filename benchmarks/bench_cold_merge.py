"""Temporal split + odometry merge + back-merge on real COLD trajectories (METHODS.md §5–§7, §9).

COLD label files (``t<time>_x<x>_y<y>_a<heading>.jpeg LABEL`` per line) give real odometry and
the room of every frame, but no images, so Louvain's output is simulated: each room's frames are
split by heading (:func:`oversegment_by_heading`; the default set-up, 2 sectors
starting at π/2, is the one behind METHODS.md §7's figures), optionally with Louvain-like mistakes
(:func:`perturb_communities`). Then the post-Louvain stages as the pipeline
runs them (:func:`regions_from_communities`: ``temporal_split`` →
``merge_pieces`` → ``back_merge`` → ``split_regions``), for the paper's procedure and the robust
default, scored against the room labels: ARI, NMI, and the per-room "mis-clustered" % (Balaska
Table 2: frames of a room outside the region that holds most of them; mean and max over rooms).

Usage (from the project root, topomap installed or ``PYTHONPATH=.``)::

    python benchmarks/bench_cold_merge.py [FOLDER_OR_FILES ...] [--bins 2] [--offset 1.5708]
        [--hysteresis 0] [--noise random|runs --fraction 0.05 --seeds 5] [--tolerance 0]
        [--share 0.25] [--contact 1.0] [--param min_extent=1.0 ...] [--family] [--loo] [--json]

``FOLDER`` defaults to the shared ``cold_labels``. Mis-clustered % only sees rooms split apart,
not rooms joined together (a region holding two whole rooms scores 0%), hence the ARI and the
region count ``reg`` next to it. ``--family`` repeats the clean run over 24
over-segmentations (2/3/4 sectors x 4 sector offsets x hysteresis 0/0.3 rad) and prints per
sequence mean and min ARI; ``--loo`` picks ``offset_fraction`` by leave-one-sequence-out over that
family (and reports held-out ARI), to show the default is not tuned to any one sequence.
``--json`` prints every figure as one JSON document instead of the tables.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from benchcommon import add_robust_options, robust_params
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score

from topomap.datasets import shared_data_dir
from topomap.evaluation.simulated import (
    oversegment_by_heading,
    perturb_communities,
    regions_from_communities,
)
from topomap.io.sequences import read_cold_list


@dataclass(frozen=True)
class Trajectory:
    name: str
    positions: np.ndarray  # (N, 3) metres, z = 0
    headings: np.ndarray  # (N,) radians
    labels: np.ndarray  # (N,) str


def read_cold_lst(path: Path) -> Trajectory:
    """One COLD ``.lst`` label file: pose from each file name, room label after it."""
    seq = read_cold_list(path)
    return Trajectory(
        path.stem, np.asarray(seq.positions), np.asarray(seq.headings), np.array(seq.labels)
    )


def misclustered(labels: np.ndarray, regions: np.ndarray) -> dict[str, float]:
    """Balaska Table 2: % of each room's frames not in the region holding most of them."""
    out = {}
    for room in np.unique(labels):
        _, counts = np.unique(regions[labels == room], return_counts=True)
        out[str(room)] = 100.0 * (1.0 - counts.max() / counts.sum())
    return out


@dataclass(frozen=True)
class Score:
    ari: float
    nmi: float
    mis_mean: float
    mis_max: float
    n_pieces: int
    n_regions: int


def run(
    traj: Trajectory,
    communities: np.ndarray,
    method: str,
    *,
    tolerance: int = 0,
    share: float | None = None,
    contact: float | None = None,
    ties: str | None = None,
    **params: float,
) -> Score:
    """§5–§7 on given communities, scored against the room labels.

    ``share`` (back-merge) and ``contact`` (region split) default to the method's own: the
    robust defaults, or the paper's union without a split.
    """
    res = regions_from_communities(
        communities,
        traj.positions,
        method=method,
        tolerance=tolerance,
        share=share,
        contact=contact,
        ties=ties,
        **params,
    )
    pieces, regions = res.pieces, res.regions
    mis = misclustered(traj.labels, regions)
    return Score(
        adjusted_rand_score(traj.labels, regions),
        normalized_mutual_info_score(traj.labels, regions),
        float(np.mean(list(mis.values()))),
        float(np.max(list(mis.values()))),
        int(pieces.max()) + 1,
        int(regions.max()) + 1,
    )


def family() -> list[tuple[int, float, float]]:
    """24 over-segmentations: sectors x sector offsets x hysteresis."""
    out = []
    for hysteresis in (0.0, 0.3):
        for n_bins in (2, 3, 4):
            for k in range(4):
                out.append((n_bins, k * (2 * np.pi / n_bins) / 4, hysteresis))
    return out


def _score_dict(s: Score) -> dict[str, float]:
    return {
        "ari": s.ari,
        "nmi": s.nmi,
        "mis_mean": s.mis_mean,
        "mis_max": s.mis_max,
        "pieces": s.n_pieces,
        "regions": s.n_regions,
    }


def _table(rows: dict[str, dict[str, dict[str, float]]], what: str) -> None:
    print(f"\n{what}")
    print(
        f"{'sequence':32s} {'pieces':>6s} | {'paper ARI':>9s} {'NMI':>5s} {'mis%':>5s} {'max%':>5s}"
        f" {'reg':>4s} | {'robust ARI':>10s} {'NMI':>5s} {'mis%':>5s} {'max%':>5s} {'reg':>4s}"
    )
    for name, row in rows.items():
        p, r = row["paper"], row["robust"]
        print(
            f"{name:32s} {p['pieces']:6d} | {p['ari']:9.3f} {p['nmi']:5.3f} {p['mis_mean']:5.1f}"
            f" {p['mis_max']:5.1f} {p['regions']:4d} | {r['ari']:10.3f} {r['nmi']:5.3f}"
            f" {r['mis_mean']:5.1f} {r['mis_max']:5.1f} {r['regions']:4d}"
        )


def _paths(args: Sequence[str]) -> list[Path]:
    if not args:
        root = shared_data_dir()
        if root is None:
            raise SystemExit("no COLD folder given and ../shared/data is not on this machine")
        args = [str(root / "cold_labels")]
    out: list[Path] = []
    for a in args:
        p = Path(a)
        out += sorted(p.glob("*.lst")) if p.is_dir() else [p]
    if not out:
        raise SystemExit(f"no .lst files in {list(args)}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="*", help="COLD .lst files or folders of them")
    ap.add_argument("--bins", type=int, default=2, help="heading sectors per room")
    ap.add_argument("--offset", type=float, default=np.pi / 2, help="start of sector 0 (rad)")
    ap.add_argument("--hysteresis", type=float, default=0.0, help="sector hysteresis (rad)")
    ap.add_argument("--noise", choices=("random", "runs"), help="perturb the communities")
    ap.add_argument("--fraction", type=float, default=0.05, help="share of frames perturbed")
    ap.add_argument("--seeds", type=int, default=5, help="noise draws per sequence")
    ap.add_argument("--tolerance", type=int, default=0, help="temporal_split tolerance (frames)")
    add_robust_options(ap, " (robust column)")
    ap.add_argument("--threshold", type=float, default=0.78, help="paper inconsistency cut")
    ap.add_argument("--family", action="store_true", help="also run 24 over-segmentations")
    ap.add_argument("--loo", action="store_true", help="leave-one-out choice of offset_fraction")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead")
    args = ap.parse_args(argv)

    trajs = [read_cold_lst(p) for p in _paths(args.paths)]
    robust = robust_params(args.param)
    t0 = time.perf_counter()
    doc = collect(trajs, args, robust)
    doc["seconds"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        report(doc)
    return 0


def collect(trajs: list[Trajectory], args: argparse.Namespace, robust: dict) -> dict:
    """Every figure of the benchmark, as a JSON-native dict."""

    def comms(t: Trajectory, n_bins: int, offset: float, hyst: float) -> np.ndarray:
        return oversegment_by_heading(
            t.labels, t.headings, n_bins=n_bins, offset=offset, hysteresis=hyst
        )

    def paper(t: Trajectory, c: np.ndarray) -> Score:
        return run(t, c, "paper", tolerance=args.tolerance, threshold=args.threshold)

    def rob(t: Trajectory, c: np.ndarray, **over: float) -> Score:
        kw = {**robust, **over}
        return run(t, c, "robust", tolerance=args.tolerance, share=args.share,
                   contact=args.contact, ties=args.ties, **kw)  # fmt: skip

    doc: dict = {
        "setup": {
            "paper": {"linkage": "single", "threshold": args.threshold, "depth": 2},
            "robust": robust,
            "share": args.share,
            "contact": args.contact,
            "ties": args.ties,
            "bins": args.bins,
            "offset": args.offset,
            "hysteresis": args.hysteresis,
            "tolerance": args.tolerance,
        },
        "clean": {},
    }
    for t in trajs:
        c = comms(t, args.bins, args.offset, args.hysteresis)
        doc["clean"][t.name] = {"paper": _score_dict(paper(t, c)), "robust": _score_dict(rob(t, c))}

    if args.noise:
        noisy_doc: dict = {"mode": args.noise, "fraction": args.fraction, "seeds": args.seeds}
        for t in trajs:
            c = comms(t, args.bins, args.offset, args.hysteresis)
            res: dict[str, list[float]] = {"paper": [], "robust": [], "robust_mis_max": []}
            for seed in range(args.seeds):
                noisy = perturb_communities(c, fraction=args.fraction, mode=args.noise, seed=seed)
                res["paper"].append(paper(t, noisy).ari)
                s = rob(t, noisy)
                res["robust"].append(s.ari)
                res["robust_mis_max"].append(s.mis_max)
            noisy_doc[t.name] = res
        doc["noisy"] = noisy_doc

    if args.family or args.loo:
        fam = family()
        cache = {(t.name, f): comms(t, *f) for t in trajs for f in fam}

        def ari_matrix(method: str, **over: float) -> np.ndarray:
            score = paper if method == "paper" else lambda t, c: rob(t, c, **over)
            return np.array([[score(t, cache[(t.name, f)]).ari for t in trajs] for f in fam])

        if args.family:
            p, r = ari_matrix("paper"), ari_matrix("robust")
            doc["family"] = {
                "over_segmentations": [list(f) for f in fam],
                **{
                    t.name: {"paper": p[:, k].tolist(), "robust": r[:, k].tolist()}
                    for k, t in enumerate(trajs)
                },
            }
        if args.loo:
            doc["loo"] = _loo(trajs, lambda fr: ari_matrix("robust", offset_fraction=fr))
    return doc


def report(doc: dict) -> None:
    """The tables of :func:`collect`'s figures."""
    setup = doc["setup"]
    print(
        f"paper: single linkage, inconsistency r = {setup['paper']['threshold']}, depth 2 | "
        "robust: "
        + ", ".join(f"{k} = {v:.3g}" for k, v in setup["robust"].items())
        + f", share = {setup['share']}, contact = {setup['contact']} m"
    )
    print(
        f"communities: room x heading, {setup['bins']} sectors from {setup['offset']:.4f} rad, "
        f"hysteresis {setup['hysteresis']} rad; temporal tolerance {setup['tolerance']}"
    )
    _table(doc["clean"], "clean communities")
    if "noisy" in doc:
        noisy = doc["noisy"]
        print(
            f"\nnoisy communities: {noisy['mode']}, {100 * noisy['fraction']:.0f}% of frames, "
            f"{noisy['seeds']} seeds (mean [min] over seeds)"
        )
        print(f"{'sequence':32s} | {'paper ARI':>14s} | {'robust ARI':>14s} | {'robust max%':>11s}")
        for name in doc["clean"]:
            p, r = np.array(noisy[name]["paper"]), np.array(noisy[name]["robust"])
            print(
                f"{name:32s} | {p.mean():6.3f} [{p.min():5.3f}] | "
                f"{r.mean():6.3f} [{r.min():5.3f}] | {np.mean(noisy[name]['robust_mis_max']):11.1f}"
            )
    if "family" in doc:
        n = len(doc["family"]["over_segmentations"])
        print(f"\nfamily of {n} over-segmentations: ARI mean [min]")
        print(f"{'sequence':32s} | {'paper':>14s} | {'robust':>14s} | robust >= paper")
        for name in doc["clean"]:
            p = np.array(doc["family"][name]["paper"])
            r = np.array(doc["family"][name]["robust"])
            print(
                f"{name:32s} | {p.mean():6.3f} [{p.min():5.3f}] | "
                f"{r.mean():6.3f} [{r.min():5.3f}] | {(r >= p - 1e-9).sum()}/{n}"
            )
    if "loo" in doc:
        loo = doc["loo"]
        print("\noffset_fraction over the family (all sequences): mean and min ARI")
        for fr, s in loo["grid"].items():
            print(f"  {float(fr):5.3f}: mean {s['mean']:.3f} min {s['min']:.3f}")
        for rule, held in loo["held_out"].items():
            print(f"leave-one-out, choosing by {rule} ARI on the other sequences:")
            for name, h in held.items():
                print(
                    f"  held out {name:32s}: chosen {h['chosen']:5.3f} -> held-out ARI"
                    f" mean {h['mean']:.3f} min {h['min']:.3f}"
                )
    print(f"\n({doc['seconds']:.1f} s)")


def _loo(trajs: list[Trajectory], ari_of: Callable[[float], np.ndarray]) -> dict:
    """Choose offset_fraction on all sequences but one, score the one left out.

    Two choice rules: best mean family ARI on the others, and best worst case (max of min).
    Ties (a flat plateau) go to the value nearest the geometric default 1/3.
    """
    grid = np.round(np.arange(0.15, 0.501, 0.025), 3)
    scores = {fr: ari_of(fr) for fr in grid}  # (family, sequence)
    rules: dict[str, Callable[[np.ndarray], float]] = {
        "mean": lambda a: round(float(a.mean()), 6),
        "worst": lambda a: round(float(a.min()), 6),
    }
    out: dict = {
        "grid": {
            f"{fr:.3f}": {"mean": float(scores[fr].mean()), "min": float(scores[fr].min())}
            for fr in grid
        },
        "held_out": {},
    }
    for rule, stat in rules.items():
        out["held_out"][rule] = {}
        for k, t in enumerate(trajs):
            others = [j for j in range(len(trajs)) if j != k]
            best = max(grid, key=lambda fr: (stat(scores[fr][:, others]), -abs(fr - 1 / 3)))
            held = scores[best][:, k]
            out["held_out"][rule][t.name] = {
                "chosen": float(best),
                "mean": float(held.mean()),
                "min": float(held.min()),
            }
    return out


if __name__ == "__main__":
    sys.exit(main())
