"""The ``topomap`` command line: a thin layer over the library.

Every foreseeable failure is one line on stderr naming the file and the problem, exit status
1: topomap's own errors (:class:`~topomap.errors.TopomapError`), and what the system or a
library raises on bad input (``OSError``, OpenCV errors, undecodable text, input nested too
deeply, out of memory, numbers out of range). Anything else is a bug: one line asking to
report it, exit status 1, and the traceback with ``--debug``. Warnings
(:class:`~topomap.errors.TopomapWarning`) are one line each. Before any work, a command
refuses outputs that would overwrite one of its inputs (:func:`topomap.io.outputs.check_outputs`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from topomap.errors import InputError, TopomapError, TopomapWarning, UsageError

_CONFIG_HELP = {
    "detector": "local features: orb (binary) or sift (float)",
    "n_features": "f, strongest keypoints kept per image (paper: 300)",
    "projection": "the images' projection: auto (the sequence's camera: equirect for the "
    "panoramas of topomap simulate --camera equirect), perspective, or equirect (360-degree "
    "panoramas: the seam wrapped, no keypoints in the top and bottom eighth of the rows)",
    "branching": "vocabulary tree branches K (paper: 10)",
    "levels": "vocabulary tree levels L (paper: 5)",
    "vocabulary_descriptors": "descriptors sampled to train the vocabulary",
    "vocabulary_node_sample": "vocabulary tree nodes with more rows fit their centres on a "
    "sample of this many (0: all rows, as DBoW2)",
    "graph": "community graph: knn (sparse) or dense (complete, paper parity)",
    "graph_search": "how the knn graph finds neighbours: auto (exact below 4000 frames, "
    "approximate from there when the community signature has a distance), exact (every pair "
    "scored), approximate (HNSW candidates, scored exactly)",
    "knn": "neighbours per frame in knn mode",
    "knn_path": "metres of odometry path the knn neighbours span at least: k = max(knn, "
    "ceil(knn_path / mean frame spacing)), for runs at higher frame rates (0 = off)",
    "context": "temporal context: sum each frame's signature over this many frames either side "
    "before the similarity (0 = paper)",
    "boundary": "metres of path around each community switch whose frames take the community "
    "of the nearest settled frame by odometry (0 = paper)",
    "lead": "metres of path by which each community switch is first moved later: a forward "
    "camera sees the next place before the robot crosses into it (0 = paper; panoramas: none)",
    "backend": "community backend: leiden, igraph, python-louvain, networkx, dense",
    "resolution": "Louvain resolution gamma",
    "temporal_tolerance": "interruptions of at most this many frames do not split a community",
    "merge": "odometry merge: robust, paper, distance, none (no poses)",
    "threshold": "inconsistency coefficient threshold r (paper: 0.78)",
    "linkage": "agglomerative linkage of the paper/distance merges",
    "merge_distance": "distance cut in metres for --merge distance",
    "back_merge_share": "back-merge joins a community and a merge group only where they share "
    "at least this fraction of either (0 = the paper's plain union)",
    "back_merge_ties": "overlap: a merge group ties to its largest community, and to others "
    "holding back_merge_share of it where the sides it bridges lie along each other; any: to "
    "every community holding back_merge_share of it; largest: to its largest only",
    "region_vocabulary_alpha": "alpha of the per-region vocabularies k = alpha*N (0: none)",
    "keep_features": "store map features (feature-voting localization needs them)",
    "signature": "node descriptor: tfidf-bow or any registered signature",
    "community_signature": "descriptor whose similarity graph Louvain partitions: "
    "colour-histogram or any registered signature; '' = the node descriptor (paper)",
    "consensus": "Louvain runs per round of consensus clustering (1 = a single run, paper)",
    "region_contact": "metres: split regions into parts that never come this close "
    "(0 = no split, paper)",
    "seed": "seed of every random choice",
}


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` of every command: each option's default, and the example epilog as written.

    Examples
    --------
    >>> p = argparse.ArgumentParser(formatter_class=HelpFormatter)
    >>> _ = p.add_argument("-k", type=int, default=10, help="matches kept")
    >>> "matches kept (default: 10)" in p.format_help()
    True
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (
            "default" in text
            or not action.option_strings
            or action.default is None
            or action.default is False
            or action.default is argparse.SUPPRESS
        ):
            return action.help
        return text + " (default: %(default)s)"


class DeprecatedAlias(argparse.Action):
    """An old spelling of an option: does what the new one does, with a note on stderr.

    Examples
    --------
    >>> p = argparse.ArgumentParser(prog="topomap build")
    >>> _ = p.add_argument("--labels")
    >>> deprecated_alias(p, "--labels-file", "--labels", dest="labels")
    >>> p.parse_args(["--labels-file", "l.txt"]).labels  # and a note on stderr
    'l.txt'
    >>> p.parse_args([]).labels is None
    True
    """

    def __init__(self, option_strings, dest, *, use: str, note: str = "", **kwargs) -> None:
        self.use, self.note = use, note
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        note = self.note or f"use {self.use}"
        print(f"{parser.prog}: warning: {option_string} is deprecated: {note}", file=sys.stderr)
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)


def deprecated_alias(
    parser: argparse.ArgumentParser, old: str, new: str, *, switch: bool = False, **kwargs
) -> None:
    """Accept option ``old`` as a hidden, deprecated spelling of ``new`` (same ``dest``).

    ``switch``: the old option takes no value (it stores True). Other keyword arguments go to
    ``add_argument`` (``dest``, ``type``, ``note``: the hint on stderr).
    """
    if switch:
        kwargs.update(nargs=0, const=True)
    parser.add_argument(
        old, action=DeprecatedAlias, use=new, default=argparse.SUPPRESS, help=argparse.SUPPRESS,
        **kwargs,
    )  # fmt: skip


def _add_config_options(p: argparse.ArgumentParser) -> None:
    """One option per :class:`~topomap.mapping.MapConfig` field, its default the field's."""
    from topomap.mapping import (
        GRAPH_SEARCHES,
        MAP_PROJECTIONS,
        MERGE_METHODS,
        PRESETS,
        MapConfig,
    )
    from topomap.merge import BACK_MERGE_TIES, LINKAGES

    # enumerated options (registries' names are checked when used: their error lists them)
    choices = {
        "graph": ("knn", "dense"),
        "graph_search": GRAPH_SEARCHES,
        "merge": MERGE_METHODS,
        "linkage": LINKAGES,
        "back_merge_ties": BACK_MERGE_TIES,
        "projection": MAP_PROJECTIONS,
    }

    p.add_argument(
        "--preset", choices=sorted(PRESETS), default="default", help="start from a named preset"
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="build options from a .toml or .json file (as --print-config writes); the "
        "options given on the command line override it",
    )
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print every build option's value (the preset, then --config, then the options "
        "given) and exit",
    )
    p.add_argument(
        "--print-format",
        choices=("toml", "json"),
        default="toml",
        help="the format of --print-config",
    )
    for f in fields(MapConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        value = "''" if default == "" else default
        shown = f"{_CONFIG_HELP.get(f.name, f.name)} (default: {value})".replace("%", "%%")
        if f.name == "signature_params":
            p.add_argument(
                "--signature-param",
                action="append",
                metavar="KEY=VALUE",
                help="parameter of --signature (repeatable)",
            )
        elif isinstance(default, bool):
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=shown)
        elif f.name in choices:
            p.add_argument(flag, choices=choices[f.name], default=None, help=shown)
        else:
            p.add_argument(
                flag, type=type(default), default=None, metavar=f.name.upper(), help=shown
            )


