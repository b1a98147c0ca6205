"""Small vectorised vector maths on (N, 3) arrays, plus the robust ray-origin offset.

embreex fixes ``tnear = 0`` and takes float32 rays, so every spawned ray must start strictly on the
correct side of the surface it leaves.  We use pbrt-v4's conservative error bound for a point
re-evaluated from barycentrics (pbrt-v4 ``src/pbrt/shapes.h``, Triangle, and ``src/pbrt/ray.h``,
``OffsetRayOrigin``): the error box is ``gamma(7) * (|b0 p0| + |b1 p1| + |b2 p2|)``, the origin moves
by ``dot(|n|, err)`` along the geometric normal towards the side the ray leaves on, and each
coordinate is then rounded one ulp further away.
"""
from __future__ import annotations

import numpy as np

F32_EPS = np.float32(np.finfo(np.float32).eps * 0.5)  # pbrt's MachineEpsilon for float32


def gamma(n: int) -> np.float32:
    """pbrt's gamma(n) = n eps / (1 - n eps): bound on the relative error of n float32 operations."""
    return np.float32(n * F32_EPS / (1.0 - n * F32_EPS))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (N, 3) arrays: one contiguous product, then two column sums (faster
    than three strided column products, and than einsum)."""
    p = a * b
    return p[:, 0] + p[:, 1] + p[:, 2]


def scale(v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """v * s[:, None] for (N, 3) v and (N,) s, one column at a time: numpy's broadcast over a
    length-3 last axis runs several times slower than three column products."""
    o = np.empty(v.shape, np.result_type(v, s))
    for k in range(3):
        np.multiply(v[:, k], s, out=o[:, k])
    return o


def put_rows(dst: np.ndarray, idx: np.ndarray, src: np.ndarray):
    """dst[idx] = src for (N, 3) arrays, one column at a time (faster than a row scatter)."""
    for k in range(3):
        dst[:, k][idx] = src[:, k]


def take_rows(a, rows):
    """np.take(a, rows, axis=0), or None for an optional array that is None."""
    return None if a is None else np.take(a, rows, axis=0)


def lincomb(a: np.ndarray, x: np.ndarray, b: np.ndarray, y: np.ndarray, c: np.ndarray, z: np.ndarray) -> np.ndarray:
    """a[:, None] x + b[:, None] y + c[:, None] z for (N, 3) x, y, z, column by column (see scale)."""
    o = np.empty(x.shape, np.result_type(a, x, b, y, c, z))
    for k in range(3):
        col = o[:, k]
        np.multiply(a, x[:, k], out=col)
        col += b * y[:, k]
        col += c * z[:, k]
    return o


def matvec(a: np.ndarray, v) -> np.ndarray:
    """a @ v for (N, 3) a and one 3-vector v, without BLAS: numpy's OpenBLAS starts threads for
    (N, 3) products, which then compete with the frame's own chunk threads."""
    v = np.asarray(v)
    a = a.astype(np.result_type(a, v), copy=False)   # numpy 1.26 keeps float32 x float64-scalar in float32
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def matmul3(a: np.ndarray, m) -> np.ndarray:
    """a @ m for (N, 3) a and a 3x3 m, column by column (see matvec)."""
    m = np.asarray(m)
    a = a.astype(np.result_type(a, m), copy=False)   # as in matvec
    o = np.empty(a.shape, a.dtype)
    for k in range(3):
        o[:, k] = a[:, 0] * m[0, k] + a[:, 1] * m[1, k] + a[:, 2] * m[2, k]
    return o


def row_max(a: np.ndarray) -> np.ndarray:
    """Largest of three columns, without numpy's slow reduction over a length-3 axis."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays, written column by column (no stacked copy)."""
    o = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        np.multiply(a[:, i], b[:, j], out=o[:, k])
        o[:, k] -= a[:, j] * b[:, i]
    return o


def length(a: np.ndarray) -> np.ndarray:
    return np.sqrt(dot(a, a))


