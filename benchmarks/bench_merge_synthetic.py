"""Post-Louvain stages on random buildings: simulated Louvain output, scored against the places.

Each world seed draws a random office floor (:func:`topomap.sim.buildings.random_plan`) and
one run through it (:func:`topomap.sim.trajectory.plan_trajectory`, no rendering): true poses,
drifting odometry, the place of every frame. The frame count is drawn per world from 800 to
4000 (the same route at about 1 to 10 Hz). Louvain's output is simulated from the places, as
``bench_cold_merge.py`` does for COLD, in several variants (``--variants``):

``clean``
    Each place split by heading (:func:`oversegment_by_heading`, 2 sectors from
    pi/2), as Louvain splits a place seen from opposite directions.
``family``
    The split drawn per world: 2-4 sectors, a random sector offset, hysteresis 0 or 0.3 rad.
``runs``, ``family+runs``
    The above with 5 % of the frames in runs of 5-25 given another community
    (:func:`perturb_communities`).
``shift``
    Every change of place happens up to 2 m of path early (uniform): the camera sees the next
    place before the robot crosses the door. The pipeline's boundary refinement
    (``--refine``, metres) is meant for this.
``alias``
    Rooms of one kind (offices, toilets, ...) share their communities, as look-alike rooms do
    in real Louvain output (the owner's dumps of real pipeline stages show it for every kind
    with two or more rooms).
``drift2``
    Odometry noise doubled (per-run wheel-scale and heading errors and the random walk).
``keepright``
    Corridor frames moved 0.3-0.8 m (per world) to the right of the direction of travel:
    the two directions of a corridor pass farther apart than in the plain route.
``hard``
    ``alias`` + ``shift`` + ``runs`` + ``drift2``.

The stages are those of :func:`regions_from_communities` (temporal split,
merge, back-merge, region split), after ``refine_boundaries`` when ``--refine`` > 0. Inputs
are the odometry positions, never the true poses. For each variant the command prints the
mean, median and 10th percentile ARI over the worlds and the share of worlds with ARI >= 0.8,
for the default stages and for the paper's (``--compare`` adds the robust merge with the
union back-merge, ``legacy``).

Usage (from the project root, ``PYTHONPATH=.``)::

    python benchmarks/bench_merge_synthetic.py --world-seeds 0 199 [--variants clean runs]
        [--param path_fraction=0.05 ...] [--share 0.25] [--contact 1.0] [--refine 0]
        [--compare] [--json]

World seeds 0-199 are the training set (constants are chosen there), 1000-1099 held out.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from benchcommon import add_robust_options, robust_overrides, robust_params
from sklearn.metrics import adjusted_rand_score

from topomap.evaluation.simulated import (
    oversegment_by_heading,
    perturb_communities,
    regions_from_communities,
)
from topomap.sim.buildings import random_plan
from topomap.sim.trajectory import OdometryNoise, plan_trajectory
from topomap.temporal import refine_boundaries

VARIANTS = (
    "clean",
    "family",
    "runs",
    "family+runs",
    "shift",
    "alias",
    "drift2",
    "keepright",
    "hard",
)


@dataclass(frozen=True)
class Case:
    """One simulated Louvain output: what the post-Louvain stages see, and the truth."""

    world: int
    variant: str
    communities: np.ndarray  # (N,) int64
    positions: np.ndarray  # (N, 2) odometry, metres
    labels: np.ndarray  # (N,) str, true place


def frames_of(world: int) -> int:
    """Frame count of a world's run, 800-4000 (the same route at about 1-10 Hz)."""
    return int(np.random.default_rng([world, 7]).integers(800, 4001))


@lru_cache(maxsize=8)
def _run(world: int, drift: float):
    noise = OdometryNoise()
    if drift != 1.0:
        noise = OdometryNoise(
            *(
                drift * v
                for v in (
                    noise.trans,
                    noise.rot,
                    noise.rot_per_m,
                    noise.scale,
                    noise.rot_scale,
                    noise.bias,
                )
            )
        )
    return plan_trajectory(random_plan(world), frames_of(world), seed=0, odometry=noise)


def _path(xy: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy[:, :2], axis=0), axis=1))]