def _config_from_args(args: argparse.Namespace):
    """The preset, then the ``--config`` file's fields, then the options given."""
    from topomap.io.configfile import read_config
    from topomap.mapping import PRESETS, MapConfig, with_overrides

    config = PRESETS[args.preset]
    if getattr(args, "config", None) is not None:
        config = read_config(args.config, config)
    overrides = {f.name: getattr(args, f.name, None) for f in fields(MapConfig)}
    if args.signature_param:
        overrides["signature_params"] = tuple(sorted(_params(args.signature_param).items()))
    return with_overrides(config, **overrides)


def read_sequence_from(
    path: Path, args: argparse.Namespace, *, poses: Path | None = None, fmt: str | None = None
):
    """Read the sequence ``path`` with the reader options of ``args`` (:func:`add_reader_options`).

    ``poses`` and ``fmt`` default to ``args.poses`` and ``args.format``; options that a
    command lacks take their defaults.

    Examples
    --------
    >>> import tempfile, cv2, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = cv2.imwrite(str(d / "t1_x0_y0_a0.png"), np.zeros((4, 4), np.uint8))
    >>> len(read_sequence_from(d, argparse.Namespace()))
    1
    """
    from topomap.io.sequences import read_sequence

    return read_sequence(
        path,
        fmt=fmt or getattr(args, "format", "auto"),
        poses=poses if poses is not None else getattr(args, "poses", None),
        labels=getattr(args, "labels", None),
        image_topic=getattr(args, "image_topic", None),
        pose_topic=getattr(args, "pose_topic", None),
        pose_frame=getattr(args, "pose_frame", None),
        base_frame=getattr(args, "base_frame", None),
        pose_format=getattr(args, "pose_format", "auto"),
        max_time_diff=getattr(args, "max_time_diff", 0.02),
        time_offset=getattr(args, "time_offset", 0.0),
        unmatched=getattr(args, "unmatched", "error"),
    )


def _sequence_formats() -> list[str]:
    from topomap.io.sequences import READERS

    return ["auto", *READERS.names()]


def add_reader_options(sp: argparse.ArgumentParser) -> None:
    """The options of how a sequence is read: pose format, time association, ROS bag topics.

    Examples
    --------
    >>> p = argparse.ArgumentParser()
    >>> add_reader_options(p)
    >>> p.parse_args(["--time-offset", "-0.5"]).time_offset
    -0.5
    """
    from topomap.io.sequences import POSE_FORMATS

    sp.add_argument(
        "--pose-format",
        choices=POSE_FORMATS,
        default="auto",
        help="format of --poses",
    )
    sp.add_argument(
        "--max-time-diff",
        type=float,
        default=0.02,
        help="seconds between a frame and its pose, at most (TUM, EuRoC, ROS bags)",
    )
    sp.add_argument(
        "--time-offset",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="added to the pose times before they are matched to the frames: the camera's "
        "clock offset from the odometry's (TUM, EuRoC, ROS bags)",
    )
    sp.add_argument(
        "--unmatched",
        choices=["error", "drop"],
        default="error",
        help="frames without a pose that close: an error, or left out",
    )
    sp.add_argument("--image-topic", help="ROS bags: the image topic (needed when several)")
    sp.add_argument("--pose-topic", help="ROS bags: odometry / pose topic (default: the only one)")
    sp.add_argument("--pose-frame", help="ROS bags: parent frame of the /tf poses (default: odom)")
    sp.add_argument("--base-frame", help="ROS bags: the robot's frame in /tf (default: base_link)")


def cmd_inspect(args: argparse.Namespace) -> int:
    from topomap.io.formats.rosbag import inspect_bag

    print(inspect_bag(args.bag).table())
    return 0


def _check_outputs(outputs: list, inputs: list, sequences: list | tuple = ()) -> None:
    from topomap.io.outputs import check_outputs

    check_outputs(outputs, inputs, sequences=sequences)


def _say(message: str, *outputs: Path | None) -> None:
    """Print a progress message: on stderr when an output goes to standard output."""
    from topomap.io.outputs import is_stdout

    to_stdout = not any(is_stdout(o) for o in outputs)
    print(message, file=sys.stdout if to_stdout else sys.stderr)


def _cache_dir(args: argparse.Namespace) -> Path | None:
    from topomap.features import default_cache_dir

    if getattr(args, "no_cache", False):
        return None
    return args.cache_dir or default_cache_dir()


def cmd_simulate(args: argparse.Namespace) -> int:
    from topomap.sim import simulate

    out = simulate(
        args.out_dir,
        frames=args.frames,
        condition=args.condition,
        traverse=args.traverse,
        seed=args.seed,
        width=args.width,
        height=args.height,
        world_seed=args.world_seed,
        building=args.building,
        overwrite=args.overwrite,
        skip=tuple(args.skip),
        camera=args.camera,
        quiet=args.quiet,
    )
    _say(f"wrote {out}")
    return 0


