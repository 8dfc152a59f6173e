"""Static figures of a map with matplotlib, for people without rerun and for the docs.

Figures are made with the object API (:class:`matplotlib.figure.Figure`, rendered by Agg), so
nothing touches pyplot's global state or needs a display.

Examples
--------
>>> import tempfile, pathlib
>>> from topomap.viz.demo import demo_map
>>> out = plot_map(demo_map(), pathlib.Path(tempfile.mkdtemp()) / "map.png")
>>> out.suffix
'.png'
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Protocol

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from topomap.io.outputs import save_figure
from topomap.types import TopoMap
from topomap.viz.colors import palette
from topomap.viz.common import runs, similarity_image

_FLOOR = "#f4f1ea"  # a warm light grey: reads as a floor under the coloured path
_WALL = "#6b6b6b"


class _Segment(Protocol):
    @property
    def a(self) -> tuple[float, float]: ...
    @property
    def b(self) -> tuple[float, float]: ...


class _Plan(Protocol):
    def segments(self) -> Iterable[_Segment]: ...


def walls_from_plan(plan: _Plan) -> np.ndarray:
    """(K, 2, 2) wall and furniture segments seen from above, from a floor plan.

    ``plan`` is anything with ``segments()`` returning items with ``a``, ``b`` and ``kind``
    (:class:`topomap.sim.plan.FloorPlan`). Lintels are left out: seen from above they would
    close the door gaps.

    Examples
    --------
    >>> from topomap.sim.plan import freiburg_plan
    >>> walls_from_plan(freiburg_plan()).shape[1:]
    (2, 2)
    """
    segs = [s for s in plan.segments() if getattr(s, "kind", "") != "lintel"]
    return np.array([[s.a, s.b] for s in segs], dtype=np.float64).reshape(-1, 2, 2)


def plot_map(
    topo: TopoMap,
    path: str | Path | None = None,
    *,
    walls: np.ndarray | None = None,
    max_similarity: int = 512,
    dpi: int = 120,
) -> Path | Figure:
    """The map in three panels: path by region over the floor, region graph, similarity matrix.

    Parameters
    ----------
    topo : TopoMap
    path : path or None
        Where to save (format from the suffix: png, pdf, svg). None: return the figure.
    walls : (K, 2, 2) or None
        Floor-plan segments to draw under the path (see :func:`walls_from_plan`).
    max_similarity : int
        The similarity panel keeps at most this many evenly spaced frames.
    dpi : int

    Returns
    -------
    Path when ``path`` is given, else the :class:`~matplotlib.figure.Figure`.

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> fig = plot_map(demo_map(80))
    >>> [ax.get_title() for ax in fig.axes][:3]
    ['Trajectory by region', 'Region graph', 'Similarity matrix']
    """
    fig = Figure(figsize=(16, 5.2), dpi=dpi, layout="constrained")
    ax_map, ax_graph, ax_sim = fig.subplots(1, 3, width_ratios=[1.25, 1.0, 0.95])
    colours = palette(topo.n_regions) / 255.0
    draw_trajectory(ax_map, topo, topo.regions, colours, walls=walls)
    ax_map.set_title("Trajectory by region")
    draw_region_graph(ax_graph, topo, colours, walls=walls)
    ax_graph.set_title("Region graph")
    draw_similarity(ax_sim, topo, colours, max_size=max_similarity)
    ax_sim.set_title("Similarity matrix")
    fig.suptitle(
        f"{topo.source or 'map'}: {len(topo)} frames, {topo.n_regions} regions, "
        f"{len(topo.transitions)} transitions"
    )
    return _finish(fig, path)


def plot_stages(
    topo: TopoMap,
    path: str | Path | None = None,
    *,
    walls: np.ndarray | None = None,
    dpi: int = 120,
) -> Path | Figure:
    """The four pipeline stages side by side (the paper's Fig. 2 a-d).

    Examples
    --------
    >>> from topomap.viz.demo import demo_map
    >>> [ax.get_title()[:3] for ax in plot_stages(demo_map(80)).axes]
    ['(a)', '(b)', '(c)', '(d)']
    """
    stages = [
        ("(a) Louvain communities", topo.communities),
        ("(b) temporal pieces", topo.pieces),
        ("(c) merged groups", topo.groups),
        ("(d) final regions", topo.regions),
    ]
    fig = Figure(figsize=(16, 4.4), dpi=dpi, layout="constrained")
    for ax, (title, labels) in zip(fig.subplots(1, 4), stages, strict=True):
        labels = np.asarray(labels, dtype=np.int64)
        k = int(labels.max()) + 1 if labels.size else 0
        draw_trajectory(ax, topo, labels, palette(k) / 255.0, walls=walls, annotate=False)
        ax.set_title(f"{title}: {len(np.unique(labels))}")
    return _finish(fig, path)


def draw_trajectory(
    ax: Axes,
    topo: TopoMap,
    labels: np.ndarray,
    colours: np.ndarray,
    *,
    walls: np.ndarray | None = None,
    annotate: bool = True,
) -> None:
    """The path seen from above, each frame coloured by ``labels`` (region ids by default).

    Without poses, the labels are drawn against the frame index instead.
    """
    labels = np.asarray(labels, dtype=np.int64)
    if topo.positions is None:
        ax.scatter(np.arange(len(labels)), labels, c=colours[labels], s=6, linewidths=0)
        ax.set_xlabel("frame")
        ax.set_ylabel("label")
        return
    xy = np.asarray(topo.positions)[:, :2]
    _floor(ax, xy, walls)
    ax.plot(xy[:, 0], xy[:, 1], color="#999999", lw=0.6, zorder=2)
    ax.scatter(xy[:, 0], xy[:, 1], c=colours[labels], s=9, linewidths=0, zorder=3)
    if annotate:
        centroids = topo.region_positions()
        assert centroids is not None
        for r, (x, y, _) in enumerate(centroids):
            ax.annotate(
                f"R{r}",
                (x, y),
                ha="center",
                va="center",
                fontsize=8,
                weight="bold",
                color="white",
                bbox={"boxstyle": "round,pad=0.2", "fc": colours[r], "ec": "none"},
                zorder=5,
            )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_region_graph(
    ax: Axes, topo: TopoMap, colours: np.ndarray, *, walls: np.ndarray | None = None
) -> None:
    """Region nodes (size ~ frames) at their centroids, edges (width ~ transitions)."""
    import networkx as nx

    g = topo.region_graph()
    if topo.positions is not None:
        pos = {r: (d["x"], d["y"]) for r, d in g.nodes(data=True)}
        _floor(ax, np.asarray(topo.positions)[:, :2], walls)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    else:
        # no poses: a seeded spring layout, so the same map always draws the same
        pos = nx.spring_layout(g, seed=0, weight="weight")
        ax.set_axis_off()
    counts = np.array([g.nodes[r]["n_frames"] for r in g.nodes])
    weights = np.array([d["weight"] for _, _, d in g.edges(data=True)], dtype=np.float64)
    for (a, b), w in zip(g.edges(), weights, strict=True):
        (xa, ya), (xb, yb) = pos[a], pos[b]
        ax.plot([xa, xb], [ya, yb], color="#444444", lw=0.8 + 1.2 * np.log2(w), zorder=3)
        if w > 1:
            ax.text(
                (xa + xb) / 2,
                (ya + yb) / 2,
                f"{int(w)}",
                fontsize=7,
                zorder=4,
                ha="center",
                va="center",
                color="#222222",
                bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8},
            )
    nodes = list(g.nodes)
    xy = np.array([pos[r] for r in nodes]).reshape(-1, 2)
    sizes = 60 + 440 * np.sqrt(counts / max(int(counts.max(initial=1)), 1))
    ax.scatter(
        xy[:, 0], xy[:, 1], s=sizes, c=colours[nodes], edgecolors="black", linewidths=0.6, zorder=5
    )
    for r, (x, y) in zip(nodes, xy, strict=True):
        ax.text(x, y, f"R{r}", ha="center", va="center", fontsize=7, zorder=6, weight="bold")


def draw_similarity(ax: Axes, topo: TopoMap, colours: np.ndarray, *, max_size: int = 512) -> None:
    """The similarity matrix of the map's signatures, region runs marked on the diagonal."""
    from matplotlib.patches import Rectangle

    from topomap.similarity import S_MIN

    n = len(topo)
    S, _ = similarity_image(topo, max_size)
    extent = (-0.5, n - 0.5, n - 0.5, -0.5)  # axes in frame numbers even when subsampled
    im = ax.imshow(S, vmin=S_MIN, vmax=1.0, cmap="viridis", extent=extent, interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="S")
    regions = np.asarray(topo.regions)
    for a, b in runs(regions):
        ax.add_patch(
            Rectangle(
                (a - 0.5, a - 0.5), b - a, b - a, fill=False, lw=1.2, ec=colours[int(regions[a])]
            )
        )
    ax.set_xlabel("frame")
    ax.set_ylabel("frame")


def _floor(ax: Axes, xy: np.ndarray, walls: np.ndarray | None) -> None:
    ax.set_facecolor(_FLOOR)
    if walls is not None and len(walls):
        w = np.asarray(walls, dtype=np.float64)
        from matplotlib.collections import LineCollection

        # an (M, 2, 2) array is a sequence of segments (the stubs take typing Sequences only)
        segments = LineCollection(w, colors=_WALL, linewidths=1.2, zorder=1)  # type: ignore[arg-type]
        ax.add_collection(segments)
        pts = np.concatenate([w.reshape(-1, 2), xy])
    else:
        ax.grid(True, color="white", lw=1.0, zorder=0)
        pts = xy
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.04 * max(float((hi - lo).max()), 1.0)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")


def _finish(fig: Figure, path: str | Path | None) -> Path | Figure:
    if path is None:
        return fig
    return save_figure(fig, path)
