"""Write a simulated run as a topomap sequence folder (the format ``topomap build`` reads).

The folder is assembled in a temporary sibling directory and renamed into place at the end
(:func:`topomap.io.outputs.output_folder`), so an interrupted run (Ctrl-C, SIGTERM) never
leaves a half-written sequence under the requested name nor a temporary folder beside it. Every
file is a deterministic function of the arguments: same arguments, same bytes.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from topomap import __version__
from topomap.errors import InputError
from topomap.io.outputs import output_folder
from topomap.progress import progress
from topomap.sim.conditions import get_condition
from topomap.sim.render import PROJECTIONS, Camera, Renderer
from topomap.sim.textures import CLASSES
from topomap.sim.trajectory import Motion, OdometryNoise, Trajectory, plan_trajectory
from topomap.sim.world import BUILDINGS, World, build_world

FORMAT = "topomap-sequence"
VERSION = 1
DEPTH_SCALE = 1000  # depth PNG units per metre (millimetres)
MAX_SIDE = 4096  # pixels per image side (a frame's renderer buffers are ~100 bytes a pixel)
MAX_FRAMES = 1_000_000
MAX_SEED = 2**32 - 1  # seeds are NumPy seeds of 32 bits


def _csv(names: list[str], ts: np.ndarray, poses: np.ndarray) -> bytes:
    rows = ["name,timestamp,x,y,heading"]
    rows += [
        f"{n},{t:.6f},{x:.6f},{y:.6f},{h:.6f}"
        for n, t, (x, y, h) in zip(names, ts, poses, strict=True)
    ]
    return ("\n".join(rows) + "\n").encode()


def _png(path: Path, img: np.ndarray, level: int) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, level])
    if not ok:
        raise OSError(f"cannot encode {path.name}")
    path.write_bytes(buf.tobytes())


def _check_target(out: Path, overwrite: bool) -> bool:
    """True when ``out`` exists and will be replaced; raises when it must not be touched."""
    if not out.exists():
        return False
    if not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    if not any(out.iterdir()):
        return True
    manifest = out / "manifest.json"
    ours = False
    if manifest.is_file():
        try:
            ours = json.loads(manifest.read_text()).get("format") == FORMAT
        except (OSError, ValueError):
            ours = False
    if not overwrite:
        raise InputError(out, "folder exists and is not empty (pass overwrite / --overwrite)")
    if not ours:
        raise InputError(out, "folder is not a topomap sequence; refusing to overwrite it")
    return True


def trajectory(
    world: World,
    frames: int = 1600,
    *,
    seed: int = 0,
    traverse: int = 0,
    motion: Motion | None = None,
    odometry: OdometryNoise | None = None,
    skip: tuple[str, ...] = (),
) -> Trajectory:
    """Run (``seed``, ``traverse``) of the robot through ``world``, sampled at ``frames`` frames.

    The whole route is always driven (about 110 m in about 310 s); ``frames`` sets the frame
    rate (1600 frames is about 5 Hz, as in COLD). ``skip``: rooms the run does not enter.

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
        skip=skip,
    )


