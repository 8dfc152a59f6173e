"""Vector-symbolic semantic scene vectors (TSVLoc, METHODS.md §10f).

Holographic reduced representations in D = 1000 real dimensions: a symbol is a random
unit-norm vector, **binding** is circular convolution (via the FFT), **bundling** is the sum,
and **fractional binding** X^x encodes a real number x by raising the Fourier coefficients of
a unitary axis vector X to the power x (Spatial Semantic Pointers).

Seed vectors are *unitary* (every Fourier coefficient of modulus 1): they have unit norm like
TSVLoc's, and binding with them is exactly undone by binding with their involution, so a
scene vector can be decoded (``unbind``) without the noise of non-unitary HRR vectors.

A scene is the segments (connected components per class) of its semantic mask:

``se``    E = Σ c over the classes present (a bundle of classes);
``seb``   E = Σ oᵢ ⊛ r ⊛ oⱼ over pairs of segments that share a border, oᵢ = cᵢ (r: "near");
``sebd``  as ``seb`` with oᵢ = cᵢ ⊛ X^dᵢ, dᵢ the depth at the segment's centre of mass scaled
          to [0, 2] (TSVLoc's range) by ``max_depth``.

Scene vectors are L2-normalised; similarity is their cosine. Used alone, or as the semantic
stage of ``rerank`` / ``fusion`` (:mod:`topomap.signatures.combinators`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from topomap.errors import InputError
from topomap.io.checks import meta_int
from topomap.progress import progress
from topomap.signatures.base import FrameData, l2_normalise_rows
from topomap.signatures.common import (
    UNLABELLED_NAMES,
    as_dense,
    check_choice,
    frame_depths,
    frame_masks,
)

VARIANTS = ("se", "seb", "sebd")


def unitary_vector(rng: np.random.Generator, dim: int = 1000) -> np.ndarray:
    """A random real (dim,) float64 vector whose Fourier coefficients all have modulus 1.

    Its norm is 1, the DC (and, for even ``dim``, Nyquist) coefficient is +1 so that real
    fractional powers stay real, and the other phases are uniform in (−π, π].

    Examples
    --------
    >>> v = unitary_vector(np.random.default_rng(0), 8)
    >>> round(float(np.linalg.norm(v)), 6), bool(np.allclose(np.abs(np.fft.rfft(v)), 1))
    (1.0, True)
    """
    if dim < 2:
        raise InputError(None, f"VSA dimension must be >= 2, got {dim}")
    n = dim // 2 + 1
    phase = rng.uniform(-np.pi, np.pi, n)
    phase[0] = 0.0
    if dim % 2 == 0:
        phase[-1] = 0.0
    return np.fft.irfft(np.exp(1j * phase), n=dim)


def bind(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular convolution a ⊛ b over the last axis (FFT), same shape as the inputs.

    Examples
    --------
    >>> bind(np.array([1.0, 2.0, 3.0]), np.array([0.0, 1.0, 0.0])).round(6).tolist()  # shift
    [3.0, 1.0, 2.0]
    """
    n = a.shape[-1]
    return np.fft.irfft(np.fft.rfft(a, axis=-1) * np.fft.rfft(b, axis=-1), n=n, axis=-1)


def involution(a: np.ndarray) -> np.ndarray:
    """The approximate inverse a⁺ (a[0], a[D−1], …, a[1]); exact inverse for unitary a.

    Examples
    --------
    >>> involution(np.array([1.0, 2.0, 3.0, 4.0])).tolist()
    [1.0, 4.0, 3.0, 2.0]
    """
    return np.roll(a[..., ::-1], 1, axis=-1)


