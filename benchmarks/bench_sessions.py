"""Multi-session maps: a map extended by a later traverse against a batch build of both.

For each building (the embedded ``freiburg`` one and random buildings by world seed):

1. **Extend vs batch**: the map of traverse 0 (cloudy) is extended with traverse 1 (sunny),
   whose odometry is first moved into a frame of its own (rotated by 0.6 rad and shifted by
   (4, -2.5) m: a robot's odometry starts wherever it is switched on). Reported: ARI and mean
   mis-clustered % over both sessions' frames, beside a batch build of the two sequences
   together (their odometry in the simulator's common frame, which the batch build needs);
   the seconds of each with the features given (the extraction both need is reported on its
   own), and their ratio.
2. **Alignment**: where the extended map puts the new session's frames against where the
   inverse of the applied transform puts them (RMS over the frames); with perfect odometry
   (``NO_ODOMETRY_NOISE``) on ``freiburg`` this is the estimator's own error; with the
   simulator's drifting odometry also the RMS of the aligned poses against the true ones,
   beside the same for the unmoved odometry (the drift floor).
3. **New room**: the map of a traverse 0 that never enters one room (``--skip``; on
   ``freiburg`` the kitchen KT; on a random building the room chosen by its world seed) is
   extended with traverse 1, which enters it: the share of that room's frames in new regions,
   the share of other places' new frames put in new regions (leak), whether the region graph
   links a new region to a corridor region, and that the map's own frames kept their regions.

Usage (from the project root)::

    python benchmarks/bench_sessions.py [--frames 1600] [--random 1000 1001 1002 1003 1004]
        [--work /tmp/sessions] [--json]

Random world seeds below 1000 are the training set; 1000 and above are held out. The
``ExtendConfig`` defaults were chosen on ``freiburg`` (world seed 0) only.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
from benchcommon import join_sequences

from topomap.evaluation import clustering_report
from topomap.features import FeatureConfig, concatenate, extract_features
from topomap.io.sequences import read_sequence
from topomap.mapping import MapConfig, build_map_timed
from topomap.sessions import Alignment, extend_map
from topomap.sim import NO_ODOMETRY_NOISE, simulate
from topomap.types import FeatureSet, Sequence

MOVE = Alignment(0.6, (4.0, -2.5))


def _inverse(a: Alignment) -> Alignment:
    t = -Alignment(-a.theta, (0.0, 0.0)).apply_xy(np.array([a.translation]))[0]
    return Alignment(-a.theta, (float(t[0]), float(t[1])))


def sim(work: Path, name: str, frames: int, **kw: object) -> Sequence:
    out = work / name
    if not (out / "manifest.json").is_file():
        simulate(out, frames=frames, overwrite=True, quiet=True, **kw)  # type: ignore[arg-type]
    return read_sequence(out)


def features(seq: Sequence, cache: Path) -> tuple[FeatureSet, float]:
    t = time.perf_counter()
    f = extract_features(seq, FeatureConfig(), cache_dir=cache, quiet=True)
    return f, time.perf_counter() - t


def moved(seq: Sequence) -> Sequence:
    assert seq.positions is not None
    pos, hd = MOVE.apply(seq.positions, seq.headings)
    return replace(seq, positions=pos, headings=hd)


def gt_xy(seq: Sequence) -> np.ndarray:
    rows = np.genfromtxt(Path(seq.source) / "gt_poses.csv", delimiter=",", names=True)
    return np.c_[rows["x"], rows["y"]]


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def extend_vs_batch(first: Sequence, second: Sequence, cache: Path) -> dict:
    f1, t_f1 = features(first, cache)
    f2, t_f2 = features(second, cache)
    topo = build_map_timed(first, MapConfig(), features=f1, quiet=True).map
    new = moved(second)
    t = time.perf_counter()
    res = extend_map(topo, new, features=f2, quiet=True)
    t_extend = time.perf_counter() - t
    both = join_sequences([first, second], "both")
    t = time.perf_counter()
    batch = build_map_timed(both, MapConfig(), features=concatenate([f1, f2]), quiet=True).map
    t_batch = time.perf_counter() - t
    bow = build_map_timed(
        both, MapConfig(community_signature=""), features=concatenate([f1, f2]), quiet=True
    ).map
    labels = list(both.labels or ())
    r_ext, r_batch = (
        clustering_report(res.map.regions, labels),
        clustering_report(batch.regions, labels),
    )
    r_bow = clustering_report(bow.regions, labels)
    r_map = clustering_report(topo.regions, list(first.labels or ()))
    assert new.positions is not None and second.positions is not None
    est = np.asarray(res.map.positions)[len(topo) :, :2]  # where the extended map put them
    return {
        "map_ari": r_map.ari,
        "extend_ari": r_ext.ari,
        "extend_mis": r_ext.mean_misclustered_pct,
        "extend_regions": r_ext.n_regions,
        "batch_ari": r_batch.ari,
        "batch_mis": r_batch.mean_misclustered_pct,
        "batch_regions": r_batch.n_regions,
        "batch_bow_ari": r_bow.ari,
        "extend_s": t_extend,
        "batch_s": t_batch,
        "ratio": t_extend / t_batch,
        "features_s": t_f1 + t_f2,
        "align_err_m": rms(est, _inverse(MOVE).apply_xy(new.positions[:, :2])),
        "aligned_vs_true_m": rms(est, gt_xy(second)),
        "drift_floor_m": rms(second.positions[:, :2], gt_xy(second)),
        "new_regions": len(res.new_regions),
    }


def new_room(without: Sequence, full: Sequence, room: str, cache: Path) -> dict:
    f1, _ = features(without, cache)
    f2, _ = features(full, cache)
    topo = build_map_timed(without, MapConfig(), features=f1, quiet=True).map
    res = extend_map(topo, moved(full), features=f2, quiet=True)
    new = np.asarray(res.map.regions[len(topo) :])
    labels = np.asarray(full.labels)
    in_room = labels == room
    is_new = np.isin(new, res.new_regions)
    corridor = {
        int(r)
        for r, lab in zip(topo.regions, without.labels or (), strict=True)
        if lab.startswith("CR")
    }
    edges = {(int(a), int(b)) for a, b, _ in res.map.transitions}
    linked = any((min(r, c), max(r, c)) in edges for r in res.new_regions for c in corridor)
    kept = bool(np.array_equal(res.map.regions[: len(topo)], topo.regions))
    return {
        "room": room,
        "room_frames": int(in_room.sum()),
        "room_in_new": float(is_new[in_room].mean()) if in_room.any() else float("nan"),
        "leak": float(is_new[~in_room].mean()),
        "new_regions": len(res.new_regions),
        "linked_to_corridor": linked,
        "map_frames_kept": kept,
        "where_room_went": Counter(new[in_room].tolist()).most_common(3),
    }


def skip_room(world_seed: int) -> str:
    """A room of the random building entered from a corridor, with no room behind it."""
    from topomap.sim.buildings import random_plan

    plan = random_plan(world_seed)
    corridors = {r.label for r in plan.rooms if r.kind == "corridor"}
    rooms = []
    for r in plan.rooms:
        if r.label in corridors:
            continue
        doors = [d for d in plan.doors if r.label in d.rooms]
        if len(doors) == 1 and (set(doors[0].rooms) - {r.label}) <= corridors:
            rooms.append(r.label)
    return sorted(rooms)[world_seed % len(rooms)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--random", type=int, nargs="*", default=[], metavar="WORLD_SEED")
    ap.add_argument("--work", type=Path, default=Path("/tmp/sessions"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "fcache"
    n = args.frames
    rows: list[dict] = []

    # freiburg
    a = sim(work, f"fr_cloudy_t0_f{n}", n)
    b = sim(work, f"fr_sunny_t1_f{n}", n, condition="sunny", traverse=1)
    row = {"building": "freiburg", **extend_vs_batch(a, b, cache)}
    ap_ = sim(work, f"fr_cloudy_t0_perfect_f{n}", n, odometry=NO_ODOMETRY_NOISE)
    bp = sim(work, f"fr_sunny_t1_perfect_f{n}", n, condition="sunny", traverse=1,
             odometry=NO_ODOMETRY_NOISE)  # fmt: skip
    perfect = extend_vs_batch(ap_, bp, cache)
    row["align_err_perfect_m"] = perfect["align_err_m"]
    skip = sim(work, f"fr_cloudy_t0_skipKT_f{n}", n, skip=("KT",))
    full = sim(work, f"fr_cloudy_t1_f{n}", n, traverse=1)
    row["new_room"] = new_room(skip, full, "KT", cache)
    rows.append(row)

    for ws in args.random:
        kw = {"building": "random", "world_seed": ws}
        a = sim(work, f"w{ws}_cloudy_t0_f{n}", n, **kw)
        b = sim(work, f"w{ws}_sunny_t1_f{n}", n, condition="sunny", traverse=1, **kw)
        row = {"building": f"random {ws}", **extend_vs_batch(a, b, cache)}
        room = skip_room(ws)
        skip = sim(work, f"w{ws}_cloudy_t0_skip{room}_f{n}", n, skip=(room,), **kw)
        full = sim(work, f"w{ws}_cloudy_t1_f{n}", n, traverse=1, **kw)
        row["new_room"] = new_room(skip, full, room, cache)
        rows.append(row)

    if args.json:
        print(json.dumps(rows, indent=1, default=str))
        return
    print(f"{'building':<12} {'map':>5} {'extend':>7} {'batch':>6} {'bow':>6} {'mis%':>5} "
          f"{'ext s':>6} {'batch s':>7} {'ratio':>5} {'align':>6} {'vs true':>7} {'floor':>6} "
          f"{'room':>5} {'in new':>6} {'leak':>5} {'link':>4}")  # fmt: skip
    for r in rows:
        nr = r["new_room"]
        print(f"{r['building']:<12} {r['map_ari']:5.3f} {r['extend_ari']:7.3f} "
              f"{r['batch_ari']:6.3f} {r['batch_bow_ari']:6.3f} {r['extend_mis']:5.1f} "
              f"{r['extend_s']:6.2f} {r['batch_s']:7.2f} {r['ratio']:5.2f} "
              f"{r['align_err_m']:6.3f} {r['aligned_vs_true_m']:7.3f} {r['drift_floor_m']:6.3f} "
              f"{nr['room']:>5} {nr['room_in_new']:6.2f} {nr['leak']:5.3f} "
              f"{'yes' if nr['linked_to_corridor'] else 'no':>4}")  # fmt: skip
    fr = rows[0]
    print(f"freiburg, perfect odometry: alignment error {fr['align_err_perfect_m']:.3f} m RMS")
    if len(rows) > 1:
        rnd = rows[1:]
        for key in ("extend_ari", "batch_ari", "ratio", "align_err_m"):
            print(f"random buildings, median {key}: {np.median([r[key] for r in rnd]):.3f}")
        print(
            "random buildings, median share of the new room in new regions: "
            f"{np.median([r['new_room']['room_in_new'] for r in rnd]):.2f}"
        )


if __name__ == "__main__":
    main()
