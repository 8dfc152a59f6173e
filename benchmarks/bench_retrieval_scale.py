"""Place retrieval at scale: 1000 queries against databases of 10^4 and 10^5 frames (thumbnail).

The database is ``N`` frames of the simulated ``freiburg`` building: traverses 0, 1, 2, ...
of its route (cloudy, run seed 0, ``--traverse-frames`` frames each, about 16 Hz at 5000),
joined until there are ``N`` frames. The queries are another run (run seed 1, traverse
``--query-traverse``) under another light (``--query-condition``, sunny by default),
``--queries`` frames spread over the whole route. Frames are rendered in memory
(:class:`topomap.sim.Renderer`, ``--width`` x ``--height``, sensor noise included) and turned
into thumbnail rows one frame at a time (:func:`topomap.signatures.thumbnail.thumbnail`, what
``ThumbnailSignature.transform`` does per image, after the RGB -> BGR swap a PNG round trip
would make), straight into one preallocated ``(N, 2048)`` float32 array: 10^5 frames are
never written as images (about 15 GB of PNGs with masks and depth) nor held in memory.

The search is :func:`topomap.retrieval.search`, the blocked top-k of ``topomap retrieve``:
``--block`` queries at a time against the whole database (the SAD kernel of the thumbnail
signature, then the partition top-k), so its memory is the database rows, a uint8 copy of
them and one ``(block, N)`` similarity block (whose top-k is checked against a full stable
sort for the first block). Each size runs in a fresh process. Reported:
wall and CPU seconds of rendering, of the thumbnail transform (database and queries) and of
the search, ms per query, peak RSS of the whole process and of the search alone (the kernel's
high-water mark reset before it), and Recall@1 within d metres of the true poses (a query's
top match closer than d; the distance of the nearest database frame is reported too).
``--faiss`` also times faiss's exact L1 flat index on the same rows (the thumbnail's metric,
in float32 without the SAD kernel's rounding to 256 levels), how often its top match is ours
and its Recall@1 within d.

Usage (from the project root)::

    python benchmarks/bench_retrieval_scale.py [--sizes 10000 100000] [--queries 1000]
        [--faiss] [--json-out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np


def _status(key: str) -> int:
    """A ``/proc/self/status`` figure in bytes (VmRSS, VmHWM; 0 where unavailable)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux); whether it could."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


class Clock:
    """Wall and CPU seconds summed over many short intervals."""

    def __init__(self) -> None:
        self.wall = 0.0
        self.cpu = 0.0

    def __enter__(self) -> Clock:
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall += time.perf_counter() - self._w
        self.cpu += time.process_time() - self._c

    def as_dict(self) -> dict[str, float]:
        return {"wall_s": round(self.wall, 3), "cpu_s": round(self.cpu, 3)}


def encode_run(
    renderer: Any,
    poses: np.ndarray,
    condition: str,
    noise: tuple[int, int],
    out: np.ndarray,
    render: Clock,
    transform: Clock,
    *,
    quiet: bool,
    desc: str,
) -> None:
    """Render the frames at ``poses`` and write their thumbnail rows into ``out``."""
    from topomap.progress import progress
    from topomap.signatures.thumbnail import thumbnail

    for i in progress(range(len(poses)), desc=desc, total=len(poses), quiet=quiet):
        with render:
            view = renderer.render(poses[i], condition, noise_seed=(*noise, i))
            bgr = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR)  # as read back from a PNG
        with transform:
            out[i] = thumbnail(bgr, 64, 32, 8)