def unbind(bound: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Recover x from ``bound`` = key ⊛ x (approximately for non-unitary keys).

    Examples
    --------
    >>> key = unitary_vector(np.random.default_rng(0), 64)
    >>> x = np.random.default_rng(1).standard_normal(64)
    >>> bool(np.allclose(unbind(bind(key, x), key), x))
    True
    """
    return bind(bound, involution(key))


def fractional_power(x: np.ndarray, p: float) -> np.ndarray:
    """X^p = Re IDFT(DFT(X)^p): fractional binding of the scalar ``p``.

    For a unitary X, X^a ⊛ X^b = X^(a+b), and ⟨X^a, X^b⟩ falls off with |a − b| (a sinc of
    width ~1 for uniform phases), so nearby depths give similar vectors.

    Examples
    --------
    >>> x = unitary_vector(np.random.default_rng(1), 64)
    >>> bool(np.allclose(bind(fractional_power(x, 0.3), fractional_power(x, 0.5)),
    ...                  fractional_power(x, 0.8)))
    True
    """
    f = np.fft.rfft(x)
    return np.fft.irfft(np.exp(1j * p * np.angle(f)) * np.abs(f) ** p, n=x.shape[-1])


def segments(mask: np.ndarray, ignore: set[int], min_area: float) -> tuple[np.ndarray, list[int]]:
    """Connected components of each class (4-connectivity), small ones dropped.

    Returns
    -------
    labels : (H, W) int32
        Segment index per pixel, −1 where no kept segment is.
    classes : list of int
        Class id of each segment.

    Examples
    --------
    >>> m = np.array([[1, 1, 2], [3, 3, 2], [1, 1, 2]], np.int32)
    >>> lab, cls = segments(m, set(), 0.0)
    >>> lab.tolist(), cls
    ([[0, 0, 2], [3, 3, 2], [1, 1, 2]], [1, 1, 2, 3])
    """
    h, w = mask.shape
    labels = np.full((h, w), -1, np.int32)
    classes: list[int] = []
    smallest = min_area * h * w
    for c in np.unique(mask).tolist():
        if c in ignore:
            continue
        on = mask == c
        n, comp, stats, _ = cv2.connectedComponentsWithStats(on.astype(np.uint8), connectivity=4)
        keep = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= max(smallest, 1)) + 1
        index = np.full(n, -1, np.int32)  # component -> segment index (-1: dropped)
        index[keep] = np.arange(len(classes), len(classes) + len(keep), dtype=np.int32)
        labels[on] = index[comp[on]]
        classes.extend([int(c)] * len(keep))
    return labels, classes


def adjacent_pairs(labels: np.ndarray) -> np.ndarray:
    """(P, 2) int64 sorted pairs (i < j) of segments that touch (4-neighbourhood).

    Examples
    --------
    >>> adjacent_pairs(np.array([[0, 0, 1], [2, -1, 1]])).tolist()
    [[0, 1], [0, 2]]
    """
    pairs = []
    for x, y in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        ok = (x >= 0) & (y >= 0) & (x != y)
        pairs.append(np.stack([np.minimum(x[ok], y[ok]), np.maximum(x[ok], y[ok])], axis=1))
    both = np.concatenate(pairs).astype(np.int64)
    if len(both) == 0:
        return np.zeros((0, 2), np.int64)
    return np.unique(both, axis=0)


def segment_depths(labels: np.ndarray, n: int, depth: np.ndarray) -> np.ndarray:
    """(n,) depth in metres at each segment's centre of mass (NaN: no reading).

    When the centre of mass falls outside its (non-convex) segment or on a pixel without a
    reading, the median valid depth of the segment stands in.

    Examples
    --------
    Segment 0 has a reading at its centre; segment 1's centre (row 1, column 2) has none,
    so its median reading stands in; segment 2 has no pixel:

    >>> labels = np.array([[0, 0, 1], [0, 0, 1], [-1, 1, 1]])
    >>> depth = np.array([[1.0, 2.0, 5.0], [3.0, 4.0, 0.0], [9.0, 6.0, 7.0]], np.float32)
    >>> segment_depths(labels, 3, depth).tolist()
    [1.0, 6.0, nan]
    """
    if depth.shape != labels.shape:
        depth = cv2.resize(depth, labels.shape[::-1], interpolation=cv2.INTER_NEAREST)
    out = np.full(n, np.nan)
    ys, xs = np.nonzero(labels >= 0)
    seg = labels[ys, xs]
    count = np.bincount(seg, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        cy = np.rint(np.bincount(seg, weights=ys, minlength=n) / count)
        cx = np.rint(np.bincount(seg, weights=xs, minlength=n) / count)
    for k in np.flatnonzero(count).tolist():
        y, x = int(cy[k]), int(cx[k])
        if labels[y, x] == k and depth[y, x] > 0:
            out[k] = float(depth[y, x])
        else:
            d = depth[ys[seg == k], xs[seg == k]]
            d = d[d > 0]
            if len(d):
                out[k] = float(np.median(d))
    return out


class VsaSceneSignature:
    """Semantic scene vector of a mask (and depth) by vector-symbolic binding.

    Parameters
    ----------
    variant : {"se", "seb", "sebd"}
        Bundle of classes; + borders; + depth (needs depth maps).
    dim : int
        D (TSVLoc: 1000, where their recall plateaus).
    min_area : float
        Segments smaller than this fraction of the image are ignored (segmentation noise).
    max_depth : float or None
        Depth (metres) mapped to 2, the top of TSVLoc's [0, 2] range; None: the 95th
        percentile of the database depths, learned in ``fit``.
    seed : int
        Seeds the symbol vectors: class c's vector depends only on (seed, c).
    quiet : bool

    Examples
    --------
    >>> sig = VsaSceneSignature(variant="se", dim=64)
    >>> e = sig.encode(np.array([[1, 1], [2, 2]], np.int32))
    >>> c1, c2 = sig.class_vector(1), sig.class_vector(2)
    >>> bool(np.allclose(e, (c1 + c2) / np.linalg.norm(c1 + c2)))
    True
    """

    name: ClassVar[str] = "vsa-scene"
    needs: ClassVar[frozenset[str]] = frozenset({"masks"})

    def __init__(
        self,
        variant: str = "seb",
        dim: int = 1000,
        min_area: float = 0.002,
        max_depth: float | None = None,
        seed: int = 0,
        quiet: bool = True,
    ):
        check_choice("vsa-scene variant", variant, VARIANTS)
        self.variant = variant
        self.dim = dim
        self.min_area = min_area
        self.max_depth = max_depth
        self.seed = seed
        self.quiet = quiet
        # instance attribute on purpose: only the depth variant needs depth maps
        self.needs = frozenset({"masks", "depth"} if variant == "sebd" else {"masks"})  # type: ignore[misc]
        self.ignore_: set[int] = set()
        self.max_depth_: float | None = max_depth
        self._symbols: dict[tuple[int, ...], np.ndarray] = {}

    # -- symbols ----------------------------------------------------------------------------

    def _symbol(self, key: tuple[int, ...]) -> np.ndarray:
        if key not in self._symbols:
            self._symbols[key] = unitary_vector(np.random.default_rng([self.seed, *key]), self.dim)
        return self._symbols[key]

    def class_vector(self, class_id: int) -> np.ndarray:
        """The (dim,) symbol of class ``class_id`` (depends only on seed and id)."""
        if class_id < 0:
            raise InputError(None, f"class ids must be >= 0, got {class_id}")
        return self._symbol((0, int(class_id)))

    @property
    def near(self) -> np.ndarray:
        """The relation vector r ("shares a border with")."""
        return self._symbol((1,))

    @property
    def depth_axis(self) -> np.ndarray:
        """The unitary axis X of fractional depth binding."""
        return self._symbol((2,))

    # -- encoding ---------------------------------------------------------------------------

    def encode(self, mask: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """(dim,) unit scene vector of one mask (zeros when the scene has nothing to encode)."""
        labels, classes = segments(np.asarray(mask, np.int32), self.ignore_, self.min_area)
        e = np.zeros(self.dim)
        if self.variant == "se":
            for c in sorted(set(classes)):
                e += self.class_vector(c)
        else:
            objects = np.array([self.class_vector(c) for c in classes]).reshape(-1, self.dim)
            if self.variant == "sebd":
                if depth is None:
                    raise InputError(None, "vsa-scene variant 'sebd' needs a depth map")
                scale = self.max_depth_ or 1.0
                d = segment_depths(labels, len(classes), np.asarray(depth, np.float32))
                for k in range(len(classes)):
                    if np.isfinite(d[k]):
                        x = 2.0 * min(max(d[k] / scale, 0.0), 1.0)
                        objects[k] = bind(objects[k], fractional_power(self.depth_axis, x))
            pairs = adjacent_pairs(labels)
            if len(pairs):
                # o_i ⊛ r ⊛ o_j for every touching pair, summed in the Fourier domain
                f = np.fft.rfft(objects, axis=1)
                fr = np.fft.rfft(self.near)
                e = np.fft.irfft((f[pairs[:, 0]] * f[pairs[:, 1]]).sum(0) * fr, n=self.dim)
        n = np.linalg.norm(e)
        return e / n if n > 0 else e

    def fit(self, data: FrameData) -> VsaSceneSignature:
        data.require(*sorted(self.needs - {"features"}), who=self.name)
        classes = data.sequence.classes
        self.ignore_ = {
            c for c, name in classes.items() if name.strip().lower() in UNLABELLED_NAMES
        }
        self.max_depth_ = self.max_depth
        if self.variant == "sebd" and self.max_depth is None:
            depths = frame_depths(data, who=self.name, quiet=self.quiet)
            rng = np.random.default_rng(self.seed)
            sample = np.concatenate(
                [rng.choice(d[d > 0], min(2000, int((d > 0).sum())), replace=False) for d in depths]
                or [np.zeros(0)]
            )
            self.max_depth_ = float(np.percentile(sample, 95)) if len(sample) else 1.0
        return self

    def transform(self, data: FrameData) -> np.ndarray:
        """(N, dim) float32 unit scene vectors."""
        data.require(*sorted(self.needs), who=self.name)
        masks = frame_masks(data, who=self.name, quiet=self.quiet)
        depths = None
        if self.variant == "sebd":
            depths = frame_depths(data, who=self.name, quiet=self.quiet)
        bar = progress(range(len(masks)), desc="vsa scenes", total=len(masks), quiet=self.quiet)
        rows = [self.encode(masks[i], None if depths is None else depths[i]) for i in bar]
        return np.array(rows, np.float32).reshape(len(masks), self.dim)

    def similarity(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Cosine of the scene vectors."""
        cos = l2_normalise_rows(as_dense(a)) @ l2_normalise_rows(as_dense(b)).T
        return cos.astype(np.float32)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta = {
            "variant": self.variant,
            "dim": self.dim,
            "min_area": self.min_area,
            "max_depth": self.max_depth,
            "seed": self.seed,
            "fitted_max_depth": self.max_depth_,
        }
        return meta, {"ignore": np.array(sorted(self.ignore_), dtype=np.int64)}

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> VsaSceneSignature:
        sig = cls(
            variant=str(meta["variant"]),
            dim=meta_int(meta, "dim", 1, 1 << 20, what="vsa-scene"),  # one vector: <= 8 MB
            min_area=float(meta["min_area"]),
            max_depth=meta["max_depth"],
            seed=int(meta["seed"]),
        )
        sig.max_depth_ = meta["fitted_max_depth"]
        sig.ignore_ = {int(c) for c in arrays.get("ignore", np.zeros(0, np.int64)).tolist()}
        return sig
