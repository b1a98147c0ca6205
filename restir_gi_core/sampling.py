"""Vectorised sampling routines and their pdfs (each one is checked by a chi-square test).

Directions are returned in a local frame whose +Z is the normal (hemisphere) or the axis (cone).
Formulas follow pbrt-v4 (``util/sampling.h``) and Heitz 2018, "Sampling the GGX Distribution of
Visible Normals".
"""
from __future__ import annotations

import numpy as np

INV_PI = 1.0 / np.pi


def concentric_disk(u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shirley-Chiu concentric map of [0,1)^2 onto the unit disk (area-preserving)."""
    a = 2.0 * u1 - 1.0
    b = 2.0 * u2 - 1.0
    first = np.abs(a) > np.abs(b)
    r = np.where(first, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.where(first, (np.pi / 4) * (b / np.where(a == 0, 1, a)),
                       (np.pi / 2) - (np.pi / 4) * (a / np.where(b == 0, 1, b)))
    zero = (a == 0) & (b == 0)
    r = np.where(zero, 0, r)
    return (r * np.cos(phi)).astype(u1.dtype), (r * np.sin(phi)).astype(u1.dtype)


def cosine_hemisphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Malley's method; pdf = cos(theta) / pi."""
    x, y = concentric_disk(u1, u2)
    z = np.sqrt(np.maximum(0, 1 - x * x - y * y))
    return np.stack([x, y, z], axis=1)


def cosine_hemisphere_pdf(cos_theta: np.ndarray) -> np.ndarray:
    return np.maximum(cos_theta, 0) * INV_PI


def uniform_sphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """pdf = 1 / (4 pi)."""
    z = 1 - 2 * u1
    r = np.sqrt(np.maximum(0, 1 - z * z))
    phi = 2 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def uniform_cone(u1: np.ndarray, u2: np.ndarray, cos_max: np.ndarray) -> np.ndarray:
    """Uniform over the cone of directions within acos(cos_max) of +Z; pdf = 1/(2 pi (1 - cos_max))."""
    cos_t = (1 - u1) + u1 * cos_max
    sin_t = np.sqrt(np.maximum(0, 1 - cos_t * cos_t))
    phi = 2 * np.pi * u2
    return np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)