def _engine(args: argparse.Namespace) -> AbstractContextManager[Any]:
    """The Dask engine of ``--workers N`` / ``--scheduler ADDRESS`` (None without them)."""
    workers, scheduler = getattr(args, "workers", None), getattr(args, "scheduler", None)
    if workers is not None and scheduler is not None:
        raise UsageError("give --workers (a local cluster) or --scheduler (a running one)")
    if workers is None and scheduler is None:
        return nullcontext(None)
    from topomap.engine import dask_engine

    return dask_engine(workers=workers, scheduler=scheduler)


def _workers(text: str) -> int:
    """``--workers``: a whole number >= 1 (argparse turns the error into a usage error)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a whole number >= 1 expected, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"a whole number >= 1 expected, got {n}")
    return n


def add_engine_options(sp: argparse.ArgumentParser, work: str) -> None:
    """``--workers N`` and ``--scheduler ADDRESS``: where the parallel ``work`` of a command runs.

    Examples
    --------
    >>> p = argparse.ArgumentParser()
    >>> add_engine_options(p, "the features")
    >>> p.parse_args(["--workers", "2"]).workers, p.parse_args([]).scheduler
    (2, None)
    """
    where = sp.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_workers,
        metavar="N",
        help=f"run {work} on a local Dask cluster of N single-threaded worker processes (the "
        "same output bytes); needs dask[distributed]",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run it on the running Dask cluster of this scheduler (e.g. tcp://10.0.0.5:8786); "
        "its workers need this topomap version and the image paths",
    )


def cmd_build(args: argparse.Namespace) -> int:
    from topomap.io.configfile import config_to_json, config_to_toml
    from topomap.io.mapfile import save_map
    from topomap.mapping import build_map_timed

    config = _config_from_args(args)
    if args.print_config:
        text = config_to_json(config) if args.print_format == "json" else config_to_toml(config)
        sys.stdout.write(text)
        return 0
    if args.sequence is None or args.output is None:
        raise UsageError("give the sequence and -o/--output (or --print-config)")
    outputs = [args.output] + ([args.timings] if args.timings is not None else [])
    _check_outputs(outputs, [args.sequence, args.poses, args.labels, args.config, args.vocabulary])
    seq = read_sequence_from(args.sequence, args)
    _check_outputs(outputs, [], [seq])
    wall, cpu = time.perf_counter(), time.process_time()
    vocabulary = None
    if args.vocabulary is not None:
        from topomap.io.mapfile import read_vocabulary

        vocabulary = read_vocabulary(args.vocabulary)
    with _engine(args) as engine:
        res = build_map_timed(
            seq,
            config,
            cache_dir=_cache_dir(args),
            vocabulary=vocabulary,
            quiet=args.quiet,
            engine=engine,
        )
    save_map(res.map, args.output)
    if args.timings is not None:
        from topomap.io.outputs import write_output

        report = {
            "stages": {
                k: {"wall_s": res.timings[k], "cpu_s": res.cpu_timings.get(k, 0.0)}
                for k in res.timings
            },
            "total_wall_s": time.perf_counter() - wall,
            "total_cpu_s": time.process_time() - cpu,
            **res.stats,
            "map_bytes": args.output.stat().st_size if args.output.is_file() else None,
        }
        write_output(args.timings, json.dumps(report, indent=1) + "\n")
    if not args.quiet:
        stages = "  ".join(f"{k} {v:.1f}s" for k, v in res.timings.items())
        _say(
            f"{len(res.map)} frames -> {res.map.n_regions} regions "
            f"({int(res.map.communities.max()) + 1} communities, "
            f"{int(res.map.pieces.max()) + 1} pieces); modularity {res.map.modularity:.3f}",
            args.output,
        )
        _say(f"stages: {stages}", args.output)
    _say(f"wrote {args.output}", args.output)
    return 0


def cmd_extend(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import load_map, save_map
    from topomap.sessions import ExtendConfig, extend_map

    _check_outputs([args.output], [args.map, args.sequence, args.poses, args.labels])
    topo = load_map(args.map)
    seq = read_sequence_from(args.sequence, args)
    _check_outputs([args.output], [], [seq])
    config = ExtendConfig(
        min_confidence=args.min_confidence,
        max_distance=args.max_distance,
        min_new=args.min_new,
        seed=args.seed,
    )
    with _engine(args) as engine:
        res = extend_map(
            topo, seq, config, cache_dir=_cache_dir(args), quiet=args.quiet, engine=engine
        )
    save_map(res.map, args.output)
    joined = len(seq) - int(np.isin(res.map.regions[len(topo) :], res.new_regions).sum())
    _say(
        f"session {len(res.map.sessions)}: {len(seq)} frames, {joined} joined existing regions, "
        f"{len(res.new_regions)} new regions; {res.alignment.describe()}",
        args.output,
    )
    _say(f"wrote {args.output}", args.output)
    return 0


def cmd_merge_maps(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import load_map, save_map
    from topomap.sessions import ExtendConfig, merge_maps

    _check_outputs([args.output], [args.first, args.second])
    res = merge_maps(load_map(args.first), load_map(args.second), ExtendConfig(seed=args.seed))
    save_map(res.map, args.output)
    _say(
        f"{len(res.region_map)} regions of the second map -> "
        f"{len(set(res.region_map.values()))} regions of the merged map "
        f"({res.map.n_regions} in all); {res.alignment.describe()}",
        args.output,
    )
    _say(f"wrote {args.output}", args.output)
    return 0


def cmd_vocabulary_train(args: argparse.Namespace) -> int:
    from topomap.features import FeatureConfig, concatenate, extract_features
    from topomap.io.mapfile import save_vocabulary
    from topomap.vocabulary import VocabularyTree

    _check_outputs([args.output], list(args.sequences))
    seqs = [read_sequence_from(p, args) for p in args.sequences]
    _check_outputs([args.output], [], seqs)

    def config_of(seq) -> FeatureConfig:  # auto: each sequence's own camera
        projection = seq.projection if args.projection == "auto" else args.projection
        return FeatureConfig(args.detector, args.n_features, projection)

    with _engine(args) as engine:
        feats = concatenate(
            [
                extract_features(
                    s, config_of(s), cache_dir=_cache_dir(args), quiet=args.quiet, engine=engine
                )
                for s in seqs
            ]
        )
        tree = VocabularyTree(
            args.branching,
            args.levels,
            seed=args.seed,
            max_descriptors=args.vocabulary_descriptors,
            quiet=args.quiet,
        )
        if engine is None:
            tree.fit(feats.descriptors, feats.offsets)
        else:  # the same tree as fit(), the IDF's descent of every descriptor on the workers
            tree.fit_transform(feats.descriptors, feats.offsets, engine=engine)
    save_vocabulary(tree, args.output)
    _say(f"{tree.n_words_} words from {len(feats)} frames", args.output)
    _say(f"wrote {args.output}", args.output)
    return 0


def cmd_vocabulary_export(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import read_vocabulary, save_vocabulary

    _check_outputs([args.output], [args.map])
    save_vocabulary(read_vocabulary(args.map), args.output)
    _say(f"wrote {args.output}", args.output)
    return 0


def _labels_for(topo, labels_file: Path | list[Path] | None) -> list[str]:
    """The map's frame labels: one file, one file per session (in session order), or the
    labels kept in the map."""
    from topomap.io.labels import labels_for
    from topomap.sessions import map_sessions

    files = [labels_file] if isinstance(labels_file, Path) else list(labels_file or [])
    if not files:
        if topo.labels is None:
            raise InputError(None, "no ground-truth labels: pass --labels FILE")
        return list(topo.labels)
    if len(files) == 1:
        return list(labels_for(files[0], topo.names))
    sessions = map_sessions(topo)
    if len(files) != len(sessions):
        raise UsageError(
            f"{len(files)} --labels files for a map of {len(sessions)} sessions: give one "
            "file, or one per session in session order"
        )
    out: list[str] = []
    for f, sess in zip(files, sessions, strict=True):
        out += labels_for(f, topo.names[sess["start"] : sess["start"] + sess["frames"]])
    return out


def cmd_evaluate(args: argparse.Namespace) -> int:
    from topomap.evaluation import clustering_report
    from topomap.io.mapfile import load_map

    topo = load_map(args.map)
    report = clustering_report(topo.regions, _labels_for(topo, args.labels))
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
    else:
        print(report.table())
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import export_map, load_map, regions_path

    suffix = {"graphml": ".graphml", "json": ".json", "tum": ".tum.txt"}[args.format]
    out = args.output or args.map.with_suffix(suffix)
    outputs = [out, regions_path(out)] if args.format == "tum" and str(out) != "-" else [out]
    _check_outputs(outputs, [args.map])
    export_map(load_map(args.map), out, args.format)
    _say(f"wrote {' and '.join(str(o) for o in outputs)}", out)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from topomap.evaluation import clustering_report
    from topomap.io.mapfile import save_map
    from topomap.io.sequences import read_sequence
    from topomap.mapping import MapConfig, build_map_timed
    from topomap.sim import simulate

    work = Path(args.out_dir) if args.out_dir else Path(tempfile.mkdtemp(prefix="topomap-demo-"))
    t0 = time.perf_counter()
    print(f"simulating the demo world ({args.frames} frames, cloudy) in {work}/world ...")
    seq_dir = simulate(work / "world", frames=args.frames, seed=args.seed, quiet=args.quiet)
    seq = read_sequence(seq_dir)
    print("building the map ...")
    res = build_map_timed(seq, MapConfig(seed=args.seed), cache_dir=None, quiet=args.quiet)
    save_map(res.map, work / "world.topomap")
    assert seq.labels is not None
    report = clustering_report(res.map.regions, seq.labels)
    print(report.table())
    print(f"map: {work / 'world.topomap'}  ({time.perf_counter() - t0:.0f} s in all)")
    return 0


def cmd_localize(args: argparse.Namespace) -> int:
    from topomap.io.localization_files import write_localization_csv
    from topomap.io.mapfile import load_map
    from topomap.localize import MapLocalizer, regions_to_places

    _check_outputs([args.output], [args.map, args.query, args.poses])
    topo = load_map(args.map)
    loc = MapLocalizer(
        topo,
        method=args.method,
        search=args.search,
        ratio=args.ratio,
        min_confidence=args.min_confidence,
    )
    seq = read_sequence_from(args.query, args)
    _check_outputs([args.output], [], [seq])
    with _engine(args) as engine:
        results = loc.localize_sequence(
            seq, cache_dir=_cache_dir(args), quiet=args.quiet, engine=engine
        )
    places = None if topo.labels is None else regions_to_places(topo.regions, topo.labels)
    write_localization_csv(args.output, seq.names, results, places)
    n_unknown = sum(r.unknown for r in results)
    _say(f"{len(results)} frames localized ({n_unknown} unknown); wrote {args.output}", args.output)
    return 0


def cmd_evaluate_localization(args: argparse.Namespace) -> int:
    from topomap.io.labels import labels_for
    from topomap.io.localization_files import read_localization_csv
    from topomap.io.mapfile import load_map
    from topomap.localize import localization_accuracy, regions_to_places

    table = read_localization_csv(args.results)
    truth = labels_for(args.labels, table.names)
    if args.map is not None:
        topo = load_map(args.map)
        map_labels = labels_for(args.map_labels, topo.names) if args.map_labels else topo.labels
        if map_labels is None:
            raise InputError(args.map, "the map carries no labels: pass --map-labels FILE")
        region_places = regions_to_places(topo.regions, map_labels)
    else:
        region_places = {
            int(r): p for r, p in zip(table.region, table.place, strict=True) if r >= 0 and p
        }
        if not region_places and (table.region >= 0).any():
            raise InputError(
                args.results,
                "the results name no place per region (the map had no labels): "
                "pass --map MAP [--map-labels FILE]",
            )
    pred = np.where(table.unknown, -1, table.region)
    score = localization_accuracy(pred, truth, region_places)
    if args.json:
        print(json.dumps(score.to_dict(), indent=1))
        return 0
    w = max(5, *(len(p) for p in score.labels))
    print(f"{'place':<{w}}  % correct")
    for place, pct in score.per_place.items():
        print(f"{place:<{w}}  {pct:9.1f}")
    print(f"overall {score.overall:.1f}% of {score.n_frames} frames")
    print("confusion (rows true, columns predicted; last column unknown):")
    print(" " * (w + 2) + " ".join(f"{c[:6]:>6}" for c in [*score.labels, "unk"]))
    for place, row in zip(score.labels, score.confusion, strict=True):
        print(f"{place:<{w}}  " + " ".join(f"{v:>6}" for v in row))
    return 0


def _params(pairs: list[str] | None) -> dict[str, object]:
    """``key=value`` options -> dict (values parsed as JSON when they parse, else strings)."""
    out: dict[str, object] = {}
    for item in pairs or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--param needs key=value, got {item!r}")
        try:
            out[key.replace("-", "_")] = json.loads(value)
        except json.JSONDecodeError:
            out[key.replace("-", "_")] = value
    return out


def _accepts(signature: str, parameter: str) -> bool:
    """Whether the registered signature's factory takes ``parameter``."""
    import inspect

    from topomap.signatures import SIGNATURES

    try:
        return parameter in inspect.signature(SIGNATURES.get(signature)).parameters
    except (TypeError, ValueError):
        return False