def one_size(args: argparse.Namespace, n: int) -> dict[str, Any]:
    """Everything for a database of ``n`` frames (run in a process of its own)."""
    from topomap.evaluation.retrieval import evaluate_retrieval
    from topomap.retrieval import Matches, search
    from topomap.signatures import create_signature
    from topomap.sim import Camera, Renderer, build_world, trajectory

    world = build_world(0)
    renderer = Renderer(world, Camera(width=args.width, height=args.height))
    render, transform = Clock(), Clock()
    db = np.empty((n, 2048), np.float32)
    db_xy = np.empty((n, 2))
    done, traverse = 0, 0
    while done < n:
        run = trajectory(world, args.traverse_frames, seed=0, traverse=traverse)
        take = min(len(run), n - done)
        encode_run(
            renderer,
            run.poses[:take],
            "cloudy",
            (0, traverse),
            db[done : done + take],
            render,
            transform,
            quiet=args.quiet,
            desc=f"database traverse {traverse}",
        )
        db_xy[done : done + take] = run.poses[:take, :2]
        done += take
        traverse += 1
    db_render, db_transform = render.as_dict(), transform.as_dict()

    qrun = trajectory(world, args.queries, seed=1, traverse=args.query_traverse)
    q = np.empty((len(qrun), 2048), np.float32)
    q_render, q_transform = Clock(), Clock()
    encode_run(
        renderer,
        qrun.poses,
        args.query_condition,
        (1, args.query_traverse),
        q,
        q_render,
        q_transform,
        quiet=args.quiet,
        desc="queries",
    )
    del renderer, world

    sig = create_signature("thumbnail")
    rss_before = _status("VmRSS")
    reset = _reset_peak()
    clock = Clock()
    with clock:
        idx, scores = search(sig, q, db, args.k, block=args.block, quiet=args.quiet)
    search_peak = _status("VmHWM") if reset else 0
    # the partition top-k against a full stable sort of the first block's similarities
    first = min(args.block, len(q))
    full = np.argsort(-sig.similarity(q[:first], db), axis=1, kind="stable")[:, : args.k]
    same_as_sort = bool(np.array_equal(full, idx[:first]))
    del full

    # the query -> retrieved and query -> nearest database frame distances, in blocks
    qpos = np.c_[qrun.poses[:, :2], np.zeros(len(q))]
    dpos = np.c_[db_xy, np.zeros(n)]
    dist = np.linalg.norm(qpos[:, None, :] - dpos[idx], axis=2)
    nearest = np.empty(len(q))
    step = max(1, (1 << 22) // n)
    for s in range(0, len(q), step):
        d = np.linalg.norm(qpos[s : s + step, None, :2] - dpos[None, :, :2], axis=2)
        nearest[s : s + step] = d.min(axis=1)
    names = np.asarray([f"{i}" for i in range(n)])
    m = Matches(
        tuple(f"q{i}" for i in range(len(q))),
        idx,
        scores.astype(np.float32),
        names[idx],
        n_db=n,
        distances=dist,
        nearest_distances=nearest,
        signature="thumbnail",
    )
    rep = evaluate_retrieval(m, radius=float(args.within[0]), within=args.within)
    out: dict[str, Any] = {
        "frames": n,
        "queries": len(q),
        "database_traverses": traverse,
        "image": f"{args.width}x{args.height}",
        "render_db": db_render,
        "transform_db": db_transform,
        "transform_db_ms_per_frame": round(1000 * db_transform["wall_s"] / n, 4),
        "render_queries": q_render.as_dict(),
        "transform_queries": q_transform.as_dict(),
        "search": clock.as_dict(),
        "search_ms_per_query": round(1000 * clock.wall / len(q), 3),
        "search_cpu_ms_per_query": round(1000 * clock.cpu / len(q), 3),
        "top_k_same_as_full_sort": same_as_sort,
        "database_rows_mib": round(db.nbytes / 2**20, 1),
        "rss_before_search_mib": round(rss_before / 2**20, 1),
        "search_peak_rss_mib": round(search_peak / 2**20, 1) if reset else None,
        "recall_at_1_within_m": {f"{d:g}": round(v, 4) for d, v in rep.ar1_within.items()},
        "recall_at_k": {str(k): round(v, 4) for k, v in rep.recall_at.items()},
        "nearest_db_frame_m": {
            "median": round(float(np.median(nearest)), 3),
            "max": round(float(nearest.max()), 3),
        },
    }
    # before faiss, whose flat index holds a copy of the rows
    out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    if args.faiss:
        import faiss

        index = faiss.IndexFlat(db.shape[1], faiss.METRIC_L1)
        index.add(db)
        fclock = Clock()
        with fclock:
            _, fidx = index.search(q, args.k)
        fdist = np.linalg.norm(qpos[:, :2] - dpos[fidx[:, 0], :2], axis=1)
        out["faiss_l1"] = {
            **fclock.as_dict(),
            "ms_per_query": round(1000 * fclock.wall / len(q), 3),
            "top1_same_as_search": round(float(np.mean(fidx[:, 0] == idx[:, 0])), 4),
            "recall_at_1_within_m": {
                f"{d:g}": round(float(np.mean(fdist < d)), 4) for d in args.within
            },
        }
        del index
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--traverse-frames", type=int, default=5000, help="frames per database run")
    ap.add_argument("--query-traverse", type=int, default=50)
    ap.add_argument("--query-condition", default="sunny", choices=["cloudy", "sunny", "night"])
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("-k", type=int, default=10)
    ap.add_argument("--block", type=int, default=512, help="queries per similarity block")
    ap.add_argument("--within", type=float, nargs="+", default=[1.0, 2.0, 5.0])
    ap.add_argument("--faiss", action="store_true", help="also time faiss's exact L1 index")
    ap.add_argument("--json-out", type=Path)
    ap.add_argument("-q", "--quiet", action="store_true")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(one_size(args, args.child)))
        return 0
    rows = []
    for n in args.sizes:
        argv_child = [a for a in (argv if argv is not None else sys.argv[1:])]
        cmd = [sys.executable, __file__, *argv_child, "--child", str(n)]
        done = subprocess.run(cmd, stdout=subprocess.PIPE, env=os.environ.copy(), check=True)
        row = json.loads(done.stdout.decode().strip().splitlines()[-1])
        rows.append(row)
        print(json.dumps(row, indent=1), flush=True)
    if args.json_out is not None:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(rows, indent=1) + "\n")
    print(f"{'frames':>8} {'transform s':>12} {'search s (cpu)':>15} {'ms/query':>9} "
          f"{'peak MiB':>9} {'search peak':>11}  recall@1 within")  # fmt: skip
    for r in rows:
        rec = ", ".join(f"{d} m {v:.3f}" for d, v in r["recall_at_1_within_m"].items())
        print(
            f"{r['frames']:8d} {r['transform_db']['wall_s']:12.1f} "
            f"{r['search']['wall_s']:7.1f} ({r['search']['cpu_s']:5.1f}) "
            f"{r['search_ms_per_query']:9.2f} {r['peak_rss_mib']:9.0f} "
            f"{r['search_peak_rss_mib'] or 0:11.0f}  {rec}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