def simulate(
    out_dir: str | Path,
    *,
    frames: int = 1600,
    condition: str = "cloudy",
    traverse: int = 0,
    seed: int = 0,
    world_seed: int = 0,
    building: str = "freiburg",
    width: int | None = None,
    height: int | None = None,
    camera: str = "perspective",
    motion: Motion | None = None,
    odometry: OdometryNoise | None = None,
    overwrite: bool = False,
    skip: tuple[str, ...] = (),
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
    width, height : int or None
        Image size in pixels (default 320 x 240; ``camera="equirect"``: 640 x 320).
    camera : str
        ``"perspective"`` (a 60° pinhole camera looking ahead) or ``"equirect"`` (a 360° x
        180° equirectangular panorama, the heading at the centre column; masks and depth in
        the same projection, depth along each pixel's ray): :class:`topomap.sim.Camera`.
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
    skip : tuple of str
        Rooms the run does not enter (e.g. ``("KT",)``: a
        mapping run that misses the kitchen, which a later run then visits).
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
    if camera not in PROJECTIONS:
        raise InputError(None, f"--camera must be one of {', '.join(PROJECTIONS)}, got {camera!r}")
    if width is None or height is None:
        w0, h0 = (640, 320) if camera == "equirect" else (320, 240)
        width, height = width or w0, height or h0
    if frames < 2:
        raise InputError(None, f"--frames must be at least 2, got {frames}")
    if frames > MAX_FRAMES:
        raise InputError(None, f"--frames must be at most {MAX_FRAMES}, got {frames}")
    if width < 16 or height < 16:
        raise InputError(None, f"image size must be at least 16 x 16, got {width} x {height}")
    if width > MAX_SIDE or height > MAX_SIDE:
        raise InputError(
            None, f"image size must be at most {MAX_SIDE} x {MAX_SIDE}, got {width} x {height}"
        )
    if traverse < 0 or seed < 0 or world_seed < 0:
        raise InputError(None, "seed, world seed and traverse must be non-negative")
    if max(traverse, seed, world_seed) > MAX_SEED:
        raise InputError(None, f"seed, world seed and traverse must be at most {MAX_SEED}")
    if building not in BUILDINGS:
        raise InputError(
            None, f"--building must be one of {', '.join(BUILDINGS)}, got {building!r}"
        )
    cond = get_condition(condition)
    motion = motion or Motion()
    odometry = odometry or OdometryNoise()
    out = Path(out_dir)
    _check_target(out, overwrite)

    world = build_world(world_seed, building)
    cam = Camera(width=width, height=height, projection=camera)
    renderer = Renderer(world, cam)
    try:
        traj = trajectory(
            world,
            frames,
            seed=seed,
            traverse=traverse,
            motion=motion,
            odometry=odometry,
            skip=tuple(skip),
        )
    except ValueError as exc:
        raise InputError(None, str(exc)) from None
    digits = max(6, len(str(frames - 1)))
    names = [f"{i:0{digits}d}" for i in range(frames)]

    # _check_target allowed replacing what is there; the folder appears whole or not at all
    with output_folder(out) as tmp:
        for sub in ("images", "masks", "depth"):
            (tmp / sub).mkdir()
        for i in progress(range(frames), desc="simulate", total=frames, quiet=quiet):
            view = renderer.render(traj.poses[i], cond, noise_seed=(seed, traverse, i))
            # sensor noise makes frames incompressible: fast level; masks and depth shrink well
            bgr = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR)
            _png(tmp / "images" / f"{names[i]}.png", bgr, 1)
            _png(tmp / "masks" / f"{names[i]}.png", view.mask, 3)
            mm = np.clip(np.round(view.depth * DEPTH_SCALE), 0, 65535).astype(np.uint16)
            _png(tmp / "depth" / f"{names[i]}.png", mm, 3)
        (tmp / "poses.csv").write_bytes(_csv(names, traj.timestamps, traj.odometry))
        (tmp / "gt_poses.csv").write_bytes(_csv(names, traj.timestamps, traj.poses))
        labels = "".join(f"{n} {lab}\n" for n, lab in zip(names, traj.labels, strict=True))
        (tmp / "labels.txt").write_bytes(labels.encode())
        classes = {str(k): v for k, v in CLASSES.items()}
        (tmp / "classes.json").write_bytes(json.dumps(classes, sort_keys=True, indent=1).encode())
        manifest: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "depth_scale": DEPTH_SCALE,
            "seed": seed,
            "world_seed": world_seed,
            "condition": cond.name,
            "traverse": traverse,
            "frames": frames,
            "generator": f"topomap.sim {__version__}",
            "params": {
                "camera": cam.as_dict(),
                "condition": cond.as_dict(),
                "motion": motion.as_dict(),
                "odometry_noise": odometry.as_dict(),
                "world": world.params,
                "route": list(traj.route),
                "places": {p: world.plan.place_name(p) for p in world.plan.labels},
                "duration_s": round(traj.duration, 6),
                "path_length_m": round(traj.length, 6),
                "frame_rate_hz": round(frames / traj.duration, 6),
            },
        }
        if building != "freiburg":  # the embedded building's manifest stays as it was
            manifest["building"] = building
            manifest["params"]["plan"] = world.plan.to_dict()
            manifest["params"]["styles"] = {k: asdict(v) for k, v in world.styles.items()}
        (tmp / "manifest.json").write_bytes(
            (json.dumps(manifest, sort_keys=True, indent=2) + "\n").encode()
        )
    return out
