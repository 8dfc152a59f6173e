"""Helpers shared by the benchmarks (imported by the scripts in this folder)."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from topomap.merge import (
    BACK_MERGE_TIES,
    ROBUST_CONTACT,
    ROBUST_DEFAULTS,
    ROBUST_SHARE,
    ROBUST_TIES,
)


def add_param_option(ap: argparse.ArgumentParser) -> None:
    """``--param NAME=VALUE`` (repeatable): override a parameter of the robust merge."""
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"override a robust parameter ({', '.join(ROBUST_DEFAULTS)}); repeatable",
    )


def robust_overrides(items: list[str]) -> dict[str, float]:
    """The ``--param`` items as ``{name: value}``; exits naming an unknown parameter."""
    params = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in ROBUST_DEFAULTS:
            raise SystemExit(f"--param {item}: unknown; known: {', '.join(ROBUST_DEFAULTS)}")
        params[key] = float(value)
    return params


def add_robust_options(ap: argparse.ArgumentParser, note: str = "") -> None:
    """``--share`` and ``--contact`` (the robust merge's defaults) and ``--param``."""
    ap.add_argument("--share", type=float, default=ROBUST_SHARE, help=f"back-merge share{note}")
    ap.add_argument("--contact", type=float, default=ROBUST_CONTACT, help=f"region split (m){note}")
    ap.add_argument(
        "--ties", default=ROBUST_TIES, choices=BACK_MERGE_TIES, help=f"back-merge ties{note}"
    )
    add_param_option(ap)


def robust_params(items: list[str]) -> dict[str, float]:
    """The robust merge's parameters: the defaults with the ``--param`` items applied."""
    return {**ROBUST_DEFAULTS, **robust_overrides(items)}


def join_sequences(parts: list[Any], source: str, *, prefix: bool = False) -> Any:
    """One Sequence of consecutive runs with poses and labels (masks and depth left out);
    ``prefix`` names frame n of run i ``t<i>_<n>`` (runs of one route reuse names)."""
    from topomap.types import Sequence

    for p in parts:
        assert p.positions is not None and p.headings is not None and p.labels is not None
    (projection,) = {p.projection for p in parts}  # runs of one camera
    return Sequence(
        names=tuple(f"t{i}_{n}" if prefix else n for i, p in enumerate(parts) for n in p.names),
        image_paths=tuple(x for p in parts for x in p.image_paths),
        timestamps=np.concatenate([p.timestamps for p in parts]),
        positions=np.concatenate([p.positions for p in parts]),
        headings=np.concatenate([p.headings for p in parts]),
        labels=tuple(x for p in parts for x in p.labels),
        source=source,
        projection=projection,
    )


def interleaved_batches(
    locs: dict[str, Any], feats: Any, rounds: int = 4
) -> tuple[dict[str, list[Any]], dict[str, float], dict[str, float]]:
    """``localize_features`` of every localizer, interleaved in ``rounds`` slices of the
    frames of ``feats`` (so that a busy machine slows all alike); results and wall / CPU
    (this thread's) ms per frame."""
    out: dict[str, list[Any]] = {k: [] for k in locs}
    wall = dict.fromkeys(locs, 0.0)
    cpu = dict.fromkeys(locs, 0.0)
    for part in np.array_split(np.arange(len(feats)), rounds):
        if len(part) == 0:
            continue
        sub = feats.subset(part)
        for name, loc in locs.items():
            c, t = time.thread_time(), time.perf_counter()
            out[name] += loc.localize_features(sub)
            wall[name] += time.perf_counter() - t
            cpu[name] += time.thread_time() - c
    n = max(1, len(feats))
    return out, {k: 1e3 * v / n for k, v in wall.items()}, {k: 1e3 * v / n for k, v in cpu.items()}


#: the synthetic world's mapping run and two later runs of the route under other light
MAP_AND_QUERY_RUNS = {
    "map": {"condition": "cloudy", "traverse": 0},
    "sunny": {"condition": "sunny", "traverse": 1},
    "night": {"condition": "night", "traverse": 1},
}


def simulated_runs(work: Any, frames: int, runs: dict[str, dict] = MAP_AND_QUERY_RUNS) -> dict:
    """``{name: Sequence}`` of the runs, simulated into ``work/<name>`` unless already there."""
    from topomap.io.sequences import read_sequence
    from topomap.sim import simulate

    seqs = {}
    for name, kw in runs.items():
        out = work / name
        if not out.exists():
            simulate(out, frames=frames, quiet=True, **kw)
        seqs[name] = read_sequence(out)
    return seqs
