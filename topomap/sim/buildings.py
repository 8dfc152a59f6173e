"""Procedural buildings: random office floors with corridors, rooms, doors and furniture.

:func:`random_plan` draws a floor plan from a world seed: 5–15 places of up to ten kinds
(corridor, one- and two-person office, kitchen, toilet, stairwell, printer area, laboratory,
meeting room, open hall), sized like the rooms of real office floors (COLD's label files give
offices of 3–5 m a side, corridors of 2 m); a corridor that is straight, L- or T-shaped or a
closed loop, 10–70 m long; rooms opening onto it through one or two doors, sometimes a room
reached only through another (a toilet behind a stairwell); furniture against the walls and
windows in the exterior walls. Rooms of one kind share a decor family (:func:`building_styles`),
so two offices look alike the way they do in real buildings (perceptual aliasing).

Every rectangle of the corridor is a :class:`~topomap.sim.plan.Room` of kind ``corridor`` and
place ``CR``; arms meet through frameless full-height openings. Each room's ``tour`` is the
rectangle its loop follows (clockwise corners), kept clear of its furniture; the route through
the building is planned by :mod:`topomap.sim.routes`.

Examples
--------
>>> plan = random_plan(3)
>>> plan.name, 5 <= len(plan.labels) <= 15
('random', True)
>>> random_plan(3) == plan
True
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from topomap.sim.plan import DOOR_LINTEL, WALL_THICKNESS, Box, Door, FloorPlan, Room

__all__ = ["KINDS", "TOPOLOGIES", "Kind", "building_styles", "random_plan"]

TOPOLOGIES = ("straight", "L", "T", "loop")
LANE = 0.75  # m: the robot's loop runs this far from walls without furniture
BOX_GAP = 0.6  # m: ... and this far from the front of furniture


@dataclass(frozen=True)
class Kind:
    """A kind of room: COLD-style label code, name, size ranges and furniture.

    ``width`` is measured along the corridor wall, ``depth`` away from it (metres). ``boxes``
    lists furniture as ``(style, depth, (min width, max width), height)``; each piece stands
    against a wall with probability 0.8. ``two_doors``: wide rooms of this kind may have a
    second door onto the corridor.
    """

    code: str
    name: str
    width: tuple[float, float]
    depth: tuple[float, float]
    weight: float
    max_count: int
    boxes: tuple[tuple[str, float, tuple[float, float], float], ...] = ()
    two_doors: bool = False


_SHELF = ("bookshelf", 0.42, (1.2, 1.8), 1.95)
_SHELF2 = ("bookshelf2", 0.45, (1.4, 2.2), 1.95)
_PAPER = ("papershelf", 0.55, (1.1, 1.4), 1.9)
_CUPBOARD = ("cupboard", 0.5, (1.0, 1.4), 2.1)
_LOCKERS = ("lockers", 0.45, (1.2, 2.0), 1.9)

#: Room kinds of generated buildings (the corridor is not drawn from this table).
KINDS: dict[str, Kind] = {
    "office": Kind(
        "1PO",
        "one-person office",
        (2.8, 3.8),
        (3.6, 5.0),
        4.0,
        6,
        (_SHELF, ("cabinet", 0.45, (1.0, 1.3), 1.25)),
    ),
    "office2": Kind(
        "2PO",
        "two-person office",
        (4.2, 5.6),
        (4.0, 5.5),
        2.5,
        4,
        (_SHELF, _SHELF2, ("cabinet", 0.42, (1.0, 1.3), 1.3)),
        two_doors=True,
    ),
    "kitchen": Kind(
        "KT",
        "kitchen",
        (3.2, 4.5),
        (3.6, 5.0),
        1.0,
        2,
        (("fridge", 0.7, (0.7, 0.7), 1.8), _CUPBOARD),
    ),
    "toilet": Kind("TL", "toilet / bath", (2.0, 2.8), (2.4, 3.2), 1.2, 2),
    "stairs": Kind(
        "ST", "stairwell", (3.0, 3.8), (3.2, 4.5), 1.0, 2, (("stairs", 0.75, (2.2, 2.9), 2.75),)
    ),
    "printer": Kind(
        "PA",
        "printer area",
        (2.8, 4.0),
        (3.0, 5.0),
        1.0,
        2,
        (("copier", 0.7, (1.0, 1.0), 1.2), _PAPER),
    ),
    "lab": Kind(
        "LAB", "laboratory", (5.0, 8.0), (5.0, 7.0), 1.0, 2, (_LOCKERS, _SHELF2, _PAPER), True
    ),
    "meeting": Kind(
        "MR", "meeting room", (4.5, 7.0), (4.0, 6.0), 1.0, 2, (_CUPBOARD, _SHELF2), True
    ),
    "hall": Kind(
        "HALL", "open hall", (10.0, 13.0), (8.0, 10.0), 0.6, 1, (_LOCKERS, _PAPER, _CUPBOARD), True
    ),
}
_BEHIND = ("toilet", "office", "printer")  # kinds that may sit behind another room
_OPPOSITE = {"N": "S", "S": "N", "E": "W", "W": "E"}


def _r(v: float) -> float:
    """Round to the centimetre (plans are exact in JSON and readable)."""
    return round(float(v), 2)


@dataclass(frozen=True)
class _Rect:
    x0: float
    y0: float
    x1: float
    y1: float

    def clear_of(self, o: _Rect, gap: float) -> bool:
        """At least ``gap`` apart along x or y (a wall fits between)."""
        e = 1e-6
        return (
            self.x1 + gap <= o.x0 + e
            or o.x1 + gap <= self.x0 + e
            or self.y1 + gap <= o.y0 + e
            or o.y1 + gap <= self.y0 + e
        )


@dataclass(frozen=True)
class _Side:
    """A wall of a corridor arm that rooms can open onto: along-coordinate interval and side."""

    arm: str
    side: str  # side of the arm: rooms lie beyond it
    lo: float
    hi: float
    core: float = np.inf  # the deepest a room may be here (inside a loop)


@dataclass
class _Placed:
    label: str
    kind: str
    rect: _Rect
    door_side: str  # the room's wall that faces its corridor or parent room
    parent: str  # the corridor arm or the room it opens onto
    n_doors: int = 1


def _arm_rect(r: Room) -> _Rect:
    return _Rect(r.x0, r.y0, r.x1, r.y1)


def _room_beyond(arm: _Rect, side: str, a: float, w: float, d: float, t: float) -> _Rect:
    """The rectangle of a room of width ``w`` and depth ``d`` beyond ``side`` of ``arm``,
    starting at along-coordinate ``a``."""
    if side == "N":
        return _Rect(a, arm.y1 + t, a + w, arm.y1 + t + d)
    if side == "S":
        return _Rect(a, arm.y0 - t - d, a + w, arm.y0 - t)
    if side == "E":
        return _Rect(arm.x1 + t, a, arm.x1 + t + d, a + w)
    return _Rect(arm.x0 - t - d, a, arm.x0 - t, a + w)


def _corridor(
    rng: np.random.Generator, topology: str, total: float, w: float, t: float
) -> tuple[list[Room], list[Door], list[_Side]]:
    """Corridor arms (rooms of place CR), the openings joining them, and their room sides."""
    arms: list[Room] = []
    doors: list[Door] = []
    sides: list[_Side] = []

    def arm(x0: float, y0: float, x1: float, y1: float) -> str:
        label = "CR" if not arms else f"CR:{len(arms) + 1}"
        rect = (_r(x0), _r(y0), _r(x1), _r(y1))
        arms.append(Room(label, "corridor", "corridor", *rect, place="CR" if arms else ""))
        return label

    def opening(a: str, b: str, x: float, y: float, axis: str) -> None:
        doors.append(Door((a, b), x, y, axis, width=w, lintel=None, frame=False))

    if topology == "straight":
        length = _r(total)
        a = arm(0.0, 0.0, length, w)
        sides += [_Side(a, "S", 0.0, length), _Side(a, "N", 0.0, length)]
    elif topology == "L":
        la = _r(max(8.0, total * rng.uniform(0.45, 0.7)))
        lb = _r(max(6.0, total - la))
        a = arm(0.0, 0.0, la, w)
        b = arm(la - w, w + t, la, w + t + lb)
        opening(a, b, la - w / 2, w + t / 2, "y")
        sides += [
            _Side(a, "S", 0.0, la),
            _Side(a, "N", 0.0, la - w - t),
            _Side(b, "E", w + t, w + t + lb),
            _Side(b, "W", w + t, w + t + lb),
        ]
    elif topology == "T":
        l1 = _r(max(10.0, total * rng.uniform(0.55, 0.7)))
        l2 = _r(max(6.0, total - l1))
        xb = _r(l1 * rng.uniform(0.3, 0.7))
        a = arm(0.0, 0.0, l1, w)
        b = arm(xb - w / 2, w + t, xb + w / 2, w + t + l2)
        opening(a, b, xb, w + t / 2, "y")
        sides += [
            _Side(a, "S", 0.0, l1),
            _Side(a, "N", 0.0, xb - w / 2 - t),
            _Side(a, "N", xb + w / 2 + t, l1),
            _Side(b, "W", w + t, w + t + l2),
            _Side(b, "E", w + t, w + t + l2),
        ]
    elif topology == "loop":
        depth = _r(rng.uniform(7.6, 10.5))  # the block of rooms inside the loop
        lx = _r(max(10.0, total / 2 - depth))
        top = w + t + depth + t
        s = arm(0.0, 0.0, lx, w)
        e = arm(lx - w, w + t, lx, w + t + depth)
        n = arm(0.0, top, lx, top + w)
        west = arm(0.0, w + t, w, w + t + depth)
        opening(s, e, lx - w / 2, w + t / 2, "y")
        opening(n, e, lx - w / 2, top - t / 2, "y")
        opening(n, west, w / 2, top - t / 2, "y")
        opening(s, west, w / 2, w + t / 2, "y")
        core = (depth - t) / 2
        sides += [
            _Side(s, "S", 0.0, lx),
            _Side(s, "N", w + t, lx - w - t, core),
            _Side(e, "E", w + t, w + t + depth),
            _Side(n, "N", 0.0, lx),
            _Side(n, "S", w + t, lx - w - t, core),
            _Side(west, "W", w + t, w + t + depth),
        ]
    else:
        raise ValueError(f"topology must be one of {TOPOLOGIES}, got {topology!r}")
    return arms, doors, sides


def _draw_kinds(rng: np.random.Generator, n: int) -> list[str]:
    names = list(KINDS)
    counts = dict.fromkeys(names, 0)
    out = []
    for _ in range(n):
        ok = [k for k in names if counts[k] < KINDS[k].max_count]
        p = np.array([KINDS[k].weight for k in ok])
        k = ok[int(rng.choice(len(ok), p=p / p.sum()))]
        counts[k] += 1
        out.append(k)
    return out


def _labels(kinds: list[str]) -> list[str]:
    """COLD-style place labels: the kind's code, numbered when the kind repeats (2PO1, 2PO2)."""
    total = {k: kinds.count(k) for k in kinds}
    seen: dict[str, int] = {}
    out = []
    for k in kinds:
        seen[k] = seen.get(k, 0) + 1
        out.append(KINDS[k].code + (str(seen[k]) if total[k] > 1 else ""))
    return out


