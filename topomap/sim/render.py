"""A vectorised raycaster: RGB, depth and semantic mask of the world from a planar pose.

Per frame, every image column casts one ray through the 2-D plan (a ``columns x segments``
intersection in NumPy); each column keeps the nearest floor-to-ceiling surface and up to
``layers - 1`` nearer partial ones (lintels, furniture). Each pixel then takes the first layer
whose height span covers it, else the floor or ceiling, which are cast perspective-correctly
(the row fixes the distance, the column the direction). Textures are sampled from mip levels
chosen by each pixel's footprint, so far and oblique surfaces do not shimmer between frames.
Illumination and the sensor model come last (see :mod:`topomap.sim.conditions`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import cv2
import numpy as np

from topomap.sim import textures as tx
from topomap.sim.conditions import Condition, get_condition
from topomap.sim.world import FLAT_PERIOD, FLAT_TEXELS, GRID_RES, MIP_LEVELS, World

_FLAT_OFFSET = 20 * FLAT_PERIOD  # shift world coordinates positive, by whole texture periods
_KEY_LIGHT = np.array([-0.35, 0.94])  # daylight travels north from the south windows


@dataclass(frozen=True)
class Camera:
    """A forward-looking pinhole camera on the robot, or a 360° panoramic one.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    hfov_deg : float
        Horizontal field of view (perspective).
    height_m : float
        Height of the optical centre above the floor (below every furniture top).
    max_depth : float
        Depth readings beyond this are 0 (no reading).
    optics_blur : float
        Gaussian sigma (pixels) of the lens; hides texel edges at close range.
    auto_exposure : float
        How far the camera's gain pulls each frame's mean brightness to ``exposure_target``
        (0: fixed gain, 1: full compensation); the gain also scales the sensor noise.
    exposure_target : float
        Mean grey level auto-exposure aims at.
    projection : str
        ``"perspective"`` (pinhole, ``hfov_deg``) or ``"equirect"``: the full sphere,
        equirectangular (column = yaw, 360° over the width, the robot's heading at the
        centre column and yaw increasing to the left; row = elevation, +90° at the top to
        -90° at the bottom; width = 2 x height for square pixels). Depth is the distance along
        each pixel's ray (perspective: along the optical axis).
    """

    width: int = 320
    height: int = 240
    hfov_deg: float = 60.0
    height_m: float = 1.0
    max_depth: float = 30.0
    optics_blur: float = 0.5
    auto_exposure: float = 0.6
    exposure_target: float = 120.0
    projection: str = "perspective"

    def __post_init__(self) -> None:
        if self.projection not in PROJECTIONS:
            raise ValueError(f"projection must be one of {PROJECTIONS}, got {self.projection!r}")

    @property
    def focal(self) -> float:
        """Focal length in pixels (equirect: pixels per radian along the equator)."""
        if self.projection == "equirect":
            return self.width / (2 * np.pi)
        return self.width / 2 / np.tan(np.radians(self.hfov_deg) / 2)

    def as_dict(self) -> dict:
        d = asdict(self)
        if self.projection == "perspective":  # the perspective camera's record stays as it was
            del d["projection"]
        return d


PROJECTIONS = ("perspective", "equirect")


class View(NamedTuple):
    """One rendered frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        Colour image, RGB order.
    depth : (H, W) float32
        Depth along the optical axis in metres; 0 = no reading (beyond ``max_depth``).
    mask : (H, W) uint8
        Semantic class ids (:data:`topomap.sim.textures.CLASSES`).
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