def shift_switches(
    communities: np.ndarray,
    labels: np.ndarray,
    xy: np.ndarray,
    max_shift: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Every change of place moved up to ``max_shift`` metres of path early (uniform)."""
    out = communities.copy()
    s = _path(xy)
    for i in np.flatnonzero(labels[1:] != labels[:-1]) + 1:
        reach = s[i] - rng.uniform(0.0, max_shift)
        j = i - 1
        while j >= 0 and labels[j] == labels[i - 1] and s[j] >= reach:
            out[j] = communities[i]
            j -= 1
    return out


def kind_labels(labels: np.ndarray) -> np.ndarray:
    """Place kinds: rooms of one kind (``1PO1``, ``1PO2``) share a label; CR stays CR."""
    return np.array([re.sub(r"\d+$", "", str(v)) for v in labels])


def keep_right(xy: np.ndarray, heading: np.ndarray, labels: np.ndarray, width: float) -> np.ndarray:
    """Corridor frames moved ``width`` metres to the right of travel, ramped over 1 m of path."""
    inside = (labels == "CR").astype(np.float64)
    s = _path(xy)
    lo, hi = np.searchsorted(s, s - 0.5), np.searchsorted(s, s + 0.5, side="right")
    cum = np.r_[0.0, np.cumsum(inside)]
    ramp = (cum[hi] - cum[lo]) / np.maximum(hi - lo, 1)
    right = np.column_stack([np.sin(heading), -np.cos(heading)])
    return xy + (width * ramp)[:, None] * right


def make_case(world: int, variant: str) -> Case:
    """Simulated Louvain output of ``variant`` on world ``world`` (deterministic)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; known: {', '.join(VARIANTS)}")
    drift = 2.0 if variant in ("drift2", "hard") else 1.0
    run = _run(world, drift)
    labels = np.array(run.labels)
    heading = run.poses[:, 2]
    positions = run.odometry[:, :2].copy()
    rng = np.random.default_rng([world, 100 + VARIANTS.index(variant)])
    seen = kind_labels(labels) if variant in ("alias", "hard") else labels
    if variant in ("family", "family+runs"):
        n_bins = int(rng.integers(2, 5))
        offset = float(rng.uniform(0, 2 * np.pi / n_bins))
        hysteresis = float(rng.choice([0.0, 0.3]))
        c = oversegment_by_heading(
            seen, heading, n_bins=n_bins, offset=offset, hysteresis=hysteresis
        )
    else:
        c = oversegment_by_heading(seen, heading)
    if variant in ("shift", "hard"):
        c = shift_switches(c, seen, run.poses, 2.0, rng)
    if variant in ("runs", "family+runs", "hard"):
        c = perturb_communities(c, fraction=0.05, mode="runs", seed=int(rng.integers(1 << 30)))
    if variant == "keepright":
        positions = keep_right(positions, run.odometry[:, 2], labels, rng.uniform(0.3, 0.8))
    return Case(world, variant, c, positions, labels)


Stage = Callable[[np.ndarray, np.ndarray], np.ndarray]


def stages(
    method: str = "robust",
    *,
    refine: float = 0.0,
    share: float | None = None,
    contact: float | None = None,
    ties: str | None = None,
    **params: float,
) -> Stage:
    """The post-Louvain stages as one function (communities, positions) -> regions."""

    def run(communities: np.ndarray, positions: np.ndarray) -> np.ndarray:
        c = refine_boundaries(communities, positions, distance=refine) if refine else communities
        return regions_from_communities(
            c, positions, method=method, share=share, contact=contact, ties=ties, **params
        ).regions

    return run


def legacy(refine: float = 0.0) -> Stage:
    """The robust merge before the path, counter-pass and visit links; union back-merge."""
    off = {"path_fraction": 0.0, "counter_fraction": 0.0, "visit_fraction": 0.0}
    return stages("robust", refine=refine, share=0.0, contact=0.0, **off)


def score_table(
    methods: dict[str, Stage], worlds: Sequence[int], variants: Sequence[str]
) -> dict[str, dict[str, np.ndarray]]:
    """ARI of every method on every (variant, world): ``table[variant][method]`` (W,)."""
    out: dict[str, dict[str, list[float]]] = {v: {m: [] for m in methods} for v in variants}
    for w in worlds:  # world-major: a world's runs are simulated once for all variants
        for v in variants:
            case = make_case(w, v)
            for name, stage in methods.items():
                regions = stage(case.communities, case.positions)
                out[v][name].append(adjusted_rand_score(case.labels, regions))
    return {v: {m: np.array(a) for m, a in row.items()} for v, row in out.items()}


def summary(ari: np.ndarray) -> dict[str, float]:
    return {
        "mean": float(ari.mean()),
        "median": float(np.median(ari)),
        "p10": float(np.percentile(ari, 10)),
        "share_ge_0.8": float(np.mean(ari >= 0.8)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world-seeds", type=int, nargs=2, default=(0, 199), metavar=("A", "B"))
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    ap.add_argument("--refine", type=float, default=0.0, help="refine_boundaries distance (m)")
    add_robust_options(ap)
    ap.add_argument("--compare", action="store_true", help="also the legacy robust merge")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead")
    args = ap.parse_args(argv)
    params = robust_overrides(args.param)
    worlds = range(args.world_seeds[0], args.world_seeds[1] + 1)
    methods: dict[str, Stage] = {
        "default": stages(
            refine=args.refine, share=args.share, contact=args.contact, ties=args.ties, **params
        ),
        "paper": stages("paper", refine=args.refine),
    }
    if args.compare:
        methods["legacy"] = legacy(args.refine)
    t0 = time.perf_counter()
    table = score_table(methods, worlds, args.variants)
    seconds = time.perf_counter() - t0
    doc = {
        "world_seeds": list(args.world_seeds),
        "n_worlds": len(worlds),
        "refine": args.refine,
        "share": args.share,
        "ties": args.ties,
        "contact": args.contact,
        "robust": robust_params(args.param),
        "variants": {v: {name: summary(a) for name, a in row.items()} for v, row in table.items()},
        "ari": {
            v: {name: a.round(4).tolist() for name, a in row.items()} for v, row in table.items()
        },
        "seconds": seconds,
    }
    if args.json:
        print(json.dumps(doc, indent=1))
        return 0
    print(
        f"world seeds {args.world_seeds[0]}-{args.world_seeds[1]} ({len(worlds)} worlds), "
        f"refine {args.refine} m, share {args.share}, ties {args.ties}, contact {args.contact} m"
    )
    print("robust: " + ", ".join(f"{k} = {v:.3g}" for k, v in doc["robust"].items()))
    head = " | ".join(f"{n:>26s}" for n in methods)
    print(f"{'variant':12s} | {head}")
    print(f"{'':12s} | " + " | ".join(f"{'mean  med   p10  >=.8':>26s}" for _ in methods))
    for v, row in doc["variants"].items():
        cells = " | ".join(
            f"{s['mean']:6.3f} {s['median']:5.3f} {s['p10']:5.3f} {s['share_ge_0.8']:4.2f}".rjust(
                26
            )
            for s in row.values()
        )
        print(f"{v:12s} | {cells}")
    print(f"({seconds:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
