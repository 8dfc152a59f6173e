"""The rerun viewer bridge: a :class:`~topomap.types.TopoMap` as a rerun recording.

The only module of topomap that imports rerun (pinned in ``pyproject.toml``: its API changes
between releases). What is logged, by entity path:

========================== ===================================================================
``/world``                 z-up frame, annotation context of the regions (class id = region)
``/world/floor``           wall segments on the floor, when given
``/world/trajectory``      the path as line strips, one per run of a region, region colours
                           (``/world/trajectory/session<k>``: one path per session of a map
                           extended by ``topomap extend``)
``/world/frames``          every frame as a point, class id = region, label = frame name
``/world/robot``           the current frame on the ``frame`` / ``time`` timelines
``/world/region_graph``    region centroids (nodes) and transitions (edges) in 3-D
``/world/stages/<stage>``  frames coloured by each pipeline stage (paper Fig. 2 a-d):
                           ``a_communities``, ``b_pieces``, ``c_groups``, ``d_regions``
``/labels/<stage>``        each stage's label per frame as a time series
``/region_graph``          graph nodes and edges for the graph view
``/similarity``            the similarity matrix as an image, region blocks as boxes
``/keyframes/R<r>``        keyframe image, keypoints, semantic mask, depth (needs a sequence)
``/camera``                every k-th frame's image, mask and depth (``camera_every``)
``/localization``          predicted / true region and confidence on the ``query`` timeline
``/summary``               a markdown table of the map
========================== ===================================================================

Examples
--------
>>> import tempfile, pathlib
>>> from topomap.viz.demo import demo_map
>>> from topomap.viz.rerun import save_rrd
>>> out = save_rrd(demo_map(), pathlib.Path(tempfile.mkdtemp()) / "map.rrd")
>>> out.stat().st_size > 0
True
"""

from __future__ import annotations

import importlib.util
import itertools
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request
import uuid
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from topomap.errors import InputError, TopomapWarning
from topomap.io.outputs import open_output, termination_raises
from topomap.similarity import S_MIN
from topomap.types import Sequence, TopoMap
from topomap.viz.colors import colormap, palette
from topomap.viz.common import STAGES, region_names, runs, similarity_image, stage_labels
from topomap.viz.tracks import LocalizationTrack

#: Frame timeline (index into the map's frames) and its clock twin.
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"
#: Localization results run on their own timeline: query frames are not map frames.
QUERY_TIMELINE = "query"


def new_recording(
    application_id: str = "topomap", recording_id: str | None = None
) -> rr.RecordingStream:
    """A fresh, enabled :class:`rerun.RecordingStream` that is nobody's global default.

    Examples
    --------
    >>> rec = new_recording()
    >>> rec.is_enabled()
    True
    """
    rec = rr.RecordingStream(
        application_id, recording_id=recording_id or str(uuid.uuid4()), default_enabled=True
    )
    if not rr.is_enabled(recording=rec):  # the RERUN environment variable switches all off
        raise InputError(
            None,
            f"rerun is disabled by RERUN={os.environ.get('RERUN', '')!r} in the environment: "
            "unset it to log or save a recording",
        )
    return rec


def map_blueprint(
    topo: TopoMap,
    *,
    sequence: Sequence | None = None,
    localization: LocalizationTrack | None = None,
    camera: bool = False,
) -> rrb.Blueprint:
    """The default layout: the 3-D map left, the region graph and details right.

    Views that would be empty (keyframes without a sequence, localization without results) are
    left out, so the layout never shows blank panels.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> type(map_blueprint(demo_map(30))).__name__
    'Blueprint'
    """
    has_poses = topo.positions is not None
    eye = _eye(np.asarray(topo.positions)) if has_poses else None
    main: list[rrb.View | rrb.Container] = []
    if has_poses:
        main.append(
            rrb.Spatial3DView(
                name="Map (final regions)",
                origin="/world",
                contents=["+ $origin/**", "- /world/stages/**"],
                eye_controls=eye,
            )
        )
    bottom: list[rrb.View | rrb.Container] = []
    if localization is not None:
        bottom.append(
            rrb.Vertical(
                rrb.TimeSeriesView(
                    name="Predicted vs true region",
                    origin="/localization/region",
                ),
                rrb.TimeSeriesView(name="Confidence", origin="/localization/confidence"),
                name="Localization",
            )
        )
    bottom.append(rrb.TimeSeriesView(name="Stages per frame", origin="/labels"))
    main.append(rrb.Tabs(*bottom))

    side_top: list[rrb.View | rrb.Container] = [
        rrb.GraphView(name="Region graph", origin="/region_graph"),
        rrb.Spatial2DView(name="Similarity matrix", origin="/similarity"),
        rrb.TextDocumentView(name="Summary", origin="/summary"),
    ]
    side_bottom: list[rrb.View | rrb.Container] = []
    if sequence is not None:
        side_bottom.append(rrb.Spatial2DView(name="Keyframes", origin="/keyframes"))
    if camera:
        side_bottom.append(rrb.Spatial2DView(name="Camera", origin="/camera"))
    if has_poses:
        side_bottom.append(
            rrb.Grid(
                *[
                    rrb.Spatial3DView(
                        name=f"({key[0]}) {title}",
                        origin="/world",
                        contents=["+ /world/floor/**", f"+ /world/stages/{key}/**"],
                        eye_controls=eye,
                    )
                    for key, title in STAGES.items()
                ],
                grid_columns=2,
                name="Pipeline stages",
            )
        )
    side: list[rrb.View | rrb.Container] = [rrb.Tabs(*side_top)]
    if side_bottom:
        side.append(rrb.Tabs(*side_bottom))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*main, row_shares=[3, 1][: len(main)]),
            rrb.Vertical(*side),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(
            state="collapsed",
            timeline=QUERY_TIMELINE if localization is not None else FRAME_TIMELINE,
        ),
    )


