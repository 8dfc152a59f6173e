"""The floor plan of the synthetic world: rooms, doors, furniture and the wall segments they make.

The building copies the scale and room mix of the COLD-Freiburg lab (METHODS.md §12, the label
files in ``data/cold_labels``): a 2.2 m wide corridor 17 m long with the stairwell (and the
toilet behind it) near its west end, the printer area near its east end, one- and two-person
offices and a kitchen off its sides. COLD-Freiburg measures (from the label files' poses): corridor
x ∈ [-15.2, 3.9] m (19 m), offices 1.5–3 m × 3–4 m of robot positions, printer area
1.6 × 3.3 m, stairs 2 × 1.1 m, toilet 1.2 × 2.8 m; rooms here are the walls around such
positions, so 3–5 m a side.

Geometry is 2-D: every wall, door jamb, lintel and furniture face is a vertical rectangle over a
line segment, spanning heights ``[z0, z1]``. Rooms are axis-aligned rectangles whose walls face
inwards, listed clockwise (seen from above, x east, y north) so that a texture's left-to-right
direction is left-to-right for a viewer inside the room.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

CEILING_HEIGHT = 2.75  # m; also the height of every full wall
WALL_THICKNESS = 0.12  # m; the gap between two rooms' wall faces
DOOR_LINTEL = 2.05  # m; top of a normal door opening

Side = str  # "N", "E", "S" or "W"


def _rect(values: Iterable[float]) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of a stored rectangle, as floats."""
    x0, y0, x1, y1 = map(float, values)
    return x0, y0, x1, y1


