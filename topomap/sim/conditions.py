"""Illumination conditions: how light, exposure and the sensor change between runs.

A condition never moves geometry or textures; it changes the light field (daylight through the
windows, ceiling lamps, direct-sun patches), what the windows show, the camera's exposure,
white balance and gamma, sensor noise and blur — the changes COLD's cloudy / sunny / night
sequences show.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from topomap.errors import InputError


@dataclass(frozen=True)
class Condition:
    """One lighting condition.

    Attributes
    ----------
    name : str
    daylight, lamps, sun : float
        Weights of the three light fields of the world (see :class:`~topomap.sim.world.World`).
    window : float
        Radiance of the outdoors seen through windows (1 = as textured).
    lamp_radiance : float
        Radiance of the lamp panels.
    directional : float
        Strength of orientation-dependent wall shading (a key light from the south windows).
    exposure : float
        Camera gain.
    cast : (r, g, b)
        White-balance error (per-channel gain).
    gamma : float
        Output gamma (> 1 darkens mid-tones).
    noise : float
        Sensor noise standard deviation, in 8-bit grey levels.
    blur : float
        Gaussian blur sigma in pixels on top of the optics (long exposures at night); 0 = none.

    Examples
    --------
    >>> get_condition("night").daylight
    0.0
    """

    name: str
    daylight: float
    lamps: float
    sun: float
    window: float
    lamp_radiance: float
    directional: float
    exposure: float
    cast: tuple[float, float, float]
    gamma: float
    noise: float
    blur: float

    def as_dict(self) -> dict:
        return asdict(self)


def _presets(name: tuple[str, ...], **fields: tuple[Any, ...]) -> dict[str, Condition]:
    """One :class:`Condition` per ``name``: the i-th value of every field goes to the i-th."""
    return {n: Condition(n, **{k: v[i] for k, v in fields.items()}) for i, n in enumerate(name)}


# A column per condition, a row per field of Condition.
CONDITIONS: dict[str, Condition] = _presets(
    name=("cloudy", "sunny", "night"),
    daylight=(0.62, 0.8, 0.0),
    lamps=(0.3, 0.1, 0.7),
    sun=(0.0, 0.6, 0.0),
    window=(1.0, 1.7, 0.12),
    lamp_radiance=(1.25, 1.1, 1.6),
    directional=(0.06, 0.16, 0.03),
    exposure=(1.0, 1.15, 0.9),
    cast=((0.96, 1.0, 1.06), (1.08, 1.0, 0.88), (1.12, 0.96, 0.72)),
    gamma=(1.0, 0.88, 1.18),
    noise=(2.0, 1.5, 3.5),
    blur=(0.0, 0.0, 0.5),
)


def get_condition(name: str | Condition) -> Condition:
    """The preset called ``name`` (a :class:`Condition` passes through)."""
    if isinstance(name, Condition):
        return name
    try:
        return CONDITIONS[name]
    except KeyError:
        raise InputError(
            None, f"unknown condition {name!r}; choose one of {', '.join(CONDITIONS)}"
        ) from None