def _eye(positions: np.ndarray) -> rrb.EyeControls3D:
    """Look at the whole path from the south, 45 degrees up (rerun's default sits far off)."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    centre, size = (lo + hi) / 2, max(float((hi - lo)[:2].max()), 1.0)
    return rrb.EyeControls3D(
        kind="Orbital",
        position=centre + np.array([0.0, -0.75 * size, 0.75 * size]),
        look_target=centre,
        eye_up=[0.0, 0.0, 1.0],
    )


def log_map(
    topo: TopoMap,
    *,
    sequence: Sequence | None = None,
    localization: LocalizationTrack | None = None,
    walls: np.ndarray | None = None,
    recording: rr.RecordingStream | None = None,
    max_similarity: int = 512,
    camera_every: int | None = None,
    blueprint: bool = True,
) -> None:
    """Log a map (and optionally its sequence and localization results) to a recording.

    Parameters
    ----------
    topo : TopoMap
    sequence : Sequence or None
        The mapping sequence (frames matched by name): keyframe images, keypoints (when the
        map keeps features), semantic masks and depth.
    localization : LocalizationTrack or None
        Results of localizing query frames against this map.
    walls : (K, 2, 2) float or None
        Floor-plan wall segments ``[[x0, y0], [x1, y1]]`` in the map's metres.
    recording : rerun.RecordingStream or None
        Where to log; None: rerun's current recording (``rerun.init``).
    max_similarity : int
        The similarity image keeps at most this many frames (evenly spaced) per side.
    camera_every : int or None
        Also log every k-th sequence frame at ``/camera`` on the frame timeline.
    blueprint : bool
        Send :func:`map_blueprint` as the recording's layout.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> rec = new_recording()
    >>> mem = rec.memory_recording()
    >>> log_map(demo_map(40), recording=rec)
    >>> rec.flush()
    >>> len(mem.drain_as_bytes()) > 1000
    True
    """
    rec = recording if recording is not None else rr.get_data_recording()
    if rec is None:
        raise InputError(None, "no rerun recording: call rerun.init(...) or pass recording=")
    if camera_every is not None and (camera_every < 1 or sequence is None):
        raise InputError(None, "camera_every needs a sequence and must be >= 1")
    if sequence is not None:
        _check_sequence(topo, sequence)
    if walls is not None:
        walls = np.asarray(walls, dtype=np.float64)
        if walls.ndim != 3 or walls.shape[1:] != (2, 2):
            raise InputError(None, f"walls must be (K, 2, 2), got shape {walls.shape}")
    if localization is not None:
        top = max(int(localization.predicted.max(initial=-1)), int(_max(localization.true)))
        if top >= topo.n_regions:
            raise InputError(
                None,
                f"localization names region {top} but the map has {topo.n_regions} regions "
                "(results of another map?)",
            )

    colours = palette(topo.n_regions)
    names = region_names(topo)
    rec.log(
        "/world",
        rr.ViewCoordinates.RIGHT_HAND_Z_UP,
        _annotation(names, colours),
        static=True,
    )
    if topo.positions is not None:
        _log_world(rec, topo, colours, names, walls)
    _log_stage_series(rec, topo)
    _log_region_graph(rec, topo, colours, names)
    _log_similarity(rec, topo, colours, max_similarity)
    _log_summary(rec, topo, names, localization)
    if sequence is not None:
        _log_keyframes(rec, topo, sequence, colours, names)
        if camera_every is not None:
            _log_camera(rec, topo, sequence, camera_every)
    if localization is not None:
        _log_localization(rec, topo, localization, colours, names)
    if blueprint:
        rec.send_blueprint(
            map_blueprint(
                topo,
                sequence=sequence,
                localization=localization,
                camera=camera_every is not None,
            )
        )


def save_rrd(
    topo: TopoMap,
    path: str | Path,
    *,
    sequence: Sequence | None = None,
    localization: LocalizationTrack | None = None,
    walls: np.ndarray | None = None,
    max_similarity: int = 512,
    camera_every: int | None = None,
) -> Path:
    """Write the map as an ``.rrd`` file with :func:`map_blueprint` as its default layout.

    Open it with ``rerun FILE.rrd`` (or ``topomap view``). Arguments as in :func:`log_map`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from topomap.viz.demo import demo_map
    >>> save_rrd(demo_map(40), pathlib.Path(tempfile.mkdtemp()) / "m.rrd").suffix
    '.rrd'
    """
    # rerun writes its file sink itself: record into a private folder, then hand the
    # finished file to the one output writer (atomic, through links, FIFOs and stdout)
    with tempfile.TemporaryDirectory(prefix="topomap-rrd-") as scratch, termination_raises():
        tmp = Path(scratch) / "map.rrd"
        rec = new_recording()
        bp = map_blueprint(
            topo, sequence=sequence, localization=localization, camera=camera_every is not None
        )
        rec.save(tmp, default_blueprint=bp)
        log_map(
            topo,
            sequence=sequence,
            localization=localization,
            walls=walls,
            recording=rec,
            max_similarity=max_similarity,
            camera_every=camera_every,
            blueprint=False,
        )
        rec.flush()
        # disconnect closes the file sink, which writes the footer the rrd reader indexes by
        rec.disconnect()
        with open(tmp, "rb") as src, open_output(path) as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
    return Path(path)


def spawn(topo: TopoMap, **kwargs) -> None:
    """Open the map in a native rerun viewer (a separate process). Keywords as :func:`log_map`."""
    rec = new_recording()
    bp = map_blueprint(
        topo,
        sequence=kwargs.get("sequence"),
        localization=kwargs.get("localization"),
        camera=kwargs.get("camera_every") is not None,
    )
    rec.spawn(default_blueprint=bp)
    log_map(topo, recording=rec, blueprint=False, **kwargs)
    rec.flush()


# ---------------------------------------------------------------- serving on loopback


@dataclass
class ViewerServer:
    """A ``rerun --serve-web`` process bound to 127.0.0.1, serving one ``.rrd`` file.

    Use as a context manager, or call :meth:`close`; both end the process group.

    Attributes
    ----------
    process : subprocess.Popen
    web_port, grpc_port : int
    log_path : Path
        The server's stdout and stderr.
    """

    process: subprocess.Popen
    web_port: int
    grpc_port: int
    log_path: Path
    temp_paths: list[Path] = field(default_factory=list)

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The web viewer, told where the recording is."""
        return f"http://127.0.0.1:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Block until the web viewer answers HTTP (raises on timeout or server exit)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"rerun exited with {self.process.returncode}: {self._log()}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.web_port}/", timeout=2):
                    return
            except OSError:
                time.sleep(0.2)
        raise TimeoutError(f"rerun web viewer not up after {timeout:.0f} s: {self._log()}")

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(timeout=10)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                try:
                    os.killpg(self.process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.process.wait(timeout=10)
        for p in self.temp_paths:
            shutil.rmtree(p, ignore_errors=True)

    def __enter__(self) -> ViewerServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-2000:]
        except OSError:
            return ""


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI binary shipped with rerun-sdk (``$RERUN_CLI_PATH`` wins)."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        exe = Path(spec.origin).parent / "rerun"
        if exe.exists():
            return str(exe)
    found = shutil.which("rerun")
    if found is None:
        raise InputError(None, "the rerun CLI is not installed (pip install rerun-sdk)")
    return found


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve_rrd(
    rrd: str | Path,
    *,
    web_port: int | None = None,
    grpc_port: int | None = None,
    env: dict[str, str] | None = None,
) -> ViewerServer:
    """Serve an ``.rrd`` to web browsers on 127.0.0.1 only; returns at once (see ``wait_ready``).

    rerun's Python ``serve_grpc``/``serve_web_viewer`` listen on every interface (0.0.0.0 in
    0.41) with no way to choose, so this runs the bundled ``rerun`` CLI with ``--bind``.

    Parameters
    ----------
    rrd : path
    web_port, grpc_port : int or None
        None: a free port each.
    env : dict or None
        Extra environment for the server (e.g. an ``XDG_CONFIG_HOME`` with analytics off).
    """
    rrd = Path(rrd)
    if not rrd.is_file():
        raise InputError(rrd, "no such recording")
    web_port = web_port or free_port()
    grpc_port = grpc_port or free_port()
    logdir = Path(tempfile.mkdtemp(prefix="topomap-rerun-"))
    log_path = logdir / "server.log"
    cmd = [
        rerun_executable(),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
        str(rrd),
    ]
    full_env = {**os.environ, "RERUN_TELEMETRY": os.environ.get("RERUN_TELEMETRY", "false")}
    full_env.update(env or {})
    with open(log_path, "wb") as log:
        # own session: close() ends the server and anything it started, nothing else
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=full_env,
            start_new_session=True,
        )
    return ViewerServer(proc, web_port, grpc_port, log_path, [logdir])


