"""The synthetic world: topomap's embedded demo data set with full ground truth.

A COLD-Freiburg-like floor (corridor, stairwell, toilet, one- and two-person offices, kitchen,
printer area; real scale), procedurally textured, seen by a robot that drives a fixed route
through every room. It renders RGB, depth and semantic masks under three conditions
(``cloudy``, ``sunny``, ``night``) and records true poses, drifting odometry and place labels.

Seeds
-----
``world_seed`` (default 0) draws the textures and decor: it is the building, and the same for
every run. ``seed`` and ``traverse`` draw the run: path deviations, speed and pauses, odometry
errors and sensor noise, each from ``np.random.default_rng([seed, traverse, stream])``. So
``traverse=0`` and ``traverse=1`` of one ``seed`` are two runs through the same building, and
the floor plan itself (room sizes, doors, furniture) never changes.

Quick start (in memory)::

    from topomap.sim import build_world, Renderer, trajectory
    world = build_world()
    run = trajectory(world, 1600, seed=0, traverse=0)
    view = Renderer(world).render(run.poses[0], "night")   # View(rgb, depth, mask)

On disk: :func:`simulate` (CLI ``topomap simulate OUT_DIR``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from topomap.sim.conditions import CONDITIONS, Condition, get_condition
from topomap.sim.export import write_sequence
from topomap.sim.plan import Box, Door, FloorPlan, Room, Segment, freiburg_plan
from topomap.sim.render import Camera, Renderer, View
from topomap.sim.textures import CLASSES
from topomap.sim.trajectory import (
    NO_ODOMETRY_NOISE,
    ROUTE,
    Motion,
    OdometryNoise,
    Trajectory,
    plan_trajectory,
)
from topomap.sim.world import World, build_world

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "CLASSES",
    "CONDITIONS",
    "NO_ODOMETRY_NOISE",
    "ROUTE",
    "Box",
    "Camera",
    "Condition",
    "Door",
    "FloorPlan",
    "Motion",
    "OdometryNoise",
    "Renderer",
    "Room",
    "Segment",
    "Trajectory",
    "View",
    "World",
    "build_world",
    "freiburg_plan",
    "get_condition",
    "plot_world",
    "simulate",
    "trajectory",
]


def trajectory(
    world: World,
    frames: int = 1600,
    *,
    seed: int = 0,
    traverse: int = 0,
    motion: Motion | None = None,
    odometry: OdometryNoise | None = None,
) -> Trajectory:
    """Run (``seed``, ``traverse``) of the robot through ``world``, sampled at ``frames`` frames.

    The whole route is always driven (about 110 m in about 310 s); ``frames`` sets the frame
    rate (1600 frames is about 5 Hz, as in COLD).

    Examples
    --------
    >>> run = trajectory(build_world(), 200, seed=3, traverse=1)
    >>> len(run), run.poses.shape, sorted(set(run.labels))
    (200, (200, 3), ['1PO', '2PO', 'CR', 'KT', 'PA', 'ST', 'TL'])
    """
    return plan_trajectory(
        world.plan,
        frames,
        seed=seed,
        traverse=traverse,
        motion=motion,
        odometry=odometry,
        clearance_fn=world.clearance,
    )


def simulate(
    out_dir: str | Path,
    *,
    frames: int = 1600,
    condition: str = "cloudy",
    traverse: int = 0,
    seed: int = 0,
    width: int = 320,
    height: int = 240,
    world_seed: int = 0,
    building: str = "freiburg",
    motion: Motion | None = None,
    odometry: OdometryNoise | None = None,
    overwrite: bool = False,
    quiet: bool = False,
) -> Path:
    """Render one run of the synthetic world into a topomap sequence folder.

    Parameters
    ----------
    out_dir : path
        Folder to create (``images/``, ``masks/``, ``depth/``, ``poses.csv`` = odometry,
        ``gt_poses.csv`` = true poses, ``labels.txt``, ``classes.json``, ``manifest.json``).
        It is written to a temporary sibling and renamed into place when complete.
    frames : int
        Number of frames spread evenly in time over the whole route (1600: about 5 Hz).
    condition : str
        ``"cloudy"``, ``"sunny"`` or ``"night"``.
    traverse : int
        0 for the mapping run; 1, 2, ... for later runs of the same route (other timing, small
        path deviations, timestamps one day later each).
    seed : int
        Seeds the run (path deviations, timing, odometry drift, sensor noise).
    width, height : int
        Image size in pixels.
    world_seed : int
        For ``building="freiburg"``: seeds the textures (0 is the default world); for
        ``"random"``: seeds the whole building (floor plan, room styles, textures).
    building : str
        ``"freiburg"`` (the embedded scale model of COLD-Freiburg) or ``"random"`` (a
        procedural office floor, :func:`topomap.sim.buildings.random_plan`; its plan is
        recorded in ``manifest.json``).
    motion, odometry : optional
        Robot motion and odometry-noise models (defaults: :class:`Motion`,
        :class:`OdometryNoise`); pass :data:`NO_ODOMETRY_NOISE` for perfect odometry.
    overwrite : bool
        Replace ``out_dir`` if it holds a previous topomap sequence (never another folder).
    quiet : bool
        No progress bar.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    InputError
        Bad arguments, or ``out_dir`` exists and may not be replaced.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = simulate(pathlib.Path(tempfile.mkdtemp()) / "seq", frames=4, width=64, height=48,
    ...                quiet=True)
    >>> sorted(p.name for p in out.iterdir())  # doctest: +NORMALIZE_WHITESPACE
    ['classes.json', 'depth', 'gt_poses.csv', 'images', 'labels.txt', 'manifest.json',
     'masks', 'poses.csv']
    """
    return write_sequence(
        out_dir,
        frames=frames,
        condition=condition,
        traverse=traverse,
        seed=seed,
        world_seed=world_seed,
        building=building,
        width=width,
        height=height,
        motion=motion,
        odometry=odometry,
        overwrite=overwrite,
        quiet=quiet,
    )


def plot_world(*args: Any, **kwargs: Any) -> Figure:
    """See :func:`topomap.sim.plot.plot_world` (imported lazily: matplotlib is slow to load)."""
    from topomap.sim.plot import plot_world as _plot_world

    return _plot_world(*args, **kwargs)
