"""A toy world of bag-of-words histograms for testing sequence matching without images.

Not the image-level synthetic world (:mod:`topomap.sim`): this one draws signatures directly,
so transition detection and VTM / VTBL can be checked in milliseconds. A route runs through
places (corridor, offices, ...) joined by doorways, COLD-style (in and out of rooms off a
corridor). What a frame at route position x (metres) sees is a mixture of

* its place's word distribution (what makes places recognisable),
* a local texture that drifts smoothly with x (consecutive frames look alike),
* near a doorway, that door's own appearance, different for each direction of travel
  (the landmark the paper detects), blended in over ``door_width`` metres,

and the frame's histogram is a multinomial draw of ``n_features`` words from it, after a
per-traverse random gain on every word (lighting: a "condition"). Traverses differ in
speed (metres per frame, with fluctuations), noise and condition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from topomap.errors import InputError

#: A COLD-Freiburg-like route: the corridor with rooms off it, each entered and left; places
#: are >= 8 m long so that at 0.1 m per frame doorways are > 60 frames apart (paper §IV-B).
DEFAULT_ROUTE = (
    ("CR", 8.0),
    ("1PO", 9.0),
    ("CR", 10.0),
    ("2PO", 9.0),
    ("CR", 10.0),
    ("KT", 9.0),
    ("CR", 10.0),
    ("PA", 9.0),
    ("CR", 8.0),
)


@dataclass(frozen=True)
class ToyWorld:
    """The fixed appearance of a route (shared by all its traverses).

    Attributes
    ----------
    route : tuple of (label, length in metres)
    place_words : dict label -> (V,) float64
        Word distribution of each place.
    knots : (K, V) float64
        Local texture every ``knot_spacing`` metres along the route.
    doors : (D, 2, V) float64
        Appearance of each doorway (route boundary) by direction (0 forward, 1 backward).
    """

    route: tuple[tuple[str, float], ...]
    place_words: dict[str, np.ndarray]
    knots: np.ndarray
    doors: np.ndarray
    knot_spacing: float
    door_width: float

    @property
    def length(self) -> float:
        return float(sum(m for _, m in self.route))

    @property
    def boundaries(self) -> np.ndarray:
        """(D,) route positions (m) of the doorways."""
        return np.cumsum([m for _, m in self.route])[:-1]


def toy_world(
    *,
    route: tuple[tuple[str, float], ...] = DEFAULT_ROUTE,
    n_words: int = 3000,
    knot_spacing: float = 0.5,
    door_width: float = 1.0,
    seed: int = 0,
) -> ToyWorld:
    """Draw a world: Dirichlet word distributions for places, texture knots and doors.

    Examples
    --------
    >>> w = toy_world(seed=1)
    >>> w.length, w.boundaries[:2].tolist(), w.doors.shape
    (82.0, [8.0, 17.0], (8, 2, 3000))
    """
    if len(route) < 2 or any(m <= 0 for _, m in route):
        raise InputError(None, "a route needs at least two places of positive length")
    rng = np.random.default_rng(seed)
    # sparse Dirichlets over a large vocabulary: like real BoW, two frames of the same spot
    # share only a fraction of their words (histogram intersection ~0.25, as the paper's ~0.2)
    places = {lab: rng.dirichlet(np.full(n_words, 0.1)) for lab, _ in route}
    length = sum(m for _, m in route)
    knots = rng.dirichlet(np.full(n_words, 0.1), size=int(np.ceil(length / knot_spacing)) + 2)
    doors = rng.dirichlet(np.full(n_words, 0.05), size=(len(route) - 1, 2))
    return ToyWorld(tuple(route), places, knots, doors, knot_spacing, door_width)


@dataclass(frozen=True)
class ToyTraverse:
    """One traverse of a :class:`ToyWorld`.

    Attributes
    ----------
    histograms : (N, V) float64
        L1-normalised word histograms, one per frame.
    labels : tuple of str
        Place of every frame.
    positions : (N,) float64
        Route position in metres.
    """

    histograms: np.ndarray
    labels: tuple[str, ...]
    positions: np.ndarray


def toy_traverse(
    world: ToyWorld,
    *,
    step: float = 0.1,
    speed_jitter: float = 0.3,
    n_features: int = 300,
    condition: float = 0.3,
    place_weight: float = 0.3,
    door_weight: float = 0.8,
    seed: int = 0,
) -> ToyTraverse:
    """Drive the route once: positions, labels and noisy histograms.

    Parameters
    ----------
    step : float
        Mean metres per frame.
    speed_jitter : float
        Relative speed fluctuation (smooth, so DTW has real warping to absorb).
    n_features : int
        Words drawn per frame (fewer = noisier).
    condition : float
        Std of the log word gains of this traverse's lighting (0 = same as the world).
    place_weight : float
        Weight of the place distribution against the local texture.
    door_weight : float
        Weight of a door's appearance at the doorway itself (falling linearly to 0 at
        ``world.door_width``): frames on both sides of a door then look alike, which is what
        makes their place labels unreliable.

    Examples
    --------
    >>> t = toy_traverse(toy_world(seed=1), seed=2)
    >>> t.histograms.shape[1], sorted(set(t.labels))
    (3000, ['1PO', '2PO', 'CR', 'KT', 'PA'])
    """
    rng = np.random.default_rng(seed)
    n_est = int(world.length / step * 1.5) + 10
    # smooth speed profile: a random walk on the log speed, low-pass filtered
    wobble = np.convolve(rng.standard_normal(n_est), np.ones(25) / 25, mode="same")
    steps = step * np.exp(speed_jitter * wobble / max(1e-9, wobble.std()))
    x = np.concatenate([[0.0], np.cumsum(steps)])
    x = x[x < world.length]
    ends = np.cumsum([m for _, m in world.route])
    seg = np.searchsorted(ends, x, side="right")
    labels = tuple(world.route[i][0] for i in seg)
    # texture: linear interpolation between knots
    u = x / world.knot_spacing
    i0 = np.floor(u).astype(int)
    a = (u - i0)[:, None]
    texture = (1 - a) * world.knots[i0] + a * world.knots[i0 + 1]
    place = np.stack([world.place_words[lab] for lab in labels])
    expect = place_weight * place + (1 - place_weight) * texture
    # doorways: a bump of the door's appearance, direction 0 on this (forward) route
    for d, b in enumerate(world.boundaries):
        w = door_weight * np.clip(1 - np.abs(x - b) / world.door_width, 0, None)[:, None]
        expect = (1 - w) * expect + w * world.doors[d, 0]
    gain = np.exp(condition * rng.standard_normal(expect.shape[1]))
    expect = expect * gain
    expect /= expect.sum(axis=1, keepdims=True)
    counts = np.stack([rng.multinomial(n_features, p) for p in expect]).astype(np.float64)
    hist = counts / counts.sum(axis=1, keepdims=True)
    return ToyTraverse(hist, labels, x)