def serve(
    topo: TopoMap, *, web_port: int | None = None, grpc_port: int | None = None, **kwargs
) -> ViewerServer:
    """Write the map to a temporary ``.rrd`` and :func:`serve_rrd` it on loopback.

    Keywords as :func:`log_map`. The returned server deletes the file when closed.
    """
    tmp = Path(tempfile.mkdtemp(prefix="topomap-view-"))
    rrd = save_rrd(topo, tmp / "map.rrd", **kwargs)
    server = serve_rrd(rrd, web_port=web_port, grpc_port=grpc_port)
    server.temp_paths.append(tmp)
    return server


# ---------------------------------------------------------------- the parts of a map


def _annotation(labels: Iterable[str], colours: np.ndarray) -> rr.AnnotationContext:
    return rr.AnnotationContext(
        [
            rr.AnnotationInfo(id=i, label=label, color=[int(c) for c in colours[i]])
            for i, label in enumerate(labels)
        ]
    )


def _extent(positions: np.ndarray) -> float:
    span = np.ptp(positions[:, :2], axis=0) if len(positions) else np.zeros(2)
    return max(float(span.max()), 1.0)


def _frame_index(topo: TopoMap) -> list[rr.TimeColumn]:
    n = len(topo)
    return [
        rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(n)),
        rr.TimeColumn(TIME_TIMELINE, duration=np.asarray(topo.timestamps, dtype=np.float64)),
    ]


