"""Routes through generated buildings: every corridor driven both ways, every room visited.

The corridor network of a plan (its rooms of kind ``corridor``) becomes a graph: nodes where
the robot turns round at a dead end (1.4 m before the end wall) and where two arms meet
(through their opening), edges along the arms' centre lines. Every edge is doubled, one copy
per direction, and the route follows an Euler circuit of that doubled graph from a dead end:
so every stretch of corridor is driven exactly once in each direction, and at each node the
route goes on rather than back wherever it can (a depth-first tour on a tree-shaped corridor,
round and back on a loop). A turn at a dead end is a tight teardrop loop, as a
differential-drive robot does it in a corridor.

Each room is visited on one of the two passes of its door, some rooms on both (revisits,
with their loop driven the other way round); a room with two doors on one stretch is driven
through, in by the first and out by the second. Inside a room the robot enters 0.75 m, joins
the room's loop rectangle (``Room.tour``), drives round it once (with a detour into any room
behind it) and leaves along the door wall with a late turn through the door, as in the
embedded building.

Which rooms are revisited, which pass visits which room, where the circuit starts and which
way it goes at junctions are drawn from the route generator: every traverse of a building
takes another route through the same rooms.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from topomap.sim.plan import Door, FloorPlan, Room

__all__ = ["plan_route"]

DEAD_END = 1.4  # m before an end wall: where the robot turns round
INSIDE = 0.75  # m inside a door: where the robot is after passing it


@dataclass(frozen=True)
class _Arm:
    label: str
    axis: str  # "x" or "y": the direction the arm runs
    c: float  # lateral coordinate of the centre line
    lo: float
    hi: float
    half: float  # half the width

    def xy(self, s: float, lat: float = 0.0) -> tuple[float, float]:
        return (s, self.c + lat) if self.axis == "x" else (self.c + lat, s)

    def along(self, x: float, y: float) -> float:
        return x if self.axis == "x" else y

    def lateral(self, x: float, y: float) -> float:
        return (y if self.axis == "x" else x) - self.c


def _arm(r: Room) -> _Arm:
    if (r.x1 - r.x0) >= (r.y1 - r.y0):
        return _Arm(r.label, "x", (r.y0 + r.y1) / 2, r.x0, r.x1, (r.y1 - r.y0) / 2)
    return _Arm(r.label, "y", (r.x0 + r.x1) / 2, r.y0, r.y1, (r.x1 - r.x0) / 2)


@dataclass(frozen=True)
class _Stop:
    """A room door on a corridor arm."""

    arm: str
    s: float
    side: float  # +1 / -1: the door is on the arm's upper / lower lateral side
    door: Door
    room: str


class _Graph:
    """Corridor nodes and edges (along arms, and through openings between arms)."""

    def __init__(self, plan: FloorPlan) -> None:
        self.arms = {r.label: _arm(r) for r in plan.rooms if r.kind == "corridor"}
        if not self.arms:
            raise ValueError("the plan has no corridor to route along")
        self.nodes: list[tuple[str, float, str]] = []  # (arm, s, "end" | "junction")
        self.edges: list[tuple[int, int, Door | None]] = []  # along an arm: door None
        at: dict[str, list[int]] = {a: [] for a in self.arms}

        def node(arm: str, s: float, kind: str) -> int:
            self.nodes.append((arm, s, kind))
            at[arm].append(len(self.nodes) - 1)
            return len(self.nodes) - 1

        for d in plan.doors:
            if d.rooms[0] in self.arms and d.rooms[1] in self.arms:
                ends = []
                for label in d.rooms:
                    a = self.arms[label]
                    ends.append(
                        node(label, float(np.clip(a.along(d.x, d.y), a.lo, a.hi)), "junction")
                    )
                self.edges.append((ends[0], ends[1], d))
        for label, a in self.arms.items():
            for end, inward in ((a.lo, 1.0), (a.hi, -1.0)):
                if all(abs(self.nodes[k][1] - end) > 2 * a.half for k in at[label]):
                    node(label, end + inward * DEAD_END, "end")
            order = sorted(at[label], key=lambda k: self.nodes[k][1])
            for u, v in itertools.pairwise(order):
                self.edges.append((u, v, None))
        self.out: list[list[tuple[int, int]]] = [[] for _ in self.nodes]  # (edge, target)
        for e, (u, v, _) in enumerate(self.edges):
            self.out[u].append((e, v))
            self.out[v].append((e, u))

    def edge_of(self, arm: str, s: float) -> int:
        """The along-arm edge whose span holds ``s``."""
        for e, (u, v, door) in enumerate(self.edges):
            if door is None and self.nodes[u][0] == arm:
                a, b = sorted((self.nodes[u][1], self.nodes[v][1]))
                if a < s <= b:
                    return e
        raise ValueError(f"door at {s:.2f} m along {arm} is outside the corridor's nodes")

    def circuit(self, rng: np.random.Generator) -> list[tuple[int, int, int]]:
        """An Euler circuit of the doubled graph as ``(from, to, edge)`` arcs, from a dead end
        (or any node of a corridor without one), going on rather than back where it can."""
        ends = [k for k, n in enumerate(self.nodes) if n[2] == "end"]
        pool = ends or list(range(len(self.nodes)))
        start = pool[int(rng.integers(len(pool)))]
        used: set[tuple[int, int]] = set()  # (edge, direction): 0 = u->v
        stack: list[tuple[int, tuple[int, int, int] | None]] = [(start, None)]
        out: list[tuple[int, int, int]] = []
        while stack:
            v, arc = stack[-1]
            free = []
            for e, w in self.out[v]:
                key = (e, 0 if self.edges[e][0] == v else 1)
                if key not in used:
                    free.append((e, w, key))
            if not free:
                stack.pop()
                if arc is not None:
                    out.append(arc)
                continue
            onward = [f for f in free if arc is None or f[0] != arc[2]]
            pick = onward or free
            e, w, key = pick[int(rng.integers(len(pick)))]
            used.add(key)
            stack.append((w, (v, w, e)))
        out.reverse()
        return out


class _Loop:
    """A room's loop, walked by perimeter parameter: its rectangle with the corners cut
    (``chamfer`` of the shorter side, at most 0.6 m), so that the robot rounds them at speed."""

    def __init__(self, corners: tuple[tuple[float, float], ...], chamfer: float = 0.3) -> None:
        c = np.asarray(corners, float)
        sides = np.hypot(*(np.roll(c, -1, axis=0) - c).T)
        r = min(0.6, chamfer * float(sides.min()))
        cut = []
        for k in range(len(c)):
            prev, here, nxt = c[k - 1], c[k], c[(k + 1) % len(c)]
            cut.append(here + r * (prev - here) / max(float(np.hypot(*(prev - here))), 1e-12))
            cut.append(here + r * (nxt - here) / max(float(np.hypot(*(nxt - here))), 1e-12))
        self.c = np.asarray(cut)
        nxt = np.roll(self.c, -1, axis=0)
        self.len = np.hypot(*(nxt - self.c).T)
        self.cum = np.concatenate([[0.0], np.cumsum(self.len)])
        self.total = float(self.cum[-1])

    def param(self, p: tuple[float, float]) -> float:
        best, where = np.inf, 0.0
        q = np.asarray(p, float)
        for k in range(len(self.c)):
            a, b = self.c[k], self.c[(k + 1) % len(self.c)]
            e = b - a
            t = float(np.clip(np.dot(q - a, e) / max(float(np.dot(e, e)), 1e-12), 0.0, 1.0))
            d = float(np.hypot(*(a + t * e - q)))
            if d < best - 1e-9:
                best, where = d, float(self.cum[k] + t * self.len[k])
        return where

    def point(self, t: float) -> tuple[float, float]:
        t = t % self.total
        k = int(np.searchsorted(self.cum, t, side="right") - 1)
        k = min(k, len(self.c) - 1)
        f = (t - self.cum[k]) / max(float(self.len[k]), 1e-12)
        a, b = self.c[k], self.c[(k + 1) % len(self.c)]
        return (float(a[0] + f * (b[0] - a[0])), float(a[1] + f * (b[1] - a[1])))

    def corners_between(self, t0: float, t1: float, forward: bool) -> list[tuple[float, float]]:
        """Corners strictly passed walking from ``t0`` to ``t1`` (``t1`` unwrapped: the walk
        goes ``t1 - t0`` forward, or ``t0 - t1`` backward)."""
        out = []
        for k in range(-2 * len(self.c), 3 * len(self.c)):
            tc = self.cum[k % len(self.c)] + self.total * (k // len(self.c))
            if (forward and t0 + 1e-6 < tc < t1 - 1e-6) or (
                not forward and t1 + 1e-6 < tc < t0 - 1e-6
            ):
                out.append((tc, tuple(self.c[k % len(self.c)])))
        out.sort(key=lambda x: x[0], reverse=not forward)
        return [p for _, p in out]


Point = tuple[float, float, str]  # x, y, jitter mode: "xy", "x", "y" or ""


def _inward(door: Door, room: Room) -> tuple[float, float]:
    """Unit vector from the door into ``room``."""
    if door.axis == "y":
        return (0.0, 1.0 if room.y0 >= door.y else -1.0)
    return (1.0 if room.x0 >= door.x else -1.0, 0.0)


def _across(door: Door) -> str:
    """Jitter axis of a door centre: along its wall."""
    return "x" if door.axis == "y" else "y"


class _Planner:
    def __init__(
        self, plan: FloorPlan, rng: np.random.Generator, skip: tuple[str, ...] = ()
    ) -> None:
        self.plan = plan
        self.rng = rng
        self.graph = _Graph(plan)
        self.rooms = {r.label: r for r in plan.rooms}
        arms = self.graph.arms
        self.stops: dict[str, list[_Stop]] = {}  # room -> its doors onto the corridor
        self.children: dict[str, list[tuple[str, Door]]] = {}
        for d in plan.doors:
            a, b = d.rooms
            if a in arms and b in arms:
                continue
            if a in arms or b in arms:
                arm, room = (a, b) if a in arms else (b, a)
                g = arms[arm]
                side = 1.0 if g.lateral(d.x, d.y) > 0 else -1.0
                self.stops.setdefault(room, []).append(_Stop(arm, g.along(d.x, d.y), side, d, room))
            else:  # a room behind another: visited from inside its parent
                self.children.setdefault(a, []).append((b, d))
        for room in skip:  # never entered (nor the rooms behind it)
            self.stops.pop(room, None)
            for kids in self.children.values():
                kids[:] = [(c, d) for c, d in kids if c != room]
        self.visits: list[str] = []

    # ---- inside rooms -----------------------------------------------------------------------

    def room_route(self, label: str, door_in: Door, door_out: Door, reverse: bool) -> list[Point]:
        """Through ``door_in``, once round the room's loop (into rooms behind it on the way),
        out through ``door_out``. The loop runs the way that ends along the exit's wall (a
        late turn through the door rather than a long approach facing it); ``reverse``
        decides where both ways do."""
        room = self.rooms[label]
        loop = _Loop(room.tour)

        def lane(d: Door) -> tuple[float, float]:
            n = _inward(d, room)
            return (d.x + n[0] * INSIDE, d.y + n[1] * INSIDE)

        p_in, p_out = lane(door_in), lane(door_out)
        t_in = loop.param(p_in)

        def end(forward: bool) -> float:
            span = loop.total
            if door_out is not door_in:
                t_out = loop.param(p_out)
                span += (t_out - t_in) % loop.total if forward else (t_in - t_out) % loop.total
            return t_in + span if forward else t_in - span

        def along_wall(forward: bool) -> float:
            """How parallel to the exit's wall the loop runs a metre before leaving it."""
            t = end(forward) - (1.0 if forward else -1.0)
            a, b = np.asarray(loop.point(t - 0.05)), np.asarray(loop.point(t + 0.05))
            wall = np.array([1.0, 0.0]) if door_out.axis == "y" else np.array([0.0, 1.0])
            return abs(float(np.dot(b - a, wall))) / max(float(np.hypot(*(b - a))), 1e-12)

        score = {f: along_wall(f) for f in (True, False)}
        if abs(score[True] - score[False]) > 0.5:
            forward = score[True] > score[False]
        else:
            forward = not reverse
        self.visits.append(("" if forward else "-") + label)
        t_end = end(forward)
        # detours into rooms behind this one, at the loop point nearest their door
        detours = []
        for child, d in self.children.get(label, []):
            t_c = loop.param(lane(d))
            k = (t_c - t_in) % loop.total if forward else (t_in - t_c) % loop.total
            detours.append((k, child, d))
        detours.sort(key=lambda x: x[0])
        out: list[Point] = [(door_in.x, door_in.y, _across(door_in)), (*p_in, "")]
        # join the loop a little ahead of the door and leave it a little before, so the
        # robot turns onto and off the loop in two half turns rather than on the spot
        j = min(0.6, loop.total / 8) * (1.0 if forward else -1.0)
        t = t_in + j
        t_end -= j
        out.append((*loop.point(t), "xy"))
        for k, child, d in detours:
            tc = t_in + k if forward else t_in - k
            out += [(*p, "xy") for p in loop.corners_between(t, tc, forward)]
            f = loop.point(tc)
            out += [(*f, ""), (*lane(d), ""), (d.x, d.y, _across(d))]
            out += self.room_route(child, d, d, bool(self.rng.random() < 0.5))[1:-1]
            out += [(d.x, d.y, _across(d)), (*lane(d), ""), (*f, "")]
            t = tc
        out += [(*p, "xy") for p in loop.corners_between(t, t_end, forward)]
        out += [
            (*loop.point(t_end), "xy"),
            (*p_out, ""),
            (door_out.x, door_out.y, _across(door_out)),
        ]
        return out

    # ---- along corridors --------------------------------------------------------------------

    def assign(self, passes: dict[int, list[int]]) -> dict[tuple[int, int], list[tuple[str, int]]]:
        """Which room each pass of each edge visits: ``(edge, pass) -> [(room, door index)]``.

        Every room is visited at least once; about a third (at least one) twice, once on each
        pass of its door's edge.
        """
        rooms = sorted(self.stops)
        n_re = max(1, round(len(rooms) / 3))
        again = set(self.rng.choice(len(rooms), size=min(n_re, len(rooms)), replace=False).tolist())
        plan: dict[tuple[int, int], list[tuple[str, int]]] = {}
        for i, room in enumerate(rooms):
            stops = self.stops[room]
            e = self.graph.edge_of(stops[0].arm, stops[0].s)
            chosen = [0, 1] if i in again else [int(self.rng.integers(2))]
            for k in chosen:
                plan.setdefault((e, k), []).append((room, 0))
        return plan

    def route(self) -> list[Point]:
        g = self.graph
        arcs = g.circuit(self.rng)
        passes: dict[int, list[int]] = {}
        for i, (_, _, e) in enumerate(arcs):
            passes.setdefault(e, []).append(i)
        visit = self.assign(passes)
        pts: list[Point] = []
        first = g.nodes[arcs[0][0]]
        pts.append((*g.arms[first[0]].xy(first[1]), ""))
        for i, (u, v, e) in enumerate(arcs):
            door = g.edges[e][2]
            if door is not None:  # through the opening between two arms
                pts.append((door.x, door.y, ""))
                arm, s, _ = g.nodes[v]
                pts.append((*g.arms[arm].xy(s), ""))
                continue
            k = passes[e].index(i)
            pts += self.leg(u, v, visit.get((e, k), []))
            nxt = arcs[i + 1] if i + 1 < len(arcs) else None
            if nxt is not None and nxt[2] == e:  # turning round at the end of this stretch
                pts = pts[:-1] + self.teardrop(u, v)
        return pts

    def leg(self, u: int, v: int, rooms: list[tuple[str, int]]) -> list[Point]:
        """Waypoints along one stretch of corridor from node ``u`` to ``v``, into ``rooms``."""
        g = self.graph
        arm_label, s0, _ = g.nodes[u]
        s1 = g.nodes[v][1]
        arm = g.arms[arm_label]
        dirn = 1.0 if s1 > s0 else -1.0
        stops: list[tuple[str, _Stop, _Stop]] = []
        for room, _ in rooms:
            first = self.stops[room][0]
            e = g.edge_of(first.arm, first.s)
            same = [
                x for x in self.stops[room] if x.arm == arm_label and g.edge_of(x.arm, x.s) == e
            ]
            same.sort(key=lambda x: dirn * x.s)
            stops.append((room, same[0], same[-1]))
        stops.sort(key=lambda x: dirn * x[1].s)
        # a room driven through (in by one door, out by the other) must not pass another
        # room's door that this pass visits: then it is left by the door it was entered by
        for j, st in enumerate(stops):
            lo, hi = sorted((st[1].s, st[2].s))
            if any(o is not st and lo < o[1].s < hi for o in stops):
                stops[j] = (st[0], st[1], st[1])
        out: list[Point] = []
        progress = s0
        lead = 0.3  # a waypoint must lie this far ahead of the last one and before the end
        axis = "x" if arm.axis == "x" else "y"

        def ahead(s: float) -> bool:
            return dirn * (s - progress) > lead and dirn * (s1 - s) > lead

        for j, (room, enter, leave) in enumerate(stops):
            h = arm.half
            for ds, lat in ((-1.2, 0.0), (-0.5, 0.1 * enter.side)):
                if ahead(enter.s + dirn * ds):
                    out.append((*arm.xy(enter.s + dirn * ds, lat), axis))
            out.append((*arm.xy(enter.s - dirn * 0.12, enter.side * (h - 0.5)), ""))
            reverse = bool(self.rng.random() < 0.5)
            out += self.room_route(room, enter.door, leave.door, reverse)
            out.append((*arm.xy(leave.s + dirn * 0.12, leave.side * (h - 0.5)), ""))
            progress = leave.s + dirn * 0.12
            nxt = stops[j + 1][1].s if j + 1 < len(stops) else s1
            for ds, lat in ((0.5, 0.1 * leave.side), (1.2, 0.0)):
                s = leave.s + dirn * ds
                if ds == 1.2 and dirn * (nxt - leave.s) < 2.7:
                    continue
                if ahead(s):
                    out.append((*arm.xy(s, lat), axis))
                    progress = s
        out.append((*arm.xy(s1), ""))
        return out

    def teardrop(self, u: int, v: int) -> list[Point]:
        """A tight loop turning the robot round at node ``v`` (arrived from ``u``); replaces
        the leg's last point."""
        g = self.graph
        arm_label, s1, _ = g.nodes[v]
        arm = g.arms[arm_label]
        dirn = 1.0 if s1 > g.nodes[u][1] else -1.0
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        shape = ((-0.3, -0.35), (0.1, -0.45), (0.5, 0.0), (0.1, 0.45), (-0.3, 0.35))
        return [(*arm.xy(s1 + dirn * a, side * b), "") for a, b in shape]


