"""Loading a real-sized map: peak memory against the bytes its arrays need, and load time.

The map is the synthetic world's (default 3000 frames, default ``MapConfig``: 300 ORB
features a frame, vocabulary K = 10, L = 5, per-region vocabularies, features kept), built
once into ``--work``; or any map file given with ``--map``. Every load runs in a fresh
Python that imports topomap, resets its peak RSS (``/proc/self/clear_refs``), loads the map
and reads the peak again: the increase over the RSS before the load is what loading cost.
Target: at most 2x the bytes of the file's arrays.

    python benchmarks/bench_mapfile.py [--frames 3000] [--work DIR] [--map FILE] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

CHILD = r"""
import resource, sys, time
import numpy, scipy.sparse
from topomap.io.mapfile import load_map


def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1])  # KiB


before = status("VmRSS:")
try:
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # the peak (VmHWM) restarts from the current RSS
    reset = True
except OSError:
    reset = False
t = time.perf_counter()
topo = load_map(sys.argv[1])
seconds = time.perf_counter() - t
peak = status("VmHWM:") if reset else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(before, peak, seconds)
"""


def array_bytes(path: Path) -> int:
    """Bytes of the arrays' data in a map file (members minus their ``.npy`` headers)."""
    total = 0
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if info.filename.endswith(".npy"):
                with zf.open(info) as f:
                    head = f.read(12)
                    n = (
                        head[8] | head[9] << 8
                        if head[6] == 1
                        else int.from_bytes(head[8:12], "little")
                    )
                    total += info.file_size - (10 if head[6] == 1 else 12) - n
    return total


def build(work: Path, frames: int) -> Path:
    from topomap.io.mapfile import save_map
    from topomap.io.sequences import read_sequence
    from topomap.mapping import build_map
    from topomap.sim import simulate

    out = work / f"world{frames}.topomap"
    if not out.is_file():
        world = work / f"world{frames}"
        if not (world / "manifest.json").is_file():
            simulate(world, frames=frames, quiet=True)
        t = time.perf_counter()
        save_map(build_map(read_sequence(world), quiet=True), out)
        print(f"built {out} in {time.perf_counter() - t:.0f} s")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "bench_mapfile")
    ap.add_argument("--map", type=Path, help="measure this map file instead of building one")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    path = args.map or build(args.work, args.frames)
    need = array_bytes(path)
    runs = []
    for _ in range(args.repeat):
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(path)], capture_output=True, text=True, check=True
        )
        before, peak, seconds = out.stdout.split()
        runs.append(((int(peak) - int(before)) * 1024, float(seconds)))
    extra = max(r[0] for r in runs)
    times = [r[1] for r in runs]
    mib = 1 << 20
    print(f"map: {path} ({path.stat().st_size / mib:.1f} MiB on disk)")
    print(f"arrays: {need / mib:.1f} MiB")
    print(
        f"peak RSS of loading: +{extra / mib:.1f} MiB = {extra / need:.2f}x the arrays' bytes "
        f"(target <= 2x; worst of {args.repeat})"
    )
    print(
        f"load time: median {statistics.median(times):.3f} s, best {min(times):.3f} s "
        f"({need / mib / min(times):.0f} MiB/s)"
    )


if __name__ == "__main__":
    main()