def uniform_cone_pdf(cos_max: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(cos_max < 1, 1.0 / (2 * np.pi * (1 - cos_max)), 0.0)


def uniform_triangle(u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barycentrics (b1, b2) uniform over a triangle (square-root parametrisation)."""
    su = np.sqrt(u1)
    return (su * (1 - u2)).astype(u1.dtype), (su * u2).astype(u1.dtype)


# -- GGX (Trowbridge-Reitz), isotropic, alpha = roughness^2 ------------------------------------
MIN_ALPHA = 1e-3  # below this the lobe is numerically a mirror; clamped like Cycles' 1e-4-ish floor


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of (N, 3) float64 v normalised, zero rows left zero (geometry.safe_normalize sits in
    this same layer, so the spherical-triangle maths keeps its own)."""
    n = np.sqrt(np.einsum("ij,ij->i", v, v))
    return v / np.where(n > 0, n, 1.0)[:, None]


def spherical_triangle_solid_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(N,) solid angle of the spherical triangles of unit vectors a, b, c (N, 3) (Van Oosterom and
    Strackee 1983): 2 atan2(|a . (b x c)|, 1 + a.b + b.c + c.a)."""
    triple = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    den = 1 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
    return 2 * np.arctan2(triple, den)


def spherical_triangle(a: np.ndarray, b: np.ndarray, c: np.ndarray, u1: np.ndarray, u2: np.ndarray):
    """Directions uniform in the solid angle of the spherical triangles of unit vectors a, b, c
    (N, 3) float64 (Arvo, "Stratified Sampling of Spherical Triangles", 1995, as Cycles'
    triangle_light_sample): u1 picks the sub-triangle of area u1 x solid angle at vertex a, u2
    the point along its edge from b.  Returns (directions (N, 3), solid angles (N,))."""
    omega = spherical_triangle_solid_angle(a, b, c)
    cos_c = np.einsum("ij,ij->i", a, b)
    cos_b = np.einsum("ij,ij->i", a, c)
    cos_alpha = np.clip(np.einsum("ij,ij->i", unit_rows(np.cross(a, b)), unit_rows(np.cross(a, c))), -1.0, 1.0)
    sin_alpha = np.sqrt(np.maximum(1 - cos_alpha * cos_alpha, 0))
    alpha = np.arccos(cos_alpha)
    phi = u1 * omega - alpha
    sin_phi, cos_phi = np.sin(phi), np.cos(phi)
    uu = cos_phi - cos_alpha
    vv = sin_phi + sin_alpha * cos_c
    num = (vv * cos_phi - uu * sin_phi) * cos_alpha - vv
    den = (vv * sin_phi + uu * cos_phi) * sin_alpha
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.clip(np.where(den != 0, num / np.where(den != 0, den, 1.0), 1.0), -1.0, 1.0)
    c_new = q[:, None] * a + np.sqrt(np.maximum(1 - q * q, 0))[:, None] * unit_rows(c - cos_b[:, None] * a)
    cb = np.einsum("ij,ij->i", c_new, b)
    z = 1 - u2 * (1 - cb)
    d = z[:, None] * b + np.sqrt(np.maximum(1 - z * z, 0))[:, None] * unit_rows(c_new - cb[:, None] * b)
    return unit_rows(d), omega


def ggx_alpha(roughness) -> np.ndarray:
    return np.maximum(np.asarray(roughness, np.float32) ** 2, np.float32(MIN_ALPHA))


def ggx_d(cos_h: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Normal distribution D(h) for a half vector at cos_h to the normal."""
    a2 = alpha * alpha
    c2 = cos_h * cos_h
    den = c2 * (a2 - 1) + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        d = a2 / (np.pi * den * den)
    return np.where((cos_h > 0) & np.isfinite(d), d, 0)


def ggx_lambda(cos_t: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    c2 = np.maximum(cos_t * cos_t, 1e-12)
    tan2 = np.maximum(0, 1 - c2) / c2
    return 0.5 * (np.sqrt(1 + alpha * alpha * tan2) - 1)


def ggx_g1(cos_t: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + ggx_lambda(cos_t, alpha))


def ggx_g2(cos_o: np.ndarray, cos_i: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Height-correlated Smith masking-shadowing."""
    return 1.0 / (1.0 + ggx_lambda(cos_o, alpha) + ggx_lambda(cos_i, alpha))


def ggx_sample_vndf(wo: np.ndarray, alpha: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """A microfacet normal from the distribution of normals visible from wo (local, wo.z > 0)."""
    a = alpha
    vh = np.stack([a * wo[:, 0], a * wo[:, 1], wo[:, 2]], axis=1)
    vh /= np.linalg.norm(vh, axis=1, keepdims=True)
    lensq = vh[:, 0] ** 2 + vh[:, 1] ** 2
    inv = np.where(lensq > 0, 1 / np.sqrt(np.where(lensq > 0, lensq, 1)), 0)
    t1 = np.where(lensq[:, None] > 0, np.stack([-vh[:, 1] * inv, vh[:, 0] * inv, np.zeros_like(inv)], 1),
                  np.array([1, 0, 0], vh.dtype))
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)
    phi = 2 * np.pi * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1 + vh[:, 2])
    p2 = (1 - s) * np.sqrt(np.maximum(0, 1 - p1 * p1)) + s * p2
    p3 = np.sqrt(np.maximum(0, 1 - p1 * p1 - p2 * p2))
    nh = p1[:, None] * t1 + p2[:, None] * t2 + p3[:, None] * vh
    m = np.stack([a * nh[:, 0], a * nh[:, 1], np.maximum(1e-7, nh[:, 2])], axis=1)
    return (m / np.linalg.norm(m, axis=1, keepdims=True)).astype(wo.dtype)


def ggx_reflect_pdf(wo: np.ndarray, wi: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Solid-angle pdf of wi when sampling VNDF normals and reflecting wo: D G1(wo) / (4 cos_o)."""
    h = wo + wi
    hl = np.linalg.norm(h, axis=1)
    ok = (hl > 0) & (wo[:, 2] > 0) & (wi[:, 2] > 0)
    h = h / np.where(hl > 0, hl, 1)[:, None]
    d = ggx_d(h[:, 2], alpha)
    with np.errstate(divide="ignore", invalid="ignore"):
        pdf = d * ggx_g1(wo[:, 2], alpha) / (4 * wo[:, 2])
    return np.where(ok & np.isfinite(pdf), pdf, 0)


def reflect(wo: np.ndarray, n: np.ndarray) -> np.ndarray:
    return -wo + 2 * np.sum(wo * n, axis=1, keepdims=True) * n