def _log_world(
    rec: rr.RecordingStream,
    topo: TopoMap,
    colours: np.ndarray,
    names: list[str],
    walls: np.ndarray | None,
) -> None:
    pos = np.asarray(topo.positions, dtype=np.float64)
    scale = _extent(pos)
    line_r, point_r = 0.003 * scale, 0.006 * scale
    regions = np.asarray(topo.regions, dtype=np.int64)

    if walls is not None:
        strips = [np.column_stack([w, np.zeros(2)]) for w in walls]
        rec.log(
            "/world/floor",
            rr.LineStrips3D(strips, radii=0.5 * line_r, colors=[[110, 110, 110]]),
            static=True,
        )
    # one strip per region run; each strip also reaches the next run's first frame so the path
    # stays unbroken where it changes colour
    # (a map of several sessions: one path per session, never joined across the gap)
    bounds = (
        np.cumsum([0, *(x["frames"] for x in topo.sessions)]) if topo.sessions else [0, len(pos)]
    )
    for k, (s0, s1) in enumerate(itertools.pairwise(bounds)):
        spans = [(a + s0, b + s0) for a, b in runs(regions[s0:s1])]
        strips = [pos[a : min(b + 1, s1)] for a, b in spans]
        run_regions = [int(regions[a]) for a, _ in spans]
        rec.log(
            "/world/trajectory" if len(bounds) == 2 else f"/world/trajectory/session{k}",
            rr.LineStrips3D(strips, radii=line_r, class_ids=run_regions, show_labels=False),
            static=True,
        )
    rec.log(
        "/world/frames",
        rr.Points3D(
            pos,
            radii=point_r,
            class_ids=regions,
            labels=[_shown(n) for n in topo.names],
            show_labels=False,
        ),
        static=True,
    )
    rr.send_columns(
        "/world/robot",
        indexes=_frame_index(topo),
        columns=rr.Points3D.columns(positions=pos, class_ids=regions),
        recording=rec,
    )
    rec.log(
        "/world/robot",
        rr.Points3D.from_fields(radii=3 * point_r, colors=[[20, 20, 20]]),
        static=True,
    )

    centroids = topo.region_positions()
    assert centroids is not None
    lift = np.array([0.0, 0.0, 0.02 * scale])  # keep nodes visible above the path
    rec.log(
        "/world/region_graph/nodes",
        rr.Points3D(
            centroids + lift,
            radii=2.5 * point_r,
            class_ids=np.arange(topo.n_regions),
            labels=names,
            show_labels=True,
        ),
        static=True,
    )
    edges = np.asarray(topo.transitions, dtype=np.int64).reshape(-1, 3)
    if len(edges):
        widths = 0.6 * line_r * (1 + np.log2(edges[:, 2].astype(np.float64)))
        rec.log(
            "/world/region_graph/edges",
            rr.LineStrips3D(
                [np.stack([centroids[a] + lift, centroids[b] + lift]) for a, b, _ in edges],
                radii=widths,
                colors=[[60, 60, 60]],
                labels=[f"{c}×" for c in edges[:, 2]],
                show_labels=False,
            ),
            static=True,
        )
    if len(topo.keyframes):
        kf = np.asarray(topo.keyframes, dtype=np.int64)
        rec.log(
            "/world/keyframes",
            rr.Points3D(
                pos[kf],
                radii=1.8 * point_r,
                colors=[[250, 250, 250]],
                labels=[f"keyframe {names[r]}: {_shown(topo.names[k])}" for r, k in enumerate(kf)],
                show_labels=False,
            ),
            static=True,
        )

    for key, labels in stage_labels(topo).items():
        n_labels = int(labels.max()) + 1 if labels.size else 0
        title = STAGES[key].split()[-1].rstrip("s")
        rec.log(
            f"/world/stages/{key}",
            _annotation([f"{title} {i}" for i in range(n_labels)], palette(n_labels)),
            rr.Points3D(pos, radii=1.6 * point_r, class_ids=labels, show_labels=False),
            static=True,
        )


