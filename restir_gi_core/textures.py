"""Image textures as Cycles samples them (Cycles ``kernel/device/cpu/image.h``, ``kernel/svm/image.h``).

An :class:`Image` keeps its texels as Cycles keeps them after loading: RGBA, bottom row first (v = 0
at the bottom), bytes as bytes (an 8-bit 4K RGBA texture costs 64 MB, not 256), alpha associated
(premultiplied) unless the image holds data, ignores its alpha or packs a channel in it.  Lookups
interpolate the stored texels (closest, bilinear, or Cycles' cubic B-spline, which Cubic and Smart
both use on the CPU), then unassociate the alpha where the Alpha output is used, then decode sRGB
(an 8-bit sRGB image is decoded after interpolation, as Cycles' ``compress_as_srgb`` does).
Extension: Repeat, Extend, Clip (transparent black outside) and Mirror.  UDIM tiles map (u, v) to
tile 1001 + floor(u) + 10 floor(v).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

INTERPOLATIONS = ("Closest", "Linear", "Cubic", "Smart")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
# What Cycles shows where an image is missing (util/texture.h TEX_IMAGE_MISSING_*): magenta.
MISSING = np.array([1.0, 0.0, 1.0, 1.0], np.float32)


@dataclass
class Image:
    """Texels (H, W, 4), uint8 or float32, bottom row first, scene-linear unless srgb.  tiles: UDIM
    tile number -> texels of that tile (then `texels` is tile 1001's)."""
    name: str
    texels: np.ndarray
    srgb: bool = False              # bytes encoded in sRGB: decoded after interpolation
    unassociate: bool = True        # the Alpha output divides the colour by alpha (not for data / packed)
    tiles: dict = field(default_factory=dict)

    def __post_init__(self):
        self.texels = as_rgba(self.texels)
        self.tiles = {int(k): as_rgba(v) for k, v in self.tiles.items()}

    @property
    def digest(self) -> bytes:
        """A hash of the texels and how they are read (computed once)."""
        d = self.__dict__.get("_digest")
        if d is None:
            h = hashlib.sha1(repr((self.srgb, self.unassociate, sorted(self.tiles))).encode())
            for t in [self.texels, *(self.tiles[k] for k in sorted(self.tiles))]:
                h.update(t.tobytes())
            d = self.__dict__["_digest"] = h.digest()
        return d

    @property
    def nbytes(self) -> int:
        return self.texels.nbytes + sum(t.nbytes for t in self.tiles.values())


def as_rgba(a: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, C) texels as (H, W, 4), as Cycles expands grey, grey + alpha and RGB."""
    a = np.asarray(a)
    if a.dtype != np.uint8:
        a = a.astype(np.float32, copy=False)
    if a.ndim == 2:
        a = a[..., None]
    c = a.shape[2]
    if c == 4:
        return np.ascontiguousarray(a)
    one = 255 if a.dtype == np.uint8 else 1.0
    out = np.full(a.shape[:2] + (4,), one, a.dtype)
    if c == 1:
        out[..., :3] = a
    elif c == 2:
        out[..., :3] = a[..., :1]
        out[..., 3] = a[..., 1]
    else:
        out[..., :3] = a[..., :3]
    return out


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB decoding curve (Cycles util/color.h color_srgb_to_linear)."""
    c = np.asarray(c, np.float32)
    lo = np.where(c < 0, np.float32(0), c * np.float32(1 / 12.92))
    hi = np.power(np.maximum(c + np.float32(0.055), 0) * np.float32(1 / 1.055), np.float32(2.4))
    return np.where(c < np.float32(0.04045), lo, hi).astype(np.float32)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """The sRGB encoding curve (Cycles util/color.h color_linear_to_srgb), inverse of srgb_to_linear."""
    c = np.asarray(c, np.float32)
    lo = np.where(c < 0, np.float32(0), c * np.float32(12.92))
    hi = np.float32(1.055) * np.power(np.maximum(c, 0), np.float32(1 / 2.4)) - np.float32(0.055)
    return np.where(c < np.float32(0.0031308), lo, hi).astype(np.float32)


def _wrap(i: np.ndarray, n: int, extension: str) -> np.ndarray:
    if extension == "REPEAT":
        return np.mod(i, n)
    if extension == "MIRROR":
        m = np.mod(np.abs(i + (i < 0)), 2 * n)
        return np.where(m >= n, 2 * n - m - 1, m)
    return np.clip(i, 0, n - 1)       # EXTEND (and CLIP, whose outside texels are masked)


def _read(tex: np.ndarray, ix: np.ndarray, iy: np.ndarray, extension: str, clip_ok=None) -> np.ndarray:
    h, w = tex.shape[:2]
    x, y = _wrap(ix, w, extension), _wrap(iy, h, extension)
    v = tex[y, x].astype(np.float32)
    if tex.dtype == np.uint8:
        v *= np.float32(1 / 255)
    if extension == "CLIP":
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        v *= inside[:, None]
    return v


def _bspline(t: np.ndarray):
    """Cycles' cubic B-spline weights (SET_CUBIC_SPLINE_WEIGHTS)."""
    return ((((-1 / 6) * t + 0.5) * t - 0.5) * t + 1 / 6, ((0.5 * t - 1) * t) * t + 2 / 3,
            ((-0.5 * t + 0.5) * t + 0.5) * t + 1 / 6, (1 / 6) * t * t * t)


def interpolate(tex: np.ndarray, u: np.ndarray, v: np.ndarray, interpolation: str, extension: str) -> np.ndarray:
    """(N, 4) float32 texels of one tile at (u, v)."""
    h, w = tex.shape[:2]
    x = np.asarray(u, np.float32) * np.float32(w)
    y = np.asarray(v, np.float32) * np.float32(h)
    if interpolation == "Closest":
        ix, iy = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        if extension == "CLIP":
            inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
            return _read(tex, ix, iy, "EXTEND") * inside[:, None]
        return _read(tex, ix, iy, extension)
    x, y = x - np.float32(0.5), y - np.float32(0.5)
    fx, fy = np.floor(x), np.floor(y)
    tx, ty = (x - fx)[:, None], (y - fy)[:, None]
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    if interpolation == "Linear":
        out = ((1 - ty) * (1 - tx) * _read(tex, ix, iy, extension) + (1 - ty) * tx * _read(tex, ix + 1, iy, extension)
               + ty * (1 - tx) * _read(tex, ix, iy + 1, extension) + ty * tx * _read(tex, ix + 1, iy + 1, extension))
        if extension == "CLIP":
            out *= ((ix >= -1) & (ix < w) & (iy >= -1) & (iy < h))[:, None]
        return out.astype(np.float32)
    wu, wv = _bspline(tx), _bspline(ty)           # Cubic and Smart
    out = np.zeros((len(x), 4), np.float32)
    for j in range(4):
        row = np.zeros((len(x), 4), np.float32)
        for i in range(4):
            row += wu[i] * _read(tex, ix + (i - 1), iy + (j - 1), extension)
        out += wv[j] * row
    if extension == "CLIP":
        out *= ((ix >= -2) & (ix <= w) & (iy >= -2) & (iy <= h))[:, None]
    return out


def lookup(img: Image, u: np.ndarray, v: np.ndarray, interpolation: str, extension: str,
           unassociate: bool) -> np.ndarray:
    """(N, 4) float32 scene-linear RGBA of an image at texture coordinates (u, v)."""
    u = np.asarray(u, np.float32)
    v = np.asarray(v, np.float32)
    if img.tiles:
        # Cycles' svm_node_tex_image: the tile is 1001 + int(u) + 10 int(v), truncating toward
        # zero, for 0 <= int(u) < 10 and int(v) >= 0; elsewhere, or where no tile is loaded, the
        # missing-texture colour.
        tu, tv = np.trunc(u), np.trunc(v)
        tile = np.where((tu >= 0) & (tv >= 0) & (tu < 10), 1001 + tu + 10 * tv, -1).astype(np.int64)
        out = np.tile(MISSING, (len(u), 1))
        for t in np.unique(tile):
            tex = img.tiles.get(int(t))
            if tex is not None:
                rows = np.flatnonzero(tile == t)
                out[rows] = interpolate(tex, u[rows] - tu[rows], v[rows] - tv[rows], interpolation, extension)
        found = np.isin(tile, list(img.tiles))
    else:
        out = interpolate(img.texels, u, v, interpolation, extension)
        found = None
    if unassociate and img.unassociate:
        a = out[:, 3].copy()
        partial = (a != 0) & (a != 1)
        out[:, :3] /= np.where(partial, a, 1)[:, None]
    if img.srgb:
        out[:, :3] = srgb_to_linear(out[:, :3])
    if found is not None:
        out[~found] = MISSING       # returned as it is, before alpha and colour handling
    return out