def plan_route(
    plan: FloorPlan,
    rng: np.random.Generator,
    jitter_rng: np.random.Generator | None = None,
    jitter: float = 0.0,
    skip: tuple[str, ...] = (),
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Waypoints of a route through a generated ``plan``, and the rooms it visits in order.

    Rooms in ``skip`` (and the rooms behind them) are not entered.

    ``rng`` draws the route (start, order, revisits, loop directions); ``jitter_rng`` and
    ``jitter`` displace waypoints by up to 2 ``jitter`` metres (door centres only along their
    wall, corridor points only along the corridor) so that one run differs from another.

    Returns
    -------
    waypoints : (M, 2) float64
        The polyline to smooth (:func:`topomap.sim.trajectory.smooth_path`).
    visits : tuple of str
        Room labels in visiting order; ``-`` marks a loop driven anticlockwise.

    Examples
    --------
    >>> from topomap.sim.buildings import random_plan
    >>> plan = random_plan(2)
    >>> pts, visits = plan_route(plan, np.random.default_rng(0))
    >>> pts.shape[1], {v.lstrip("-") for v in visits} == set(plan.labels) - {"CR"}
    (2, True)
    """
    planner = _Planner(plan, rng, skip)
    pts = planner.route()
    out = []
    jr = jitter_rng if jitter_rng is not None else np.random.default_rng(0)
    for x, y, mode in pts:
        if jitter > 0 and mode:
            d = np.clip(jr.normal(0, jitter, 2), -2 * jitter, 2 * jitter)
            x += d[0] if "x" in mode else 0.0
            y += d[1] if "y" in mode else 0.0
        out.append((x, y))
    # waypoints a few centimetres apart (a loop joined right where the robot stands) would
    # make kinks that the robot takes at a crawl
    kept = [out[0]]
    for p in out[1:]:
        if np.hypot(p[0] - kept[-1][0], p[1] - kept[-1][1]) > 0.15:
            kept.append(p)
    return np.asarray(kept, float), tuple(planner.visits)
