"""The sheen lobe: the Sheen BSDF node and the Principled BSDF's Sheen layer, as Cycles evaluates it
(``kernel/closure/bsdf_sheen.h``).

Zeltner, Burley and Chiang, "Practical Multiple-Scattering Sheen Using Linearly Transformed
Cosines" (2022): the light a fibre layer scatters is a clamped cosine distribution under the
linear transform M = [[a, 0, b], [0, a, 0], [0, 0, 1]], in the frame whose x axis is the view
direction's tangential part.  Its density at a direction l (local to that frame) is

    D(l) = max(l.z, 0) / pi * (a / |M^-1 l|'^2)^2,   |M^-1 l|'^2 = (a l.x + b l.z)^2 + (a l.y)^2 + l.z^2,

which is at once the BSDF times cosine (per unit albedo) and the pdf of `sample`: a cosine sample
pushed through M.  a, b and the layer's albedo depend on the view cosine and the roughness; they
are the fit Cycles ships (``scene/shader.tables``, ``table_sheen_ltc``: Apache-2.0, Blender
Foundation), stored in ``data/sheen_ltc.npz`` and read with Cycles' bilinear ``lookup_table_read_2D``.
"""
from __future__ import annotations

import os

import numpy as np

from .microfacet import sample_uniform_disk

SIZE = 32
_TABLES: dict = {}


def _tables() -> dict:
    if not _TABLES:
        path = os.path.join(os.path.dirname(__file__), "data", "sheen_ltc.npz")
        with np.load(path) as z:
            _TABLES.update({k: z[k].astype(np.float64) for k in ("transform_a", "transform_b", "albedo")})
    return _TABLES


def _read_1d(table: np.ndarray, row: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Cycles' lookup_table_read along one row: x in [0, 1] over SIZE entries, linear."""
    x = np.clip(x, 0.0, 1.0) * (SIZE - 1)
    i = np.minimum(x.astype(np.int64), SIZE - 1)
    j = np.minimum(i + 1, SIZE - 1)
    t = x - i
    return (1.0 - t) * table[row, i] + t * table[row, j]


def _read_2d(table: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cycles' lookup_table_read_2D: x (the view cosine) along a row, y (the roughness) across rows."""
    y = np.clip(y, 0.0, 1.0) * (SIZE - 1)
    i = np.minimum(y.astype(np.int64), SIZE - 1)
    j = np.minimum(i + 1, SIZE - 1)
    t = y - i
    return (1.0 - t) * _read_1d(table, i, x) + t * _read_1d(table, j, x)


def setup(cos_v, roughness):
    """Cycles' bsdf_sheen_setup: (a, b, albedo, valid) per row, float64, for the view cosine to the
    normal and the sheen roughness (clamped to [1e-3, 1]).  Invalid rows (|a| < 1e-5 or albedo
    < 1e-5: no usable fit) get no closure; the caller multiplies the closure weight by albedo."""
    cos_v = np.asarray(cos_v, np.float64)
    r = np.clip(np.asarray(roughness, np.float64), 1e-3, 1.0)
    tab = _tables()
    a = _read_2d(tab["transform_a"], cos_v, r)
    b = _read_2d(tab["transform_b"], cos_v, r)
    albedo = _read_2d(tab["albedo"], cos_v, r)
    valid = (np.abs(a) >= 1e-5) & (albedo >= 1e-5)
    return a, b, albedo, valid


def _frame(v: np.ndarray):
    """Cycles' make_orthonormals_safe_tangent(N, wi) in the local frame (N = +z): the tangent along
    v's tangential part, and z x that; a fixed frame where v is (nearly) the normal."""
    r2 = v[:, 0] ** 2 + v[:, 1] ** 2
    ok = r2 > 1e-12
    inv = np.where(ok, 1.0 / np.sqrt(np.where(ok, r2, 1.0)), 0.0)
    t = np.stack([np.where(ok, v[:, 0] * inv, 1.0), np.where(ok, v[:, 1] * inv, 0.0), np.zeros(len(v))], axis=1)
    b = np.stack([-t[:, 1], t[:, 0], np.zeros(len(v))], axis=1)
    return t, b


def _density(a, b, x, y, z):
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        len_sqr = (a * x + b * z) ** 2 + (a * y) ** 2 + z * z
        val = np.maximum(z, 0.0) / np.pi * (a / len_sqr) ** 2
    return np.where(np.isfinite(val), val, 0.0)


def evaluate(a, b, v, l) -> np.ndarray:
    """Cycles' bsdf_sheen_eval (N,): the lobe's value per unit weight (f times cos) and its pdf,
    which are equal, for local view v and light l."""
    v = np.asarray(v, np.float64)
    l = np.asarray(l, np.float64)
    t, bt = _frame(v)
    return _density(np.asarray(a, np.float64), np.asarray(b, np.float64),
                    (l * t).sum(axis=1), (l * bt).sum(axis=1), l[:, 2])


def sample(a, b, v, u):
    """Cycles' bsdf_sheen_sample for u (N, 2): (l local (N, 3) float64, pdf (N,) = value per unit
    weight).  pdf 0 where l falls below the surface."""
    v = np.asarray(v, np.float64)
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    disk = sample_uniform_disk(np.asarray(u, np.float64))
    dz = np.sqrt(np.maximum(1.0 - (disk * disk).sum(axis=1), 0.0))
    lo = np.stack([disk[:, 0] - dz * b, disk[:, 1], dz * a], axis=1)
    norm = np.sqrt((lo * lo).sum(axis=1))
    lo = lo / np.where(norm > 0, norm, 1.0)[:, None]
    t, bt = _frame(v)
    l = lo[:, :1] * t + lo[:, 1:2] * bt + lo[:, 2:] * np.array([0.0, 0.0, 1.0])
    pdf = np.where(l[:, 2] > 0, _density(a, b, lo[:, 0], lo[:, 1], lo[:, 2]), 0.0)
    return l, pdf
