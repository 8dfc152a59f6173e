"""Mapping on the synthetic world, per place (METHODS.md §9): default and ablations.

Builds the map of each world with the default configuration, the paper preset, and the default
with each of topomap's additions switched off (temporal context, boundary refinement, loop
links of the robust merge), for a few Louvain seeds, and scores the regions against the
world's place labels: per-place mis-clustered % (Balaska Table 2), mean and max, ARI, NMI and
the number of regions. Features are cached, so a second run takes seconds per build.

Usage (from the project root)::

    python benchmarks/bench_synthetic_map.py [WORLD ...] [--seeds 0 1 2 3]
        [--backend NAME] [--cache /tmp/fcache] [--variants default "no context" ...]

``WORLD`` defaults to /tmp/wf when it exists, else a world rendered with
``topomap.sim.simulate`` into a temporary folder (default parameters: 1600 frames, cloudy,
traverse 0). Other traverses and conditions: ``topomap simulate DIR --traverse 1`` or
``--condition sunny``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from topomap.evaluation import clustering_report
from topomap.features import extract_features
from topomap.io.sequences import read_sequence
from topomap.mapping import PRESETS, MapConfig, build_map_timed
from topomap.merge import ROBUST_DEFAULTS


def _world(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    default = Path("/tmp/wf")
    if (default / "labels.txt").exists():
        return default
    from topomap.sim import simulate

    return Path(simulate(Path(tempfile.mkdtemp()) / "w", quiet=True))


# variants that switch off one link of the robust merge (its defaults, not MapConfig fields)
_ROBUST_OFF = {
    "no loop link": {"centroid_fraction": 0.0},
    "no excursion": {"excursion_fraction": 0.0},
}


def _variants(backend: str | None) -> dict[str, MapConfig]:
    """The variants; ``backend`` None keeps each configuration's own community backend."""
    own = {} if backend is None else {"backend": backend}
    base = replace(MapConfig(region_vocabulary_alpha=0.0), **own)
    return {
        "default": base,
        "no context": replace(base, context=0),
        "no boundary": replace(base, boundary=0.0),
        "no loop link": base,  # with _ROBUST_OFF
        "no excursion": base,
        "paper preset": replace(PRESETS["paper"], region_vocabulary_alpha=0.0, **own),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("worlds", nargs="*", help="rendered world folders (default /tmp/wf)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--backend", help="community backend (default: each variant's own)")
    ap.add_argument("--cache", default="/tmp/fcache", help="feature cache folder")
    ap.add_argument(
        "--variants", nargs="+", help="only these variants (default: all), e.g. default"
    )
    args = ap.parse_args(argv)
    variants = _variants(args.backend)
    unknown = set(args.variants or []) - set(variants)
    if unknown:
        ap.error(f"unknown variants {sorted(unknown)}; choose from {sorted(variants)}")

    import topomap.merge as merge_module

    t0 = time.perf_counter()
    for world in args.worlds or [None]:
        path = _world(world)
        seq = read_sequence(path)
        if seq.labels is None or seq.positions is None:
            raise SystemExit(f"{path}: the world needs labels and poses")
        fcfg = MapConfig().for_sequence(seq).feature_config
        feats = extract_features(seq, fcfg, cache_dir=Path(args.cache), quiet=True)
        places = sorted(set(seq.labels))
        backend = args.backend or variants["default"].backend
        print(f"\n{path}: {len(seq)} frames, places {places}; backend {backend}")
        print(
            f"{'variant':<14}{'seed':>5}{'reg':>5}{'ARI':>7}{'NMI':>7}{'mean%':>7}{'max%':>6} | "
            + " ".join(f"{p:>5s}" for p in places)
        )
        for name, config in variants.items():
            if args.variants and name not in args.variants:
                continue
            aris = []
            for seed in args.seeds:
                saved = dict(ROBUST_DEFAULTS)
                merge_module.ROBUST_DEFAULTS.update(_ROBUST_OFF.get(name, {}))
                try:
                    m = build_map_timed(
                        seq, replace(config, seed=seed), features=feats, quiet=True
                    ).map
                finally:
                    merge_module.ROBUST_DEFAULTS.update(saved)
                r = clustering_report(m.regions, seq.labels)
                mis = {row.place: row.misclustered_pct for row in r.places}
                aris.append(r.ari)
                print(
                    f"{name:<14}{seed:>5}{r.n_regions:>5}{r.ari:>7.3f}{r.nmi:>7.3f}"
                    f"{r.mean_misclustered_pct:>7.1f}{r.max_misclustered_pct:>6.1f} | "
                    + " ".join(f"{mis[p]:>5.1f}" for p in places)
                )
            print(f"{'':<14}mean ARI {np.mean(aris):.3f}, min {np.min(aris):.3f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
