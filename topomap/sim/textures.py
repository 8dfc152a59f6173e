"""Procedural textures: wall materials, decor items, furniture fronts, floors and ceilings.

Every texel carries an RGB albedo and a semantic class id. The class byte also holds two
lighting flags (``OUTSIDE``: lit by the outdoor light seen through a window; ``LAMP``: a light
source) that the renderer strips before writing masks.

Textures are built from things that give local features real, stable structure: text (OpenCV's
Hershey fonts), book spines, tiles, bricks, frames and handles, plus noise at several scales so
that no surface is blank. A few items are generated from a shared seed and hung in two rooms
(perceptual aliasing, as in real buildings).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# semantic classes of the masks (ids < 64; the two high bits are lighting flags)
CLASSES: dict[int, str] = {
    0: "unlabelled",
    1: "wall",
    2: "floor",
    3: "ceiling",
    4: "door",
    5: "window",
    6: "poster",
    7: "furniture",
    8: "lamp",
}
WALL, FLOOR, CEILING, DOOR, WINDOW, POSTER, FURNITURE, LAMP = range(1, 9)
OUTSIDE = 0x80  # texel shows the outdoors (window glass): lit by the condition's outdoor light
EMITS = 0x40  # texel is a light source (lamp): lit by the condition's lamp radiance
CLASS_BITS = 0x3F

Item = tuple[np.ndarray, np.ndarray]  # (h, w, 3) uint8 RGB and (h, w) uint8 class
_FONTS = (
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
)
_LETTERS = np.array(list("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789"))


# ---------------------------------------------------------------------------------------------
# basic helpers


def fbm(rng: np.random.Generator, h: int, w: int, scales: tuple[int, ...]) -> np.ndarray:
    """Multi-scale value noise, (h, w) float32 with about unit standard deviation.

    Each octave is white noise on a grid ``scale`` texels apart, upsampled bicubically; octave
    amplitudes fall with the scale so that fine grain and large blotches both show.

    Examples
    --------
    >>> n = fbm(np.random.default_rng(0), 32, 48, (2, 8))
    >>> n.shape, bool(abs(float(n.mean())) < 0.5)
    ((32, 48), True)
    """
    out = np.zeros((h, w), np.float32)
    for s in scales:
        small = rng.standard_normal((h // s + 2, w // s + 2)).astype(np.float32)
        big = cv2.resize(small, ((w // s + 2) * s, (h // s + 2) * s), interpolation=cv2.INTER_CUBIC)
        out += big[:h, :w]
    return out / np.sqrt(len(scales))


def periodic_noise(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """Tileable (n, n) float32 noise of about unit std, features ``scale`` texels across."""
    white = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    r2 = f[:, None] ** 2 + f[None, :] ** 2
    spec = np.fft.fft2(white) * np.exp(-r2 * (np.pi * scale) ** 2 / 2)
    out = np.fft.ifft2(spec).real
    return ((out - out.mean()) / (out.std() + 1e-9)).astype(np.float32)


def _colour(rng: np.random.Generator, base: tuple[int, int, int], jitter: float) -> tuple:
    c = np.clip(np.asarray(base, float) + rng.normal(0, jitter, 3), 0, 255)
    return tuple(int(v) for v in c)


def _bright(rng: np.random.Generator) -> tuple:
    """A saturated colour (poster ink, book cover)."""
    hsv = np.array(
        [[[rng.integers(0, 180), rng.integers(120, 256), rng.integers(90, 240)]]], dtype=np.uint8
    )
    return tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def _add_noise(rgb: np.ndarray, noise: np.ndarray, amp: float) -> np.ndarray:
    return np.clip(rgb.astype(np.float32) + amp * noise[..., None], 0, 255).astype(np.uint8)


def _word(rng: np.random.Generator, lo: int = 2, hi: int = 9) -> str:
    return "".join(rng.choice(_LETTERS, int(rng.integers(lo, hi))))


def _text(
    img: np.ndarray,
    rng: np.random.Generator,
    x: int,
    y: int,
    width: int,
    height: int,
    colour: tuple,
    *,
    words: int = 3,
    thickness: int = 1,
) -> None:
    """Write random words fitting ``width`` x ``height`` texels with baseline at ``y``."""
    font = int(rng.choice(_FONTS))
    text = " ".join(_word(rng) for _ in range(words))
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, thickness)
    scale = min(width / max(tw, 1), height / max(th, 1))
    if scale * th < 3:
        # too small to draw glyphs: draw word-like dashes instead (text seen from afar)
        xx = x
        while xx < x + width - 2:
            ww = int(rng.integers(3, 12))
            cv2.line(img, (xx, y), (min(xx + ww, x + width), y), colour, 1)
            xx += ww + 2
        return
    cv2.putText(img, text, (x, y), font, scale, colour, thickness, cv2.LINE_AA)


def _blit(dst: np.ndarray, src: np.ndarray, x: int, y: int) -> None:
    """Copy ``src`` into ``dst`` with its top-left corner at (x, y), clipped to ``dst``."""
    h, w = src.shape[:2]
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, dst.shape[1]), min(y + h, dst.shape[0])
    if x1 > x0 and y1 > y0:
        dst[y0:y1, x0:x1] = src[y0 - y : y1 - y, x0 - x : x1 - x]


def _item(h: int, w: int, colour: tuple, cls: int) -> Item:
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = colour
    return rgb, np.full((h, w), cls, np.uint8)


# ---------------------------------------------------------------------------------------------
# decor items (all sizes in texels)


def text_sheet(rng: np.random.Generator, w: int, h: int) -> Item:
    """A printed sheet: title, lines of text, maybe a table or a picture."""
    rgb, cls = _item(h, w, _colour(rng, (238, 236, 228), 6), POSTER)
    ink = _colour(rng, (30, 30, 40), 15)
    m = max(2, w // 12)
    y = m + max(4, h // 10)
    _text(rgb, rng, m, y, w - 2 * m, max(4, h // 9), _bright(rng), words=2, thickness=2)
    line = max(3, h // 18)
    y += line * 2
    while y < h - m:
        if rng.random() < 0.15 and y + 4 * line < h - m:
            cv2.rectangle(rgb, (m, y - line), (w - m, y + 3 * line), _bright(rng), -1)
            y += 5 * line
            continue
        _text(rgb, rng, m, y, int((w - 2 * m) * rng.uniform(0.6, 1.0)), line, ink, words=5)
        y += int(line * 1.6)
    return rgb, cls


def poster(rng: np.random.Generator, w: int, h: int) -> Item:
    """A poster: coloured background, a title, a picture of shapes, body text, a border."""
    bg = _bright(rng) if rng.random() < 0.5 else _colour(rng, (235, 232, 222), 10)
    rgb, cls = _item(h, w, bg, POSTER)
    n = fbm(rng, h, w, (2, 9))
    rgb = _add_noise(rgb, n, 5)
    m = max(3, w // 14)
    dark = tuple(int(255 - c) // 2 for c in bg)
    _text(rgb, rng, m, m + h // 8, w - 2 * m, h // 8, dark, words=2, thickness=3)
    # picture block with random shapes
    px0, py0, px1, py1 = m, h // 4, w - m, int(h * rng.uniform(0.55, 0.7))
    cv2.rectangle(rgb, (px0, py0), (px1, py1), _bright(rng), -1)
    for _ in range(int(rng.integers(4, 10))):
        c = _bright(rng)
        kind = rng.integers(0, 3)
        cx, cy = int(rng.integers(px0, px1)), int(rng.integers(py0, py1))
        s = int(rng.integers(max(3, w // 20), max(4, w // 5)))
        if kind == 0:
            cv2.circle(rgb, (cx, cy), s, c, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(rgb, (cx - s, cy - s // 2), (cx + s, cy + s // 2), c, -1)
        else:
            pts = rng.integers([px0, py0], [px1, py1], (3, 2)).astype(np.int32)
            cv2.fillPoly(rgb, [pts], c, cv2.LINE_AA)
    cv2.rectangle(rgb, (px0, py0), (px1, py1), dark, 1)
    rgb[py1 + 1 :, :] = bg
    y, line = py1 + max(6, h // 14), max(3, h // 22)
    while y < h - m:
        _text(rgb, rng, m, y, int((w - 2 * m) * rng.uniform(0.5, 1.0)), line, dark, words=4)
        y += int(line * 1.8)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), dark, max(1, w // 60))
    return rgb, cls


def framed_picture(rng: np.random.Generator, w: int, h: int) -> Item:
    """A framed picture: a landscape-like composition of bands and blobs inside a frame."""
    frame = _colour(rng, (70, 50, 35), 30)
    rgb, cls = _item(h, w, frame, POSTER)
    f = max(3, w // 12)
    inner = np.empty((h - 2 * f, w - 2 * f, 3), np.uint8)
    ih, iw = inner.shape[:2]
    sky = np.array(_colour(rng, (150, 190, 230), 30), float)
    ground = np.array(_bright(rng), float)
    t = np.linspace(0, 1, ih)[:, None, None]
    inner[:] = (sky * (1 - t) + ground * t).astype(np.uint8)
    for _ in range(int(rng.integers(3, 8))):
        cx, cy = int(rng.integers(0, iw)), int(rng.integers(ih // 3, ih))
        cv2.ellipse(
            inner,
            (cx, cy),
            (int(rng.integers(3, iw // 3 + 4)), int(rng.integers(3, ih // 4 + 4))),
            0,
            0,
            360,
            _bright(rng),
            -1,
            cv2.LINE_AA,
        )
    inner = _add_noise(inner, fbm(rng, ih, iw, (2, 6)), 8)
    rgb[f : h - f, f : w - f] = inner
    cv2.rectangle(rgb, (f, f), (w - f, h - f), (230, 230, 225), 1)
    return rgb, cls


def pinboard(rng: np.random.Generator, w: int, h: int) -> Item:
    """A cork board with pinned sheets and notes."""
    rgb, cls = _item(h, w, (170, 125, 80), POSTER)
    rgb = _add_noise(rgb, fbm(rng, h, w, (1, 3)), 18)
    for _ in range(int(rng.integers(4, 9))):
        sw = int(rng.integers(w // 6, w // 3 + 2))
        sh = int(sw * rng.uniform(0.7, 1.5))
        if sw < 6 or sh < 6 or sh >= h - 4:
            continue
        x, y = int(rng.integers(2, max(3, w - sw - 2))), int(rng.integers(2, max(3, h - sh - 2)))
        if rng.random() < 0.4:
            note = _item(sh, sw, _colour(rng, (250, 230, 110), 40), POSTER)[0]
            _text(note, rng, 2, sh // 2, sw - 4, sh // 5, (40, 40, 120), words=2)
        else:
            note = text_sheet(rng, sw, sh)[0]
        _blit(rgb, note, x, y)
        cv2.circle(rgb, (x + sw // 2, y + 3), 2, _bright(rng), -1)
    frame = (120, 90, 60)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), frame, max(2, w // 50))
    return rgb, cls


def whiteboard(rng: np.random.Generator, w: int, h: int) -> Item:
    """A whiteboard with marker writing, boxes and arrows."""
    rgb, cls = _item(h, w, (242, 244, 246), POSTER)
    rgb = _add_noise(rgb, fbm(rng, h, w, (8, 32)), 3)
    inks = [(20, 40, 160), (20, 20, 20), (180, 30, 30), (20, 120, 50)]
    for _ in range(int(rng.integers(5, 11))):
        ink = inks[int(rng.integers(0, 4))]
        x, y = int(rng.integers(5, w - 20)), int(rng.integers(10, h - 5))
        r = rng.random()
        if r < 0.5:
            _text(rgb, rng, x, y, int(rng.integers(20, max(21, w - x - 4))), h // 14, ink, words=3)
        elif r < 0.75:
            x1, y1 = min(w - 3, x + int(rng.integers(10, w // 3 + 12))), max(3, y - h // 6)
            cv2.rectangle(rgb, (x, y1), (x1, y), ink, 2)
        else:
            p1 = (int(rng.integers(5, w - 5)), int(rng.integers(5, h - 5)))
            cv2.arrowedLine(rgb, (x, y), p1, ink, 2, cv2.LINE_AA, tipLength=0.15)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (160, 165, 170), max(2, w // 70))
    cv2.rectangle(rgb, (0, h - max(3, h // 25)), (w - 1, h - 1), (120, 125, 130), -1)
    return rgb, cls


def calendar(rng: np.random.Generator, w: int, h: int) -> Item:
    """A wall calendar: picture on top, a grid of day numbers below."""
    rgb, cls = _item(h, w, (245, 245, 240), POSTER)
    pic = framed_picture(rng, w, h // 2)[0]
    rgb[: h // 2] = pic
    gx0, gy0 = 2, h // 2 + h // 10
    cw, ch = (w - 4) / 7, (h - gy0 - 2) / 5
    red = _bright(rng)
    for i in range(35):
        x, y = int(gx0 + (i % 7) * cw), int(gy0 + (i // 7) * ch)
        cv2.rectangle(rgb, (x, y), (int(x + cw), int(y + ch)), (150, 150, 150), 1)
        col = red if i % 7 == 6 else (30, 30, 30)
        cv2.putText(rgb, str(i % 31 + 1), (x + 1, int(y + ch - 2)), 0, ch / 40, col, 1)
    _text(rgb, rng, 2, gy0 - 2, w - 4, h // 14, red, words=1, thickness=2)
    return rgb, cls


def sign(rng: np.random.Generator, w: int, h: int, colour: tuple | None = None) -> Item:
    """A plate with a symbol and text (room numbers, exits, instructions)."""
    bg = colour or _bright(rng)
    rgb, cls = _item(h, w, bg, POSTER)
    fg = (255, 255, 255) if sum(bg) < 380 else (20, 20, 20)
    s = min(w, h)
    cv2.rectangle(rgb, (2, 2), (w - 3, h - 3), fg, 1)
    if w > 1.5 * h:
        cv2.circle(rgb, (s // 2, h // 2), max(2, s // 3), fg, -1, cv2.LINE_AA)
        _text(rgb, rng, s, int(h * 0.7), w - s - 4, int(h * 0.5), fg, words=1, thickness=2)
    else:
        _text(rgb, rng, 3, int(h * 0.45), w - 6, h // 3, fg, words=1, thickness=2)
        _text(rgb, rng, 3, int(h * 0.85), w - 6, h // 5, fg, words=2)
    return rgb, cls


def extinguisher(rng: np.random.Generator, w: int, h: int) -> Item:
    """A red fire extinguisher with a label, on a wall bracket."""
    rgb, cls = _item(h, w, (0, 0, 0), 0)
    body = np.zeros((h, w), np.uint8)
    cv2.rectangle(body, (w // 5, h // 6), (4 * w // 5, h - 2), 1, -1)
    cv2.ellipse(body, (w // 2, h // 6), (3 * w // 10, w // 5), 0, 180, 360, 1, -1)
    cv2.rectangle(body, (2 * w // 5, 0), (3 * w // 5, h // 6), 1, -1)
    red = _colour(rng, (200, 20, 25), 10)
    rgb[body > 0] = red
    shade = np.linspace(0.7, 1.2, w)[None, :, None]
    rgb = np.clip(rgb * shade, 0, 255).astype(np.uint8)
    lab = text_sheet(rng, 3 * w // 5, h // 3)[0]
    _blit(rgb, lab, w // 5, h // 3)
    cv2.line(rgb, (w // 2, h // 8), (w - 2, h // 2), (20, 20, 20), 2)
    cls[body > 0] = FURNITURE
    return rgb, cls


def radiator(rng: np.random.Generator, w: int, h: int) -> Item:
    """A panel radiator: fins, a valve and a pipe."""
    base = _colour(rng, (232, 230, 222), 6)
    rgb, cls = _item(h, w, base, FURNITURE)
    step = max(4, int(rng.integers(4, 7)))
    for x in range(0, w, step):
        cv2.line(rgb, (x, 2), (x, h - 3), (170, 168, 160), 1)
        cv2.line(rgb, (x + 1, 2), (x + 1, h - 3), (250, 250, 248), 1)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (150, 150, 145), 1)
    cv2.circle(rgb, (w - 6, h - 6), 4, (200, 200, 210), -1)
    cv2.circle(rgb, (w - 6, h - 6), 4, (60, 60, 60), 1)
    return rgb, cls


def door_closed(rng: np.random.Generator, w: int, h: int, leaf: tuple) -> Item:
    """A closed door in its frame: leaf, handle, nameplate with text, kick plate."""
    rgb, cls = _item(h, w, (90, 90, 95), DOOR)
    f = max(4, w // 14)
    lw, lh = w - 2 * f, h - f
    grain = fbm(rng, lh, lw, (1, 4))
    grain2 = cv2.resize(fbm(rng, lh, max(2, lw // 12), (1, 2)), (lw, lh))
    leaf_rgb = _add_noise(_item(lh, lw, _colour(rng, leaf, 8), DOOR)[0], 0.5 * grain + grain2, 10)
    rgb[f:, f : w - f] = leaf_rgb
    # two recessed panels, bevelled (dark upper-left edge, light lower-right edge)
    for t0, t1 in ((0.08, 0.42), (0.6, 0.86)):
        p0, p1 = (f + lw // 7, f + int(lh * t0)), (w - f - lw // 7, f + int(lh * t1))
        cv2.rectangle(rgb, p0, p1, tuple(int(c * 0.6) for c in leaf), 2)
        cv2.line(rgb, (p0[0] + 2, p1[1]), p1, tuple(min(255, int(c * 1.3)) for c in leaf), 2)
        cv2.line(rgb, (p1[0], p0[1] + 2), p1, tuple(min(255, int(c * 1.3)) for c in leaf), 2)
    for y in (int(h * 0.15), int(h * 0.8)):
        cv2.rectangle(rgb, (f, y), (f + 3, y + 12), (60, 60, 60), -1)  # hinges
    hx, hy = f + lw - max(8, lw // 8), int(h * 0.52)
    cv2.rectangle(rgb, (hx - 2, hy - 14), (hx + 4, hy + 14), (150, 150, 155), -1)
    cv2.rectangle(rgb, (hx - 20, hy - 3), (hx + 3, hy + 3), (200, 200, 205), -1)
    cv2.rectangle(rgb, (hx - 20, hy - 3), (hx + 3, hy + 3), (60, 60, 60), 1)
    # nameplate at eye height
    px0, py0 = f + lw // 5, int(h * 0.25)
    pw, ph = 3 * lw // 5, max(14, h // 16)
    plate = sign(rng, pw, ph, _colour(rng, (230, 230, 230), 8))[0]
    _blit(rgb, plate, px0, py0)
    cv2.rectangle(rgb, (f + 2, h - h // 9), (w - f - 3, h - 3), (170, 170, 175), -1)
    return rgb, cls


def window(rng: np.random.Generator, w: int, h: int, outside: np.ndarray) -> Item:
    """A window: frame, mullions and glass showing ``outside`` (an RGB crop of the view)."""
    frame = _colour(rng, (235, 235, 232), 5)
    rgb, cls = _item(h, w, frame, WINDOW)
    f = max(4, w // 25)
    glass = outside[: h - 2 * f, : w - 2 * f]
    rgb[f : h - f, f : w - f] = glass
    cls[f : h - f, f : w - f] = WINDOW | OUTSIDE
    nx = int(rng.integers(1, 3))
    for k in range(1, nx + 1):
        x = int(k * w / (nx + 1))
        rgb[:, x - f // 2 : x + f // 2 + 1] = frame
        cls[:, x - f // 2 : x + f // 2 + 1] = WINDOW
    y = int(h * rng.uniform(0.25, 0.35))
    rgb[y - f // 2 : y + f // 2 + 1] = frame
    cls[y - f // 2 : y + f // 2 + 1] = WINDOW
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (150, 150, 150), 1)
    return rgb, cls


def outdoor_view(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """What one window shows: sky, a facade across the yard (its own colour, window grid and
    storeys), trees; each window gets its own view so windows do not alias across rooms."""
    t = np.linspace(0, 1, h)[:, None, None]
    sky = (
        np.array(_colour(rng, (165, 198, 235), 12), float) * (1 - t)
        + np.array([215, 225, 235], float) * t
    )
    img = np.repeat(sky, w, axis=1).astype(np.uint8)
    y0 = int(h * rng.uniform(0.1, 0.45))
    cv2.rectangle(img, (0, y0), (w, h), _colour(rng, (175, 160, 140), 35), -1)
    px, py = int(rng.integers(28, 50)), int(rng.integers(34, 52))
    ww, wh = int(px * rng.uniform(0.4, 0.7)), int(py * rng.uniform(0.45, 0.7))
    glass = _colour(rng, (80, 95, 110), 20)
    for x in range(int(rng.integers(0, px)), w, px):
        for y in range(y0 + 8, h - 8, py):
            cv2.rectangle(img, (x, y), (x + ww, y + wh), glass, -1)
            cv2.line(img, (x + ww // 2, y), (x + ww // 2, y + wh), (220, 220, 220), 2)
    for _ in range(int(rng.integers(0, w // 20 + 1))):
        cx, cy = int(rng.integers(0, w)), int(rng.integers(int(h * 0.4), h))
        r = int(rng.integers(10, 40))
        cv2.circle(img, (cx, cy), r, _colour(rng, (60, 110, 50), 20), -1, cv2.LINE_AA)
    return _add_noise(img, fbm(rng, h, w, (1, 3, 9)), 12)


def bookshelf(rng: np.random.Generator, w: int, h: int) -> Item:
    """Shelf boards with books (spines with bands and titles) and binders."""
    wood = _colour(rng, (150, 110, 70), 25)
    rgb, cls = _item(h, w, wood, FURNITURE)
    rgb = _add_noise(rgb, fbm(rng, h, w, (1, 5)), 10)
    b = max(4, w // 40)
    shelf_h = int(rng.integers(40, 50))
    y = h - b
    while y - shelf_h > b:
        top = y - shelf_h
        cv2.rectangle(rgb, (b, top), (w - b, y), (60, 45, 30), -1)
        x = b + 1
        while x < w - b - 3:
            bw = int(rng.integers(3, 9))
            if rng.random() < 0.12:
                x += int(rng.integers(5, 20))  # a gap
                continue
            bh = int(shelf_h * rng.uniform(0.65, 0.97))
            x1 = min(x + bw, w - b - 1)
            c = _bright(rng) if rng.random() < 0.7 else _colour(rng, (200, 190, 170), 30)
            cv2.rectangle(rgb, (x, y - bh), (x1, y - 1), c, -1)
            if bw >= 5 and rng.random() < 0.7:
                band = _colour(rng, (230, 210, 120), 40)
                yb = y - int(bh * rng.uniform(0.2, 0.8))
                cv2.rectangle(rgb, (x + 1, yb - 2), (x1 - 1, yb + 2), band, -1)
            cv2.line(rgb, (x1, y - bh), (x1, y - 1), (30, 25, 20), 1)
            x = x1 + 1
        rgb[y : y + b] = wood
        y = top - b
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (80, 60, 40), b)
    return rgb, cls


def cabinet(rng: np.random.Generator, w: int, h: int, colour: tuple = (200, 200, 195)) -> Item:
    """A cabinet front: doors and drawers with handles and a label."""
    rgb, cls = _item(h, w, _colour(rng, colour, 12), FURNITURE)
    rgb = _add_noise(rgb, fbm(rng, h, w, (2, 16)), 5)
    cols = max(1, round(w / 55))
    rows = int(rng.integers(1, 4))
    for i in range(cols):
        for j in range(rows):
            x0, x1 = int(i * w / cols) + 2, int((i + 1) * w / cols) - 2
            y0, y1 = int(j * h / rows) + 2, int((j + 1) * h / rows) - 2
            cv2.rectangle(rgb, (x0, y0), (x1, y1), (90, 90, 90), 1)
            hx = (x0 + x1) // 2
            cv2.rectangle(rgb, (hx - 8, y0 + 6), (hx + 8, y0 + 9), (60, 60, 65), -1)
            if rng.random() < 0.5 and x1 - x0 > 20:
                lab = sign(rng, (x1 - x0) // 2, 10, (240, 240, 235))[0]
                _blit(rgb, lab, hx - lab.shape[1] // 2, y0 + 14)
    return rgb, cls


def lockers(rng: np.random.Generator, w: int, h: int) -> Item:
    """Metal lockers: narrow doors with vents, numbers and locks."""
    rgb, cls = _item(h, w, _colour(rng, (120, 140, 165), 20), FURNITURE)
    n = max(1, w // 38)
    for i in range(n):
        x0, x1 = int(i * w / n) + 1, int((i + 1) * w / n) - 1
        cv2.rectangle(rgb, (x0, 2), (x1, h - 3), (60, 70, 85), 1)
        for y in range(10, 40, 5):
            cv2.line(rgb, (x0 + 6, y), (x1 - 6, y), (50, 60, 70), 2)
        cv2.putText(
            rgb, str(i + int(rng.integers(1, 60))), (x0 + 5, 60), 0, 0.5, (240, 240, 240), 1
        )
        cv2.circle(rgb, (x1 - 8, h // 2), 3, (200, 200, 200), -1)
    return rgb, cls


def fridge(rng: np.random.Generator, w: int, h: int) -> Item:
    """A fridge front with two doors, handles, magnets and notes."""
    rgb, cls = _item(h, w, (236, 238, 240), FURNITURE)
    rgb = _add_noise(rgb, fbm(rng, h, w, (4, 24)), 3)
    ys = int(h * 0.38)
    cv2.line(rgb, (2, ys), (w - 3, ys), (150, 150, 150), 2)
    cv2.rectangle(rgb, (w - 14, ys - 60), (w - 9, ys - 8), (170, 170, 175), -1)
    cv2.rectangle(rgb, (w - 14, ys + 8), (w - 9, ys + 70), (170, 170, 175), -1)
    for _ in range(int(rng.integers(4, 8))):
        sw, sh = int(rng.integers(14, 30)), int(rng.integers(14, 36))
        x, y = int(rng.integers(4, w - sw - 16)), int(rng.integers(ys + 10, h - sh - 10))
        _blit(rgb, text_sheet(rng, sw, sh)[0], x, y)
        cv2.circle(rgb, (x + sw // 2, y + 2), 3, _bright(rng), -1)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (120, 120, 125), 2)
    return rgb, cls


def copier(rng: np.random.Generator, w: int, h: int) -> Item:
    """A copier: grey body, control panel with a display and keys, paper trays."""
    rgb, cls = _item(h, w, (205, 205, 200), FURNITURE)
    rgb = _add_noise(rgb, fbm(rng, h, w, (2, 12)), 5)
    ph = h // 5
    cv2.rectangle(rgb, (w // 2, 4), (w - 6, ph), (60, 65, 70), -1)
    cv2.rectangle(rgb, (w // 2 + 4, 8), (w // 2 + 40, ph - 6), (120, 200, 140), -1)
    _text(rgb, rng, w // 2 + 6, ph // 2 + 4, 30, 6, (20, 40, 20), words=2)
    for i in range(3):
        for j in range(4):
            cv2.circle(rgb, (w // 2 + 50 + j * 9, 12 + i * 8), 3, (220, 220, 220), -1)
    for k in range(4):
        y0 = ph + 10 + k * (h - ph - 14) // 4
        y1 = y0 + (h - ph - 14) // 4 - 4
        cv2.rectangle(rgb, (6, y0), (w - 6, y1), (160, 160, 158), 1)
        cv2.rectangle(rgb, (w // 2 - 15, y0 + 4), (w // 2 + 15, y0 + 9), (70, 70, 70), -1)
        lab = sign(rng, 26, 10, (240, 240, 240))[0]
        _blit(rgb, lab, 12, y0 + 12)
    return rgb, cls


def paper_shelf(rng: np.random.Generator, w: int, h: int) -> Item:
    """An open metal shelf with paper reams, boxes and binders."""
    rgb, cls = _item(h, w, (110, 115, 120), FURNITURE)
    y = h - 4
    while y > 45:
        top = y - 42
        cv2.rectangle(rgb, (4, top), (w - 4, y), (50, 52, 55), -1)
        x = 5
        while x < w - 20:
            bw = int(rng.integers(18, 45))
            bh = int(rng.integers(12, 40))
            c = _colour(rng, (235, 235, 230), 10) if rng.random() < 0.6 else _bright(rng)
            x1 = min(x + bw, w - 5)
            cv2.rectangle(rgb, (x, y - bh), (x1, y - 1), c, -1)
            for yy in range(y - bh + 3, y - 1, 4):
                cv2.line(rgb, (x, yy), (x1, yy), tuple(int(v * 0.8) for v in c), 1)
            if bw > 25:
                _blit(rgb, sign(rng, 20, 8, (250, 250, 250))[0], x + 3, y - bh + 2)
            x = x1 + int(rng.integers(1, 5))
        y = top - 4
    return rgb, cls


def cupboard(rng: np.random.Generator, w: int, h: int) -> Item:
    """A tall wooden kitchen cupboard with two doors and knobs, a note taped on."""
    rgb, cls = bookshelf(rng, w, h)
    wood = _colour(rng, (175, 135, 90), 15)
    grain = cv2.resize(fbm(rng, h, max(2, w // 10), (1, 3)), (w, h))
    doors = _add_noise(_item(h, w, wood, FURNITURE)[0], grain, 14)
    rgb[:] = doors
    cv2.line(rgb, (w // 2, 3), (w // 2, h - 3), (90, 60, 40), 2)
    for x in (w // 2 - 8, w // 2 + 8):
        cv2.circle(rgb, (x, h // 2), 4, (60, 50, 40), -1)
    for _ in range(2):
        sw, sh = int(rng.integers(24, 36)), int(rng.integers(30, 44))
        x, y = int(rng.integers(5, w - sw - 5)), int(rng.integers(h // 4, h // 2))
        _blit(rgb, text_sheet(rng, sw, sh)[0], x, y)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (90, 60, 40), 3)
    return rgb, cls


def stairs_side(rng: np.random.Generator, w: int, h: int) -> Item:
    """A flight of stairs seen from the side: steps, stringer, handrail and balusters."""
    rgb, cls = _item(h, w, _colour(rng, (185, 185, 180), 6), FURNITURE)
    rgb = _add_noise(rgb, fbm(rng, h, w, (2, 8, 32)), 10)
    step_w, step_h = 36, 22  # 28 cm x 17 cm at 128 texels/m
    pts = [(0, h - 1)]
    x, y = 0, h - 1
    while x < w and y > 30:
        y -= step_h
        pts.append((x, y))
        x += step_w
        pts.append((x, y))
    pts.append((w - 1, y))
    pts.append((w - 1, h - 1))
    wall = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], *pts[::-1]], np.int32)
    cv2.fillPoly(rgb, [wall], _colour(rng, (205, 200, 190), 5))
    cv2.polylines(rgb, [np.array(pts, np.int32)], False, (70, 70, 75), 3)
    for x in range(10, w, 24):
        ys = h - 1 - step_h * (1 + x // step_w)
        cv2.line(rgb, (x, ys), (x, ys - 110), (90, 90, 95), 2)
    cv2.line(
        rgb,
        (0, h - 110 - step_h),
        (w - 1, h - 110 - step_h - w * step_h // step_w),
        (60, 40, 30),
        5,
    )
    return rgb, cls


def mirror(rng: np.random.Generator, w: int, h: int) -> Item:
    """A mirror: a grey-blue gradient with blurred 'reflections' and a frame."""
    t = np.linspace(0, 1, w)[None, :, None]
    img = (np.array([170, 185, 195]) * (1 - t) + np.array([120, 135, 150]) * t) * np.ones((h, 1, 1))
    img = _add_noise(img.astype(np.uint8), fbm(rng, h, w, (6, 20)), 14)
    for _ in range(3):
        x = int(rng.integers(0, w))
        cv2.line(img, (x, 0), (x + w // 3, h), (215, 220, 225), 3, cv2.LINE_AA)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (90, 90, 95), 3)
    return img, np.full((h, w), FURNITURE, np.uint8)


def dispenser(rng: np.random.Generator, w: int, h: int) -> Item:
    """A towel or soap dispenser / hand dryer box with a logo and a slot."""
    rgb, cls = _item(h, w, _colour(rng, (230, 232, 235), 10), FURNITURE)
    cv2.rectangle(rgb, (w // 5, h - h // 5), (4 * w // 5, h - h // 8), (40, 40, 45), -1)
    cv2.circle(rgb, (w // 2, h // 3), max(3, w // 6), _bright(rng), -1, cv2.LINE_AA)
    _text(rgb, rng, 3, h // 2 + 6, w - 6, h // 8, (60, 60, 70), words=1)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (120, 120, 125), 2)
    return rgb, cls


def switch_plate(rng: np.random.Generator, w: int, h: int) -> Item:
    rgb, cls = _item(h, w, (238, 238, 232), FURNITURE)
    cv2.rectangle(rgb, (0, 0), (w - 1, h - 1), (150, 150, 145), 1)
    if rng.random() < 0.5:
        cv2.rectangle(rgb, (w // 3, h // 4), (2 * w // 3, 3 * h // 4), (200, 200, 195), -1)
    else:
        cv2.circle(rgb, (w // 2, h // 2), w // 4, (120, 120, 120), 1)
        cv2.circle(rgb, (w // 2 - w // 8, h // 2), 1, (20, 20, 20), -1)
        cv2.circle(rgb, (w // 2 + w // 8, h // 2), 1, (20, 20, 20), -1)
    return rgb, cls


def boxes(rng: np.random.Generator, w: int, h: int) -> Item:
    """Stacked cardboard boxes with tape, printed labels and handles."""
    rgb, cls = _item(h, w, (0, 0, 0), 0)
    x = 0
    while x < w - 10:
        bw = min(w - x, int(rng.integers(w // 3 + 5, w + 1)))
        y = h
        while y > 12:
            bh = min(y, int(rng.integers(h // 3, h // 2 + 2)))
            c = _colour(rng, (175, 135, 90), 18)
            cv2.rectangle(rgb, (x, y - bh), (x + bw - 2, y - 1), c, -1)
            cv2.rectangle(rgb, (x, y - bh), (x + bw - 2, y - 1), (110, 80, 50), 1)
            cv2.line(rgb, (x, y - bh // 2), (x + bw - 2, y - bh // 2), (200, 170, 120), 3)
            if bw > 30 and bh > 24:
                _blit(rgb, sign(rng, 24, 12, (245, 245, 240))[0], x + 4, y - bh + 4)
            cls[y - bh : y, x : x + bw - 1] = FURNITURE
            y -= bh
            if rng.random() < 0.4:
                break
        x += bw + int(rng.integers(2, 10))
    return rgb, cls


def waste_bin(rng: np.random.Generator, w: int, h: int) -> Item:
    """A tapered bin with a coloured lid and a recycling label."""
    rgb, cls = _item(h, w, (0, 0, 0), 0)
    body = np.array(
        [[0, h // 8], [w - 1, h // 8], [w - 1 - w // 8, h - 1], [w // 8, h - 1]], np.int32
    )
    col = _bright(rng)
    cv2.fillPoly(rgb, [body], col)
    cv2.fillPoly(cls, [body], FURNITURE)
    rgb[: h // 8] = tuple(int(v * 0.6) for v in col)
    cls[: h // 8] = FURNITURE
    cv2.circle(rgb, (w // 2, h // 2), max(3, w // 5), (250, 250, 250), 2, cv2.LINE_AA)
    _text(rgb, rng, w // 6, int(h * 0.8), 2 * w // 3, h // 10, (250, 250, 250), words=1)
    return rgb, cls


def plant(rng: np.random.Generator, w: int, h: int) -> Item:
    """A potted plant: a pot with a rim and a crown of leaves."""
    rgb, cls = _item(h, w, (0, 0, 0), 0)
    ph = h // 3
    pot = np.array(
        [[w // 4, h - ph], [3 * w // 4, h - ph], [2 * w // 3, h - 1], [w // 3, h - 1]], np.int32
    )
    cv2.fillPoly(rgb, [pot], _colour(rng, (170, 80, 50), 20))
    cv2.fillPoly(cls, [pot], FURNITURE)
    cv2.rectangle(rgb, (w // 4 - 2, h - ph - 4), (3 * w // 4 + 2, h - ph + 2), (120, 60, 40), -1)
    cls[h - ph - 4 : h - ph + 2, w // 4 - 2 : 3 * w // 4 + 2] = FURNITURE
    for _ in range(int(rng.integers(12, 25))):
        a = rng.uniform(-np.pi * 0.95, -np.pi * 0.05)
        length = rng.uniform(0.3, 1.0) * (h - ph)
        cx, cy = w // 2, h - ph - 4
        tip = (int(cx + np.cos(a) * length * w / h * 1.3), int(cy + np.sin(a) * length))
        c = _colour(rng, (60, 130, 50), 25)
        leaf = (
            ((cx + tip[0]) // 2, (cy + tip[1]) // 2),
            (int(length / 2), max(2, w // 14)),
            float(np.degrees(a)),
            0,
            360,
        )
        cv2.ellipse(rgb, *leaf, c, -1, cv2.LINE_AA)
        cv2.ellipse(cls, *leaf, FURNITURE, -1)
    return rgb, cls


def chair(rng: np.random.Generator, w: int, h: int) -> Item:
    """An office chair against the wall: backrest, seat, gas lift and star base."""
    rgb, cls = _item(h, w, (0, 0, 0), 0)
    col = _colour(rng, (50, 55, 70), 25) if rng.random() < 0.6 else _bright(rng)
    dark = (30, 30, 32)
    seat_y = int(h * 0.55)
    parts = [
        ((w // 6, int(h * 0.05)), (5 * w // 6, int(h * 0.45)), col),
        ((w // 10, seat_y - 4), (9 * w // 10, seat_y + 8), col),
        ((w // 2 - 3, seat_y + 8), (w // 2 + 3, int(h * 0.85)), dark),
        ((w // 10, int(h * 0.85)), (9 * w // 10, int(h * 0.85) + 5), dark),
    ]
    for p0, p1, c in parts:
        cv2.rectangle(rgb, p0, p1, c, -1)
        cv2.rectangle(cls, p0, p1, FURNITURE, -1)
    for x in (w // 10, w // 2, 9 * w // 10):
        cv2.circle(rgb, (x, h - 5), 4, dark, -1)
        cv2.circle(cls, (x, h - 5), 4, FURNITURE, -1)
    cv2.rectangle(
        rgb,
        (w // 6 + 4, int(h * 0.08)),
        (5 * w // 6 - 4, int(h * 0.42)),
        tuple(int(v * 0.8) for v in col),
        2,
    )
    return rgb, cls


def sideboard(rng: np.random.Generator, w: int, h: int) -> Item:
    """A low cabinet drawn on the wall (its top is below the camera), with things on it."""
    rgb, cls = cabinet(rng, w, h, _colour(rng, (190, 170, 140), 30))
    cv2.rectangle(rgb, (0, 0), (w - 1, 5), (90, 70, 50), -1)
    return rgb, cls


def kitchen_run(rng: np.random.Generator, w: int, h: int, tile: np.ndarray, tpm: int) -> Item:
    """A kitchen counter drawn on the wall (its top is below the camera's line of sight):
    lower units, worktop with a sink and kettle, tiled splashback, wall units."""
    rgb, cls = _item(h, w, (0, 0, 0), FURNITURE)

    def z(v: float) -> int:
        return int(h - v * tpm)

    lower = cabinet(rng, w, z(0.1) - z(0.88), (235, 225, 200))[0]
    rgb[z(0.88) : z(0.1)] = lower
    rgb[z(0.1) :] = (60, 55, 50)
    rgb[z(0.92) : z(0.88)] = _colour(rng, (90, 80, 70), 10)
    ts = tile[z(1.5) : z(0.92)]
    rgb[z(1.5) : z(0.92)] = ts[:, :w] if ts.shape[1] >= w else np.resize(ts, (ts.shape[0], w, 3))
    uppers = cabinet(rng, w, z(1.5) - z(2.25), (235, 225, 200))[0]
    rgb[z(2.25) : z(1.5)] = uppers
    rgb[z(2.25) - 4 : z(2.25)] = (70, 65, 60)
    cls[: z(2.25) - 4] = 0
    # a kettle and a coffee machine on the worktop
    x = int(rng.integers(20, max(21, w // 3)))
    cv2.rectangle(rgb, (x, z(1.25)), (x + 40, z(0.92)), (40, 40, 45), -1)
    cv2.rectangle(rgb, (x + 8, z(1.15)), (x + 32, z(1.05)), (150, 60, 40), -1)
    cv2.putText(rgb, _word(rng, 4, 7), (x + 3, z(1.2)), 0, 0.3, (220, 220, 220), 1)
    x2 = x + int(rng.integers(80, 140))
    if x2 + 30 < w:
        cv2.ellipse(rgb, (x2 + 15, z(1.0)), (15, 10), 0, 180, 360, (190, 190, 195), -1)
        cv2.rectangle(rgb, (x2, z(1.0)), (x2 + 30, z(0.92)), (190, 190, 195), -1)
    return rgb, cls


# ---------------------------------------------------------------------------------------------
# wall materials (full wall height, h x w texels)


def plaster(rng: np.random.Generator, w: int, h: int, colour: tuple) -> np.ndarray:
    """Painted plaster: grain, blotches and a few scuffs (noise at four scales)."""
    n = fbm(rng, h, w, (1, 4, 16, 64))
    img = _add_noise(_item(h, w, colour, WALL)[0], n, 9)
    for _ in range(w * h // 2500):  # nail holes, specks and scratches
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        c = tuple(int(v * rng.uniform(0.5, 0.8)) for v in colour)
        if rng.random() < 0.7:
            cv2.circle(img, (x, y), int(rng.integers(1, 3)), c, -1)
        else:
            cv2.line(
                img, (x, y), (x + int(rng.integers(-9, 10)), y + int(rng.integers(-4, 5))), c, 1
            )
    for _ in range(max(1, w // 200)):
        x, y = int(rng.integers(0, w)), int(rng.integers(h // 2, h))
        cv2.ellipse(
            img,
            (x, y),
            (int(rng.integers(4, 25)), int(rng.integers(2, 6))),
            float(rng.uniform(0, 180)),
            0,
            360,
            tuple(int(c * 0.85) for c in colour),
            -1,
            cv2.LINE_AA,
        )
    return img


def wallpaper(
    rng: np.random.Generator, w: int, h: int, c1: tuple, c2: tuple, pattern: str = "stripes"
) -> np.ndarray:
    """Wallpaper with a fixed repeated motif: every instance is identical, so the pattern is a
    room-wide signature that local features pick up from any wall of the room.

    ``stripes``: vertical stripes with small diamonds; ``lattice``: a diagonal trellis with
    squares at the crossings.
    """
    img = _item(h, w, c1, WALL)[0]
    if pattern == "stripes":
        p = 20
        for x in range(0, w, p):
            cv2.rectangle(img, (x, 0), (x + 6, h), c2, -1)
        for k, y in enumerate(range(12, h, 24)):
            for x in range(13 + (k % 2) * 0, w, p * 2 if k % 2 else p):
                cv2.fillPoly(
                    img, [np.array([[x, y - 5], [x + 4, y], [x, y + 5], [x - 4, y]], np.int32)], c2
                )
    elif pattern == "lattice":
        p = 24
        for x0 in range(-h, w + h, p):
            cv2.line(img, (x0, 0), (x0 + h, h), c2, 2)
            cv2.line(img, (x0 + h, 0), (x0, h), c2, 2)
        for y in range(0, h + p, p // 2):
            off = 0 if (y // (p // 2)) % 2 == 0 else p // 2
            for x in range(off, w + p, p):
                cv2.rectangle(img, (x - 3, y - 3), (x + 3, y + 3), c2, -1)
    else:
        raise ValueError(f"unknown wallpaper pattern {pattern!r}")
    return _add_noise(img, fbm(rng, h, w, (1, 8, 48)), 6)


def panelling(rng: np.random.Generator, w: int, h: int, colour: tuple) -> np.ndarray:
    """Vertical tongue-and-groove boards 12 cm wide, with knots."""
    grain = cv2.resize(fbm(rng, h, max(2, w // 6), (1, 3)), (w, h))
    img = _add_noise(_item(h, w, colour, WALL)[0], grain, 14)
    for x in range(0, w, 15):
        cv2.line(img, (x, 0), (x, h), tuple(int(c * 0.55) for c in colour), 2)
    for _ in range(w * h // 3000):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.ellipse(img, (x, y), (2, 4), 0, 0, 360, tuple(int(c * 0.5) for c in colour), -1)
    return img


def acoustic(rng: np.random.Generator, w: int, h: int, colour: tuple) -> np.ndarray:
    """Perforated acoustic wall panels: 60 cm squares with joints and a 6 cm hole grid."""
    img = _add_noise(_item(h, w, colour, WALL)[0], fbm(rng, h, w, (2, 20)), 5)
    dark = tuple(int(c * 0.45) for c in colour)
    for y in range(h % 77, h, 77):
        cv2.line(img, (0, y), (w, y), dark, 2)
    for x in range(0, w, 77):
        cv2.line(img, (x, 0), (x, h), dark, 2)
    for y in range(h % 77 + 6, h, 8):
        if (y - h % 77) % 77 < 5 or (y - h % 77) % 77 > 72:
            continue
        for x in range(6, w, 8):
            if 5 <= x % 77 <= 72:
                img[y : y + 2, x : x + 2] = dark
    return img


def stencil_border(w: int, h: int, colour: tuple, ink: tuple) -> np.ndarray:
    """A painted frieze: a repeated motif of a circle between two bars."""
    img = _item(h, w, colour, WALL)[0]
    cv2.rectangle(img, (0, 0), (w, 2), ink, -1)
    cv2.rectangle(img, (0, h - 3), (w, h), ink, -1)
    for x in range(10, w, 20):
        cv2.circle(img, (x, h // 2), h // 4, ink, 2, cv2.LINE_AA)
        cv2.line(img, (x + 7, h // 2), (x + 13, h // 2), ink, 2)
    return img


@dataclass(frozen=True)
class BrickStyle:
    """Parameters of a brick wall; one style can be shared by two rooms (aliasing)."""

    colour: tuple[int, int, int]
    mortar: tuple[int, int, int]
    seed: int


def brick(rng: np.random.Generator, w: int, h: int, style: BrickStyle) -> np.ndarray:
    """Bricks 24 x 7 cm with 1 cm mortar, per-brick colour variation, chipped edges."""
    img = _item(h, w, style.mortar, WALL)[0]
    bw, bh = 31, 10
    for row, y in enumerate(range(h - bh, -bh, -bh)):
        off = (bw // 2) * (row % 2)
        for x in range(-off, w, bw):
            c = _colour(rng, style.colour, 18)
            cv2.rectangle(img, (x + 1, y + 1), (x + bw - 1, y + bh - 1), c, -1)
    return _add_noise(img, fbm(rng, h, w, (1, 3, 24)), 10)


def concrete(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """Fair-faced concrete: board marks and a grid of formwork tie holes."""
    img = _add_noise(_item(h, w, (168, 166, 160), WALL)[0], fbm(rng, h, w, (1, 6, 40, 120)), 12)
    for y in range(0, h, 64):
        cv2.line(img, (0, y), (w, y), (140, 138, 132), 1)
    for x in range(int(rng.integers(0, 154)), w, 154):  # formwork panel joints every 1.2 m
        cv2.line(img, (x, 0), (x, h), (120, 118, 112), 2)
    for y in range(32, h, 64):
        for x in range(int(rng.integers(20, 60)), w, 96):
            cv2.circle(img, (x, y), 4, (95, 95, 92), -1, cv2.LINE_AA)
            cv2.circle(img, (x, y), 6, (150, 148, 142), 1, cv2.LINE_AA)
    return img


@dataclass(frozen=True)
class TileStyle:
    """Square wall tiles; shared by the kitchen splashback and the toilet (aliasing)."""

    size: int  # texels
    colour: tuple[int, int, int]
    accent: tuple[int, int, int]
    grout: tuple[int, int, int]
    seed: int


def tiles(rng: np.random.Generator, w: int, h: int, style: TileStyle) -> np.ndarray:
    """A tiled wall; the pattern (incl. accent tiles) depends only on ``style.seed``."""
    r = np.random.default_rng(style.seed)
    s = style.size
    ny, nx = h // s + 2, w // s + 2
    accent = r.random((ny, nx)) < 0.08
    img = _item(h, w, style.grout, WALL)[0]
    for j in range(ny):
        for i in range(nx):
            c = style.accent if accent[j, i] else _colour(r, style.colour, 6)
            y1 = h - j * s
            cv2.rectangle(img, (i * s + 1, y1 - s + 1), (i * s + s - 1, y1 - 1), c, -1)
    return _add_noise(img, fbm(rng, h, w, (1, 5)), 4)


# ---------------------------------------------------------------------------------------------
# floors and ceilings: tileable (n x n texels over ``period`` metres)


def floor_texture(kind: str, rng: np.random.Generator, n: int) -> Item:
    """A tileable floor texture: ``linoleum``, ``carpet``, ``checker``, ``terrazzo``, ``mosaic``."""
    cls = np.full((n, n), FLOOR, np.uint8)
    if kind == "linoleum":
        base = np.array([150, 158, 165], float)
        img = (
            base
            + 14 * periodic_noise(rng, n, 6)[..., None]
            + 6 * periodic_noise(rng, n, 1)[..., None]
        )
        img = img.astype(np.float32)
        for _ in range(n * n // 60):
            x, y = rng.integers(0, n - 2, 2)
            img[y : y + 2, x : x + 2] = _bright(rng) if rng.random() < 0.3 else (60, 60, 65)
        img[:, :2] *= 0.7  # sheet seams every period / 2
        img[:, n // 2 : n // 2 + 2] *= 0.7
    elif kind == "carpet":
        base = np.array([75, 85, 110], float)
        img = (
            base
            + 22 * periodic_noise(rng, n, 0.7)[..., None]
            + 10 * periodic_noise(rng, n, 10)[..., None]
        )
        q = n // 4  # 60 cm carpet tiles, alternate pile direction = brightness
        for j in range(4):
            for i in range(4):
                img[j * q : (j + 1) * q, i * q : (i + 1) * q] *= 1.0 + 0.12 * ((i + j) % 2)
                img[j * q, i * q : (i + 1) * q] *= 0.6
                img[j * q : (j + 1) * q, i * q] *= 0.6
                # printed motif: an inner square outline and a dot per tile
                m = q // 4
                img[j * q + m : j * q + m + 2, i * q + m : (i + 1) * q - m] *= 1.6
                img[(j + 1) * q - m - 2 : (j + 1) * q - m, i * q + m : (i + 1) * q - m] *= 1.6
                img[j * q + m : (j + 1) * q - m, i * q + m : i * q + m + 2] *= 1.6
                img[j * q + m : (j + 1) * q - m, (i + 1) * q - m - 2 : (i + 1) * q - m] *= 1.6
                img[
                    j * q + q // 2 - 3 : j * q + q // 2 + 3, i * q + q // 2 - 3 : i * q + q // 2 + 3
                ] *= 0.5
    elif kind == "checker":
        q = n // 8
        img = np.zeros((n, n, 3), np.float32)
        for j in range(8):
            for i in range(8):
                c = (220, 215, 200) if (i + j) % 2 else (110, 60, 50)
                img[j * q : (j + 1) * q, i * q : (i + 1) * q] = _colour(rng, c, 6)
                img[j * q, i * q : (i + 1) * q] = (90, 90, 90)
                img[j * q : (j + 1) * q, i * q] = (90, 90, 90)
        img += 8 * periodic_noise(rng, n, 1.5)[..., None]
    elif kind == "terrazzo":
        img = np.array([190, 185, 175], np.float32) + 8 * periodic_noise(rng, n, 3)[..., None]
        for _ in range(n * n // 90):
            x, y = rng.integers(0, n, 2)
            r = int(rng.integers(1, 4))
            c = _colour(rng, (90, 80, 70), 60)
            img[max(0, y - r) : y + r, max(0, x - r) : x + r] = c
    elif kind == "mosaic":
        k = 24
        img = np.zeros((n, n, 3), np.float32)
        edges = np.round(np.arange(k + 1) * n / k).astype(int)
        for j in range(k):
            for i in range(k):
                c = _colour(rng, (170, 190, 200) if rng.random() < 0.85 else (60, 90, 140), 10)
                img[edges[j] : edges[j + 1], edges[i] : edges[i + 1]] = c
                img[edges[j], edges[i] : edges[i + 1]] = (230, 230, 230)
                img[edges[j] : edges[j + 1], edges[i]] = (230, 230, 230)
    else:
        raise ValueError(f"unknown floor kind {kind!r}")
    return np.clip(img, 0, 255).astype(np.uint8), cls


def ceiling_texture(kind: str, rng: np.random.Generator, n: int) -> Item:
    """A tileable ceiling with one light per period: ``panels``, ``plaster``, ``concrete``."""
    cls = np.full((n, n), CEILING, np.uint8)
    if kind == "panels":
        img = np.array([228, 228, 224], np.float32) + 6 * periodic_noise(rng, n, 1)[..., None]
        for _ in range(n * n // 40):
            x, y = rng.integers(0, n, 2)
            img[y, x] = (170, 170, 165)
        q = n // 4
        for k in range(4):
            img[k * q : k * q + 2, :] = (150, 150, 150)
            img[:, k * q : k * q + 2] = (150, 150, 150)
        lamp = (slice(q + 2, 2 * q), slice(q + 2, 3 * q))
    elif kind == "plaster":
        img = np.array([238, 236, 230], np.float32) + 7 * periodic_noise(rng, n, 4)[..., None]
        lamp = (slice(n // 2 - 14, n // 2 + 14), slice(n // 2 - 14, n // 2 + 14))
    elif kind == "concrete":
        img = np.array([160, 158, 152], np.float32) + 12 * periodic_noise(rng, n, 2)[..., None]
        for y in range(0, n, n // 8):
            img[y : y + 1] *= 0.85
        lamp = (slice(n // 2 - 8, n // 2 + 8), slice(n // 2 - 30, n // 2 + 30))
    else:
        raise ValueError(f"unknown ceiling kind {kind!r}")
    img[lamp] = (255, 250, 235)
    cls[lamp] = LAMP | EMITS
    ys, xs = lamp
    img[ys.start - 2 : ys.stop + 2, xs.start - 2 : xs.start] = (120, 120, 120)
    img[ys.start - 2 : ys.stop + 2, xs.stop : xs.stop + 2] = (120, 120, 120)
    img[ys.start - 2 : ys.start, xs.start - 2 : xs.stop + 2] = (120, 120, 120)
    img[ys.stop : ys.stop + 2, xs.start - 2 : xs.stop + 2] = (120, 120, 120)
    return np.clip(img, 0, 255).astype(np.uint8), cls