def _log_stage_series(rec: rr.RecordingStream, topo: TopoMap) -> None:
    for key, labels in stage_labels(topo).items():
        _send_series(
            rec,
            f"/labels/{key}",
            rr.SeriesLines(names=STAGES[key]),
            _frame_index(topo),
            labels.astype(np.float64),
        )


def _log_region_graph(
    rec: rr.RecordingStream, topo: TopoMap, colours: np.ndarray, names: list[str]
) -> None:
    ids = [f"R{r}" for r in range(topo.n_regions)]
    counts = np.bincount(topo.regions, minlength=topo.n_regions)
    labels = [f"{names[r]} ({counts[r]})" for r in range(topo.n_regions)]
    centroids = topo.region_positions()
    positions = None
    if centroids is not None and topo.n_regions:
        # the graph view lays out in UI points with y down: scale the map to ~300 points (labels
        # keep their size, so a larger layout shrinks them when fitted) and
        # flip y so the graph reads like the map seen from above
        xy = centroids[:, :2] - centroids[:, :2].mean(axis=0)
        span = max(float(np.ptp(xy, axis=0).max()), 1e-9)
        positions = np.column_stack([xy[:, 0], -xy[:, 1]]) * (300.0 / span)
    radii = 6.0 + 10.0 * np.sqrt(counts / max(int(counts.max(initial=1)), 1))
    rec.log(
        "/region_graph",
        rr.GraphNodes(
            ids, positions=positions, colors=colours, labels=labels, show_labels=True, radii=radii
        ),
        static=True,
    )
    edges = np.asarray(topo.transitions, dtype=np.int64).reshape(-1, 3)
    rec.log(
        "/region_graph",
        rr.GraphEdges([(ids[a], ids[b]) for a, b, _ in edges], graph_type="undirected"),
        static=True,
    )


def _log_similarity(
    rec: rr.RecordingStream, topo: TopoMap, colours: np.ndarray, max_size: int
) -> None:
    if topo.signatures is None or len(topo) == 0:
        return
    S, frames = similarity_image(topo, max_size)

    rec.log("/similarity/matrix", rr.Image(colormap(S, S_MIN, 1.0)), static=True)
    # diagonal blocks of the region runs, in the kept frames' pixel coordinates
    kept_regions = np.asarray(topo.regions)[frames]
    spans = runs(kept_regions)
    rec.log(
        "/similarity/regions",
        rr.Boxes2D(
            mins=[[a, a] for a, _ in spans],
            sizes=[[b - a, b - a] for a, b in spans],
            colors=[colours[int(kept_regions[a])] for a, _ in spans],
            labels=[f"R{int(kept_regions[a])}" for a, _ in spans],
            show_labels=False,
            draw_order=10.0,
        ),
        static=True,
    )