def cmd_retrieve(args: argparse.Namespace) -> int:
    from topomap.io.retrieval_files import write_matches
    from topomap.retrieval import retrieve
    from topomap.signatures import create_signature

    inputs = [args.db, args.query, args.db_poses, args.query_poses]
    _check_outputs([args.output], inputs)
    db = read_sequence_from(args.db, args, poses=args.db_poses)
    q = read_sequence_from(args.query, args, poses=args.query_poses)
    _check_outputs([args.output], [], [db, q])
    seq_params = None
    if args.seqslam is not None:
        v_min, v_max, n_v = args.velocities
        seq_params = {
            "v_min": v_min,
            "v_max": v_max,
            "n_velocities": int(n_v),
            "enhance_window": None
            if args.enhance_window in ("none", "0")
            else int(args.enhance_window),
            "anchor": args.anchor,
        }
    params = _params(args.param)
    if "quiet" not in params and _accepts(args.signature, "quiet"):
        params["quiet"] = args.quiet
    # made here, not by retrieve(): a --param key such as hog's `block` or `k` is the
    # signature's, not one of retrieve()'s keywords of the same name
    try:
        signature = create_signature(args.signature, **params)
    except TypeError as exc:  # an unknown or misspelt parameter
        raise InputError(None, f"signature {args.signature!r}: {exc}") from None
    with _engine(args) as engine:
        m = retrieve(
            db,
            q,
            signature,
            k=args.k,
            sequence=args.seqslam,
            sequence_params=seq_params,
            engine=engine,
            quiet=args.quiet,
        )
    write_matches(args.output, m)
    ms = m.timings
    total = sum(ms.values()) * 1000 / max(1, len(q))
    _say(
        f"{len(q)} queries x {len(db)} database frames ({args.signature}): "
        f"{total:.1f} ms/query; wrote {args.output}",
        args.output,
    )
    return 0


