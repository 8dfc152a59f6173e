"""Distributed build: one process against a local Dask cluster (``topomap build --workers N``).

One simulated ``freiburg`` traverse (cloudy, traverse 0, run seed 0) of ``--frames`` frames,
the default ``MapConfig()``, no feature cache. Per engine: the wall seconds of every stage
of ``build_map_timed`` ("features" is the extraction), of the whole build, and, for the
cluster, of starting it (``LocalCluster`` of N single-threaded worker processes, the build's
modules imported on every worker) and closing it. Then the ratios one process / cluster for
the extraction and the whole build (above 1: the cluster is faster), the CPU seconds of the
whole build summed over every process it ran in (this one and, for the cluster, each
worker: what the cluster costs in work, whatever the machine's load), and whether the two
map files are the same bytes (they must be). ``--repeats R`` alternates the two builds R times
and reports the median of each figure.

The one-process build already runs its stages in threads on every core (the default), so on
a machine with few cores the cluster can only add its overhead: the figure that matters
there is the ratio on a cluster with more cores than one machine has.

Usage (from the project root)::

    python benchmarks/bench_distributed.py [--frames 1600] [--workers 2] [--repeats 1]
        [--work /tmp/distributed] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any


def simulated(work: Path, frames: int) -> Path:
    """The folder of the benchmark's traverse, rendered on first use."""
    from topomap.sim import simulate

    folder = work / f"freiburg_{frames}"
    if not (folder / "manifest.json").is_file():
        simulate(folder, frames=frames, quiet=True, overwrite=True)
    return folder


def cpu_seconds(engine: Any) -> float:
    """CPU seconds so far of this process and of every worker process of ``engine``."""
    mine = time.process_time()
    if engine is None:
        return mine
    return mine + sum(engine.client.run(time.process_time).values())


def one_build(folder: Path, out: Path, engine: Any) -> dict[str, Any]:
    """Stage and total wall seconds of one build (no feature cache) and the CPU seconds of
    every process it ran in; the map written."""
    from topomap.io.mapfile import save_map
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map_timed

    seq = read_sequence(folder)
    cpu = cpu_seconds(engine)
    t = time.perf_counter()
    res = build_map_timed(seq, MapConfig(), cache_dir=None, quiet=True, engine=engine)
    total = time.perf_counter() - t
    cpu = cpu_seconds(engine) - cpu
    save_map(res.map, out)
    return {"stages": dict(res.timings), "build": total, "cpu": cpu, "regions": res.map.n_regions}


def run(frames: int, workers: int, repeats: int, work: Path) -> dict[str, Any]:
    from topomap.engine import dask_engine

    work.mkdir(parents=True, exist_ok=True)
    folder = simulated(work, frames)
    local: list[dict[str, Any]] = []
    cluster: list[dict[str, Any]] = []
    same = True
    for r in range(repeats):
        a, b = work / f"one_{r}.topomap", work / f"cluster_{r}.topomap"
        local.append(one_build(folder, a, None))
        t = time.perf_counter()
        with dask_engine(workers=workers) as engine:
            started = time.perf_counter() - t
            res = one_build(folder, b, engine)
            t = time.perf_counter()
        res["start"], res["close"] = started, time.perf_counter() - t
        cluster.append(res)
        same = same and a.read_bytes() == b.read_bytes()

    def med(rows: list[dict[str, Any]], key: str) -> float:
        return statistics.median(row["stages"].get(key, row.get(key)) for row in rows)

    stages = list(local[0]["stages"])
    out: dict[str, Any] = {
        "frames": frames,
        "workers": workers,
        "repeats": repeats,
        "same_bytes": same,
        "one_process": {k: med(local, k) for k in [*stages, "build", "cpu"]},
        "cluster": {k: med(cluster, k) for k in [*stages, "build", "cpu", "start", "close"]},
    }
    one, many = out["one_process"], out["cluster"]
    out["ratio_extraction"] = one["features"] / many["features"]
    out["ratio_build"] = one["build"] / many["build"]
    out["ratio_build_with_start"] = one["build"] / (many["build"] + many["start"] + many["close"])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1600)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--work", type=Path, default=Path("/tmp/distributed"))
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    res = run(args.frames, args.workers, args.repeats, args.work)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    one, many = res["one_process"], res["cluster"]
    print(
        f"{res['frames']} frames, one process vs --workers {res['workers']} "
        f"(median of {res['repeats']}); wall seconds"
    )
    print(f"{'stage':22s} {'one process':>12s} {'cluster':>10s} {'ratio':>7s}")
    for k in one:
        label = "build, CPU s (all)" if k == "cpu" else k
        print(f"{label:22s} {one[k]:12.2f} {many[k]:10.2f} {one[k] / max(many[k], 1e-9):7.2f}")
    print(f"{'cluster start, close':22s} {'':12s} {many['start']:10.2f} {many['close']:>7.2f}")
    print(
        f"extraction ratio {res['ratio_extraction']:.2f}, whole build {res['ratio_build']:.2f} "
        f"({res['ratio_build_with_start']:.2f} with the cluster's start and close); "
        f"same map bytes: {'yes' if res['same_bytes'] else 'NO'}"
    )
    return 0 if res["same_bytes"] else 1


if __name__ == "__main__":
    sys.exit(main())