def _log_summary(
    rec: rr.RecordingStream,
    topo: TopoMap,
    names: list[str],
    localization: LocalizationTrack | None,
) -> None:
    counts = np.bincount(topo.regions, minlength=topo.n_regions)
    lines = [
        f"# Map of `{topo.source or 'a sequence'}`",
        "",
        "| frames | communities | pieces | groups | regions | transitions | modularity |",
        "|---|---|---|---|---|---|---|",
        f"| {len(topo)} | {len(np.unique(topo.communities))} | {len(np.unique(topo.pieces))} "
        f"| {len(np.unique(topo.groups))} | {topo.n_regions} | {len(topo.transitions)} "
        f"| {topo.modularity:.3f} |",
        "",
        "| region | frames | keyframe |",
        "|---|---|---|",
    ]
    lines += [
        f"| {names[r]} | {counts[r]} | `{_shown(topo.names[int(topo.keyframes[r])])}` |"
        for r in range(topo.n_regions)
    ]
    if localization is not None:
        acc = localization.accuracy()
        lines += ["", f"Localization: {len(localization)} query frames"]
        if acc is not None:
            lines[-1] += f", accuracy {acc:.1%}"
    if topo.config:
        lines += ["", "Config: " + ", ".join(f"`{k}={v}`" for k, v in sorted(topo.config.items()))]
    rec.log("/summary", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)


def _shown(name: str) -> str:
    """A frame name as rerun text: bytes of a non-UTF-8 file name as ``\\xNN`` escapes."""
    return name.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def _frames_in(topo: TopoMap, seq: Sequence) -> list[int | None]:
    """Per map frame, the index of the same frame in ``seq`` (None: not there).

    Frames are matched by name; in a map of several sessions, whose traverses may reuse
    names, also by timestamp (a frame of another session is not there).
    """
    index = {name: i for i, name in enumerate(seq.names)}
    found = [index.get(n) for n in topo.names]
    if not topo.sessions:
        return found
    ts = np.asarray(seq.timestamps, np.float64)
    return [
        i if i is not None and abs(ts[i] - float(topo.timestamps[f])) <= 1e-6 else None
        for f, i in enumerate(found)
    ]


def _check_sequence(topo: TopoMap, seq: Sequence) -> None:
    """Refuse a sequence without the map's keyframes; warn when it is not the map's own.

    Frames are matched by name, and another run can reuse the names (a later traverse of
    the same route): the frames' timestamps, poses and image size tell.
    """
    at = _frames_in(topo, seq)
    if not any(at[int(k)] is not None for k in topo.keyframes):
        raise InputError(
            seq.source or None,
            f"none of the map's {topo.n_regions} keyframes is a frame of this sequence "
            "(pass the sequence the map was built from)",
        )
    shared = [(f, i) for f, i in enumerate(at) if i is not None]
    mine = np.array([f for f, _ in shared], np.int64)
    theirs = np.array([i for _, i in shared], np.int64)
    problems = []
    if len(shared) < len(topo):
        problems.append(f"{len(topo) - len(shared)} of the map's {len(topo)} frames are missing")
    ts = np.asarray(seq.timestamps, np.float64)[theirs]
    if not np.allclose(ts, np.asarray(topo.timestamps)[mine], rtol=0, atol=1e-6):
        problems.append("the timestamps differ")
    if topo.positions is not None and seq.positions is not None:
        pos = np.asarray(seq.positions, np.float64)[theirs]
        if not np.allclose(pos, np.asarray(topo.positions)[mine], rtol=0, atol=1e-6):
            problems.append("the poses differ")
    if topo.image_size is not None:
        h, w = seq.image(int(theirs[0])).shape[:2]
        if (w, h) != tuple(topo.image_size):
            problems.append(
                f"its frames are {w} x {h}, the map's {topo.image_size[0]} x {topo.image_size[1]}"
            )
    if problems:
        warnings.warn(
            f"{seq.source or 'the sequence'}: not the sequence this map was built from "
            f"({'; '.join(problems)}): the images shown may not be the map's frames",
            TopomapWarning,
            stacklevel=3,
        )