def cmd_evaluate_retrieval(args: argparse.Namespace) -> int:
    from topomap.evaluation.retrieval import (
        evaluate_retrieval,
        plot_distance_distributions,
        plot_pr_curves,
    )
    from topomap.io.retrieval_files import read_frame_ground_truth, read_matches

    _check_outputs([args.plot_pr, args.plot_distances], [args.matches, args.gt])
    m = read_matches(args.matches)
    if (args.gt is None) == (args.radius is None):
        raise UsageError("give exactly one ground truth: --gt FILE or --radius METRES")
    if args.gt is not None:
        truth = read_frame_ground_truth(args.gt, n_queries=len(m.query_names), n_db=m.n_db)
        rep = evaluate_retrieval(m, truth=truth, within=args.within)
    else:
        rep = evaluate_retrieval(m, radius=args.radius, within=args.within)
    if args.plot_pr:
        plot_pr_curves({m.signature or "signature": rep}, args.plot_pr)
    if args.plot_distances:
        plot_distance_distributions({m.signature or "signature": rep}, args.plot_distances)
    print(json.dumps(rep.to_dict(curves=False), indent=1) if args.json else rep.table())
    return 0


#: An example command line for each command's ``--help``.
EXAMPLES = {
    "simulate": "topomap simulate out/world --frames 1600\n"
    "  topomap simulate out/sunny --condition sunny --traverse 1\n"
    "  topomap simulate out/pano --camera equirect",
    "build": "topomap build out/world -o out/world.topomap\n"
    "  topomap build out/world --print-config > run.toml   # edit, then:\n"
    "  topomap build out/world --config run.toml -o out/world.topomap\n"
    "  topomap build run1.bag --image-topic /camera/image_raw --time-offset -0.03 "
    "-o run1.topomap\n"
    "  topomap build out/world --workers 2 -o out/world.topomap   # on a local Dask cluster",
    "inspect": "topomap inspect run1.bag",
    "evaluate": "topomap evaluate out/world.topomap --labels out/world/labels.txt",
    "export": "topomap export out/world.topomap --format graphml -o out/world.graphml",
    "demo": "topomap demo --frames 800 --out-dir out/demo",
    "localize": "topomap localize out/world.topomap out/sunny -o out/sunny.csv",
    "evaluate-localization": "topomap evaluate-localization out/sunny.csv "
    "--labels out/sunny/labels.txt",
    "retrieve": "topomap retrieve out/world out/sunny --signature thumbnail -o out/matches.csv\n"
    "  topomap retrieve out/world out/sunny --signature thumbnail --workers 2 "
    "-o out/matches.csv   # on a local Dask cluster",
    "evaluate-retrieval": "topomap evaluate-retrieval out/matches.csv --radius 1.5 --within 1 2",
    "extend": "topomap extend out/world.topomap out/sunny -o out/two-sessions.topomap",
    "merge-maps": "topomap merge-maps out/world.topomap out/sunny.topomap -o out/both.topomap",
    "vocabulary": "topomap vocabulary train out/world out/sunny -o out/office.voc\n"
    "  topomap vocabulary export out/world.topomap -o out/world.voc\n"
    "  topomap build out/night --vocabulary out/office.voc -o out/night.topomap",
    "vocabulary train": "topomap vocabulary train out/world out/sunny -o out/office.voc",
    "vocabulary export": "topomap vocabulary export out/world.topomap -o out/world.voc",
}