def _place_rooms(
    rng: np.random.Generator,
    arms: list[Room],
    sides: list[_Side],
    rooms: list[tuple[str, str, float, float]],
    t: float,
) -> list[_Placed]:
    """Greedy placement of ``(label, kind, width, depth)`` rooms along the corridor sides."""
    taken: list[_Rect] = [_arm_rect(a) for a in arms]
    arm_rects = {a.label: _arm_rect(a) for a in arms}
    # where each side is free: a cursor that only moves forward, from a random start
    cursor = [s.lo + rng.uniform(0.0, 1.5) for s in sides]
    placed: list[_Placed] = []
    for label, kind, width, depth in rooms:
        free = np.array([max(0.0, s.hi - c) for s, c in zip(sides, cursor, strict=True)])
        order = list(rng.permutation(len(sides)))
        order.sort(key=lambda i: -free[i] * rng.uniform(0.6, 1.0))
        done = False
        for i in order:
            s = sides[i]
            d = min(depth, s.core)
            if d < KINDS[kind].depth[0] - 1e-9:
                continue
            a = cursor[i]
            while a + width <= s.hi + 1e-9:
                rect = _room_beyond(arm_rects[s.arm], s.side, a, width, d, t)
                rect = _Rect(*(_r(v) for v in (rect.x0, rect.y0, rect.x1, rect.y1)))
                if all(rect.clear_of(o, t) for o in taken):
                    taken.append(rect)
                    placed.append(_Placed(label, kind, rect, _OPPOSITE[s.side], s.arm))
                    gap = t if rng.random() < 0.5 else rng.uniform(0.4, 2.5)
                    cursor[i] = a + width + gap
                    done = True
                    break
                a += 0.25
            if done:
                break
    return placed


