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

import atexit
import functools
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from topomap.sim.conditions import CONDITIONS, Condition, get_condition
from topomap.sim.export import simulate, trajectory
from topomap.sim.plan import Box, Door, FloorPlan, Room, Segment, freiburg_plan
from topomap.sim.render import Camera, Renderer, View
from topomap.sim.textures import CLASSES
from topomap.sim.trajectory import (
    NO_ODOMETRY_NOISE,
    ROUTE,
    Motion,
    OdometryNoise,
    Trajectory,
)
from topomap.sim.world import World, build_world

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from topomap.types import Sequence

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
    "example_sequence",
    "freiburg_plan",
    "get_condition",
    "plot_world",
    "simulate",
    "trajectory",
]


def plot_world(*args: Any, **kwargs: Any) -> Figure:
    """See :func:`topomap.sim.plot.plot_world` (imported lazily: matplotlib is slow to load)."""
    from topomap.sim.plot import plot_world as _plot_world

    return _plot_world(*args, **kwargs)


@functools.cache
def example_sequence(frames: int = 6, width: int = 160, height: int = 120) -> Sequence:
    """A few frames of the default world, for examples: rendered once per process.

    The frames go to a temporary folder removed when the process exits.

    Examples
    --------
    >>> seq = example_sequence()
    >>> len(seq), seq.image(0).shape, seq.mask(0).dtype.name
    (6, (120, 160, 3), 'int32')
    """
    from topomap.io.sequences import read_sequence

    folder = Path(tempfile.mkdtemp(prefix="topomap-example-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    out = simulate(folder / "w", frames=frames, width=width, height=height, quiet=True)
    return read_sequence(out)