def build_parser() -> argparse.ArgumentParser:
    """The ``topomap`` parser: one sub-command per task, each ``--help`` with an example."""
    import topomap

    p = argparse.ArgumentParser(
        prog="topomap",
        description="Topological semantic maps from robot image sequences.",
        epilog="example:\n  topomap demo\n  topomap COMMAND --help",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"topomap {topomap.__version__}")
    p.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error")
    sub = p.add_subparsers(dest="command", required=True)

    def add(name: str, fn: Callable[[argparse.Namespace], int], help_: str):
        example = EXAMPLES.get(name)
        sp = sub.add_parser(
            name,
            help=help_,
            description=help_,
            formatter_class=HelpFormatter,
            epilog=f"example:\n  {example}" if example else None,
        )
        sp.set_defaults(func=fn)
        sp.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
        sp.add_argument(
            "--debug",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show the traceback of an unexpected error",
        )
        return sp

    s = add("simulate", cmd_simulate, "render the synthetic world into a sequence folder")
    s.add_argument("out_dir", type=Path, help="the sequence folder to write")
    s.add_argument("--frames", type=int, default=1600, help="frames to render")
    s.add_argument(
        "--condition", choices=["cloudy", "sunny", "night"], default="cloudy", help="lighting"
    )
    s.add_argument("--traverse", type=int, default=0, help="0 = mapping run, 1.. = later runs")
    s.add_argument(
        "--skip",
        action="append",
        default=[],
        metavar="ROOM",
        help="a room the run does not enter (repeatable; e.g. KT, the freiburg kitchen)",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the path and the noise")
    s.add_argument(
        "--camera",
        choices=["perspective", "equirect"],
        default="perspective",
        help="a 60-degree pinhole camera looking ahead, or a 360 x 180 equirectangular panorama",
    )
    s.add_argument(
        "--width", type=int, default=None, help="image width (pixels; default 320, equirect 640)"
    )
    s.add_argument(
        "--height", type=int, default=None, help="image height (pixels; default 240, equirect 320)"
    )
    s.add_argument(
        "--building",
        choices=["freiburg", "random"],
        default="freiburg",
        help="freiburg: the embedded scale model of COLD-Freiburg; random: a "
        "procedural office floor drawn from --world-seed",
    )
    s.add_argument(
        "--world-seed",
        type=int,
        default=0,
        help="freiburg: seeds its textures; random: seeds the whole building",
    )
    s.add_argument("--overwrite", action="store_true", help="replace a previous sequence there")

    b = add("build", cmd_build, "build a topological map from an image sequence")
    b.add_argument(
        "sequence",
        type=Path,
        nargs="?",
        help="sequence folder, video, image folder or ROS bag (not needed by --print-config)",
    )
    b.add_argument("-o", "--output", type=Path, help="map file to write")
    b.add_argument("--format", choices=_sequence_formats(), default="auto", help="sequence format")
    b.add_argument("--poses", type=Path, help="poses file (CSV, TUM, KITTI) beside the images")
    b.add_argument("--labels", type=Path, help="ground-truth labels to keep in the map")
    deprecated_alias(b, "--labels-file", "--labels", dest="labels", type=Path)
    b.add_argument("--cache-dir", type=Path, help="feature cache (default: ~/.cache/topomap)")
    b.add_argument("--no-cache", action="store_true", help="do not cache features")
    b.add_argument(
        "--timings",
        type=Path,
        metavar="FILE.json",
        help="write wall and CPU seconds per stage, the whole run's, peak memory, frames, "
        "descriptors, graph edges, regions and the map's size as JSON",
    )
    b.add_argument(
        "--vocabulary",
        type=Path,
        metavar="FILE",
        help="use this trained vocabulary tree (a vocabulary file or a map) instead of "
        "training one: the same words and IDF",
    )
    b.add_argument(
        "--workers",
        type=_workers,
        metavar="N",
        help="build on a local Dask cluster of N single-threaded worker processes (features, "
        "the vocabulary descent and the per-region vocabularies; the same map bytes); needs "
        "dask[distributed]",
    )
    b.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="build on the running Dask cluster of this scheduler (e.g. tcp://10.0.0.5:8786); "
        "its workers need this topomap version and the image paths",
    )
    add_reader_options(b)
    _add_config_options(b)

    ex = add("extend", cmd_extend, "add a later traverse to a saved map as a new session")
    ex.add_argument("map", type=Path, help="the map to extend (never written to)")
    ex.add_argument("sequence", type=Path, help="the new traverse (with its odometry)")
    ex.add_argument("-o", "--output", type=Path, required=True, help="extended map to write")
    ex.add_argument("--format", choices=_sequence_formats(), default="auto", help="sequence format")
    ex.add_argument("--poses", type=Path, help="poses file of the new traverse")
    ex.add_argument("--labels", type=Path, help="ground-truth labels of the new traverse")
    ex.add_argument("--cache-dir", type=Path, help="feature cache (default ~/.cache/topomap)")
    ex.add_argument("--no-cache", action="store_true", help="do not cache features")
    from topomap.sessions import ExtendConfig

    ec = ExtendConfig()
    ex.add_argument(
        "--min-confidence",
        type=float,
        default=ec.min_confidence,
        help="vote share for a frame to count as recognised",
    )
    ex.add_argument(
        "--max-distance",
        type=float,
        default=ec.max_distance,
        help="metres from the voted region's frames, after alignment, for a recognised frame "
        "to join it",
    )
    ex.add_argument(
        "--min-new",
        type=float,
        default=ec.min_new,
        help="seconds: shorter unrecognised runs are not new places",
    )
    ex.add_argument("--seed", type=int, default=0, help="seed of the alignment")
    add_engine_options(
        ex,
        "the features, the vocabulary descent, the build of new places and the per-region words",
    )
    add_reader_options(ex)

    mm = add("merge-maps", cmd_merge_maps, "merge two maps of one building into one")
    mm.add_argument("first", type=Path, help="the map to merge into (its frame is kept)")
    mm.add_argument("second", type=Path, help="the map whose frames and regions are added")
    mm.add_argument("-o", "--output", type=Path, required=True, help="merged map to write")
    mm.add_argument("--seed", type=int, default=0, help="seed of the alignment")

    vo = add("vocabulary", cmd_vocabulary_train, "train a vocabulary tree, or export a map's")
    vsub = vo.add_subparsers(dest="vocabulary_command", required=True)

    def add_vocabulary(name: str, help_: str) -> argparse.ArgumentParser:
        return vsub.add_parser(
            name,
            help=help_,
            description=help_,
            formatter_class=HelpFormatter,
            epilog=f"example:\n  {EXAMPLES['vocabulary ' + name]}",
        )

    vt = add_vocabulary("train", "train a vocabulary tree on sequences")
    vt.set_defaults(func=cmd_vocabulary_train)
    vt.add_argument("sequences", type=Path, nargs="+", help="sequences to train on")
    vt.add_argument("-o", "--output", type=Path, required=True, help="vocabulary file to write")
    from topomap.mapping import MAP_PROJECTIONS, MapConfig

    mc = MapConfig()
    vt.add_argument("--detector", default=mc.detector, help="local features")
    vt.add_argument("--n-features", type=int, default=mc.n_features, help="features per frame")
    vt.add_argument(
        "--projection",
        choices=MAP_PROJECTIONS,
        default=mc.projection,
        help="the images' projection (auto: each sequence's camera)",
    )
    vt.add_argument("--branching", type=int, default=mc.branching, help="tree branching K")
    vt.add_argument("--levels", type=int, default=mc.levels, help="tree depth L")
    vt.add_argument(
        "--vocabulary-descriptors",
        type=int,
        default=mc.vocabulary_descriptors,
        help="training sample size",
    )
    vt.add_argument("--seed", type=int, default=mc.seed, help="seed of the training sample")
    vt.add_argument("--cache-dir", type=Path, help="feature cache (default ~/.cache/topomap)")
    vt.add_argument("--no-cache", action="store_true", help="do not cache features")
    vt.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    add_engine_options(vt, "the features and the descent of every descriptor for the IDF")
    add_reader_options(vt)
    ve = add_vocabulary("export", "write a map's vocabulary tree to a vocabulary file")
    ve.set_defaults(func=cmd_vocabulary_export)
    ve.add_argument("map", type=Path)
    ve.add_argument("-o", "--output", type=Path, required=True, help="vocabulary file to write")
    ve.add_argument("-q", "--quiet", action="store_true", help="no progress bars")

    ins = add("inspect", cmd_inspect, "list the topics of a ROS bag: types, counts, rates")
    ins.add_argument("bag", type=Path, help="ROS 1 .bag file or ROS 2 bag folder")

    e = add("evaluate", cmd_evaluate, "score a map's regions against ground-truth places")
    e.add_argument("map", type=Path)
    e.add_argument(
        "--labels",
        type=Path,
        action="append",
        help="labels of the map's frames (`name label` lines; default: those kept in the map); "
        "for a map of several sessions one file, or one per session in session order",
    )
    e.add_argument("--json", action="store_true", help="print JSON instead of a table")

    x = add("export", cmd_export, "export the region graph, the labelling or the trajectory")
    x.add_argument("map", type=Path)
    x.add_argument(
        "--format",
        choices=["graphml", "json", "tum"],
        default="graphml",
        help="graphml: region graph; json: the whole labelling; tum: trajectory + regions file",
    )
    x.add_argument("-o", "--output", type=Path, help="default: the map's name, new suffix")

    d = add("demo", cmd_demo, "simulate the demo world, build its map, evaluate it")
    d.add_argument("--frames", type=int, default=1600, help="frames to render")
    d.add_argument("--seed", type=int, default=0, help="seed of the world and the map")
    d.add_argument("--out-dir", type=Path, help="keep the outputs here (default: a temp dir)")

    lo = add("localize", cmd_localize, "localize query frames in a saved map")
    lo.add_argument("map", type=Path)
    lo.add_argument("query", type=Path, help="query sequence (folder, video, ...)")
    lo.add_argument("-o", "--output", type=Path, required=True, help="results CSV")
    lo.add_argument(
        "--method",
        choices=["feature", "bow"],
        default="bow",
        help="bow: per-region BoW voting (default; 45-57x faster than exact feature voting, "
        "within 3 points of its accuracy); feature: the paper's reference, nearest map descriptor",
    )
    lo.add_argument(
        "--search",
        choices=["exact", "approx"],
        default=None,
        help="nearest-neighbour search (default: exact for feature voting, approx for BoW)",
    )
    lo.add_argument("--ratio", type=float, help="Lowe ratio test (feature voting)")
    lo.add_argument(
        "--min-confidence", type=float, default=0.0, help="vote share below which: unknown"
    )
    lo.add_argument("--format", choices=_sequence_formats(), default="auto", help="query format")
    lo.add_argument("--poses", type=Path, help="poses file of the query sequence")
    add_reader_options(lo)
    lo.add_argument("--cache-dir", type=Path, help="feature cache (default: ~/.cache/topomap)")
    lo.add_argument("--no-cache", action="store_true", help="do not cache features")
    add_engine_options(lo, "the query frames' features (the voting runs here)")

    el = add(
        "evaluate-localization",
        cmd_evaluate_localization,
        "score localization results against ground-truth places",
    )
    el.add_argument("results", type=Path)
    el.add_argument("--labels", type=Path, required=True, help="labels of the query frames")
    el.add_argument("--map", type=Path, help="map (when the results carry no places)")
    el.add_argument(
        "--map-labels", type=Path, help="labels of the map frames (default: those in the map)"
    )
    el.add_argument("--json", action="store_true", help="print JSON instead of tables")

    rt = add("retrieve", cmd_retrieve, "rank database frames for every query frame")
    rt.add_argument("db", type=Path, help="database sequence")
    rt.add_argument("query", type=Path, help="query sequence")
    rt.add_argument("--signature", default="tfidf-bow", help="a registered signature")
    rt.add_argument("-k", type=int, default=10, help="matches kept per query")
    rt.add_argument("-o", "--output", type=Path, required=True, help="matches CSV")
    rt.add_argument("--param", action="append", metavar="KEY=VALUE", help="signature parameter")
    rt.add_argument("--db-poses", type=Path, help="poses of the database (e.g. gt_poses.csv)")
    rt.add_argument("--query-poses", type=Path, help="poses of the queries")
    rt.add_argument(
        "--seqslam", type=int, metavar="D_S", help="match SeqSLAM sequences of d_s frames"
    )
    deprecated_alias(rt, "--sequence", "--seqslam", dest="seqslam", type=int)
    rt.add_argument(
        "--velocities",
        type=float,
        nargs=3,
        default=(0.8, 1.2, 5),
        metavar=("VMIN", "VMAX", "N"),
        help="--seqslam: relative speeds searched, VMIN to VMAX in N steps",
    )
    rt.add_argument(
        "--enhance-window", default="10", help="--seqslam: contrast window (frames) or none"
    )
    rt.add_argument(
        "--anchor",
        choices=["end", "centre"],
        default="end",
        help="--seqslam: the query frame ends or centres its sequence",
    )
    add_engine_options(
        rt,
        "the local features, frame-local signatures (thumbnail, hog, colour-thumbnail) and "
        "the similarity blocks",
    )
    add_reader_options(rt)

    er = add("evaluate-retrieval", cmd_evaluate_retrieval, "Recall@K, PR curve, AR@1 within d")
    er.add_argument("matches", type=Path)
    er.add_argument("--gt", type=Path, help="ground truth: a query_index,matching_ref_indices file")
    er.add_argument(
        "--radius", type=float, help="ground truth from poses: matches within this many metres"
    )
    deprecated_alias(
        er, "--poses", "--radius", switch=True, dest="poses", note="--radius M alone is enough"
    )
    er.add_argument("--within", type=float, nargs="+", help="AR@1 within these metres")
    er.add_argument("--plot-pr", type=Path, help="PR curve PNG")
    er.add_argument("--plot-distances", type=Path, help="distance distribution PNG")
    er.add_argument("--json", action="store_true", help="print JSON instead of a table")

    for extra in _EXTRA_COMMANDS:
        extra(add)
    return p