def _place_behind(
    rng: np.random.Generator,
    placed: list[_Placed],
    taken: list[_Rect],
    label: str,
    kind: str,
    width: float,
    depth: float,
    t: float,
) -> _Placed | None:
    """A room reached only through another: beyond a placed room's back wall."""
    parents = [p for p in placed if p.kind not in ("hall", "stairs") or kind == "toilet"]
    for k in rng.permutation(len(parents)):
        p = parents[int(k)]
        back = _OPPOSITE[p.door_side]
        r = p.rect
        along = (r.x1 - r.x0) if back in "NS" else (r.y1 - r.y0)
        w = min(width, along)
        if w < KINDS[kind].width[0]:
            continue
        lo = r.x0 if back in "NS" else r.y0
        a = lo + rng.uniform(0.0, along - w)
        rect = _room_beyond(_Rect(r.x0, r.y0, r.x1, r.y1), back, a, w, depth, t)
        rect = _Rect(*(_r(v) for v in (rect.x0, rect.y0, rect.x1, rect.y1)))
        if all(rect.clear_of(o, t) for o in taken):
            return _Placed(label, kind, rect, _OPPOSITE[back], p.label)
    return None


def _door_on(rect: _Rect, side: str, u: float, t: float) -> tuple[float, float, str]:
    """Centre (x, y) and axis of a door ``u`` metres along ``side`` of ``rect`` (from its
    lower-coordinate end), in the middle of the wall gap."""
    if side == "S":
        return _r(rect.x0 + u), rect.y0 - t / 2, "y"
    if side == "N":
        return _r(rect.x0 + u), rect.y1 + t / 2, "y"
    if side == "W":
        return rect.x0 - t / 2, _r(rect.y0 + u), "x"
    return rect.x1 + t / 2, _r(rect.y0 + u), "x"


