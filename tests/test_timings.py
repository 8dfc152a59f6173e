"""Stage timings: StageTimer and ``topomap build --timings``."""

from __future__ import annotations

import json
import time

from topomap.cli import main
from topomap.sim import simulate
from topomap.timing import StageTimer, peak_rss_bytes


def test_stage_timer_adds_repeated_stages_and_skips_restarts():
    t = StageTimer()
    time.sleep(0.02)
    t.lap("a")
    time.sleep(0.05)
    t.restart()  # not counted
    time.sleep(0.02)
    t.lap("a")
    assert list(t.wall) == ["a"]
    assert 0.035 <= t.wall["a"] < 0.065
    assert t.cpu["a"] < t.wall["a"]  # sleeping costs no CPU


def test_build_writes_its_timings(tmp_path):
    seq = simulate(tmp_path / "w", frames=60, width=160, height=120, quiet=True)
    out, report = tmp_path / "m.topomap", tmp_path / "t.json"
    argv = ["build", str(seq), "-o", str(out), "--levels", "2", "-q", "--no-cache"]
    assert main([*argv, "--timings", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert next(iter(doc["stages"])) == "features" and "region_vocabularies" in doc["stages"]
    walls = [s["wall_s"] for s in doc["stages"].values()]
    assert all(w >= 0 for w in walls) and sum(walls) <= doc["total_wall_s"]
    assert doc["frames"] == 60 and doc["descriptors"] > 0 and doc["edges"] > 0
    assert doc["map_bytes"] == out.stat().st_size
    assert 0 < doc["peak_rss_bytes"] <= peak_rss_bytes()
    # the timings file is an output like the map: never written over an input
    assert main([*argv, "--timings", str(seq / "labels.txt")]) == 1
