"""The world: a floor plan dressed with textures, a room grid and light fields, ready to render.

Everything here depends only on the **world seed** (textures, decor placement), never on the
traverse or the run seed, so every run of the same world sees the same building.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from topomap.sim import textures as tx
from topomap.sim.plan import DOOR_LINTEL, FloorPlan, Room, Segment, freiburg_plan

TEXELS_PER_M = 128  # wall texture density: 7.8 mm texels
MIP_LEVELS = 4
FLAT_TEXELS = 256  # floor/ceiling textures are FLAT_TEXELS^2 texels ...
FLAT_PERIOD = 2.4  # ... tiling every FLAT_PERIOD metres (4 ceiling panels of 60 cm)
GRID_RES = 0.05  # m; room and light grids


@dataclass(frozen=True)
class RoomStyle:
    """How a kind of room is dressed: wall material, decor mix, floor and ceiling."""

    material: str
    colour: tuple[int, int, int]
    colour2: tuple[int, int, int] = (0, 0, 0)
    pattern: str = "stripes"  # wallpaper motif
    dado: tuple[int, int, int] | None = None  # painted lower band (z < 1 m)
    decor: tuple[tuple[str, float], ...] = ()  # (item kind, weight) hung at 1.1-1.9 m
    low: tuple[tuple[str, float], ...] = ()  # (item kind, weight) standing below 1 m
    floor: str = "linoleum"
    ceiling: str = "panels"
    duct: bool = False  # cable duct with sockets at desk height


STYLES: dict[str, RoomStyle] = {
    "corridor": RoomStyle(
        "plaster",
        (214, 208, 194),
        dado=(150, 160, 172),
        decor=(
            ("poster", 3),
            ("notices", 3),
            ("pinboard", 2),
            ("sign", 2),
            ("extinguisher", 1),
            ("framed", 2),
            ("radiator", 1),
        ),
        low=(("radiator", 2), ("extinguisher", 1), ("bin", 1), ("plant", 1), ("boxes", 1)),
    ),
    "office": RoomStyle(
        "wallpaper",
        (226, 216, 190),
        (150, 115, 85),
        decor=(("poster", 2), ("framed", 2), ("calendar", 1), ("whiteboard", 2), ("notices", 1)),
        low=(("sideboard", 2), ("chair", 2), ("boxes", 1), ("bin", 1), ("plant", 1)),
        floor="carpet",
        duct=True,
    ),
    "office2": RoomStyle(
        "wallpaper",
        (200, 218, 195),
        (90, 125, 95),
        pattern="lattice",
        decor=(("pinboard", 2), ("poster", 2), ("whiteboard", 1), ("calendar", 1), ("map", 1)),
        low=(("sideboard", 2), ("chair", 2), ("boxes", 2), ("plant", 1), ("bin", 1)),
        floor="carpet",
        duct=True,
    ),
    "kitchen": RoomStyle(
        "panelling",
        (236, 224, 196),
        (190, 150, 105),
        decor=(("notices", 2), ("poster", 1), ("calendar", 1), ("framed", 1), ("sign", 1)),
        low=(("chair", 2), ("bin", 2), ("sideboard", 1), ("plant", 1)),
        floor="checker",
        ceiling="plaster",
    ),
    "printer": RoomStyle(
        "acoustic",
        (200, 200, 210),
        decor=(("notices", 3), ("sign", 2), ("poster", 2), ("pinboard", 1)),
        low=(("boxes", 3), ("bin", 2), ("sideboard", 1)),
    ),
    "stairs": RoomStyle(
        "concrete",
        (168, 166, 160),
        decor=(("sign", 3), ("poster", 2), ("notices", 1), ("framed", 1)),
        low=(("extinguisher", 1), ("radiator", 1), ("plant", 1), ("bin", 1)),
        floor="terrazzo",
        ceiling="concrete",
    ),
    "toilet": RoomStyle(
        "tiles",
        (232, 232, 228),
        decor=(("mirror", 2), ("dispenser", 2), ("sign", 1)),
        low=(("bin", 1), ("dispenser", 1)),
        floor="mosaic",
        ceiling="plaster",
    ),
    # kinds of the generated buildings (topomap.sim.buildings)
    "lab": RoomStyle(
        "acoustic",
        (205, 210, 200),
        (120, 130, 140),
        decor=(("whiteboard", 2), ("pinboard", 2), ("notices", 2), ("sign", 2), ("poster", 1)),
        low=(("boxes", 2), ("sideboard", 2), ("chair", 2), ("bin", 1)),
        duct=True,
    ),
    "meeting": RoomStyle(
        "panelling",
        (230, 222, 205),
        (120, 85, 60),
        decor=(("framed", 2), ("whiteboard", 2), ("map", 1), ("calendar", 1), ("poster", 1)),
        low=(("chair", 4), ("sideboard", 1), ("plant", 1)),
        floor="carpet",
        ceiling="plaster",
    ),
    "hall": RoomStyle(
        "concrete",
        (175, 172, 165),
        decor=(("poster", 3), ("sign", 2), ("framed", 2), ("pinboard", 1), ("notices", 1)),
        low=(("plant", 2), ("bin", 1), ("boxes", 1), ("radiator", 1)),
        floor="terrazzo",
        ceiling="concrete",
    ),
}
FLOOR_KINDS = ("linoleum", "carpet", "checker", "terrazzo", "mosaic")
CEILING_KINDS = ("panels", "plaster", "concrete")

# item kind -> (width range m, height range m, centre-height range m)
_ITEM_SIZES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "poster": ((0.45, 0.75), (0.6, 0.95), (1.25, 1.55)),
    "notices": ((0.45, 0.9), (0.3, 0.3), (1.2, 1.5)),
    "pinboard": ((0.8, 1.3), (0.6, 0.9), (1.3, 1.5)),
    "whiteboard": ((1.1, 1.6), (0.85, 1.05), (1.35, 1.5)),
    "framed": ((0.35, 0.7), (0.3, 0.5), (1.35, 1.6)),
    "calendar": ((0.3, 0.36), (0.45, 0.55), (1.35, 1.5)),
    "map": ((0.9, 1.3), (0.6, 0.8), (1.35, 1.5)),
    "sign": ((0.22, 0.45), (0.1, 0.2), (1.45, 1.7)),
    "extinguisher": ((0.18, 0.2), (0.5, 0.55), (0.55, 0.6)),
    "radiator": ((0.8, 1.3), (0.5, 0.55), (0.42, 0.45)),
    "mirror": ((0.5, 0.7), (0.7, 0.9), (1.4, 1.5)),
    "dispenser": ((0.25, 0.32), (0.3, 0.4), (1.15, 1.35)),
}
# low items stand on the floor: (width range, height range)
_LOW_SIZES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "radiator": ((0.7, 1.2), (0.5, 0.6)),
    "extinguisher": ((0.18, 0.2), (0.5, 0.55)),
    "bin": ((0.3, 0.4), (0.45, 0.6)),
    "plant": ((0.4, 0.6), (0.7, 1.0)),
    "boxes": ((0.5, 1.0), (0.5, 0.9)),
    "chair": ((0.5, 0.6), (0.9, 1.0)),
    "sideboard": ((0.8, 1.4), (0.7, 0.8)),
    "dispenser": ((0.3, 0.4), (0.5, 0.6)),
}


@dataclass(frozen=True)
class Shared:
    """Seeds and styles of the items that recur in two rooms (perceptual aliasing)."""

    tile: tx.TileStyle
    brick: tx.BrickStyle
    poster_seed: int
    shelf_seed: int


@dataclass(frozen=True, eq=False)
class World:
    """A textured floor plan with everything the renderer needs.

    Build it with :func:`build_world`; arrays are read-only.

    Attributes
    ----------
    plan : FloorPlan
    seed : int
        The world seed (textures and decor placement).
    segments : tuple of Segment, length S
    seg_a, seg_b : (S, 2) float64
        Segment end points.
    seg_z : (S, 2) float64
        Bottom and top heights.
    seg_full : (S,) bool
        Spans floor to ceiling (walls, jambs, full-height boxes): a ray stops there.
    seg_u0, seg_width : (S,) int64
        First atlas column and number of texel columns of each segment.
    seg_normal : (S, 2) float64
        Unit normal on the textured side.
    atlas : (M,) uint32
        Wall texture pyramid, flattened: texel = R | G << 8 | B << 16 | class << 24.
    atlas_levels : ((offset, width, height), ...)
        Where each mip level starts in ``atlas`` and its size.
    flat_atlas : (M2,) uint32
        Floor and ceiling textures, level-major: level l holds ``n_flat`` textures of
        ``(FLAT_TEXELS >> l)^2`` texels.
    flat_levels : tuple of int
        Offset of each level in ``flat_atlas``.
    room_grid : (GH, GW) int16
        Room index at each ``GRID_RES`` cell (door gaps take a neighbouring room).
    floor_tex, ceil_tex : (R,) int64
        Flat texture index of each room's floor and ceiling.
    grid_origin : (x, y)
        World position of cell (0, 0)'s corner.
    light_day, light_lamps, light_sun : (GH, GW) float32
        Light fields (daylight through windows, ceiling lamps, direct-sun patches), combined
        per condition by the renderer.
    lamps : (L, 2) float64
        Lamp positions (the lit panels of the ceiling textures).
    styles : dict of str to RoomStyle
        How each kind of room is dressed.
    windows : (Q, 4) float64
        Window glass as wall-line pieces x0, y0, x1, y1 (plotting, sun patches).
    """

    plan: FloorPlan
    seed: int
    segments: tuple[Segment, ...]
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_z: np.ndarray
    seg_full: np.ndarray
    seg_u0: np.ndarray
    seg_width: np.ndarray
    seg_normal: np.ndarray
    atlas: np.ndarray
    atlas_levels: tuple[tuple[int, int, int], ...]
    flat_atlas: np.ndarray
    flat_levels: tuple[int, ...]
    room_grid: np.ndarray
    floor_tex: np.ndarray
    ceil_tex: np.ndarray
    grid_origin: tuple[float, float]
    light_day: np.ndarray
    light_lamps: np.ndarray
    light_sun: np.ndarray
    lamps: np.ndarray
    windows: np.ndarray
    tpm: int = TEXELS_PER_M
    params: dict = field(default_factory=dict)
    styles: dict = field(default_factory=dict)

    @property
    def labels(self) -> tuple[str, ...]:
        return self.plan.labels

    def place_at(self, x: float, y: float) -> str:
        """Ground-truth place label of position (x, y)."""
        return self.plan.place_at(x, y)

    def clearance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest wall or furniture face standing on the floor
        (lintels hang above the robot), in metres."""
        low = self.seg_z[:, 0] < 0.5
        a, b = self.seg_a[low], self.seg_b[low]
        p = np.array([x, y])
        e = b - a
        t = np.clip(((p - a) * e).sum(1) / (e * e).sum(1), 0.0, 1.0)
        d = np.hypot(*(a + t[:, None] * e - p).T)
        return float(d.min())