def _exterior(rect: _Rect, side: str, others: list[_Rect], t: float) -> bool:
    """No other rectangle within a metre beyond ``side`` of ``rect``."""
    reach = 1.0
    probe = {
        "N": _Rect(rect.x0, rect.y1, rect.x1, rect.y1 + reach),
        "S": _Rect(rect.x0, rect.y0 - reach, rect.x1, rect.y0),
        "E": _Rect(rect.x1, rect.y0, rect.x1 + reach, rect.y1),
        "W": _Rect(rect.x0 - reach, rect.y0, rect.x0, rect.y1),
    }[side]
    return all(probe.clear_of(o, 1e-3) for o in others if o != rect)


def _furnish(
    rng: np.random.Generator,
    p: _Placed,
    door_sides: set[str],
    avoid: set[str],
    doors: list[tuple[float, float]],
) -> tuple[list[Box], dict[str, float]]:
    """Furniture against walls without doors or windows, at least 1.3 m from every door
    (the robot's way in), and the loop margin of each side."""
    r = p.rect
    margins = dict.fromkeys("NESW", LANE)
    boxes: list[Box] = []
    used: set[str] = set()
    for style, depth, (w0, w1), height in KINDS[p.kind].boxes:
        if rng.random() >= 0.8:
            continue
        walls = [s for s in "NESW" if s not in door_sides | avoid | used]
        if not walls:
            break
        side = walls[int(rng.integers(len(walls)))]
        length = (r.x1 - r.x0) if side in "NS" else (r.y1 - r.y0)
        bw = _r(rng.uniform(w0, w1))
        if bw > length - 0.6:
            continue
        m = dict(margins)
        m[side] = depth + BOX_GAP
        if (r.x1 - r.x0) - m["E"] - m["W"] < 0.9 or (r.y1 - r.y0) - m["N"] - m["S"] < 0.9:
            continue
        for _try in range(4):
            a = _r(rng.uniform(0.3, length - 0.3 - bw))
            if side == "N":
                b = (r.x0 + a, r.y1 - depth, r.x0 + a + bw, r.y1)
            elif side == "S":
                b = (r.x0 + a, r.y0, r.x0 + a + bw, r.y0 + depth)
            elif side == "E":
                b = (r.x1 - depth, r.y0 + a, r.x1, r.y0 + a + bw)
            else:
                b = (r.x0, r.y0 + a, r.x0 + depth, r.y0 + a + bw)
            near = [
                np.hypot(max(b[0] - x, 0.0, x - b[2]), max(b[1] - y, 0.0, y - b[3])) < 1.3
                for x, y in doors
            ]
            if not any(near):
                break
        else:
            continue
        bx0, by0, bx1, by1 = (_r(v) for v in b)
        boxes.append(Box(p.label, bx0, by0, bx1, by1, height, style, _OPPOSITE[side]))
        margins = m
        used.add(side)
    return boxes, margins


