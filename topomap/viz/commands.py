"""``topomap view`` and ``topomap plot``: thin CLI handlers over :mod:`topomap.viz`.

:func:`register` has the signature of the CLI's extra-command hook; nothing here imports rerun
or matplotlib until a command runs, so ``topomap --help`` stays fast.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

AddCommand = Callable[[str, Callable[[argparse.Namespace], int], str], argparse.ArgumentParser]


def register(add: AddCommand) -> None:
    """Add the ``view`` and ``plot`` sub-commands through the CLI's ``add(name, fn, help)``."""
    from topomap.cli import add_reader_options, deprecated_alias
    from topomap.io.sequences import READERS

    v = add("view", cmd_view, "show a map in the rerun viewer (save, spawn or serve on loopback)")
    v.epilog = (
        "example:\n  topomap view out/world.topomap out/world --save out/world.rrd\n"
        "  topomap view out/world.topomap --serve"
    )
    v.add_argument("map", type=Path)
    v.add_argument(
        "sequence",
        type=Path,
        nargs="?",
        help="the mapping sequence: keyframe images, masks, depth (optional)",
    )
    deprecated_alias(v, "--seq", "SEQUENCE (after MAP)", dest="seq", type=Path)
    v.add_argument(
        "--format", choices=["auto", *READERS.names()], default="auto", help="sequence format"
    )
    v.add_argument("--poses", type=Path, help="poses file of the sequence")
    v.add_argument(
        "--localization", type=Path, help="results CSV: name,predicted,confidence[,true]"
    )
    v.add_argument("--sim-plan", action="store_true", help="draw the synthetic world's walls")
    v.add_argument("--camera-every", type=int, help="also show every k-th frame (needs SEQUENCE)")
    v.add_argument("--max-similarity", type=int, default=512, help="similarity image side")
    add_reader_options(v)
    how = v.add_mutually_exclusive_group(required=True)
    how.add_argument("--save", type=Path, metavar="OUT.rrd", help="write a recording file")
    how.add_argument("--spawn", action="store_true", help="open a native viewer")
    how.add_argument("--serve", action="store_true", help="web viewer on 127.0.0.1")
    v.add_argument("--web-port", type=int, help="--serve: web viewer port (default: free)")
    v.add_argument("--grpc-port", type=int, help="--serve: data port (default: free)")

    p = add("plot", cmd_plot, "draw a map as a static figure (path by region, graph, similarity)")
    p.epilog = "example:\n  topomap plot out/world.topomap -o out/map.png --stages out/stages.png"
    p.add_argument("map", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="figure file (png, pdf, svg)")
    p.add_argument("--stages", type=Path, help="also draw the four pipeline stages to this file")
    p.add_argument("--sim-plan", action="store_true", help="draw the synthetic world's walls")
    p.add_argument("--max-similarity", type=int, default=512, help="similarity image side")


def _walls(args: argparse.Namespace):
    if not args.sim_plan:
        return None
    from topomap.sim.plan import freiburg_plan
    from topomap.viz.plot import walls_from_plan

    return walls_from_plan(freiburg_plan())


def cmd_view(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import load_map
    from topomap.io.outputs import check_outputs
    from topomap.viz import rerun as viz
    from topomap.viz.tracks import read_localization_csv

    _check_limits(args)
    path = _sequence_path(args)
    inputs = [args.map, path, args.poses, args.localization]
    check_outputs([args.save], inputs)
    topo = load_map(args.map)
    seq = None
    if path is not None:
        from topomap.cli import read_sequence_from

        seq = read_sequence_from(path, args)
        check_outputs([args.save], [], sequences=[seq])
    kwargs = {
        "sequence": seq,
        "localization": (
            read_localization_csv(args.localization) if args.localization is not None else None
        ),
        "walls": _walls(args),
        "max_similarity": args.max_similarity,
        "camera_every": args.camera_every,
    }
    if args.save is not None:
        from topomap.io.outputs import is_stdout

        wrote = viz.save_rrd(topo, args.save, **kwargs)
        print(f"wrote {wrote}", file=sys.stderr if is_stdout(args.save) else sys.stdout)
        return 0
    if args.spawn:
        viz.spawn(topo, **kwargs)
        return 0
    # the server runs in its own session, so a plain SIGTERM to us would orphan it: turn
    # SIGTERM into SystemExit while serving so the with-block below ends it
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        with viz.serve(topo, web_port=args.web_port, grpc_port=args.grpc_port, **kwargs) as server:
            server.wait_ready()
            print(f"serving on 127.0.0.1 only; open {server.url}  (Ctrl-C stops)", flush=True)
            while server.process.poll() is None:
                time.sleep(0.5)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


def _sequence_path(args: argparse.Namespace) -> Path | None:
    """SEQUENCE, or the deprecated ``--seq``; not both."""
    old = getattr(args, "seq", None)
    if old is not None and args.sequence is not None:
        from topomap.errors import UsageError

        raise UsageError("give the sequence once: SEQUENCE (or the old --seq), not both")
    return args.sequence if old is None else old


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def cmd_plot(args: argparse.Namespace) -> int:
    from topomap.io.mapfile import load_map
    from topomap.io.outputs import check_outputs, is_stdout
    from topomap.viz.plot import plot_map, plot_stages

    _check_limits(args)
    check_outputs([args.output, args.stages], [args.map])
    topo = load_map(args.map)
    walls = _walls(args)
    out = sys.stderr if is_stdout(args.output) or is_stdout(args.stages) else sys.stdout
    wrote = plot_map(topo, args.output, walls=walls, max_similarity=args.max_similarity)
    print(f"wrote {wrote}", file=out)
    if args.stages is not None:
        print(f"wrote {plot_stages(topo, args.stages, walls=walls)}", file=out)
    return 0


#: Largest side of the similarity image (a square of this many pixels a side).
MAX_SIMILARITY_SIDE = 8192


def _check_limits(args: argparse.Namespace) -> None:
    from topomap.errors import InputError

    side = args.max_similarity
    if not 1 <= side <= MAX_SIMILARITY_SIDE:
        raise InputError(
            None, f"--max-similarity must be in [1, {MAX_SIMILARITY_SIDE}], got {side}"
        )
    every = getattr(args, "camera_every", None)
    if every is not None and every < 1:
        raise InputError(None, f"--camera-every must be >= 1, got {every}")
