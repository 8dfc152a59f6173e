"""The robot's run through the building: route, smooth motion, timing and drifting odometry.

The route is fixed (it is part of the world): start at the west end of the corridor, visit every
room on the way east, return west revisiting the two-person office with its loop driven the
other way round, visit the stairwell and the toilet behind it, end in the corridor. A *run*
(seed, traverse) perturbs it: the waypoints move by a few centimetres, the cruise speed changes
by a few percent and the robot
stops briefly at random places, so two traverses differ in timing and path but see the same
rooms. Motion follows a differential-drive robot: forward only, speed limited by a turn-rate
cap on curves and by an acceleration cap.

Odometry integrates the true frame-to-frame motion corrupted by a per-run systematic error
(wheel scale, heading bias) and random noise that grows with the square root of the distance
and angle travelled, so its drift does not depend on the frame rate.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d

from topomap.sim.plan import FloorPlan, Room

CORRIDOR_Y = 1.1  # corridor centre line


@dataclass(frozen=True)
class Motion:
    """How the robot drives.

    Attributes
    ----------
    speed : float
        Cruise speed, m/s (COLD's robots: 0.25–0.4 m/s).
    max_turn_rate : float
        rad/s; the robot slows down on curves to respect it.
    accel : float
        m/s², for starting and stopping.
    path_jitter : float
        Std (m) of the per-run displacement of waypoints.
    speed_jitter : float
        Relative std of the per-run cruise speed.
    pauses : float
        Expected number of short stops (1–3 s) per run.
    """

    speed: float = 0.4
    max_turn_rate: float = 0.8
    accel: float = 0.3
    path_jitter: float = 0.1
    speed_jitter: float = 0.06
    pauses: float = 3.0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class OdometryNoise:
    """Wheel-odometry error model (per-run systematic part + random walk).

    Attributes
    ----------
    trans : float
        Random translation error, m per √m travelled.
    rot : float
        Random rotation error, rad per √rad turned.
    rot_per_m : float
        Random heading error from driving, rad per √m.
    scale : float
        Std of the per-run wheel-scale error (relative).
    rot_scale : float
        Std of the per-run turning-scale error (relative).
    bias : float
        Std of the per-run heading drift, rad per m.

    Examples
    --------
    >>> OdometryNoise(trans=0.0).trans
    0.0
    """

    trans: float = 0.01
    rot: float = 0.01
    rot_per_m: float = 0.003
    scale: float = 0.01
    rot_scale: float = 0.003
    bias: float = 0.0005

    def as_dict(self) -> dict:
        return asdict(self)


NO_ODOMETRY_NOISE = OdometryNoise(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Trajectory:
    """Sampled frames of one run.

    Attributes
    ----------
    timestamps : (N,) float64
        Seconds, strictly increasing.
    poses : (N, 3) float64
        True x, y (m), heading (rad, in (-pi, pi]).
    odometry : (N, 3) float64
        What the robot's odometry reported, same units, starting at the true first pose.
    labels : tuple of str, length N
        Place of each true pose.
    duration : float
        Length of the run in seconds.
    length : float
        Distance driven in metres.
    route : tuple of str
        Rooms visited, in order (``-``: loop driven the other way round).
    """

    timestamps: np.ndarray
    poses: np.ndarray
    odometry: np.ndarray
    labels: tuple[str, ...]
    duration: float
    length: float
    route: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.timestamps)


ROUTE: tuple[str, ...] = ("1PO", "2PO", "KT", "PA", "-2PO", "ST")
"""Rooms visited in order from the corridor; ``-`` drives the room's loop the other way round.
Rooms behind a room (``TL`` behind ``ST``) are visited from inside it."""
START_X = 0.8  # the run starts on the corridor centre line here, heading east


def _tour(room: Room, reverse: bool) -> list[tuple[float, float]]:
    pts = list(room.tour)
    return [pts[0], *pts[:0:-1]] if reverse else pts


def route_waypoints(
    plan: FloorPlan,
    route: tuple[str, ...] = ROUTE,
    rng: np.random.Generator | None = None,
    jitter: float = 0.0,
) -> np.ndarray:
    """Polyline (M, 2) of the route, before smoothing.

    In the corridor the robot drives on the centre line and swings towards a door on a short
    diagonal; in a room it drives the room's tour and leaves along the door wall. ``rng`` and
    ``jitter`` displace waypoints by up to 2 ``jitter`` (door centres only across the door) so
    that one run differs from another.

    Examples
    --------
    >>> from topomap.sim.plan import freiburg_plan
    >>> route_waypoints(freiburg_plan())[0].tolist()
    [0.8, 1.1]
    """
    r = rng if rng is not None else np.random.default_rng(0)

    def jit(p: tuple[float, float], along: str = "xy") -> tuple[float, float]:
        if jitter <= 0:
            return p
        d = np.clip(r.normal(0, jitter, 2), -2 * jitter, 2 * jitter)
        return (p[0] + (d[0] if "x" in along else 0.0), p[1] + (d[1] if "y" in along else 0.0))

    def visit(parent: str, label: str, reverse: bool) -> list:
        room = plan.room(label)
        loop = [jit(p) for p in _tour(room, reverse)]
        neighbours = (
            d.rooms[0] if d.rooms[1] == label else d.rooms[1]
            for d in plan.doors
            if label in d.rooms
        )
        body = list(loop)
        for c in (c for c in neighbours if c not in ("CR", parent)):
            d = plan.door_between(label, c)
            k = int(np.argmin([np.hypot(p[0] - d.x, p[1] - d.y) for p in loop]))
            i = body.index(loop[k])
            body = [*body[: i + 1], *visit(label, c, reverse), loop[k], *body[i + 1 :]]
        d = plan.door_between(parent, label)
        door = jit((d.x, d.y), "x" if d.axis == "y" else "y")
        return [door, *body, loop[0], door]

    doors = [plan.door_between("CR", v.lstrip("-")) for v in route]
    xs = [d.x for d in doors]
    heading = [
        float(np.sign(b - a)) or 1.0 for a, b in zip(xs, [*xs[1:], xs[-1] + 1.0], strict=True)
    ]
    pts: list = [(START_X, CORRIDOR_Y)]
    s_in = 1.0
    for k, v in enumerate(route):
        d, s_out = doors[k], heading[k]
        n = 1.0 if d.y > CORRIDOR_Y else -1.0  # door on the north or south wall
        gap_before = abs(d.x - (pts[-1][0])) if k else 9.0
        approach = [(d.x - s_in * 1.2, CORRIDOR_Y), (d.x - s_in * 0.5, CORRIDOR_Y + n * 0.1)]
        # a door close to the previous one: one swing from door to door
        approach = approach[1:] if gap_before < 1.2 else approach
        pts += [jit(p, "x") for p in approach] + [(d.x - s_in * 0.12, CORRIDOR_Y + n * 0.6)]
        pts += visit("CR", v.lstrip("-"), v.startswith("-"))
        nxt = abs(xs[k + 1] - d.x) if k + 1 < len(xs) else 9.0
        leave = [
            (d.x + s_out * 0.12, CORRIDOR_Y + n * 0.6),
            (d.x + s_out * 0.5, CORRIDOR_Y + n * 0.1),
        ]
        if nxt >= 2.7:
            leave.append((d.x + s_out * 1.2, CORRIDOR_Y))
        pts += [leave[0]] + [jit(p, "x") for p in leave[1:]]
        s_in = s_out
    pts.append((pts[-1][0] + 2.0 * s_in, CORRIDOR_Y))
    return np.asarray(pts, float)


def _densify(pts: np.ndarray, step: float) -> np.ndarray:
    out = [pts[0]]
    for a, b in itertools.pairwise(pts):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        out += [a + (b - a) * k / n for k in range(1, n + 1)]
    return np.asarray(out)


def smooth_path(pts: np.ndarray, *, step: float = 0.9, iterations: int = 5) -> np.ndarray:
    """Chaikin corner cutting of a densified polyline (ends kept): a smooth drivable curve
    that stays inside the polygon of the waypoints (so inside the free space they span)."""
    p = _densify(pts, step)
    for _ in range(iterations):
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        mid = np.empty((2 * len(q), 2))
        mid[0::2], mid[1::2] = q, r
        p = np.vstack([p[:1], mid, p[-1:]])
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-9])
    return p[keep]


def _time_law(
    path: np.ndarray, motion: Motion, speed: float, rng: np.random.Generator, pauses: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, heading and time at each sample of a dense path (pauses add time)."""
    ds_min = 0.01
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(s[-1] / ds_min), 2)
    sg = np.linspace(0, s[-1], n)
    xy = np.stack([np.interp(sg, s, path[:, 0]), np.interp(sg, s, path[:, 1])], 1)
    d = np.gradient(xy, sg, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    kappa = np.abs(np.gradient(heading, sg))
    kappa = maximum_filter1d(kappa, 41)  # slow down 20 cm before a bend, not in it
    v = np.minimum(speed, motion.max_turn_rate / np.maximum(kappa, 1e-6))
    ds = np.diff(sg)
    v[0] = v[-1] = 0.0
    for i in range(1, n):  # acceleration limit, forwards then backwards
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * motion.accel * ds[i - 1]))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * motion.accel * ds[i]))
    vm = np.maximum(0.5 * (v[1:] + v[:-1]), 0.02)
    t = np.concatenate([[0.0], np.cumsum(ds / vm)])
    k = int(rng.poisson(pauses)) if pauses > 0 else 0
    for i in np.sort(rng.integers(n // 10, n - n // 10, size=k)) if k else ():
        t[i:] += rng.uniform(1.0, 3.0)
    return sg, xy, heading, t


def _odometry(poses: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    n = len(poses)
    scale = 1 + rng.normal(0, noise.scale)
    rot_scale = 1 + rng.normal(0, noise.rot_scale)
    bias = rng.normal(0, noise.bias)
    out = np.empty_like(poses)
    out[0] = poses[0]
    th = np.unwrap(poses[:, 2])
    for i in range(1, n):
        c, s = np.cos(th[i - 1]), np.sin(th[i - 1])
        gx, gy = poses[i, 0] - poses[i - 1, 0], poses[i, 1] - poses[i - 1, 1]
        fx, fy = c * gx + s * gy, -s * gx + c * gy  # increment in the robot's frame
        dth = th[i] - th[i - 1]
        dist = np.hypot(fx, fy)
        e = rng.standard_normal(4)
        fx = fx * scale + e[0] * noise.trans * np.sqrt(dist)
        fy = fy * scale + e[1] * noise.trans * np.sqrt(dist)
        dth = (
            dth * rot_scale
            + bias * dist
            + e[2] * noise.rot * np.sqrt(abs(dth))
            + e[3] * noise.rot_per_m * np.sqrt(dist)
        )
        c, s = np.cos(out[i - 1, 2]), np.sin(out[i - 1, 2])
        out[i, 0] = out[i - 1, 0] + c * fx - s * fy
        out[i, 1] = out[i - 1, 1] + s * fx + c * fy
        out[i, 2] = out[i - 1, 2] + dth
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def plan_trajectory(
    plan: FloorPlan,
    frames: int,
    *,
    seed: int = 0,
    traverse: int = 0,
    motion: Motion | None = None,
    odometry: OdometryNoise | None = None,
    route: tuple[str, ...] = ROUTE,
    clearance: float = 0.3,
    clearance_fn: Callable[[float, float], float] | None = None,
    skip: tuple[str, ...] = (),
) -> Trajectory:
    """Sample ``frames`` frames, evenly in time, from run ``(seed, traverse)`` of the route.

    The whole route is always driven; ``frames`` sets the frame rate (the embedded building's
    route takes about 330 s, so 1600 frames is about 5 Hz, COLD's rate). Traverse ``k`` starts
    ``k`` days after traverse 0 (timestamps ``k * 86400 + t``). ``clearance_fn(x, y)`` (the
    world's distance to the nearest surface) rejects perturbed paths that come closer than
    ``clearance`` metres; the jitter is then halved until the path is clear.

    The embedded building (``plan.name == "freiburg"``) follows ``route``; any other plan
    gets a route of its own for each run (:func:`topomap.sim.routes.plan_route`: every
    corridor driven both ways, every room visited, some twice), drawn from
    ``(seed, traverse)``. ``skip`` leaves rooms out of the route (a run that never enters
    them, e.g. a mapping run that misses a room a later run visits).

    Examples
    --------
    >>> from topomap.sim.plan import freiburg_plan
    >>> tr = plan_trajectory(freiburg_plan(), 100, seed=1)
    >>> len(tr), sorted(set(tr.labels)) == sorted(freiburg_plan().labels)
    (100, True)
    """
    if frames < 2:
        raise ValueError(f"need at least 2 frames, got {frames}")
    motion = motion or Motion()
    odometry = odometry or OdometryNoise()
    rng = np.random.default_rng([seed, traverse, 1])
    jitter = motion.path_jitter
    if skip:
        rooms = (
            {v.lstrip("-") for v in route}
            if plan.name == "freiburg"
            else {r.label for r in plan.rooms if r.kind != "corridor"}
        )
        unknown = sorted(set(skip) - rooms)
        if unknown:
            raise ValueError(f"cannot skip {unknown}: the route visits {sorted(rooms)}")
        if set(skip) >= rooms:
            raise ValueError("skip leaves no room on the route")
        route = tuple(v for v in route if v.lstrip("-") not in set(skip))
    visits = tuple(route)
    for _ in range(6):
        if plan.name == "freiburg":
            pts = route_waypoints(plan, route, rng, jitter)
        else:
            from topomap.sim.routes import plan_route

            pts, visits = plan_route(
                plan, np.random.default_rng([seed, traverse, 3]), rng, jitter, skip=tuple(skip)
            )
        path = smooth_path(pts)
        if clearance_fn is None or jitter == 0:
            break
        probe = path[:: max(1, len(path) // 4000)]
        if min(clearance_fn(x, y) for x, y in probe) >= clearance:
            break
        jitter = jitter / 2 if jitter > 0.02 else 0.0
    speed = motion.speed * float(np.clip(1 + rng.normal(0, motion.speed_jitter), 0.8, 1.2))
    sg, xy, heading, t = _time_law(path, motion, speed, rng, motion.pauses)
    duration = float(t[-1])
    ts = np.linspace(0.0, duration, frames)
    ts[1:-1] += rng.uniform(-0.002, 0.002, frames - 2) * duration / frames  # capture jitter
    sf = np.interp(ts, t, sg)
    poses = np.stack(
        [np.interp(sf, sg, xy[:, 0]), np.interp(sf, sg, xy[:, 1]), np.interp(sf, sg, heading)], 1
    )
    odo = _odometry(poses, odometry, np.random.default_rng([seed, traverse, 2]))
    poses[:, 2] = _wrap(poses[:, 2])
    odo[:, 2] = _wrap(odo[:, 2])
    labels = tuple(plan.place_at(x, y) for x, y in poses[:, :2])
    return Trajectory(
        timestamps=ts + 86400.0 * traverse,
        poses=poses,
        odometry=odo,
        labels=labels,
        duration=duration,
        length=float(sg[-1]),
        route=visits,
    )