def _loop(rect: _Rect, m: dict[str, float]) -> tuple[tuple[float, float], ...]:
    """Clockwise corners (SW, NW, NE, SE) of the loop rectangle inside ``rect``."""
    x0, x1 = _r(rect.x0 + m["W"]), _r(rect.x1 - m["E"])
    y0, y1 = _r(rect.y0 + m["S"]), _r(rect.y1 - m["N"])
    return ((x0, y0), (x0, y1), (x1, y1), (x1, y0))


def random_plan(seed: int) -> FloorPlan:
    """A random office floor drawn from world seed ``seed`` (same seed, same plan).

    Parameters
    ----------
    seed : int
        World seed (>= 0).

    Returns
    -------
    FloorPlan
        ``name="random"``; 5–15 places (``plan.labels``); corridor rectangles of place
        ``CR``; every room's ``tour`` is its loop rectangle.

    Examples
    --------
    >>> p = random_plan(0)
    >>> p.labels[0], all(r.tour for r in p.rooms if r.kind != "corridor")
    ('CR', True)
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"world seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([int(seed), 0xB11D])
    t = WALL_THICKNESS
    for _attempt in range(20):
        plan = _try_plan(rng, t)
        if plan is not None:
            return plan
    raise RuntimeError(f"no valid plan for world seed {seed}")  # pragma: no cover


def _try_plan(rng: np.random.Generator, t: float) -> FloorPlan | None:
    n_places = int(rng.integers(5, 16))
    kinds = _draw_kinds(rng, n_places - 1)
    labels = _labels(kinds)
    sizes = [(_r(rng.uniform(*KINDS[k].width)), _r(rng.uniform(*KINDS[k].depth))) for k in kinds]
    behind = -1
    if rng.random() < 0.35:
        small = [i for i, k in enumerate(kinds) if k in _BEHIND]
        if small:
            behind = small[int(rng.integers(len(small)))]
    frontage = sum(w + 0.8 for i, (w, _) in enumerate(sizes) if i != behind)
    topology = TOPOLOGIES[int(rng.choice(4, p=[0.3, 0.25, 0.25, 0.2]))]
    w = 2 * _r(rng.uniform(0.9, 1.3))  # even centimetres: arms meet on whole centimetres
    total = float(np.clip(frontage * rng.uniform(0.55, 0.75) + 4.0, 10.0, 70.0))
    arms, openings, sides = _corridor(rng, topology, total, w, t)

    order = sorted(range(len(kinds)), key=lambda i: -sizes[i][0] * sizes[i][1])
    todo = [(labels[i], kinds[i], *sizes[i]) for i in order if i != behind]
    placed = _place_rooms(rng, arms, sides, todo, t)
    taken = [_arm_rect(a) for a in arms] + [p.rect for p in placed]
    if behind >= 0:
        extra = _place_behind(rng, placed, taken, labels[behind], kinds[behind], *sizes[behind], t)
        if extra is not None:
            placed.append(extra)
            taken.append(extra.rect)
    if len(placed) + 1 < 5:
        return None
    # number repeated kinds in the order the rooms were placed (no gaps for rooms left out)
    new = dict(zip([p.label for p in placed], _labels([p.kind for p in placed]), strict=True))
    for p in placed:
        p.label = new[p.label]
        p.parent = new.get(p.parent, p.parent)

    arm_of = {a.label: a for a in arms}
    doors: list[Door] = list(openings)
    door_sides: dict[str, set[str]] = {p.label: set() for p in placed}
    for p in placed:
        r = p.rect
        side = p.door_side
        length = (r.x1 - r.x0) if side in "NS" else (r.y1 - r.y0)
        dw = 1.4 if p.kind == "hall" else 0.95
        frame = True
        if p.kind == "printer" and p.parent in arm_of and rng.random() < 0.4:
            dw, frame = _r(min(length - 1.0, 2.0)), False  # an alcove open to the corridor
        lo, hi = 0.5 + dw / 2, length - 0.5 - dw / 2
        if p.parent in arm_of:  # keep doors 1.5 m from the corridor's dead ends
            arm = arm_of[p.parent]
            a_lo = (arm.x0 if side in "NS" else arm.y0) - (r.x0 if side in "NS" else r.y0)
            a_hi = (arm.x1 if side in "NS" else arm.y1) - (r.x0 if side in "NS" else r.y0)
            lo, hi = max(lo, a_lo + 1.5), min(hi, a_hi - 1.5)
        else:  # behind a room: the door must open into the parent's wall
            q = next(x for x in placed if x.label == p.parent).rect
            a_lo = (q.x0 if side in "NS" else q.y0) - (r.x0 if side in "NS" else r.y0)
            a_hi = (q.x1 if side in "NS" else q.y1) - (r.x0 if side in "NS" else r.y0)
            lo, hi = max(lo, a_lo + 0.5 + dw / 2), min(hi, a_hi - 0.5 - dw / 2)
        if hi < lo:
            return None
        two = (
            KINDS[p.kind].two_doors and p.parent in arm_of and hi - lo >= 3.0 and rng.random() < 0.5
        )
        if two:
            us = [lo + rng.uniform(0, 0.4), hi - rng.uniform(0, 0.4)]
        elif rng.random() < 0.7:
            off = rng.uniform(0, min(0.5, hi - lo))
            us = [lo + off if rng.random() < 0.5 else hi - off]
        else:
            us = [rng.uniform(lo, hi)]
        for u in us:
            x, y, axis = _door_on(r, side, u, t)
            doors.append(
                Door((p.parent, p.label), x, y, axis, width=dw, lintel=DOOR_LINTEL, frame=frame)
            )
        p.n_doors = len(us)
        door_sides[p.label].add(side)
        if p.parent not in arm_of:
            door_sides[p.parent].add(_OPPOSITE[side])

    rooms: list[Room] = []
    boxes: list[Box] = []
    for a in arms:
        rect = _arm_rect(a)
        along_x = (a.x1 - a.x0) >= (a.y1 - a.y0)
        ends = "EW" if along_x else "NS"
        windows = [s for s in ends if _exterior(rect, s, taken, t)]
        windows += [s for s in "NESW" if s not in ends and _exterior(rect, s, taken, t)]
        rooms.append(
            replace(a, windows=tuple(s for s in windows if s in ends or rng.random() < 0.5))
        )
    for p in placed:
        back = _OPPOSITE[p.door_side]
        out = [s for s in "NESW" if s not in door_sides[p.label] and _exterior(p.rect, s, taken, t)]
        windows = [s for s in out if (s == back and rng.random() < 0.85) or rng.random() < 0.3]
        if p.kind == "toilet":
            windows = [s for s in windows if s == back][:1]
        walls = [s for s in "NESW" if s not in door_sides[p.label] and s not in windows]
        accent = ""
        if p.kind == "kitchen" and walls:
            accent = walls[int(rng.integers(len(walls)))]
        elif p.kind in ("printer", "stairs") and walls and rng.random() < 0.6:
            accent = walls[int(rng.integers(len(walls)))]
        avoid = set(windows) | ({accent} if p.kind == "kitchen" else set())
        mine = [(d.x, d.y) for d in doors if p.label in d.rooms]
        furniture, margins = _furnish(rng, p, door_sides[p.label], avoid, mine)
        boxes += furniture
        k = KINDS[p.kind]
        rooms.append(
            Room(
                p.label,
                k.name,
                p.kind,
                p.rect.x0,
                p.rect.y0,
                p.rect.x1,
                p.rect.y1,
                windows=tuple(windows),
                tour=_loop(p.rect, margins),
                accent=accent,
            )
        )
    return FloorPlan(rooms=tuple(rooms), doors=tuple(doors), boxes=tuple(boxes), name="random")


def building_styles(seed: int) -> dict:
    """The dress of every room kind in the random building of world seed ``seed``.

    Each kind keeps its character (offices papered or painted, stairwells in concrete,
    toilets tiled) with colours, wallpaper motifs, floors and ceilings drawn per building;
    all rooms of one kind in a building share it: a decor family.

    Examples
    --------
    >>> s = building_styles(4)
    >>> s == building_styles(4), s["office"].material in ("wallpaper", "plaster")
    (True, True)
    """
    from topomap.sim.world import STYLES

    rng = np.random.default_rng([int(seed), 0x57E5])
    # Wall materials: the corridor is painted plaster above a dado, rooms are dressed in a
    # material of their kind, so kinds sharing one (offices and meeting rooms papered,
    # laboratories and printer areas panelled acoustically) alias, the corridor does not.
    choices = {
        "corridor": (("plaster",), ("linoleum", "terrazzo"), ("panels", "plaster")),
        "office": (("wallpaper",), ("carpet", "linoleum"), ("panels",)),
        "office2": (("wallpaper", "panelling"), ("carpet", "linoleum"), ("panels",)),
        "kitchen": (("panelling", "tiles"), ("checker", "linoleum"), ("plaster", "panels")),
        "printer": (("acoustic",), ("linoleum", "carpet"), ("panels",)),
        "stairs": (("concrete",), ("terrazzo",), ("concrete",)),
        "toilet": (("tiles",), ("mosaic", "checker"), ("plaster",)),
        "lab": (("acoustic", "concrete"), ("linoleum",), ("panels", "concrete")),
        "meeting": (("panelling", "wallpaper"), ("carpet",), ("plaster", "panels")),
        "hall": (("concrete",), ("terrazzo", "linoleum"), ("concrete", "panels")),
    }

    def jitter(c: tuple[int, int, int], amount: int) -> tuple[int, int, int]:
        v = np.clip(np.asarray(c) + rng.integers(-amount, amount + 1, 3), 40, 245)
        return (int(v[0]), int(v[1]), int(v[2]))

    out = {}
    for kind, base in STYLES.items():
        materials, floors, ceilings = choices.get(
            kind, ((base.material,), (base.floor,), (base.ceiling,))
        )
        material = str(materials[int(rng.integers(len(materials)))])
        colour2 = jitter(base.colour2 if base.colour2 != (0, 0, 0) else (130, 110, 90), 35)
        out[kind] = replace(
            base,
            material=material,
            colour=jitter(base.colour, 22),
            colour2=colour2,
            pattern=("stripes", "lattice")[int(rng.integers(2))],
            floor=str(floors[int(rng.integers(len(floors)))]),
            ceiling=str(ceilings[int(rng.integers(len(ceilings)))]),
        )
    return out