# ---------------------------------------------------------------------------------------------
# wall textures


def _paste(rgb: np.ndarray, cls: np.ndarray, item: tx.Item, x: int, y: int) -> None:
    """Paste ``item`` with its top-left corner at texel (x, y), clipped; class 0 = transparent."""
    irgb, icls = item
    h, w = icls.shape
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + w, rgb.shape[1]), min(y + h, rgb.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    sub = icls[y0 - y : y1 - y, x0 - x : x1 - x]
    keep = sub > 0
    rgb[y0:y1, x0:x1][keep] = irgb[y0 - y : y1 - y, x0 - x : x1 - x][keep]
    cls[y0:y1, x0:x1][keep] = sub[keep]


def _material(
    rng: np.random.Generator,
    seg: Segment,
    room: Room,
    style: RoomStyle,
    shared: Shared,
    w: int,
    h: int,
) -> np.ndarray:
    if room.kind in ("printer", "stairs") and seg.side == room.accent:  # one brick, two rooms
        return tx.brick(rng, w, h, shared.brick)
    if style.material == "plaster":
        return tx.plaster(rng, w, h, style.colour)
    if style.material == "wallpaper":
        return tx.wallpaper(rng, w, h, style.colour, style.colour2, style.pattern)
    if style.material == "panelling":
        # boards up to 1.1 m, plaster above with a frieze at 1.6 m
        img = tx.plaster(rng, w, h, style.colour)
        lo = h - int(1.1 * TEXELS_PER_M)
        img[lo:] = tx.panelling(rng, w, h - lo, style.colour2)
        img[lo - 5 : lo] = (110, 80, 50)
        fy = h - int(1.7 * TEXELS_PER_M)
        img[fy : fy + 16] = tx.stencil_border(w, 16, style.colour, (170, 90, 60))
        return img
    if style.material == "acoustic":
        return tx.acoustic(rng, w, h, style.colour)
    if style.material == "concrete":
        return tx.concrete(rng, w, h)
    if style.material == "tiles":
        img = tx.plaster(rng, w, h, style.colour)
        t = tx.tiles(rng, w, h, shared.tile)
        top = h - int(1.9 * TEXELS_PER_M)
        img[top:] = t[top:]
        return img
    raise ValueError(style.material)


def _make_item(rng: np.random.Generator, kind: str, w: int, h: int, shared: Shared) -> tx.Item:
    if kind == "poster":
        return tx.poster(rng, w, h)
    if kind == "notices":
        # a row of A4 sheets
        rgb, cls = np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.uint8)
        sw = int(0.21 * TEXELS_PER_M)
        for x in range(0, w - sw + 1, sw + 6):
            y = int(rng.integers(0, 6))
            sheet = tx.text_sheet(rng, sw, h - 6)
            _paste(rgb, cls, sheet, x, y)
        return rgb, cls
    if kind == "pinboard":
        return tx.pinboard(rng, w, h)
    if kind == "whiteboard":
        return tx.whiteboard(rng, w, h)
    if kind == "framed":
        return tx.framed_picture(rng, w, h)
    if kind == "calendar":
        return tx.calendar(rng, w, h)
    if kind == "map":
        rgb, cls = tx.framed_picture(rng, w, h)
        for x in range(8, w - 8, 16):
            cv2.line(rgb, (x, 8), (x, h - 8), (240, 240, 240), 1)
        for y in range(8, h - 8, 16):
            cv2.line(rgb, (8, y), (w - 8, y), (240, 240, 240), 1)
        return rgb, cls
    if kind == "sign":
        return tx.sign(rng, w, h)
    if kind == "extinguisher":
        return tx.extinguisher(rng, w, h)
    if kind == "radiator":
        return tx.radiator(rng, w, h)
    if kind == "mirror":
        return tx.mirror(rng, w, h)
    if kind == "dispenser":
        return tx.dispenser(rng, w, h)
    if kind == "bin":
        return tx.waste_bin(rng, w, h)
    if kind == "plant":
        return tx.plant(rng, w, h)
    if kind == "boxes":
        return tx.boxes(rng, w, h)
    if kind == "chair":
        return tx.chair(rng, w, h)
    if kind == "sideboard":
        return tx.sideboard(rng, w, h)
    raise ValueError(kind)