#: Later stages (localization, retrieval, viewer) register their sub-commands here.
_EXTRA_COMMANDS: list[Callable] = []


def _viz_commands(add: Callable) -> None:
    from topomap.viz.commands import register

    register(add)


_EXTRA_COMMANDS.append(_viz_commands)


_REPORT = "a bug in topomap: please report it with the command line"


def _text(value: object) -> str:
    """A file name or message as printable text (bytes of non-UTF-8 names as escapes)."""
    text = os.fsdecode(value) if isinstance(value, bytes) else str(value)
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def describe_error(exc: BaseException) -> str | None:
    """One line for a foreseeable failure (the file, then the problem); None for a bug.

    Examples
    --------
    >>> describe_error(FileNotFoundError(2, "No such file or directory", "out/m.map"))
    'out/m.map: No such file or directory'
    >>> describe_error(MemoryError())
    'out of memory (try smaller images, fewer frames or fewer features)'
    >>> describe_error(KeyError("x")) is None
    True
    """
    import cv2

    if isinstance(exc, TopomapError):
        return str(exc)
    if isinstance(exc, BrokenPipeError):
        return "the output was closed before everything was written (broken pipe)"
    if isinstance(exc, OSError):
        names = [n for n in (exc.filename, exc.filename2) if n is not None]
        where = " -> ".join(_text(n) for n in names)
        problem = exc.strerror or str(exc)
        return f"{where}: {problem}" if where else problem
    if isinstance(exc, cv2.error):
        detail = _text(getattr(exc, "err", "") or str(exc).strip().splitlines()[-1])
        return f"OpenCV cannot process an image ({detail.strip()})"
    if isinstance(exc, UnicodeError):
        return f"a text input is not valid UTF-8 ({exc})"
    if isinstance(exc, RecursionError):
        return "an input is nested too deeply to read"
    if isinstance(exc, MemoryError):
        return "out of memory (try smaller images, fewer frames or fewer features)"
    if isinstance(exc, OverflowError):
        return f"a number is out of range ({exc})"
    return None