class Renderer:
    """Renders views of a :class:`World`; holds per-resolution tables and a noise bank.

    Parameters
    ----------
    world : World
    camera : Camera
    layers : int
        Surfaces kept per column (nearest full wall plus ``layers - 1`` partial ones).

    Examples
    --------
    >>> from topomap.sim.world import build_world
    >>> r = Renderer(build_world(0), Camera(width=64, height=48))
    >>> v = r.render((9.0, 1.1, 0.0), "cloudy")
    >>> v.rgb.shape, v.depth.dtype.name, int(v.mask.max()) <= 8
    ((48, 64, 3), 'float32', True)
    """

    def __init__(self, world: World, camera: Camera | None = None, *, layers: int = 4) -> None:
        self.world = world
        self.camera = cam = camera or Camera()
        if cam.width < 8 or cam.height < 8:
            raise ValueError(f"image too small: {cam.width} x {cam.height}")
        self.layers = layers
        w, h, f = cam.width, cam.height, cam.focal
        self._equirect = cam.projection == "equirect"
        if self._equirect:
            # a column's yaw from the heading (left of centre: positive), a row's downward
            # tangent; in these units (focal 1) the pinhole code below applies unchanged
            self._yaw = (np.pi - 2 * np.pi * (np.arange(w) + 0.5) / w).astype(np.float64)
            elev = np.pi / 2 - np.pi * (np.arange(h) + 0.5) / h
            self._yr = np.clip(-np.tan(elev), -1e4, 1e4).astype(np.float32)
            self._ray = np.sqrt(1.0 + self._yr.astype(np.float64) ** 2).astype(np.float32)
            f_proj = 1.0
        else:
            self._t = ((np.arange(w) + 0.5 - w / 2) / f).astype(np.float64)
            self._yr = (np.arange(h) + 0.5 - h / 2).astype(np.float32)
            f_proj = f
        # f: pixels per unit of the image plane (mip levels); f_proj: the projection's own
        ceil = world.plan.ceiling_height
        ch = cam.height_m
        # segments
        a, b = world.seg_a, world.seg_b
        e = b - a
        length = np.hypot(e[:, 0], e[:, 1])
        self._ax, self._ay, self._ex, self._ey = a[:, 0], a[:, 1], e[:, 0], e[:, 1]
        self._eu = e / length[:, None]
        self._len_tex = length * world.tpm
        self._full = np.flatnonzero(world.seg_full)
        self._part = np.flatnonzero(~world.seg_full)
        self._lo = ((ch - world.seg_z[:, 1]) * f_proj).astype(np.float32)  # / s -> first row
        self._hi = ((ch - world.seg_z[:, 0]) * f_proj).astype(np.float32)
        self._A0 = np.float32((ceil - ch) * world.tpm)
        self._vmax = np.float32(world.atlas_levels[0][2] - 1)
        self._lvl_off = np.array([o for o, _, _ in world.atlas_levels], np.int64)
        self._lvl_w = np.array([wd for _, wd, _ in world.atlas_levels], np.int64)
        # floor / ceiling rows: distance, texture plane, mip level
        yr = self._yr.astype(np.float64)
        plane_h = np.where(yr > 0, ch, ceil - ch)
        dist = np.minimum(plane_h * f_proj / np.maximum(np.abs(yr), 1e-6), 1e3)
        self._row_dist = dist.astype(np.float32)
        tpm_flat = FLAT_TEXELS / FLAT_PERIOD
        # texels per pixel: a panorama's pixel spans 2 pi / width radians along its ray
        ray_len = dist * np.sqrt(1.0 + yr**2) if self._equirect else dist
        foot = tpm_flat * ray_len / f * np.sqrt(np.maximum(dist / plane_h, 1.0))
        lvl = np.clip(np.floor(np.log2(np.maximum(foot, 1e-6)) + 0.3), 0, MIP_LEVELS - 1).astype(
            np.int64
        )
        n_l = FLAT_TEXELS >> lvl
        self._row_shift = lvl[:, None]
        self._row_n = n_l[:, None]
        self._row_base = np.asarray(world.flat_levels, np.int64)[lvl][:, None]
        self._row_ceiling = (yr < 0)[:, None]
        self._row_light = np.where(yr < 0, 0.8, 1.0).astype(np.float32)[:, None]
        gh, gw = world.room_grid.shape
        self._gw, self._gh = gw, gh
        tex = np.stack([world.floor_tex[world.room_grid], world.ceil_tex[world.room_grid]])
        self._tex_grid = tex.reshape(2, -1).astype(np.int64)
        self._cols = np.arange(w)
        # one bank of sensor noise read at a seeded offset per frame: drawing 230k normals per
        # frame would cost a third of the frame time
        self._noise = (
            np.random.default_rng(0x7E57).standard_normal(2 * h * w * 3).astype(np.float32)
        )
        self._light: dict[Condition, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._flags = np.arange(256) & (tx.OUTSIDE | tx.EMITS)  # lighting flags of a class byte

    # -----------------------------------------------------------------------------------------
    def _condition_tables(
        self, cond: Condition
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if cond not in self._light:
            w = self.world
            field = (
                cond.daylight * w.light_day + cond.lamps * w.light_lamps + cond.sun * w.light_sun
            )
            mult = np.where(self._flags == 0, 1.0, 0.0).astype(np.float32)
            add = np.where(self._flags == tx.OUTSIDE, cond.window, 0.0)
            add = np.where(self._flags == tx.EMITS, cond.lamp_radiance, add).astype(np.float32)
            shade = 1.0 - cond.directional * (w.seg_normal @ _KEY_LIGHT)
            gamma = (255.0 * (np.arange(256) / 255.0) ** cond.gamma).round().astype(np.uint8)
            self._light[cond] = (
                field.astype(np.float32).ravel(),
                np.stack([mult, add]),
                shade.astype(np.float32),
                gamma,
            )
        return self._light[cond]

    def render(
        self,
        pose: tuple[float, float, float] | np.ndarray,
        condition: str | Condition = "cloudy",
        *,
        noise_seed: int | tuple[int, ...] | None = 0,
    ) -> View:
        """Render the view from ``pose`` = (x, y, heading) under ``condition``.

        ``noise_seed`` picks the sensor noise deterministically; None renders without noise.
        """
        cond = get_condition(condition)
        field, emis, shade, gamma = self._condition_tables(cond)
        w = self.world
        cam = self.camera
        W, H, K = cam.width, cam.height, self.layers
        f = cam.focal
        px, py, th = (float(v) for v in pose)
        c, s = np.cos(th), np.sin(th)
        if self._equirect:  # unit rays all round: the ray length is the horizontal range
            dx, dy = np.cos(th + self._yaw), np.sin(th + self._yaw)
            f_proj = 1.0
        else:
            dx = c + self._t * s  # ray directions (forward component 1: ray length = depth)
            dy = s - self._t * c
            f_proj = f

        # ---- ray / segment intersections, (W, S)
        apx, apy = self._ax - px, self._ay - py
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / (dx[:, None] * self._ey - dy[:, None] * self._ex)
            dist = (apx * self._ey - apy * self._ex) * inv
            u = (apx * dy[:, None] - apy * dx[:, None]) * inv
        ok = (dist > 1e-4) & (u >= -1e-6) & (u <= 1 + 1e-6)
        dist = np.where(ok, dist, np.inf)
        cols = self._cols
        jf = np.argmin(dist[:, self._full], axis=1)
        seg_back = self._full[jf]
        s_back = dist[cols, seg_back]
        dp = dist[:, self._part]
        dp = np.where(dp < s_back[:, None], dp, np.inf)
        order = np.argsort(dp, axis=1, kind="stable")[:, : K - 1]
        seg = np.concatenate([self._part[order].T, seg_back[None]], axis=0)  # (K, W)
        K = seg.shape[0]  # fewer layers when the world has few partial surfaces
        sd = np.concatenate([np.take_along_axis(dp, order, 1).T, s_back[None]], axis=0)
        uu = u[cols[None, :], seg]
        live = np.isfinite(sd)
        sd_safe = np.where(live, sd, 1.0)

        # ---- per (layer, column) tables
        inv_s = (1.0 / sd_safe).astype(np.float32)
        lo = np.where(live, self._lo[seg] * inv_s, np.inf)
        hi = np.where(live, self._hi[seg] * inv_s, -np.inf)
        # mip level from the texel footprint; oblique walls compress texels horizontally
        eu = self._eu[seg]
        nrm = w.seg_normal[seg]
        e_r = eu[..., 0] * s - eu[..., 1] * c
        n_r = nrm[..., 0] * s - nrm[..., 1] * c
        e_d = eu[..., 0] * dx + eu[..., 1] * dy
        n_d = nrm[..., 0] * dx + nrm[..., 1] * dy
        slant = np.minimum(np.abs(e_r - n_r * e_d / np.where(np.abs(n_d) < 1e-6, 1e-6, n_d)), 16.0)
        foot = sd_safe * w.tpm / f
        foot = foot * np.sqrt(np.maximum(slant, 1.0))
        lvl = np.clip(np.floor(np.log2(foot) + 0.3), 0, MIP_LEVELS - 1).astype(np.int64)
        ut = np.clip(np.floor(uu * self._len_tex[seg]), 0, np.ceil(self._len_tex[seg]) - 1)
        ut = np.where(live, ut, 0).astype(np.int64) + w.seg_u0[seg]
        base = self._lvl_off[lvl] + (ut >> lvl)
        stride = self._lvl_w[lvl]
        bscale = (sd_safe * w.tpm / f_proj).astype(np.float32)
        hx = px + (sd_safe - 0.03) * dx
        hy = py + (sd_safe - 0.03) * dy
        cell = self._cell(hx, hy)
        wall_light = field[cell] * shade[seg]

        # ---- which layer covers each pixel (first = nearest)
        yr = self._yr[:, None]
        L = np.full((H, W), -1, np.int16)
        for k in range(K - 1, -1, -1):
            L = np.where((yr >= lo[k]) & (yr < hi[k]), np.int16(k), L)
        is_wall = L >= 0
        ti = np.maximum(L, 0).astype(np.int64) * W + cols
        v0 = np.clip(self._A0 + yr * bscale.ravel()[ti], 0, self._vmax).astype(np.int64)
        widx = base.ravel()[ti] + (v0 >> lvl.ravel()[ti]) * stride.ravel()[ti]

        # ---- floor and ceiling
        rd = self._row_dist[:, None]
        X = px + rd * dx.astype(np.float32)
        Y = py + rd * dy.astype(np.float32)
        fcell = self._cell(X, Y)
        tex = np.where(self._row_ceiling, self._tex_grid[1][fcell], self._tex_grid[0][fcell])
        n = FLAT_TEXELS - 1
        fu = (
            ((X + _FLAT_OFFSET) * (FLAT_TEXELS / FLAT_PERIOD)).astype(np.int64) & n
        ) >> self._row_shift
        fv = (
            ((Y + _FLAT_OFFSET) * (FLAT_TEXELS / FLAT_PERIOD)).astype(np.int64) & n
        ) >> self._row_shift
        fidx = self._row_base + (tex * self._row_n + fv) * self._row_n + fu

        texel = np.where(
            is_wall, w.atlas[np.where(is_wall, widx, 0)], w.flat_atlas[np.where(is_wall, 0, fidx)]
        )
        light = np.where(is_wall, wall_light.ravel()[ti], field[fcell] * self._row_light)
        depth = np.where(is_wall, sd_safe.ravel()[ti].astype(np.float32), rd)
        if self._equirect:
            depth = depth * self._ray[:, None]  # the distance along each pixel's ray

        # ---- shading and sensor
        t8 = texel.view(np.uint8).reshape(H, W, 4)
        cls = t8[..., 3]
        light = light * emis[0][cls] + emis[1][cls]
        albedo = t8[..., :3].astype(np.float32)
        grey = float((albedo[::4, ::4].mean(axis=2) * light[::4, ::4]).mean())
        ae = float(np.clip((cam.exposure_target / max(grey, 1.0)) ** cam.auto_exposure, 0.4, 2.5))
        gain = np.float32(cond.exposure * ae) * np.asarray(cond.cast, np.float32)
        img = albedo * (light[..., None] * gain)
        sigma = float(np.hypot(cam.optics_blur, cond.blur))
        if sigma > 0.05:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        if noise_seed is not None and cond.noise > 0:
            off = int(np.random.default_rng(noise_seed).integers(0, self._noise.size // 2))
            amp = np.float32(cond.noise * max(ae, 1.0))  # gain amplifies sensor noise
            img += amp * self._noise[off : off + img.size].reshape(img.shape)
        rgb = cv2.LUT(np.clip(img, 0, 255).astype(np.uint8), gamma)
        depth = np.where(depth <= cam.max_depth, depth, 0).astype(np.float32)
        return View(rgb, depth, (cls & tx.CLASS_BITS).astype(np.uint8))

    def _cell(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ox, oy = self.world.grid_origin
        gi = np.clip(((x - ox) * (1 / GRID_RES)).astype(np.int64), 0, self._gw - 1)
        gj = np.clip(((y - oy) * (1 / GRID_RES)).astype(np.int64), 0, self._gh - 1)
        return gj * self._gw + gi