def _place(
    rgb: np.ndarray, cls: np.ndarray, item: tx.Item, u: float, zc: float, h_m: float
) -> None:
    tpm = TEXELS_PER_M
    top = int((rgb.shape[0] / tpm - (zc + h_m / 2)) * tpm)
    _paste(rgb, cls, item, int(u * tpm), top)


def _wall_texture(
    rng: np.random.Generator,
    seg: Segment,
    room: Room,
    style: RoomStyle,
    shared: Shared,
    ceiling: float,
) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """RGB and class texture of one wall piece, and its windows as (u0, u1) in metres."""
    tpm = TEXELS_PER_M
    length = seg.length
    w = max(8, -(-int(np.ceil(length * tpm)) // 8) * 8)
    h = round(ceiling * tpm)
    rgb = _material(rng, seg, room, style, shared, w, h)
    cls = np.full((h, w), tx.WALL, np.uint8)

    def row(z: float) -> int:
        return round((ceiling - z) * tpm)

    if style.dado is not None:
        band = tx.plaster(rng, w, row(0.0) - row(1.0), style.dado)
        rgb[row(1.0) : row(0.0)] = band
        # a wooden bumper rail with screws on top of the dado
        rgb[row(1.0) : row(0.9)] = (120, 85, 55)
        rgb[row(0.905) : row(0.9)] = (70, 50, 35)
        for u in np.arange(rng.uniform(0.1, 0.4), length, 0.45):
            cv2.circle(rgb, (int(u * tpm), row(0.95)), 2, (200, 200, 205), -1)
    rgb[row(0.08) :] = (70, 62, 55)  # skirting board
    rgb[: row(ceiling - 0.03)] = (190, 188, 182)  # shadow line under the ceiling
    if style.duct:
        rgb[row(0.82) : row(0.74)] = (225, 225, 220)
        rgb[row(0.74) : row(0.73)] = (150, 150, 150)
        for u in np.arange(0.4, length - 0.2, 1.3):
            _place(rgb, cls, tx.switch_plate(rng, 10, 9), u, 0.78, 0.07)

    free: list[tuple[float, float]] = []
    windows: list[tuple[float, float]] = []
    lo = 0.12 + (0.1 if seg.frames[0] else 0.0)
    hi = length - 0.12 - (0.1 if seg.frames[1] else 0.0)
    if seg.window and hi - lo > 1.4:
        # windows 1.1 m wide, one per 2.6 m of wall, a radiator under each
        n = max(1, int((hi - lo) // 2.6))
        gap = (hi - lo - 1.1 * n) / (n + 1)
        u = lo + gap
        for _ in range(n):
            view = tx.outdoor_view(rng, int(1.1 * tpm), int(1.2 * tpm))
            _place(rgb, cls, tx.window(rng, int(1.1 * tpm), int(1.2 * tpm), view), u, 1.6, 1.2)
            _place(rgb, cls, tx.radiator(rng, int(0.9 * tpm), int(0.5 * tpm)), u + 0.1, 0.45, 0.5)
            windows.append((u + 0.03, u + 1.07))
            free.append((lo, u - 0.1))
            lo = u + 1.2
            u += 1.1 + gap
    free.append((lo, hi))

    if room.kind == "kitchen" and seg.side == room.accent:
        # the kitchen run along the east wall
        run = tx.kitchen_run(rng, int((hi - lo) * tpm), h, tx.tiles(rng, w, h, shared.tile), tpm)
        _paste(rgb, cls, run, int(lo * tpm), 0)
        free = []
    if room.kind == "corridor":
        free = _corridor_doors(rng, rgb, cls, free)

    kinds, weights = zip(*style.decor, strict=True)
    p = np.asarray(weights, float) / sum(weights)
    for a, b in free:
        u = a + rng.uniform(0.0, 0.15)
        while u < b - 0.25:
            kind = str(rng.choice(kinds, p=p))
            (w0, w1), (h0, h1), (z0, z1) = _ITEM_SIZES[kind]
            iw = min(rng.uniform(w0, w1), b - u)
            if iw < w0 * 0.8:
                break
            ih, zc = rng.uniform(h0, h1), rng.uniform(z0, z1)
            item_rng = rng
            if kind == "poster" and room.kind in ("office", "office2") and rng.random() < 0.5:
                # the same poster hangs in both offices
                item_rng = np.random.default_rng(shared.poster_seed)
                iw, ih = 0.6, 0.85
                if iw > b - u:
                    break
            item = _make_item(item_rng, kind, int(iw * tpm), int(ih * tpm), shared)
            _place(rgb, cls, item, u, zc, ih)
            if kind in ("poster", "framed", "pinboard") and rng.random() < 0.5:
                _place(
                    rgb,
                    cls,
                    tx.sign(rng, int(0.2 * tpm), int(0.06 * tpm)),
                    u,
                    zc - ih / 2 - 0.08,
                    0.06,
                )
            if rng.random() < 0.25:
                _place(rgb, cls, tx.switch_plate(rng, 10, 10), u + iw + 0.05, 1.05, 0.08)
            u += iw + rng.uniform(0.05, 0.3)
    if style.low:
        kinds, weights = zip(*style.low, strict=True)
        p = np.asarray(weights, float) / sum(weights)
        for a, b in free:
            u = a + rng.uniform(0.0, 0.2)
            while u < b - 0.2:
                kind = str(rng.choice(kinds, p=p))
                (w0, w1), (h0, h1) = _LOW_SIZES[kind]
                iw = min(rng.uniform(w0, w1), b - u)
                if iw < w0 * 0.8:
                    break
                ih = rng.uniform(h0, h1)
                item = _make_item(rng, kind, int(iw * tpm), int(ih * tpm), shared)
                _place(rgb, cls, item, u, ih / 2 + 0.01, ih)
                u += iw + rng.uniform(0.05, 0.5)

    # door frames at the ends next to an opening
    fw = int(0.07 * tpm)
    for end, top in zip((0, 1), seg.frames, strict=True):
        if top <= 0:
            continue
        cols = slice(0, fw) if end == 0 else slice(int(length * tpm) - fw, int(length * tpm))
        rgb[row(top) :, cols] = (95, 95, 100)
        rgb[row(top) :, cols.start : cols.start + 1] = (60, 60, 60)
        cls[row(top) :, cols] = tx.DOOR
    return rgb, cls, windows


def _corridor_doors(
    rng: np.random.Generator, rgb: np.ndarray, cls: np.ndarray, free: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    """Closed office doors every 3-4 m along corridor walls; returns the wall left between."""
    tpm = TEXELS_PER_M
    out = []
    leaf = tx._colour(rng, (150, 110, 70), 10)  # all corridor doors alike (aliasing)
    for a, b in free:
        u = a + rng.uniform(0.3, 1.2)
        start = a
        while u + 1.1 < b:
            door = tx.door_closed(rng, int(1.1 * tpm), int(DOOR_LINTEL * tpm + 0.07 * tpm), leaf)
            _place(rgb, cls, door, u, (DOOR_LINTEL + 0.07) / 2, DOOR_LINTEL + 0.07)
            out.append((start, u - 0.1))
            start = u + 1.2
            u += 1.1 + rng.uniform(2.2, 3.4)
        out.append((start, b))
    return [(x, y) for x, y in out if y - x > 0.3]


def _box_texture(
    rng: np.random.Generator, seg: Segment, room: Room, shared: Shared, ceiling: float
) -> tuple[np.ndarray, np.ndarray]:
    tpm = TEXELS_PER_M
    w = max(8, -(-int(np.ceil(seg.length * tpm)) // 8) * 8)
    h = round(ceiling * tpm)
    bh = round(seg.z1 * tpm)
    rgb = np.zeros((h, w, 3), np.uint8)
    cls = np.zeros((h, w), np.uint8)
    fw = int(np.ceil(seg.length * tpm))
    style = seg.style
    if style == "side":
        col = (150, 110, 70)
        body = tx._add_noise(
            tx._item(bh, fw, col, tx.FURNITURE)[0], tx.fbm(rng, bh, fw, (1, 6)), 14
        )
        for y in range(bh - 40, 0, -int(rng.integers(45, 70))):
            cv2.line(body, (0, y), (fw, y), (110, 80, 50), 1)
        item: tx.Item = (body, np.full((bh, fw), tx.FURNITURE, np.uint8))
    elif style == "bookshelf":
        item = tx.bookshelf(np.random.default_rng(shared.shelf_seed), fw, bh)
    elif style == "bookshelf2":
        item = tx.bookshelf(rng, fw, bh)
    elif style == "cabinet":
        item = tx.cabinet(rng, fw, bh) if room.kind != "office2" else tx.lockers(rng, fw, bh)
    elif style == "lockers":
        item = tx.lockers(rng, fw, bh)
    elif style == "fridge":
        item = tx.fridge(rng, fw, bh)
    elif style == "cupboard":
        item = tx.cupboard(rng, fw, bh)
    elif style == "copier":
        item = tx.copier(rng, fw, bh)
    elif style == "papershelf":
        item = tx.paper_shelf(rng, fw, bh)
    elif style == "stairs":
        item = tx.stairs_side(rng, fw, bh)
    else:
        raise ValueError(style)
    _paste(rgb, cls, item, 0, h - bh)
    return rgb, cls


def _jamb_texture(
    rng: np.random.Generator, seg: Segment, style: RoomStyle, ceiling: float
) -> tuple[np.ndarray, np.ndarray]:
    h = round(ceiling * TEXELS_PER_M)
    if seg.style == "open":  # the reveal of an open passage: plain wall, no door frame
        rgb = tx.plaster(rng, 8, h, style.colour)
        rgb[h - int(0.08 * TEXELS_PER_M) :] = (70, 62, 55)
        return rgb, np.full((h, 8), tx.WALL, np.uint8)
    rgb = tx._add_noise(tx._item(h, 8, (95, 95, 100), tx.DOOR)[0], tx.fbm(rng, h, 8, (1, 4)), 6)
    return rgb, np.full((h, 8), tx.DOOR, np.uint8)


def _lintel_texture(
    rng: np.random.Generator,
    seg: Segment,
    room: Room,
    style: RoomStyle,
    shared: Shared,
    ceiling: float,
) -> tuple[np.ndarray, np.ndarray]:
    tpm = TEXELS_PER_M
    w = max(8, -(-int(np.ceil(seg.length * tpm)) // 8) * 8)
    h = round(ceiling * tpm)
    rgb = _material(rng, seg, room, style, shared, w, h)
    cls = np.full((h, w), tx.WALL, np.uint8)
    b = round((ceiling - seg.z0) * tpm)
    rgb[b - int(0.07 * tpm) : b] = (95, 95, 100)
    cls[b - int(0.07 * tpm) : b] = tx.DOOR
    if room.kind == "corridor" or rng.random() < 0.5:
        # room sign above the door
        s = tx.sign(rng, int(0.3 * tpm), int(0.12 * tpm))
        _paste(rgb, cls, s, int((seg.length / 2 - 0.15) * tpm), b - int(0.26 * tpm))
    return rgb, cls


def _pack(rgb: np.ndarray, cls: np.ndarray) -> np.ndarray:
    rgba = np.concatenate([rgb, cls[..., None]], axis=2)
    return np.ascontiguousarray(rgba).view(np.uint32)[..., 0]


def _pyramid(img: np.ndarray, levels: int) -> list[np.ndarray]:
    """Box-filtered mip levels of a packed (h, w) uint32 texture; class ids are subsampled."""
    out = [img]
    for _ in range(levels - 1):
        u8 = out[-1].view(np.uint8).reshape(*out[-1].shape, 4)
        h, w = u8.shape[0] // 2, u8.shape[1] // 2
        rgb = u8[: 2 * h, : 2 * w, :3].reshape(h, 2, w, 2, 3).astype(np.uint16).sum((1, 3))
        nxt = np.empty((h, w, 4), np.uint8)
        nxt[..., :3] = (rgb + 2) // 4
        nxt[..., 3] = u8[: 2 * h : 2, : 2 * w : 2, 3]
        out.append(np.ascontiguousarray(nxt).view(np.uint32)[..., 0])
    return out


# ---------------------------------------------------------------------------------------------
# grids and light


def _rasterize_rooms(plan: FloorPlan) -> tuple[np.ndarray, tuple[float, float]]:
    x0, y0, x1, y1 = plan.bounds
    gw, gh = int(np.ceil((x1 - x0) / GRID_RES)) + 1, int(np.ceil((y1 - y0) / GRID_RES)) + 1
    grid = np.zeros((gh, gw), np.int16)
    xs = x0 + (np.arange(gw) + 0.5) * GRID_RES
    ys = y0 + (np.arange(gh) + 0.5) * GRID_RES
    best = np.full((gh, gw), np.inf)
    for i, r in enumerate(plan.rooms):
        dx = np.maximum(np.maximum(r.x0 - xs, 0), xs - r.x1)
        dy = np.maximum(np.maximum(r.y0 - ys, 0), ys - r.y1)
        d = np.hypot(dy[:, None], dx[None, :])
        closer = d < best - 1e-9
        grid[closer] = i
        best = np.minimum(best, d)
    return grid, (x0, y0)


def _light_fields(
    plan: FloorPlan,
    grid: np.ndarray,
    origin: tuple[float, float],
    lamps: np.ndarray,
    windows: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gh, gw = grid.shape
    xs = origin[0] + (np.arange(gw) + 0.5) * GRID_RES
    ys = origin[1] + (np.arange(gh) + 0.5) * GRID_RES
    X, Y = np.meshgrid(xs, ys)
    day = np.zeros((gh, gw), np.float32)
    lamp = np.zeros((gh, gw), np.float32)
    sun: np.ndarray = np.zeros((gh, gw), np.float32)
    for i, r in enumerate(plan.rooms):
        inside = grid == i
        dists = []
        for side in r.windows:
            dists.append({"N": r.y1 - Y, "S": Y - r.y0, "E": r.x1 - X, "W": X - r.x0}[side])
        if dists:
            d = np.maximum(np.min(dists, axis=0), 0)
            f = 0.7 + 0.5 * np.exp(-d / 2.0)
            day[inside] = f[inside] / float(f[inside].mean())
        else:
            day[inside] = 0.75  # no windows: daylight only from the rooms around
        mine = [p for p in lamps if r.contains(*p)]
        acc = np.full((gh, gw), 0.12, np.float32)
        for px, py in mine:
            acc += np.exp(-((X - px) ** 2 + (Y - py) ** 2) / (2 * 1.3**2)).astype(np.float32)
        lamp[inside] = acc[inside] / max(float(acc[inside].mean()), 1e-6)
    # direct sun through south- and east-facing windows: floor patches set back from the wall
    for x0, y0, x1, y1 in windows:
        room = plan.rooms[int(grid[_cell(origin, (x0 + x1) / 2, (y0 + y1) / 2, grid.shape)])]
        inward = {"S": (0.0, 1.0), "E": (-1.0, 0.0)}
        wall = _wall_side(room, x0, y0, x1, y1)
        if wall not in inward:
            continue
        nx, ny = inward[wall]
        shift = np.array([0.6 * ny, -0.6 * nx])  # the sun comes from the side a little
        near, far = 1.0, 2.6
        p0, p1 = np.array([x0, y0]), np.array([x1, y1])
        n = np.array([nx, ny])
        quad = np.array([p0 + n * near, p1 + n * near, p1 + n * far + shift, p0 + n * far + shift])
        pix = ((quad - origin) / GRID_RES).astype(np.int32)
        m = np.zeros((gh, gw), np.uint8)
        cv2.fillPoly(m, [pix], 1)
        sun += m.astype(np.float32) * (grid == plan.rooms.index(room))
    sun = cv2.GaussianBlur(sun, (0, 0), 1.5)
    for f in (day, lamp, sun):
        f.setflags(write=False)
    return day, lamp, sun


def _cell(
    origin: tuple[float, float], x: float, y: float, shape: tuple[int, int]
) -> tuple[int, int]:
    i = int(np.clip((y - origin[1]) / GRID_RES, 0, shape[0] - 1))
    j = int(np.clip((x - origin[0]) / GRID_RES, 0, shape[1] - 1))
    return i, j


def _wall_side(room: Room, x0: float, y0: float, x1: float, y1: float) -> str:
    if abs(y0 - y1) < 1e-9:
        return "N" if abs(y0 - room.y1) < abs(y0 - room.y0) else "S"
    return "E" if abs(x0 - room.x1) < abs(x0 - room.x0) else "W"


def _lamp_positions(plan: FloorPlan, styles: dict[str, RoomStyle]) -> np.ndarray:
    """World positions of the lit panels that the tiled ceiling textures show in each room."""
    centres = {
        "panels": ((1.5 + 0.5) / 4 * FLAT_PERIOD, (0.5 + 1.0) / 4 * FLAT_PERIOD),
        "plaster": (FLAT_PERIOD / 2, FLAT_PERIOD / 2),
        "concrete": (FLAT_PERIOD / 2, FLAT_PERIOD / 2),
    }
    out = []
    for r in plan.rooms:
        cx, cy = centres[styles[r.kind].ceiling]
        for i in range(int(np.floor(r.x0 / FLAT_PERIOD)) - 1, int(np.ceil(r.x1 / FLAT_PERIOD)) + 1):
            for j in range(
                int(np.floor(r.y0 / FLAT_PERIOD)) - 1, int(np.ceil(r.y1 / FLAT_PERIOD)) + 1
            ):
                x, y = i * FLAT_PERIOD + cx, j * FLAT_PERIOD + cy
                if r.contains(x, y):
                    out.append((x, y))
    return np.array(out, float).reshape(-1, 2)


# ---------------------------------------------------------------------------------------------


BUILDINGS = ("freiburg", "random")


@functools.lru_cache(maxsize=2)
def build_world(seed: int = 0, building: str = "freiburg") -> World:
    """A building dressed with textures drawn from ``seed``.

    ``building="freiburg"`` (default) is the embedded floor plan, whose textures ``seed``
    draws; ``"random"`` is the procedural building of world seed ``seed``
    (:func:`topomap.sim.buildings.random_plan`: ``seed`` draws its plan, its room styles and
    its textures). Cached (the result is immutable): building takes a few seconds and every
    renderer and test of the same seed shares it.

    Examples
    --------
    >>> w = build_world(0)
    >>> w.labels
    ('CR', 'ST', 'TL', '1PO', '2PO', 'KT', 'PA')
    >>> w.place_at(15.0, -2.0)
    'PA'
    >>> build_world(7, "random").plan.name
    'random'
    """
    if building == "freiburg":
        return dress_plan(freiburg_plan(), seed)
    if building == "random":
        from topomap.sim.buildings import building_styles, random_plan

        return dress_plan(random_plan(seed), seed, building_styles(seed))
    raise ValueError(f"building must be one of {BUILDINGS}, got {building!r}")


def dress_plan(plan: FloorPlan, seed: int = 0, styles: dict[str, RoomStyle] | None = None) -> World:
    """Dress ``plan`` with textures drawn from ``seed``; ``styles`` maps room kinds to their
    dress (default :data:`STYLES`)."""
    styles = STYLES if styles is None else styles
    rng = np.random.default_rng([seed, 0x5107])
    shared = Shared(
        tile=tx.TileStyle(
            19, (236, 238, 236), (70, 110, 170), (180, 180, 176), int(rng.integers(1 << 30))
        ),
        brick=tx.BrickStyle((160, 82, 60), (190, 185, 175), int(rng.integers(1 << 30))),
        poster_seed=int(rng.integers(1 << 30)),
        shelf_seed=int(rng.integers(1 << 30)),
    )
    ceiling = plan.ceiling_height
    segments = plan.segments()
    rooms = {r.label: r for r in plan.rooms}
    tiles_rgb, tiles_cls, windows = [], [], []
    for seg in segments:
        room = rooms[seg.room]
        style = styles[room.kind]
        if seg.kind == "wall":
            rgb, cls, wins = _wall_texture(rng, seg, room, style, shared, ceiling)
            (ax, ay), (bx, by) = seg.a, seg.b
            ux, uy = (bx - ax) / seg.length, (by - ay) / seg.length
            windows += [(ax + ux * a, ay + uy * a, ax + ux * b, ay + uy * b) for a, b in wins]
        elif seg.kind == "box":
            rgb, cls = _box_texture(rng, seg, room, shared, ceiling)
        elif seg.kind == "jamb":
            rgb, cls = _jamb_texture(rng, seg, style, ceiling)
        else:
            rgb, cls = _lintel_texture(rng, seg, room, style, shared, ceiling)
        tiles_rgb.append(rgb)
        tiles_cls.append(cls)
    widths = np.array([t.shape[1] for t in tiles_rgb], np.int64)
    u0 = np.concatenate([[0], np.cumsum(widths)[:-1]])
    level0 = _pack(np.concatenate(tiles_rgb, axis=1), np.concatenate(tiles_cls, axis=1))
    pyr = _pyramid(level0, MIP_LEVELS)
    offsets = np.concatenate([[0], np.cumsum([p.size for p in pyr])[:-1]])
    atlas = np.concatenate([p.ravel() for p in pyr])
    levels = tuple((int(o), p.shape[1], p.shape[0]) for o, p in zip(offsets, pyr, strict=True))

    # floor and ceiling textures: index = position in FLOOR_KINDS + CEILING_KINDS
    flats = [tx.floor_texture(k, rng, FLAT_TEXELS) for k in FLOOR_KINDS]
    flats += [tx.ceiling_texture(k, rng, FLAT_TEXELS) for k in CEILING_KINDS]
    fpyr = [_pyramid(_pack(*f), MIP_LEVELS) for f in flats]
    flat_blocks = [np.concatenate([p[lvl].ravel() for p in fpyr]) for lvl in range(MIP_LEVELS)]
    flat_offsets = tuple(
        int(o) for o in np.concatenate([[0], np.cumsum([b.size for b in flat_blocks])[:-1]])
    )
    flat_atlas = np.concatenate(flat_blocks)

    grid, origin = _rasterize_rooms(plan)
    floor_tex = np.array([FLOOR_KINDS.index(styles[r.kind].floor) for r in plan.rooms], np.int64)
    ceil_tex = np.array(
        [len(FLOOR_KINDS) + CEILING_KINDS.index(styles[r.kind].ceiling) for r in plan.rooms],
        np.int64,
    )
    lamps = _lamp_positions(plan, styles)
    win = np.array(windows, float).reshape(-1, 4)
    day, lamp, sun = _light_fields(plan, grid, origin, lamps, win)

    seg_a = np.array([s.a for s in segments], float)
    seg_b = np.array([s.b for s in segments], float)
    e = seg_b - seg_a
    normal = np.stack([e[:, 1], -e[:, 0]], 1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    seg_z = np.array([(s.z0, s.z1) for s in segments], float)
    full = (seg_z[:, 0] <= 0) & (seg_z[:, 1] >= ceiling - 1e-9)
    arrays = [
        seg_a,
        seg_b,
        seg_z,
        full,
        u0,
        widths,
        normal,
        atlas,
        flat_atlas,
        grid,
        floor_tex,
        ceil_tex,
        lamps,
        win,
    ]
    for a in arrays:
        a.setflags(write=False)
    return World(
        plan=plan,
        seed=seed,
        segments=segments,
        seg_a=seg_a,
        seg_b=seg_b,
        seg_z=seg_z,
        seg_full=full,
        seg_u0=u0,
        seg_width=widths,
        seg_normal=normal,
        atlas=atlas,
        atlas_levels=levels,
        flat_atlas=flat_atlas,
        flat_levels=flat_offsets,
        room_grid=grid,
        floor_tex=floor_tex,
        ceil_tex=ceil_tex,
        grid_origin=origin,
        light_day=day,
        light_lamps=lamp,
        light_sun=sun,
        lamps=lamps,
        windows=win,
        styles=dict(styles),
        params={
            "texels_per_m": TEXELS_PER_M,
            "mip_levels": MIP_LEVELS,
            "flat_texels": FLAT_TEXELS,
            "flat_period_m": FLAT_PERIOD,
            "ceiling_height_m": ceiling,
            "wall_thickness_m": plan.wall_thickness,
        },
    )