def _warning_line(command: str):
    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if issubclass(category, TopomapWarning):
            text = f"topomap {command}: warning: {_text(message)}"
        else:
            text = f"topomap {command}: warning: {category.__name__}: {_text(message)}"
        print(text, file=sys.stderr if file is None else file)

    return show


#: Commands whose sequence is an optional positional argument (``view MAP [SEQUENCE]``).
_OPTIONAL_SEQUENCE = ("build", "view")


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, but an optional ``SEQUENCE`` may also come after the options.

    (argparse before 3.12.8 fills an optional positional that follows another positional with
    its default as soon as it meets an option: ``view MAP --save r.rrd SEQ`` would fail.)
    """
    args, extras = parser.parse_known_args(argv)
    if (
        len(extras) == 1
        and not extras[0].startswith("-")
        and args.command in _OPTIONAL_SEQUENCE
        and getattr(args, "sequence", "") is None
    ):
        args.sequence = Path(extras[0])
        extras = []
    if extras:
        parser.error(f"unrecognized arguments: {' '.join(extras)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = _parse(parser, argv)
    debug = bool(getattr(args, "debug", False))
    with warnings.catch_warnings():
        if not debug:
            warnings.showwarning = _warning_line(args.command)
        try:
            return int(args.func(args))
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        except UsageError as exc:  # options that do not go together: argparse's status
            print(f"topomap {args.command}: error: {_text(exc)}", file=sys.stderr)
            return 2
        except Exception as exc:
            if debug:
                traceback.print_exc()
            line = describe_error(exc)
            if isinstance(exc, BrokenPipeError):
                _silence_stdout()
            if line is None:
                line = f"internal error: {type(exc).__name__}: {_text(exc)} ({_REPORT}"
                line += ")" if debug else "; --debug shows the traceback)"
            print(f"topomap {args.command}: error: {_text(line)}", file=sys.stderr)
            return 1


def _silence_stdout() -> None:
    """Point stdout at /dev/null: flushing a closed pipe again at exit would fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":
    sys.exit(main())