@dataclass(frozen=True)
class Room:
    """An axis-aligned rectangular place with a ground-truth label.

    Attributes
    ----------
    label : str
        Place label written to ``labels.txt`` (COLD style: ``CR``, ``1PO``, ...).
    name : str
        Human-readable name.
    kind : str
        Style key: selects wall decor, floor and ceiling textures.
    x0, y0, x1, y1 : float
        Inner wall faces in metres.
    windows : tuple of str
        Sides (``"N"``, ``"E"``, ``"S"``, ``"W"``) that are exterior walls with windows.
    tour : tuple of (x, y)
        A closed loop of waypoints inside the room that the robot drives round; the first point
        is the one just inside the room's main door. In generated buildings: the four corners
        of the loop's rectangle, clockwise.
    place : str
        Ground-truth place of the rectangle when it differs from ``label`` (the arms of one
        L-, T-shaped or looped corridor are rectangles ``CR``, ``CR:2``, ... of place ``CR``);
        empty: the place is ``label``.
    accent : str
        Side of the room's feature wall (the kitchen run, a brick wall), or empty.
    """

    label: str
    name: str
    kind: str
    x0: float
    y0: float
    x1: float
    y1: float
    windows: tuple[Side, ...] = ()
    tour: tuple[tuple[float, float], ...] = ()
    place: str = ""
    accent: str = ""

    @property
    def place_label(self) -> str:
        """The ground-truth place this rectangle belongs to."""
        return self.place or self.label

    @property
    def size(self) -> tuple[float, float]:
        """Width (x) and depth (y) in metres."""
        return (self.x1 - self.x0, self.y1 - self.y0)

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the rectangle (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return float(np.hypot(dx, dy))


@dataclass(frozen=True)
class Door:
    """An opening between two rooms, centred in the wall gap.

    Attributes
    ----------
    rooms : (str, str)
        Labels of the two rooms it joins.
    x, y : float
        Centre of the opening (in the middle of the wall thickness).
    axis : str
        ``"x"`` when one walks through it along x (the wall runs along y), else ``"y"``.
    width : float
        Clear width in metres.
    lintel : float or None
        Height of the top of the opening; None for a full-height opening.
    frame : bool
        Whether the opening has a door frame; False for an open passage (corridor arms meeting
        at a junction, an alcove open to the corridor).
    """

    rooms: tuple[str, str]
    x: float
    y: float
    axis: str
    width: float = 0.95
    lintel: float | None = DOOR_LINTEL
    frame: bool = True


@dataclass(frozen=True)
class Box:
    """A piece of furniture: a box standing on the floor, taller than the camera.

    Attributes
    ----------
    room : str
        Label of the room it stands in.
    x0, y0, x1, y1 : float
        Footprint in metres.
    height : float
        Top, in metres (kept above the camera height so its top face is never seen).
    style : str
        Texture style of the front face (``"bookshelf"``, ``"fridge"``, ...).
    front : str
        Side whose face carries the front texture; the opposite side (against a wall) is omitted.
    """

    room: str
    x0: float
    y0: float
    x1: float
    y1: float
    height: float
    style: str
    front: Side


@dataclass(frozen=True)
class Segment:
    """One textured vertical rectangle over the line ``a -> b`` from height ``z0`` to ``z1``.

    ``kind`` is ``"wall"``, ``"jamb"``, ``"lintel"`` or ``"box"``; ``side`` the compass side of
    the room (walls, lintels) or box face; ``frames`` the height of the door frame bordering the
    segment at its ``a`` and ``b`` ends (0: no door there); ``style`` the box style for box faces
    (``"side"`` for plain sides); ``window`` whether the wall is an exterior wall with windows.
    """

    a: tuple[float, float]
    b: tuple[float, float]
    z0: float
    z1: float
    kind: str
    room: str
    side: Side
    style: str = ""
    frames: tuple[float, float] = (0.0, 0.0)
    window: bool = False

    @property
    def length(self) -> float:
        return float(np.hypot(self.b[0] - self.a[0], self.b[1] - self.a[1]))


@dataclass(frozen=True)
class FloorPlan:
    """Rooms, doors and furniture, plus the wall segments derived from them.

    ``name`` is ``"freiburg"`` for the embedded building, ``"random"`` for a generated one
    (:func:`topomap.sim.buildings.random_plan`); it selects how the robot's route is planned.

    Examples
    --------
    >>> plan = freiburg_plan()
    >>> [r.label for r in plan.rooms]
    ['CR', 'ST', 'TL', '1PO', '2PO', 'KT', 'PA']
    >>> plan.place_at(9.0, 1.1)
    'CR'
    >>> FloorPlan.from_dict(plan.to_dict()) == plan
    True
    """

    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    boxes: tuple[Box, ...]
    ceiling_height: float = CEILING_HEIGHT
    wall_thickness: float = WALL_THICKNESS
    name: str = "custom"

    def room(self, label: str) -> Room:
        """The rectangle with id ``label``."""
        for r in self.rooms:
            if r.label == label:
                return r
        raise KeyError(label)

    @property
    def labels(self) -> tuple[str, ...]:
        """Place labels, each once, in the order of their first rectangle."""
        return tuple(dict.fromkeys(r.place_label for r in self.rooms))

    def place_name(self, place: str) -> str:
        """Human-readable name of a place (of its first rectangle)."""
        for r in self.rooms:
            if r.place_label == place:
                return r.name
        raise KeyError(place)

    def to_dict(self) -> dict:
        """JSON-native description of the plan (what a sequence's ``manifest.json`` records)."""
        return {
            "name": self.name,
            "ceiling_height": self.ceiling_height,
            "wall_thickness": self.wall_thickness,
            "rooms": [
                {
                    "label": r.label,
                    "place": r.place_label,
                    "name": r.name,
                    "kind": r.kind,
                    "rect": [r.x0, r.y0, r.x1, r.y1],
                    "windows": list(r.windows),
                    "tour": [list(p) for p in r.tour],
                    "accent": r.accent,
                }
                for r in self.rooms
            ],
            "doors": [
                {
                    "rooms": list(d.rooms),
                    "x": d.x,
                    "y": d.y,
                    "axis": d.axis,
                    "width": d.width,
                    "lintel": d.lintel,
                    "frame": d.frame,
                }
                for d in self.doors
            ],
            "boxes": [
                {
                    "room": b.room,
                    "rect": [b.x0, b.y0, b.x1, b.y1],
                    "height": b.height,
                    "style": b.style,
                    "front": b.front,
                }
                for b in self.boxes
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> FloorPlan:
        """Inverse of :meth:`to_dict`."""
        rooms = tuple(
            Room(
                r["label"],
                r["name"],
                r["kind"],
                *_rect(r["rect"]),
                windows=tuple(r["windows"]),
                tour=tuple((float(x), float(y)) for x, y in r["tour"]),
                place="" if r["place"] == r["label"] else r["place"],
                accent=r.get("accent", ""),
            )
            for r in d["rooms"]
        )
        doors = tuple(
            Door(
                (q["rooms"][0], q["rooms"][1]),
                float(q["x"]),
                float(q["y"]),
                q["axis"],
                float(q["width"]),
                None if q["lintel"] is None else float(q["lintel"]),
                bool(q["frame"]),
            )
            for q in d["doors"]
        )
        boxes = tuple(
            Box(b["room"], *_rect(b["rect"]), float(b["height"]), b["style"], b["front"])
            for b in d["boxes"]
        )
        return cls(
            rooms,
            doors,
            boxes,
            float(d["ceiling_height"]),
            float(d["wall_thickness"]),
            d["name"],
        )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all rooms, walls included."""
        t = self.wall_thickness
        return (
            min(r.x0 for r in self.rooms) - t,
            min(r.y0 for r in self.rooms) - t,
            max(r.x1 for r in self.rooms) + t,
            max(r.y1 for r in self.rooms) + t,
        )

    def place_at(self, x: float, y: float) -> str:
        """Place of the room containing (x, y); in a door gap, the nearest room (ties: first)."""
        for r in self.rooms:
            if r.contains(x, y):
                return r.place_label
        return min(self.rooms, key=lambda r: r.distance(x, y)).place_label

    def door_between(self, a: str, b: str) -> Door:
        for d in self.doors:
            if set(d.rooms) == {a, b}:
                return d
        raise KeyError((a, b))

    def segments(self) -> tuple[Segment, ...]:
        """Every textured vertical rectangle of the building, in a fixed order."""
        out: list[Segment] = []
        for r in self.rooms:
            out += _room_walls(self, r)
        for d in self.doors:
            out += _door_segments(self, d)
        for b in self.boxes:
            out += _box_faces(b)
        return tuple(out)


def _side_line(r: Room, side: Side) -> tuple[tuple[float, float], tuple[float, float]]:
    """Clockwise wall line of ``side`` (start, end)."""
    return {
        "N": ((r.x0, r.y1), (r.x1, r.y1)),
        "E": ((r.x1, r.y1), (r.x1, r.y0)),
        "S": ((r.x1, r.y0), (r.x0, r.y0)),
        "W": ((r.x0, r.y0), (r.x0, r.y1)),
    }[side]


def _doors_on_side(plan: FloorPlan, r: Room, side: Side) -> list[Door]:
    t2 = plan.wall_thickness / 2
    found = []
    for d in plan.doors:
        if r.label not in d.rooms:
            continue
        if side in "NS" and d.axis == "y":
            wy = r.y1 + t2 if side == "N" else r.y0 - t2
            if abs(d.y - wy) < 1e-6 and r.x0 < d.x < r.x1:
                found.append(d)
        if side in "EW" and d.axis == "x":
            wx = r.x1 + t2 if side == "E" else r.x0 - t2
            if abs(d.x - wx) < 1e-6 and r.y0 < d.y < r.y1:
                found.append(d)
    return found


def _room_walls(plan: FloorPlan, r: Room) -> list[Segment]:
    h = plan.ceiling_height
    out = []
    for side in "NESW":
        (ax, ay), (bx, by) = _side_line(r, side)
        length = float(np.hypot(bx - ax, by - ay))
        ux, uy = (bx - ax) / length, (by - ay) / length
        # openings as intervals of the distance along the clockwise wall line
        gaps = []
        for d in _doors_on_side(plan, r, side):
            c = (d.x - ax) * ux + (d.y - ay) * uy
            gaps.append((c - d.width / 2, c + d.width / 2, d))
        gaps.sort(key=lambda g: g[0])
        start, frame_a = 0.0, 0.0
        for g0, g1, d in gaps:
            frames = (frame_a, (d.lintel or h) if d.frame else 0.0)
            if g0 - start > 1e-6:
                out.append(
                    Segment(
                        (ax + ux * start, ay + uy * start),
                        (ax + ux * g0, ay + uy * g0),
                        0.0,
                        h,
                        "wall",
                        r.label,
                        side,
                        frames=frames,
                        window=side in r.windows,
                    )
                )
            start, frame_a = g1, (d.lintel or h) if d.frame else 0.0
        if length - start > 1e-6:
            out.append(
                Segment(
                    (ax + ux * start, ay + uy * start),
                    (bx, by),
                    0.0,
                    h,
                    "wall",
                    r.label,
                    side,
                    frames=(frame_a, 0.0),
                    window=side in r.windows,
                )
            )
        # lintels over the openings, on this room's face
        for g0, g1, d in gaps:
            if d.lintel is not None:
                out.append(
                    Segment(
                        (ax + ux * g0, ay + uy * g0),
                        (ax + ux * g1, ay + uy * g1),
                        d.lintel,
                        h,
                        "lintel",
                        r.label,
                        side,
                    )
                )
    return out


def _door_segments(plan: FloorPlan, d: Door) -> list[Segment]:
    """The two jambs (reveals) that close the wall thickness at the sides of an opening."""
    t2, w2 = plan.wall_thickness / 2, d.width / 2
    h = plan.ceiling_height
    room = d.rooms[0]
    st = "" if d.frame else "open"
    if d.axis == "y":
        return [
            Segment((d.x - w2, d.y - t2), (d.x - w2, d.y + t2), 0.0, h, "jamb", room, "E", st),
            Segment((d.x + w2, d.y + t2), (d.x + w2, d.y - t2), 0.0, h, "jamb", room, "W", st),
        ]
    return [
        Segment((d.x - t2, d.y + w2), (d.x + t2, d.y + w2), 0.0, h, "jamb", room, "S", st),
        Segment((d.x + t2, d.y - w2), (d.x - t2, d.y - w2), 0.0, h, "jamb", room, "N", st),
    ]


def _box_faces(b: Box) -> list[Segment]:
    # counter-clockwise outward faces: left-to-right for a viewer outside the box
    faces = {
        "S": ((b.x0, b.y0), (b.x1, b.y0)),
        "E": ((b.x1, b.y0), (b.x1, b.y1)),
        "N": ((b.x1, b.y1), (b.x0, b.y1)),
        "W": ((b.x0, b.y1), (b.x0, b.y0)),
    }
    back = {"N": "S", "S": "N", "E": "W", "W": "E"}[b.front]
    return [
        Segment(
            a, e, 0.0, b.height, "box", b.room, side, style=b.style if side == b.front else "side"
        )
        for side, (a, e) in faces.items()
        if side != back
    ]


def freiburg_plan() -> FloorPlan:
    """The embedded building: 7 places in the style of COLD-Freiburg (part A).

    Corridor ``CR`` 17 × 2.2 m along x, with windows at both ends. To the north: stairwell
    ``ST`` (3.4 × 3.4 m) with the toilet/bath ``TL`` (2.2 × 2.8 m) behind it, one-person
    office ``1PO`` (3.5 × 4.5 m), kitchen ``KT`` (4 × 4.5 m); to the south: two-person office
    ``2PO`` (5 × 4.5 m) and printer area ``PA`` (3.5 × 5 m). Every room opens on the
    corridor through one door (TL through ST). Each room's ``tour`` starts just inside its
    door and returns to it along the door wall, so the robot turns through a door at the last
    moment instead of facing it from afar (frames in one place looking into another are the
    ambiguous ones for place labels). The plan is fixed (it is the scale model); the world
    seed only changes textures.

    Examples
    --------
    >>> plan = freiburg_plan()
    >>> plan.room("CR").size
    (17.0, 2.2)
    """
    t = WALL_THICKNESS
    n0 = 2.2 + t  # inner face of the north rooms' south walls
    s0 = -t  # inner face of the south rooms' north walls
    lane_n, lane_s = n0 + 0.75, s0 - 0.75  # robot lanes along the door walls, inside the rooms
    rooms = (
        Room("CR", "corridor", "corridor", 0.0, 0.0, 17.0, 2.2, windows=("W", "E")),
        Room(
            "ST",
            "stairwell",
            "stairs",
            0.0,
            n0,
            3.4,
            n0 + 3.4,
            windows=("W",),
            accent="E",
            tour=((1.5, lane_n), (1.5, 4.2), (1.6, 4.95), (2.7, 5.0), (2.75, 4.2), (2.7, lane_n)),
        ),
        Room(
            "TL",
            "toilet / bath",
            "toilet",
            1.2,
            n0 + 3.4 + t,
            3.4,
            n0 + 3.4 + t + 2.8,
            windows=("N",),
            tour=((2.7, 6.6), (2.95, 7.45), (2.3, 8.0), (1.7, 7.4), (2.1, 6.75)),
        ),
        Room(
            "1PO",
            "one-person office",
            "office",
            3.52,
            n0,
            7.0,
            n0 + 4.5,
            windows=("N",),
            tour=((4.7, lane_n), (4.55, 4.3), (4.6, 5.9), (5.9, 5.9), (5.9, 4.2), (5.85, lane_n)),
        ),
        Room(
            "2PO",
            "two-person office",
            "office2",
            5.0,
            s0 - 4.5,
            10.0,
            s0,
            windows=("S",),
            tour=(
                (6.5, lane_s),
                (7.7, lane_s),
                (8.85, -1.6),
                (8.8, -3.45),
                (6.7, -3.5),
                (6.05, -2.5),
                (5.8, -1.5),
                (5.75, lane_s),
            ),
        ),
        Room(
            "KT",
            "kitchen",
            "kitchen",
            9.0,
            n0,
            13.0,
            n0 + 4.5,
            windows=("N",),
            accent="E",
            tour=(
                (10.2, lane_n),
                (10.1, 4.4),
                (10.3, 5.55),
                (11.7, 5.45),
                (12.0, 4.2),
                (11.8, lane_n),
            ),
        ),
        Room(
            "PA",
            "printer area",
            "printer",
            13.5,
            s0 - 5.0,
            17.0,
            s0,
            windows=("S",),
            accent="E",
            tour=(
                (14.7, lane_s),
                (14.75, -2.4),
                (14.8, -3.9),
                (15.8, -3.8),
                (15.75, -2.2),
                (15.6, lane_s),
            ),
        ),
    )
    doors = (
        Door(("CR", "ST"), 1.5, 2.2 + t / 2, "y"),
        Door(("ST", "TL"), 2.7, n0 + 3.4 + t / 2, "y", width=0.9),
        Door(("CR", "1PO"), 4.7, 2.2 + t / 2, "y"),
        Door(("CR", "2PO"), 6.5, -t / 2, "y"),
        Door(("CR", "KT"), 10.2, 2.2 + t / 2, "y"),
        Door(("CR", "PA"), 14.7, -t / 2, "y"),
    )
    boxes = (
        # stairwell: the flight of stairs going up along the west wall
        Box("ST", 0.0, n0, 0.75, n0 + 2.9, 2.75, "stairs", "E"),
        # one-person office: bookshelf on the east wall, cabinet on the west wall
        Box("1PO", 6.58, 3.5, 7.0, 5.3, 1.95, "bookshelf", "W"),
        Box("1PO", 3.52, 4.3, 3.97, 5.5, 1.25, "cabinet", "E"),
        # two-person office: two shelves (one the same as in 1PO: aliasing), lockers
        Box("2PO", 5.0, -3.9, 5.42, -2.2, 1.95, "bookshelf", "E"),
        Box("2PO", 9.55, -3.7, 10.0, -1.4, 1.95, "bookshelf2", "W"),
        Box("2PO", 7.0, -4.62, 8.2, -4.2, 1.3, "cabinet", "N"),
        # kitchen: fridge in the north-east corner, tall cupboard on the north wall
        Box("KT", 12.3, 5.4, 13.0, n0 + 4.5, 1.8, "fridge", "W"),
        Box("KT", 9.3, 6.22, 10.5, n0 + 4.5, 2.1, "cupboard", "S"),
        # printer area: copier in the south-east corner, paper shelf on the west wall
        Box("PA", 16.0, s0 - 5.0, 17.0, s0 - 4.3, 1.2, "copier", "N"),
        Box("PA", 13.5, -4.4, 14.05, -3.1, 1.9, "papershelf", "E"),
    )
    return FloorPlan(rooms=rooms, doors=doors, boxes=boxes, name="freiburg")