def safe_normalize(a: np.ndarray) -> np.ndarray:
    """Normalise rows; zero-length or non-finite rows become (0, 0, 1) instead of NaN."""
    n = length(a)
    good = np.isfinite(n) & (n > 0)
    with np.errstate(divide="ignore"):
        out = scale(a, np.where(good, 1 / np.where(good, n, 1), 0).astype(a.dtype, copy=False))
    if not good.all():
        out[~good] = (0.0, 0.0, 1.0)
    return out


def orthonormal_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent frame (t, b) for unit normals n (Duff et al. 2017, branchless; as in pbrt-v4)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0).astype(n.dtype)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] * n[:, 0] * a, sign * b, -sign * n[:, 0]], axis=1)
    bt = np.stack([b, sign + n[:, 1] * n[:, 1] * a, -n[:, 1]], axis=1)
    return t.astype(n.dtype, copy=False), bt.astype(n.dtype, copy=False)


def to_world(local: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    return lincomb(local[:, 0], t, local[:, 1], b, local[:, 2], n)


def to_local(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    return np.stack([dot(v, t), dot(v, b), dot(v, n)], axis=1)


def point_error_bound(b0, b1, b2, p0, p1, p2) -> np.ndarray:
    """Conservative absolute error (N,) of p = b0 p0 + b1 p1 + b2 p2 in float32 (pbrt-v4 Triangle).

    pbrt's bound is per axis; we keep its largest component as an isotropic bound.  An axis-aligned
    triangle at z = 0 has an exact z (per-axis bound 0), yet Embree's own t for a ray starting on
    its plane rounds with the magnitude of all coordinates, and with tnear fixed at 0 a hit at
    t = 0 counts: the isotropic bound keeps such origins strictly off the plane.
    """
    e = [np.abs(b0 * p0[:, k]) + np.abs(b1 * p1[:, k]) + np.abs(b2 * p2[:, k]) for k in range(3)]
    return gamma(7) * np.maximum(np.maximum(e[0], e[1]), e[2])


# The rounding of p + offset moves each coordinate by at most 2^-24 |p_i| <= (2/7) p_error / |n|_1 along
# the normal (p_error >= gamma(7) max|p_i|), so a 1.5x longer offset replaces pbrt's per-axis nextafter.
_OFFSET_SCALE = np.float32(1.5)


def offset_ray_origin(p: np.ndarray, p_error: np.ndarray, ng: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Move p off its surface towards the side of direction w (pbrt-v4 ``OffsetRayOrigin``).

    p, ng (unit geometric normal), w: float32 (N, 3); p_error: (N,) isotropic error bound.  The origin
    moves by p_error |n|_1 (the error box's extent along n), enlarged to cover the rounding of the
    addition.  Returns float32 origins.
    """
    an = np.abs(ng)
    d = (p_error * _OFFSET_SCALE) * (an[:, 0] + an[:, 1] + an[:, 2])
    d = np.where(dot(w, ng) < 0, -d, d).astype(np.float32, copy=False)
    return (p + scale(ng, d)).astype(np.float32, copy=False)


def luminance(rgb) -> np.ndarray:
    """Rec.709 luminance, Blender's default scene-linear space, of an (..., 3) array or of a sequence
    of its three channel arrays (the resampling passes keep f cos as separate columns)."""
    r, gr, b = (rgb[..., 0], rgb[..., 1], rgb[..., 2]) if isinstance(rgb, np.ndarray) else rgb
    return 0.2126 * r + 0.7152 * gr + 0.0722 * b


def transform_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return matmul3(p, m[:3, :3].T) + m[:3, 3]


def transform_normals(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Normals transform by the inverse transpose; a singular matrix falls back to the plain matrix."""
    a = m[:3, :3]
    try:
        nm = np.linalg.inv(a).T
    except np.linalg.LinAlgError:
        nm = a
    return matmul3(n, nm.T)