def _class_context(seq: Sequence) -> rr.AnnotationContext:
    ids = sorted(seq.classes)
    colours = palette(max(ids, default=-1) + 1)
    return rr.AnnotationContext(
        [
            rr.AnnotationInfo(id=i, label=seq.classes[i], color=[int(c) for c in colours[i]])
            for i in ids
        ]
    )


def _mask_image(mask: np.ndarray) -> np.ndarray:
    if mask.min(initial=0) < 0 or mask.max(initial=0) > np.iinfo(np.uint16).max:
        raise InputError(None, "semantic mask class ids must be in [0, 65535]")
    return mask.astype(np.uint16)


def _log_frame_views(
    rec: rr.RecordingStream, base: str, seq: Sequence, i: int, *, static: bool
) -> tuple[int, int]:
    """Image, semantic mask (over it) and depth (below it) of frame ``i`` under ``base``."""
    bgr = seq.image(i)
    h, w = bgr.shape[:2]
    # JPEG keeps an rrd of many keyframes small; the viewer decodes it natively
    image = rr.Image(bgr, color_model="BGR").compress(jpeg_quality=85)
    rec.log(f"{base}/image", image, static=static)
    if seq.mask_paths is not None:
        mask = rr.SegmentationImage(_mask_image(seq.mask(i)), opacity=0.45, draw_order=5.0)
        rec.log(f"{base}/image/mask", mask, static=static)
    if seq.depth_paths is not None:
        rec.log(f"{base}/depth", rr.Transform3D(translation=[0.0, float(h), 0.0]), static=static)
        depth = rr.DepthImage(seq.depth(i), meter=1.0, colormap="turbo")
        rec.log(f"{base}/depth", depth, static=static)
    return h, w


