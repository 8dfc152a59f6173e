"""Pictures of the synthetic world: the floor plan with a run coloured by place, and frames
under the three conditions (matplotlib, Agg backend; used for ``docs/sim_world.png``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from topomap.io.outputs import save_figure
from topomap.sim.render import Camera, Renderer
from topomap.sim.trajectory import Trajectory
from topomap.sim.world import World

_COLOURS = {
    "CR": "#4e79a7",
    "ST": "#f28e2b",
    "TL": "#e15759",
    "1PO": "#76b7b2",
    "2PO": "#59a14f",
    "KT": "#edc948",
    "PA": "#b07aa1",
}


def plot_world(
    world: World,
    run: Trajectory,
    *,
    frame: int | None = None,
    conditions: tuple[str, ...] = ("cloudy", "sunny", "night"),
    camera: Camera | None = None,
    truth: bool = True,
    path: str | Path | None = None,
) -> Figure:
    """Floor plan with ``run`` coloured by true place (odometry dashed), and one frame of the
    run rendered under each of ``conditions`` (plus its mask and depth when ``truth``); saved
    to ``path`` when given.

    Examples
    --------
    >>> from topomap.sim import build_world, trajectory
    >>> w = build_world()
    >>> fig = plot_world(w, trajectory(w, 100), camera=Camera(width=80, height=60))
    >>> len(fig.axes)
    6
    """
    n = len(conditions) + (2 if truth else 0)
    fig = Figure(figsize=(13, 7.2), dpi=110)
    grid = fig.add_gridspec(2, n, height_ratios=[2.5, 1.0], hspace=0.3, wspace=0.04)
    ax = fig.add_subplot(grid[0, :])
    plan = world.plan
    for r in plan.rooms:
        ax.add_patch(
            Rectangle(
                (r.x0, r.y0),
                r.x1 - r.x0,
                r.y1 - r.y0,
                color=_COLOURS.get(r.label, "#ccc"),
                alpha=0.12,
                lw=0,
            )
        )
        w_, d_ = r.size
        box = {"facecolor": "white", "alpha": 0.75, "lw": 0, "pad": 1}
        ax.text(
            r.x0 + 0.1,
            r.y1 - 0.1,
            f"{r.label} {w_:.1f}×{d_:.1f} m",
            ha="left",
            va="top",
            fontsize=6.5,
            bbox=box,
            zorder=5,
        )
    for s in world.segments:
        if s.kind == "lintel":
            continue
        (ax_, ay), (bx, by) = s.a, s.b
        style = {"wall": ("#222", 1.6), "jamb": ("#222", 1.6), "box": ("#8c6d46", 1.2)}[s.kind]
        ax.plot([ax_, bx], [ay, by], color=style[0], lw=style[1], solid_capstyle="butt")
    for x0, y0, x1, y1 in world.windows:
        ax.plot([x0, x1], [y0, y1], color="#7fb8e6", lw=3.5, solid_capstyle="butt")
    p, labels = run.poses, np.array(run.labels)
    ax.plot(run.odometry[:, 0], run.odometry[:, 1], "--", color="#999", lw=0.8, label="odometry")
    for lab in plan.labels:
        m = labels == lab
        name = f"{lab} {plan.room(lab).name}"
        ax.scatter(p[m, 0], p[m, 1], s=3, color=_COLOURS.get(lab, "k"), label=name, zorder=3)
    k = len(p) // 2 if frame is None else frame
    ax.annotate(
        "",
        xy=(p[k, 0] + 0.8 * np.cos(p[k, 2]), p[k, 1] + 0.8 * np.sin(p[k, 2])),
        xytext=(p[k, 0], p[k, 1]),
        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.5},
        zorder=4,
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, markerscale=3)
    ax.set_title(
        f"synthetic world: {len(plan.rooms)} places, run of {len(p)} frames, "
        f"{run.length:.0f} m in {run.duration:.0f} s; below: frame {k} (arrow)",
        fontsize=9,
    )
    renderer = Renderer(world, camera or Camera())
    panels: list[tuple[str, np.ndarray, dict[str, Any]]] = [
        (c, renderer.render(p[k], c, noise_seed=k).rgb, {}) for c in conditions
    ]
    if truth:
        view = renderer.render(p[k], conditions[0], noise_seed=None)
        panels.append(("mask (class ids)", view.mask, {"cmap": "tab10", "vmin": 0, "vmax": 9}))
        panels.append(("depth (m)", view.depth, {"cmap": "magma_r", "vmin": 0, "vmax": 8}))
    for i, (title, img, kw) in enumerate(panels):
        a = fig.add_subplot(grid[1, i])
        a.imshow(img, interpolation="nearest", **kw)
        a.set_title(title, fontsize=9)
        a.axis("off")
    if path is not None:
        save_figure(fig, path, bbox_inches="tight")
    return fig


def plot_places(
    world: World,
    run: Trajectory,
    *,
    condition: str = "cloudy",
    camera: Camera | None = None,
    path: str | Path | None = None,
) -> Figure:
    """One frame per place (the middle of its longest visit), in plan order.

    Examples
    --------
    >>> from topomap.sim import build_world, trajectory
    >>> w = build_world()
    >>> len(plot_places(w, trajectory(w, 100), camera=Camera(width=48, height=36)).axes)
    7
    """
    renderer = Renderer(world, camera or Camera())
    labels = list(run.labels)
    fig = Figure(figsize=(2.2 * len(world.labels), 2.0), dpi=110)
    axes = fig.subplots(1, len(world.labels))
    for a, lab in zip(np.atleast_1d(axes), world.labels, strict=True):
        best, start = (0, 0), None
        for i in range(len(labels) + 1):
            inside = i < len(labels) and labels[i] == lab
            if inside and start is None:
                start = i
            if not inside and start is not None:
                best = max(best, (i - start, (start + i) // 2))
                start = None
        k = best[1]
        a.imshow(renderer.render(run.poses[k], condition, noise_seed=k).rgb)
        a.set_title(f"{lab}: {world.plan.room(lab).name}", fontsize=8)
        a.axis("off")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, bbox_inches="tight")
    return fig
