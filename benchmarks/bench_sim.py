"""Benchmark of the synthetic world: world build time, rendering frames/s, writing frames/s.

Run ``python benchmarks/bench_sim.py`` (``--help`` for options). Prints one line per figure;
rendering is measured in memory (RGB + depth + mask per frame, sensor noise included), writing
with :func:`topomap.sim.simulate` (PNG encoding included). Also prints the ORB keypoint
distribution of the rendered frames (f = 300, the mapping pipeline's default).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from topomap.sim import Camera, Renderer, build_world, simulate, trajectory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames rendered per condition")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--conditions", default="cloudy,sunny,night")
    ap.add_argument("--write", type=int, default=100, help="frames written to disk (0: skip)")
    ap.add_argument("--orb", action="store_true", help="also count ORB keypoints per frame")
    args = ap.parse_args()

    t = time.perf_counter()
    build_world.cache_clear()
    world = build_world(0)
    mb = world.atlas.nbytes / 1e6
    print(f"world build: {time.perf_counter() - t:.2f} s ({mb:.0f} MB of wall texture)")
    run = trajectory(world, args.frames)
    renderer = Renderer(world, Camera(width=args.width, height=args.height))
    renderer.render(run.poses[0])  # warm-up: per-condition tables
    orb = cv2.ORB_create(nfeatures=300)
    for cond in args.conditions.split(","):
        renderer.render(run.poses[0], cond)
        t = time.perf_counter()
        views = [renderer.render(p, cond, noise_seed=i) for i, p in enumerate(run.poses)]
        dt = time.perf_counter() - t
        line = f"render {cond:7s} {args.width}x{args.height}: {len(views) / dt:6.1f} frames/s"
        if args.orb:
            grey = (cv2.cvtColor(v.rgb, cv2.COLOR_RGB2GRAY) for v in views)
            c = np.array([len(orb.detect(g, None)) for g in grey])
            line += (
                f"   ORB-300 keypoints min {c.min()}, 5th pct {np.percentile(c, 5):.0f}, "
                f"median {np.median(c):.0f}, >= 150 on {100 * np.mean(c >= 150):.1f}% of frames"
            )
        print(line)
    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            simulate(
                Path(tmp) / "seq",
                frames=args.write,
                width=args.width,
                height=args.height,
                quiet=True,
            )
            dt = time.perf_counter() - t
        print(f"simulate (render + write PNGs): {args.write / dt:6.1f} frames/s")


if __name__ == "__main__":
    main()