def caption_band(text: str, width: int, colour: np.ndarray) -> np.ndarray:
    """(H, width, 3) uint8 RGB: ``text`` in white on a band of ``colour`` (darkened), the
    text shrunk to fit; H is a sixth of ``width`` (at least 14 pixels).

    Examples
    --------
    >>> band = caption_band("R0 kitchen", 320, np.array([200, 40, 40], np.uint8))
    >>> band.shape, bool(band.max() == 255)
    ((53, 320, 3), True)
    """
    h = max(14, round(width / 6))
    band = np.empty((h, width, 3), np.uint8)
    band[:] = (np.asarray(colour, np.float64) * 0.55).astype(np.uint8)
    if text:
        font = cv2.FONT_HERSHEY_SIMPLEX
        scale = h / 40.0
        (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
        if tw > 0.94 * width:
            scale *= 0.94 * width / tw
            (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
        thick = max(1, round(scale * 1.5))
        org = (max(0, (width - tw) // 2), (h + th) // 2)
        cv2.putText(band, text, org, font, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return band


def _log_keyframes(
    rec: rr.RecordingStream,
    topo: TopoMap,
    seq: Sequence,
    colours: np.ndarray,
    names: list[str],
) -> None:
    at = _frames_in(topo, seq)
    if seq.classes:
        rec.log("/keyframes", _class_context(seq), static=True)
    # a contact sheet: one cell per region, image on top and depth below it when present
    found = [(r, at[int(k)]) for r, k in enumerate(topo.keyframes)]
    cells = [(r, i) for r, i in found if i is not None]
    first = seq.image(cells[0][1])
    h, w = first.shape[:2]
    rows_per_cell = 2 if seq.depth_paths is not None else 1
    cols = max(1, int(np.ceil(np.sqrt(len(cells) * h / w * rows_per_cell))))
    gap = 1.15 * caption_band("", w, np.zeros(3, np.uint8)).shape[0]  # the caption above
    for j, (r, i) in enumerate(cells):
        base = f"/keyframes/R{r}"
        x, y = (j % cols) * (w + gap), (j // cols) * (rows_per_cell * h + gap)
        rec.log(base, rr.Transform3D(translation=[x, y, 0.0]), static=True)
        ih, iw = _log_frame_views(rec, base, seq, i, static=True)
        rec.log(
            f"{base}/outline",
            rr.Boxes2D(
                mins=[[0, 0]],
                sizes=[[iw, ih]],
                colors=[colours[r]],
                radii=0.01 * w,
                draw_order=20.0,
            ),
            static=True,
        )
        # the caption is drawn into an image band above the cell: it scales with the images
        # (a text label is drawn at a fixed screen size, and over the images once the panel
        # shows many small cells)
        band = caption_band(f"{names[r]}  {_shown(seq.names[i])}", iw, colours[r])
        rec.log(
            f"{base}/caption",
            rr.Transform3D(translation=[0.0, -float(band.shape[0]), 0.0]),
            static=True,
        )
        rec.log(f"{base}/caption", rr.Image(band, color_model="RGB"), static=True)
        if topo.features is not None:
            kp = topo.features.frame_keypoints(int(topo.keyframes[r]))
            rec.log(
                f"{base}/image/keypoints",
                rr.Points2D(kp, radii=0.006 * w, colors=[colours[r]], draw_order=15.0),
                static=True,
            )


def _log_camera(rec: rr.RecordingStream, topo: TopoMap, seq: Sequence, every: int) -> None:
    at = _frames_in(topo, seq)
    if seq.classes:
        rec.log("/camera", _class_context(seq), static=True)
    for f in range(0, len(topo), every):
        i = at[f]
        if i is None:
            continue
        rec.set_time(FRAME_TIMELINE, sequence=f)
        rec.set_time(TIME_TIMELINE, duration=float(topo.timestamps[f]))
        _log_frame_views(rec, "/camera", seq, i, static=False)
    rec.reset_time()


def _send_series(
    rec: rr.RecordingStream,
    path: str,
    style: rr.SeriesLines | rr.SeriesPoints,
    indexes: list[rr.TimeColumn],
    scalars: np.ndarray,
) -> None:
    """A scalar time series at ``path``: its style once (static), then all its values."""
    rec.log(path, style, static=True)
    rr.send_columns(
        path, indexes=indexes, columns=rr.Scalars.columns(scalars=scalars), recording=rec
    )


def _log_localization(
    rec: rr.RecordingStream,
    topo: TopoMap,
    loc: LocalizationTrack,
    colours: np.ndarray,
    names: list[str],
) -> None:
    q = len(loc)
    idx = [rr.TimeColumn(QUERY_TIMELINE, sequence=np.arange(q))]
    if loc.timestamps is not None:
        idx.append(rr.TimeColumn("query_time", duration=loc.timestamps))
    _send_series(
        rec,
        "/localization/region/predicted",
        rr.SeriesPoints(names="predicted", colors=[[214, 39, 40]], markers="circle"),
        idx,
        _gaps(loc.predicted),
    )
    if loc.true is not None:
        _send_series(
            rec,
            "/localization/region/true",
            rr.SeriesLines(names="true", colors=[[40, 40, 40]]),
            idx,
            _gaps(loc.true),
        )
    _send_series(
        rec,
        "/localization/confidence",
        rr.SeriesLines(names="confidence", colors=[[31, 119, 180]]),
        idx,
        loc.confidence,
    )
    rr.send_columns(
        "/localization/frame",
        indexes=idx,
        columns=rr.TextDocument.columns(text=[_loc_text(loc, k, names) for k in range(q)]),
        recording=rec,
    )
    centroids = topo.region_positions()
    ok = (loc.predicted >= 0) & (loc.predicted < topo.n_regions)
    if centroids is not None and ok.any():
        scale = _extent(np.asarray(topo.positions))
        rows = np.flatnonzero(ok)
        rr.send_columns(
            "/world/localization",
            indexes=[rr.TimeColumn(QUERY_TIMELINE, sequence=rows)],
            columns=rr.Points3D.columns(
                positions=centroids[loc.predicted[rows]] + [0.0, 0.0, 0.05 * scale],
                class_ids=loc.predicted[rows],
                labels=[f"query {_shown(loc.names[k])} → {names[loc.predicted[k]]}" for k in rows],
            ),
            recording=rec,
        )
        rec.log(
            "/world/localization",
            rr.Points3D.from_fields(radii=0.025 * scale, show_labels=True),
            static=True,
        )


def _max(a: np.ndarray | None) -> int:
    return -1 if a is None else int(a.max(initial=-1))


def _gaps(regions: np.ndarray) -> np.ndarray:
    """Region ids as floats, with "none" (-1) as NaN: a gap in the plot, not a region."""
    out = regions.astype(np.float64)
    out[regions < 0] = np.nan
    return out


def _loc_text(loc: LocalizationTrack, k: int, names: list[str]) -> str:
    def region(r: int) -> str:
        return names[r] if 0 <= r < len(names) else "none"

    text = f"query `{_shown(loc.names[k])}`: predicted {region(int(loc.predicted[k]))}"
    if loc.true is not None:
        text += f", true {region(int(loc.true[k]))}"
    return text + f", confidence {loc.confidence[k]:.3f}"
