"""Cycles' Noise Texture (``kernel/svm/noise.h``, ``fractal_noise.h``, ``noisetex.h``), vectorised.

Perlin gradient noise in 1-4 dimensions with Cycles' Jenkins hash (``util/hash.h``), its output
scales and its precision wrap (coordinates repeat every 100000), fBM over the octaves of Detail with
Roughness and Lacunarity (normalised or not), Distortion and the Color output's offset copies.
fBM, Multifractal, Hetero Terrain, Hybrid and Ridged Multifractal.  Arithmetic is float32, as
Cycles' (the corner weights are summed as one product form instead of nested lerps: a difference
in the last bits only).
"""
from __future__ import annotations

from itertools import product

import numpy as np

F32 = np.float32
U32 = np.uint32
SCALES = {1: 0.2500, 2: 0.6616, 3: 0.9820, 4: 0.8344}    # noise_scale1..4


def _rot(x, k):
    return (x << U32(k)) | (x >> U32(32 - k))


def _final(a, b, c):
    c ^= b; c -= _rot(b, 14)         # noqa: E702  (Bob Jenkins' lookup3 final(), line by line)
    a ^= c; a -= _rot(c, 11)         # noqa: E702
    b ^= a; b -= _rot(a, 25)         # noqa: E702
    c ^= b; c -= _rot(b, 16)         # noqa: E702
    a ^= c; a -= _rot(c, 4)          # noqa: E702
    b ^= a; b -= _rot(a, 14)         # noqa: E702
    c ^= b; c -= _rot(b, 24)         # noqa: E702
    return a, b, c


def _mix(a, b, c):
    a -= c; a ^= _rot(c, 4); c += b      # noqa: E702
    b -= a; b ^= _rot(a, 6); a += c      # noqa: E702
    c -= b; c ^= _rot(b, 8); b += a      # noqa: E702
    a -= c; a ^= _rot(c, 16); c += b     # noqa: E702
    b -= a; b ^= _rot(a, 19); a += c     # noqa: E702
    c -= b; c ^= _rot(b, 4); b += a      # noqa: E702
    return a, b, c


def hash_uint(*k) -> np.ndarray:
    """Cycles' hash_uint / hash_uint2 / hash_uint3 / hash_uint4 of uint32 arrays."""
    k = [np.asarray(x).astype(np.int64).astype(U32) for x in k]
    n = len(k)
    with np.errstate(over="ignore"):
        init = U32((0xDEADBEEF + (n << 2) + 13) & 0xFFFFFFFF)
        a = np.full(k[0].shape, init, U32)
        b, c = a.copy(), a.copy()
        if n == 1:
            a += k[0]
        elif n == 2:
            b += k[1]
            a += k[0]
        elif n == 3:
            c += k[2]
            b += k[1]
            a += k[0]
        else:
            a += k[0]
            b += k[1]
            c += k[2]
            a, b, c = _mix(a, b, c)
            a += k[3]
        a, b, c = _final(a, b, c)
    return c


def hash_float2_to_float(x, y) -> np.ndarray:
    """Cycles' hash_float2_to_float: the hash of the floats' bits, mapped to [0, 1]."""
    bx = np.asarray(x, F32).view(U32)
    by = np.asarray(y, F32).view(U32)
    return (hash_uint(bx, by).astype(F32) * F32(1.0 / 0xFFFFFFFF)).astype(F32)


def _grad(h, f):
    """Cycles' grad1..grad4 of hashes h and the corner offsets f (list of D arrays)."""
    d = len(f)
    h = h.astype(np.int64)
    if d == 1:
        hh = h & 15
        g = (1 + (hh & 7)).astype(F32)
        return np.where(hh & 8, -g, g) * f[0]
    if d == 2:
        hh = h & 7
        u = np.where(hh < 4, f[0], f[1])
        v = F32(2) * np.where(hh < 4, f[1], f[0])
        return np.where(hh & 1, -u, u) + np.where(hh & 2, -v, v)
    if d == 3:
        hh = h & 15
        u = np.where(hh < 8, f[0], f[1])
        vt = np.where((hh == 12) | (hh == 14), f[0], f[2])
        v = np.where(hh < 4, f[1], vt)
        return np.where(hh & 1, -u, u) + np.where(hh & 2, -v, v)
    hh = h & 31
    u = np.where(hh < 24, f[0], f[1])
    v = np.where(hh < 16, f[1], f[2])
    s = np.where(hh < 8, f[2], f[3])
    return np.where(hh & 1, -u, u) + np.where(hh & 2, -v, v) + np.where(hh & 4, -s, s)


def _fade(t):
    return t * t * t * (t * (t * F32(6) - F32(15)) + F32(10))


def perlin(p: list) -> np.ndarray:
    """Cycles' perlin_1d..4d at points p (list of D float32 arrays)."""
    cell = [np.floor(x) for x in p]
    frac = [(x - c).astype(F32) for x, c in zip(p, cell)]
    ints = [c.astype(np.int64) for c in cell]
    fades = [_fade(f) for f in frac]
    out = np.zeros(p[0].shape, F32)
    for corner in product((0, 1), repeat=len(p)):
        h = hash_uint(*[i + c for i, c in zip(ints, corner)])
        g = _grad(h, [f - F32(c) for f, c in zip(frac, corner)])
        w = np.ones(p[0].shape, F32)
        for f, c in zip(fades, corner):
            w = w * (f if c else F32(1) - f)
        out += w * g
    return out


def snoise(p: list) -> np.ndarray:
    """Cycles' snoise_1d..4d: signed noise in about [-1, 1], repeating every 100000."""
    q = [(np.fmod(x, F32(100000)) + F32(0.5) * (np.abs(x) >= F32(1000000))).astype(F32) for x in p]
    return (F32(SCALES[len(p)]) * perlin(q)).astype(F32)


def fbm(p: list, detail, roughness, lacunarity, normalize: bool) -> np.ndarray:
    """Cycles' noise_fbm, per point (detail, roughness, lacunarity: arrays or scalars)."""
    n = p[0].shape
    detail = np.broadcast_to(np.asarray(detail, F32), n)
    roughness = np.broadcast_to(np.asarray(roughness, F32), n)
    lacunarity = np.broadcast_to(np.asarray(lacunarity, F32), n)
    octaves = detail.astype(np.int64)        # float_to_int
    fscale = np.ones(n, F32)
    amp = np.ones(n, F32)
    maxamp = np.zeros(n, F32)
    total = np.zeros(n, F32)
    for i in range(int(octaves.max(initial=0)) + 1):
        on = i <= octaves
        t = snoise([fscale * x for x in p])
        total = np.where(on, total + t * amp, total)
        maxamp = np.where(on, maxamp + amp, maxamp)
        amp = np.where(on, amp * roughness, amp)
        fscale = np.where(on, fscale * lacunarity, fscale)
    rmd = (detail - np.floor(detail)).astype(F32)
    t = snoise([fscale * x for x in p])
    sum2 = total + t * amp
    with np.errstate(divide="ignore", invalid="ignore"):
        if normalize:
            a = F32(0.5) * total / maxamp + F32(0.5)
            b = F32(0.5) * sum2 / (maxamp + amp) + F32(0.5)
        else:
            a, b = total, sum2
    out = np.where(rmd != 0, (F32(1) - rmd) * a + rmd * b, a)
    return np.where(np.isfinite(out), out, 0).astype(F32)


def _arrays(n, *xs):
    return [np.broadcast_to(np.asarray(x, F32), n) for x in xs]


def multi_fractal(p, detail, roughness, lacunarity):
    """Cycles' noise_multi_fractal."""
    n = p[0].shape
    detail, roughness, lacunarity = _arrays(n, detail, roughness, lacunarity)
    octaves = detail.astype(np.int64)
    value, pwr = np.ones(n, F32), np.ones(n, F32)
    q = list(p)
    for i in range(int(octaves.max(initial=0)) + 1):
        on = i <= octaves
        value = np.where(on, value * (pwr * snoise(q) + F32(1)), value)
        pwr = np.where(on, pwr * roughness, pwr)
        q = [np.where(on, x * lacunarity, x) for x in q]
    rmd = detail - np.floor(detail)
    return np.where(rmd != 0, value * (rmd * pwr * snoise(q) + F32(1)), value).astype(F32)


def hetero_terrain(p, detail, roughness, lacunarity, offset):
    """Cycles' noise_hetero_terrain."""
    n = p[0].shape
    detail, roughness, lacunarity, offset = _arrays(n, detail, roughness, lacunarity, offset)
    octaves = detail.astype(np.int64)
    pwr = roughness.copy()
    value = offset + snoise(p)
    q = [x * lacunarity for x in p]
    for i in range(1, int(octaves.max(initial=0)) + 1):
        on = i <= octaves
        value = np.where(on, value + (snoise(q) + offset) * pwr * value, value)
        pwr = np.where(on, pwr * roughness, pwr)
        q = [np.where(on, x * lacunarity, x) for x in q]
    rmd = detail - np.floor(detail)
    return np.where(rmd != 0, value + rmd * ((snoise(q) + offset) * pwr * value), value).astype(F32)


def hybrid_multi_fractal(p, detail, roughness, lacunarity, offset, gain):
    """Cycles' noise_hybrid_multi_fractal."""
    n = p[0].shape
    detail, roughness, lacunarity, offset, gain = _arrays(n, detail, roughness, lacunarity, offset, gain)
    octaves = detail.astype(np.int64)
    pwr, value, weight = np.ones(n, F32), np.zeros(n, F32), np.ones(n, F32)
    q = list(p)
    for i in range(int(octaves.max(initial=0)) + 1):
        on = (weight > F32(0.001)) & (i <= octaves)
        weight = np.where(on, np.minimum(weight, F32(1)), weight)
        signal = (snoise(q) + offset) * pwr
        pwr = np.where(on, pwr * roughness, pwr)
        value = np.where(on, value + weight * signal, value)
        weight = np.where(on, weight * gain * signal, weight)
        q = [np.where(on, x * lacunarity, x) for x in q]
    rmd = detail - np.floor(detail)
    last = (rmd != 0) & (weight > F32(0.001))
    w = np.minimum(weight, F32(1))
    return np.where(last, value + rmd * w * ((snoise(q) + offset) * pwr), value).astype(F32)


def ridged_multi_fractal(p, detail, roughness, lacunarity, offset, gain):
    """Cycles' noise_ridged_multi_fractal."""
    n = p[0].shape
    detail, roughness, lacunarity, offset, gain = _arrays(n, detail, roughness, lacunarity, offset, gain)
    octaves = detail.astype(np.int64)
    pwr = roughness.copy()
    signal = offset - np.abs(snoise(p))
    signal = signal * signal
    value, weight = signal.copy(), np.ones(n, F32)
    q = list(p)
    for i in range(1, int(octaves.max(initial=0)) + 1):
        on = i <= octaves
        q = [np.where(on, x * lacunarity, x) for x in q]
        weight = np.where(on, np.clip(signal * gain, 0, 1), weight)
        s2 = offset - np.abs(snoise(q))
        s2 = s2 * s2 * weight
        signal = np.where(on, s2, signal)
        value = np.where(on, value + s2 * pwr, value)
        pwr = np.where(on, pwr * roughness, pwr)
    return value.astype(F32)


def noise_select(p, detail, roughness, lacunarity, offset, gain, kind: str, normalize: bool):
    """Cycles' noise_select over the Noise Texture's types."""
    if kind == "FBM":
        return fbm(p, detail, roughness, lacunarity, normalize)
    if kind == "MULTIFRACTAL":
        out = multi_fractal(p, detail, roughness, lacunarity)
    elif kind == "HETERO_TERRAIN":
        out = hetero_terrain(p, detail, roughness, lacunarity, offset)
    elif kind == "HYBRID_MULTIFRACTAL":
        out = hybrid_multi_fractal(p, detail, roughness, lacunarity, offset, gain)
    elif kind == "RIDGED_MULTIFRACTAL":
        out = ridged_multi_fractal(p, detail, roughness, lacunarity, offset, gain)
    else:
        raise ValueError(f"unknown noise type {kind!r}")
    return np.where(np.isfinite(out), out, 0).astype(F32)


def _offset(seed: float, k: int, dims: int):
    """Cycles' random_float{D}_offset(seed) component k (1D: random_float_offset)."""
    if dims == 1:
        bits = np.asarray([seed], F32).view(U32)
        return F32(100) + (hash_uint(bits).astype(F32) * F32(1.0 / 0xFFFFFFFF))[0] * F32(100)
    return F32(100) + hash_float2_to_float([seed], [float(k)])[0] * F32(100)


def noise_texture(vector, w, scale, detail, roughness, lacunarity, distortion, dims: int, normalize: bool,
                  kind: str = "FBM", offset=0.0, gain=1.0):
    """Cycles' svm_node_tex_noise: (Fac (N,), Color (N, 3)) float32."""
    vector = np.asarray(vector, F32)
    scale = np.asarray(scale, F32)
    v = vector * scale[:, None] if scale.ndim else vector * scale
    ww = np.asarray(w, F32) * scale
    detail = np.clip(np.asarray(detail, F32), 0, 15)
    roughness = np.maximum(np.asarray(roughness, F32), 0)
    if dims == 1:
        p = [np.broadcast_to(ww, (len(v),)).astype(F32)]
    elif dims == 4:
        p = [v[:, 0], v[:, 1], v[:, 2], np.broadcast_to(ww, (len(v),)).astype(F32)]
    else:
        p = [v[:, k] for k in range(dims)]
    dist = np.broadcast_to(np.asarray(distortion, F32), p[0].shape)
    if np.any(dist != 0):
        seeds = [0.0] if dims == 1 else [float(k) for k in range(dims)]
        shifted = [snoise([x + _offset(s, j, dims) for j, x in enumerate(p)]) for s in seeds] if dims > 1 else \
            [snoise([p[0] + _offset(0.0, 0, 1)])]
        p = [x + d * dist for x, d in zip(p, shifted)]
    def select(q):
        return noise_select(q, detail, roughness, lacunarity, offset, gain, kind, normalize)
    fac = select(p)
    first = 1 if dims == 1 else dims     # the colour offsets' seeds follow the distortion's
    g = select([x + _offset(float(first), j, dims) for j, x in enumerate(p)])
    b = select([x + _offset(float(first + 1), j, dims) for j, x in enumerate(p)])
    return fac, np.stack([fac, g, b], axis=1)


def wave_texture(co, scale, distortion, detail, dscale, droughness, phase, wave_type: str, bands: str,
                 rings: str, profile: str) -> np.ndarray:
    """Cycles' svm_wave (Wave Texture): (N,) float32."""
    p = np.asarray(co, F32) * np.asarray(scale, F32)[:, None]
    p = (p + F32(0.000001)) * F32(0.999999)
    if wave_type == "BANDS":
        if bands == "DIAGONAL":
            n = (p[:, 0] + p[:, 1] + p[:, 2]) * F32(10)
        else:
            n = p[:, "XYZ".index(bands)] * F32(20)
    else:
        rp = p.copy()
        if rings != "SPHERICAL":
            rp[:, "XYZ".index(rings)] = 0
        n = np.sqrt((rp * rp).sum(axis=1)) * F32(20)
    n = n + np.asarray(phase, F32)
    distortion = np.broadcast_to(np.asarray(distortion, F32), n.shape)
    if np.any(distortion != 0):
        ds = np.asarray(dscale, F32)
        q = p * (ds[:, None] if ds.ndim else ds)
        n = n + distortion * (fbm([q[:, 0], q[:, 1], q[:, 2]], detail, droughness, 2.0, True) * F32(2) - F32(1))
    if profile == "SIN":
        out = F32(0.5) + F32(0.5) * np.sin(n - F32(np.pi / 2))
    elif profile == "SAW":
        n = n / F32(2 * np.pi)
        out = n - np.floor(n)
    else:
        n = n / F32(2 * np.pi)
        out = np.abs(n - np.floor(n + F32(0.5))) * F32(2)
    return np.where(np.isfinite(out), out, 0).astype(F32)


# -- Voronoi Texture (kernel/svm/voronoi.h), 2D and 3D ---------------------------------------------
I32 = np.int32


def _pcg(v: list) -> list:
    """Cycles' hash_pcg2d_i / hash_pcg3d_i on int32 arrays (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        v = [x.astype(I32) * I32(1664525) + I32(1013904223) for x in v]
        if len(v) == 2:
            v[0] = v[0] + v[1] * I32(1664525)
            v[1] = v[1] + v[0] * I32(1664525)
            v = [x ^ (x >> I32(16)) for x in v]
            v[0] = v[0] + v[1] * I32(1664525)
            v[1] = v[1] + v[0] * I32(1664525)
        else:
            v[0] = v[0] + v[1] * v[2]
            v[1] = v[1] + v[2] * v[0]
            v[2] = v[2] + v[0] * v[1]
            v = [x ^ (x >> I32(16)) for x in v]
            v[0] = v[0] + v[1] * v[2]
            v[1] = v[1] + v[2] * v[0]
            v[2] = v[2] + v[0] * v[1]
    return [x & I32(0x7FFFFFFF) for x in v]


def _cell_hash(cell: list) -> list:
    """Cycles' hash_int2_to_float2 / hash_int3_to_float3: components in [0, 1]."""
    return [x.astype(F32) * F32(1.0 / 0x7FFFFFFF) for x in _pcg(cell)]


def _cells(coord: list):
    """Each point's cell corner (float), position in its cell, and cell index (int32)."""
    cell_f = [np.floor(x) for x in coord]
    return cell_f, [(x - c).astype(F32) for x, c in zip(coord, cell_f)], [c.astype(np.int64).astype(I32) for c in cell_f]


def _colour_hash(cell: list) -> list:
    """The cell colour: hash_int3_to_float3, of (x, y, 0) in 2D (hash_int2_to_float3)."""
    return _cell_hash(cell if len(cell) == 3 else list(cell) + [np.zeros_like(cell[0])])


def _distance(a: list, b: list, metric: str, exponent, bound=False):
    d = [np.abs(x - y) for x, y in zip(a, b)]
    if metric == "EUCLIDEAN":
        s = sum(x * x for x in d)
        return s if bound else np.sqrt(s)
    if metric == "MANHATTAN":
        return sum(d)
    if metric == "CHEBYCHEV":
        out = d[0]
        for x in d[1:]:
            out = np.maximum(out, x)
        return out
    s = sum(np.power(x, exponent) for x in d)
    return s if bound else np.power(s, F32(1) / exponent)


def _offsets(dims: int, r: int):
    """Cell offsets in Cycles' loop order (the last axis outermost)."""
    rng = range(-r, r + 1)
    return [tuple(reversed(o)) for o in product(rng, repeat=dims)]


def _smoothstep(x):
    t = np.clip(x, 0, 1)
    return np.where(x < 0, 0, np.where(x >= 1, 1, (F32(3) - F32(2) * t) * (t * t))).astype(F32)


def _lerp(a, b, t):
    return a + t * (b - a)


def _voronoi_octave(coord: list, feature: str, metric: str, exponent, randomness, smoothness):
    """voronoi_f1 / voronoi_f2 / voronoi_smooth_f1 at coord: (distance, colour list, position list)."""
    dims = len(coord)
    cell_f, local, cell = _cells(coord)
    n = coord[0].shape
    if feature == "SMOOTH_F1":
        sd = np.zeros(n, F32)
        sc = [np.zeros(n, F32) for _ in range(3)]
        sp = [np.zeros(n, F32) for _ in range(dims)]
        h = None
        for off in _offsets(dims, 2):
            hashed = _cell_hash([c + I32(o) for c, o in zip(cell, off)])
            point = [F32(o) + hv * randomness for o, hv in zip(off, hashed)]
            d = _distance(point, local, metric, exponent)
            h = np.ones(n, F32) if h is None else _smoothstep(F32(0.5) + F32(0.5) * (sd - d) / smoothness)
            corr = smoothness * h * (F32(1) - h)
            sd = _lerp(sd, d, h) - corr
            corr = corr / (F32(1) + F32(3) * smoothness)
            colour = hashed if dims == 3 else _colour_hash([c + I32(o) for c, o in zip(cell, off)])
            sc = [_lerp(a, b, h) - corr for a, b in zip(sc, colour)]
            sp = [_lerp(a, b, h) - corr for a, b in zip(sp, point)]
        return sd, sc, [c + p for c, p in zip(cell_f, sp)]
    best = [np.full(n, np.finfo(F32).max, F32), np.full(n, np.finfo(F32).max, F32)]
    off_best = [[np.zeros(n, I32) for _ in range(dims)] for _ in range(2)]
    pos_best = [[np.zeros(n, F32) for _ in range(dims)] for _ in range(2)]
    for off in _offsets(dims, 1):
        hashed = _cell_hash([c + I32(o) for c, o in zip(cell, off)])
        point = [F32(o) + hv * randomness for o, hv in zip(off, hashed)]
        if feature == "F2":
            d = _distance(point, local, metric, exponent)
            first = d < best[0]
            second = ~first & (d < best[1])
            best[1] = np.where(first, best[0], np.where(second, d, best[1]))
            off_best[1] = [np.where(first, a, np.where(second, I32(o), b)) for a, b, o in zip(off_best[0], off_best[1], off)]
            pos_best[1] = [np.where(first, a, np.where(second, q, b)) for a, b, q in zip(pos_best[0], pos_best[1], point)]
            best[0] = np.where(first, d, best[0])
            off_best[0] = [np.where(first, I32(o), a) for a, o in zip(off_best[0], off)]
            pos_best[0] = [np.where(first, q, a) for a, q in zip(pos_best[0], point)]
        else:
            d = _distance(point, local, metric, exponent, bound=True)
            first = d < best[0]
            best[0] = np.where(first, d, best[0])
            off_best[0] = [np.where(first, I32(o), a) for a, o in zip(off_best[0], off)]
            pos_best[0] = [np.where(first, q, a) for a, q in zip(pos_best[0], point)]
    k = 1 if feature == "F2" else 0
    dist = best[1] if feature == "F2" else _distance(pos_best[0], local, metric, exponent)
    colour = _colour_hash([c + o for c, o in zip(cell, off_best[k])])
    return dist.astype(F32), colour, [p + c for p, c in zip(pos_best[k], cell_f)]


def voronoi_texture(vector, scale, detail, roughness, lacunarity, smoothness, exponent, randomness,
                    dims: int, feature: str, metric: str, normalize: bool):
    """Cycles' svm_node_tex_voronoi for 2D and 3D F1, F2 and Smooth F1 (fractal_voronoi_x_fx):
    (Distance (N,), Color (N, 3), Position (N, 3)) float32."""
    def scalar(x):
        x = np.asarray(x, F32)
        if x.ndim and np.ptp(x) != 0:
            raise ValueError("Voronoi parameters must be constant over the surface")
        return F32(x.ravel()[0] if x.ndim else x)
    scale_a = np.asarray(scale, F32)
    detail, roughness, lacunarity = np.clip(scalar(detail), 0, 15), np.clip(scalar(roughness), 0, 1), scalar(lacunarity)
    smoothness = np.clip(scalar(smoothness) / F32(2), 0, F32(0.5))
    exponent, randomness = scalar(exponent), np.clip(scalar(randomness), 0, 1)
    v = np.asarray(vector, F32) * (scale_a[:, None] if scale_a.ndim else scale_a)
    coord = [v[:, k] for k in range(dims)]
    n = coord[0].shape
    half = [np.full(n, F32(0.5) + F32(0.5) * randomness)] * dims
    zero = [np.zeros(n, F32)] * dims
    max_distance = _distance(zero, half, metric, exponent) * (F32(2) if feature == "F2" else F32(1))
    if feature == "SMOOTH_F1" and smoothness == 0:
        feature = "F1"
    amplitude, max_amp, sc = F32(1), F32(0), F32(1)
    dist = np.zeros(n, F32)
    colour = [np.zeros(n, F32) for _ in range(3)]
    pos = [np.zeros(n, F32) for _ in range(dims)]
    zero_input = detail == 0 or roughness == 0
    for i in range(int(np.ceil(detail)) + 1):
        d, c, p = _voronoi_octave([x * sc for x in coord], feature, metric, exponent, randomness, smoothness)
        if zero_input:
            max_amp, dist, colour, pos = F32(1), d, c, p
            break
        if i <= detail:
            max_amp = max_amp + amplitude
            dist = dist + d * amplitude
            colour = [a + b * amplitude for a, b in zip(colour, c)]
            pos = [_lerp(a, b / sc, amplitude) for a, b in zip(pos, p)]
            sc = sc * lacunarity
            amplitude = amplitude * roughness
        else:
            rem = detail - np.floor(detail)
            if rem != 0:
                max_amp = _lerp(max_amp, max_amp + amplitude, rem)
                dist = _lerp(dist, dist + d * amplitude, rem)
                colour = [_lerp(a, a + b * amplitude, rem) for a, b in zip(colour, c)]
                pos = [_lerp(a, _lerp(a, b / sc, amplitude), rem) for a, b in zip(pos, p)]
    if normalize:
        dist = dist / (max_amp * max_distance)
        colour = [x / max_amp for x in colour]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = scale_a if scale_a.ndim else np.full(n, scale_a)
        pos = [np.where(s != 0, x / np.where(s != 0, s, 1), 0) for x in pos]
    if dims == 2:
        pos = pos + [np.zeros(n, F32)]
    fix = lambda x: np.where(np.isfinite(x), x, 0).astype(F32)     # noqa: E731
    return fix(dist), fix(np.stack(colour, axis=1)), fix(np.stack(pos, axis=1))


# -- White Noise, Magic and Brick Textures (white_noise.h, magic.h, brick.h) -----------------------
def _bits(x):
    return np.asarray(x, F32).view(U32)


def _hash_floats(*k) -> np.ndarray:
    """Cycles' hash_float_to_float .. hash_float4_to_float: [0, 1]."""
    return (hash_uint(*[_bits(x) for x in k]).astype(F32) * F32(1.0 / 0xFFFFFFFF)).astype(F32)


def white_noise(vector, w, dims: int):
    """Cycles' svm_node_tex_white_noise: (Value (N,), Color (N, 3))."""
    v = np.asarray(vector, F32)
    n = len(v)
    w = np.broadcast_to(np.asarray(w, F32), (n,))
    one, two = np.ones(n, F32), np.full(n, 2, F32)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    if dims == 1:
        value = _hash_floats(w)
        color = [value, _hash_floats(w, one), _hash_floats(w, two)]
    elif dims == 2:
        value = _hash_floats(x, y)
        color = [value, _hash_floats(x, y, one), _hash_floats(x, y, two)]
    elif dims == 3:
        value = _hash_floats(x, y, z)
        color = [value, _hash_floats(x, y, z, one), _hash_floats(x, y, z, two)]
    else:
        value = _hash_floats(x, y, z, w)
        color = [value, _hash_floats(z, x, w, y), _hash_floats(w, z, y, x)]
    return value, np.stack(color, axis=1)


def magic(co, scale, depth: int, distortion):
    """Cycles' svm_magic: Color (N, 3); Fac is its average."""
    p = np.asarray(co, F32)
    scale = np.asarray(scale, F32)
    d = np.broadcast_to(np.asarray(distortion, F32), (len(p),)).astype(F32)
    two_pi = F32(2 * np.pi)
    px, py, pz = (np.fmod(p[:, k] * scale, two_pi) for k in range(3))
    x = np.sin((px + py + pz) * F32(5))
    y = np.cos((-px + py - pz) * F32(5))
    z = -np.cos((-px - py + pz) * F32(5))
    steps = [("y", lambda x, y, z: -np.cos(x - y + z)), ("x", lambda x, y, z: np.cos(x - y - z)),
             ("z", lambda x, y, z: np.sin(-x - y - z)), ("x", lambda x, y, z: -np.cos(-x + y - z)),
             ("y", lambda x, y, z: -np.sin(-x + y + z)), ("y", lambda x, y, z: -np.cos(-x + y + z)),
             ("x", lambda x, y, z: np.cos(x + y + z)), ("z", lambda x, y, z: np.sin(x + y - z)),
             ("x", lambda x, y, z: -np.cos(-x - y + z)), ("y", lambda x, y, z: -np.sin(x - y + z))]
    if depth > 0:
        x, y, z = x * d, y * d, z * d
        for k, (axis, f) in enumerate(steps[:min(depth, 10)]):
            val = f(x, y, z) * d
            x, y, z = (val, y, z) if axis == "x" else (x, val, z) if axis == "y" else (x, y, val)
    with np.errstate(divide="ignore", invalid="ignore"):
        dd = np.where(d != 0, d * F32(2), F32(1))
        x, y, z = x / dd, y / dd, z / dd
    out = np.stack([F32(0.5) - x, F32(0.5) - y, F32(0.5) - z], axis=1)
    return np.where(np.isfinite(out), out, 0).astype(F32)


def _brick_noise(n: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        n = (n.astype(U32) + U32(1013)) & U32(0x7FFFFFFF)
        n = (n >> U32(13)) ^ n
        nn = (n * (n * n * U32(60493) + U32(19990303)) + U32(1376312589)) & U32(0x7FFFFFFF)
    return (F32(0.5) * (nn.astype(F32) / F32(1073741824))).astype(F32)


def brick(co, color1, color2, mortar_color, scale, mortar_size, mortar_smooth, bias, brick_width, row_height,
          offset_amount: float, offset_frequency: int, squash_amount: float, squash_frequency: int):
    """Cycles' svm_node_tex_brick: (Color (N, 3), Fac (N,))."""
    p = np.asarray(co, F32) * np.asarray(scale, F32)[:, None]
    n = len(p)
    bw = np.broadcast_to(np.asarray(brick_width, F32), (n,)).astype(F32)
    rh = np.broadcast_to(np.asarray(row_height, F32), (n,)).astype(F32)
    with np.errstate(divide="ignore", invalid="ignore"):
        rownum = np.floor(np.nan_to_num(p[:, 1] / rh)).astype(np.int64)
        offset = np.zeros(n, F32)
        if offset_frequency and squash_frequency:
            bw = np.where(rownum % squash_frequency != 0, bw, bw * F32(squash_amount)).astype(F32)
            offset = np.where(rownum % offset_frequency != 0, F32(0), bw * F32(offset_amount)).astype(F32)
        bricknum = np.floor(np.nan_to_num((p[:, 0] + offset) / bw)).astype(np.int64)
    x = (p[:, 0] + offset) - bw * bricknum.astype(F32)
    y = p[:, 1] - rh * rownum.astype(F32)
    key = (((rownum << 16) + (bricknum & 0xFFFF)) & 0xFFFFFFFF).astype(U32)
    tint = np.clip(_brick_noise(key) + np.asarray(bias, F32), 0, 1).astype(F32)
    min_dist = np.minimum(np.minimum(x, y), np.minimum(bw - x, rh - y))
    ms = np.broadcast_to(np.asarray(mortar_size, F32), (n,))
    smooth = np.broadcast_to(np.asarray(mortar_smooth, F32), (n,))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (F32(1) - min_dist / ms) / smooth
        ss = np.where(t <= 0, F32(0), np.where(t >= 1, F32(1), F32(3) * t * t - F32(2) * t * t * t))
    f = np.where(min_dist >= ms, F32(0), np.where(smooth == 0, F32(1), ss)).astype(F32)
    c1 = np.asarray(color1, F32)
    c1 = np.where((f != 1)[:, None], (F32(1) - tint)[:, None] * c1 + tint[:, None] * np.asarray(color2, F32), c1)
    color = c1 * (F32(1) - f)[:, None] + np.asarray(mortar_color, F32) * f[:, None]
    return np.where(np.isfinite(color), color, 0).astype(F32), np.where(np.isfinite(f), f, 0).astype(F32)


def _voronoi_distance_to_edge(coord: list, randomness):
    """Cycles' voronoi_distance_to_edge (2D / 3D)."""
    dims = len(coord)
    cell_f, local, cell = _cells(coord)
    n = coord[0].shape
    vectors = []
    for off in _offsets(dims, 1):
        hashed = _cell_hash([c + I32(o) for c, o in zip(cell, off)])
        vectors.append([F32(o) + hv * randomness - lp for o, hv, lp in zip(off, hashed, local)])
    best = np.full(n, np.finfo(F32).max, F32)
    closest = [np.zeros(n, F32) for _ in range(dims)]
    for v in vectors:
        d = sum(x * x for x in v)
        take = d < best
        best = np.where(take, d, best)
        closest = [np.where(take, a, b) for a, b in zip(v, closest)]
    out = np.full(n, np.finfo(F32).max, F32)
    for v in vectors:
        perp = [a - b for a, b in zip(v, closest)]
        length2 = sum(x * x for x in perp)
        ok = length2 > F32(0.0001)
        inv = F32(1) / np.sqrt(np.where(ok, length2, 1))
        dist = sum((a + b) / F32(2) * p * inv for a, b, p in zip(closest, v, perp))
        out = np.where(ok, np.minimum(out, dist), out)
    return out.astype(F32)


def _voronoi_n_sphere_radius(coord: list, randomness):
    """Cycles' voronoi_n_sphere_radius (2D / 3D)."""
    dims = len(coord)
    cell_f, local, cell = _cells(coord)
    n = coord[0].shape
    best = np.full(n, np.finfo(F32).max, F32)
    closest = [np.zeros(n, F32) for _ in range(dims)]
    closest_off = [np.zeros(n, I32) for _ in range(dims)]
    for off in _offsets(dims, 1):
        hashed = _cell_hash([c + I32(o) for c, o in zip(cell, off)])
        point = [F32(o) + hv * randomness for o, hv in zip(off, hashed)]
        d = sum((p - lp) * (p - lp) for p, lp in zip(point, local))
        take = d < best
        best = np.where(take, d, best)
        closest = [np.where(take, p, c) for p, c in zip(point, closest)]
        closest_off = [np.where(take, I32(o), c) for o, c in zip(off, closest_off)]
    best = np.full(n, np.finfo(F32).max, F32)
    other = [np.zeros(n, F32) for _ in range(dims)]
    for off in _offsets(dims, 1):
        if not any(off):
            continue
        o = [I32(a) + b for a, b in zip(off, closest_off)]
        hashed = _cell_hash([c + a for c, a in zip(cell, o)])
        point = [a.astype(F32) + hv * randomness for a, hv in zip(o, hashed)]
        d = sum((a - b) * (a - b) for a, b in zip(closest, point))
        take = d < best
        best = np.where(take, d, best)
        other = [np.where(take, p, q) for p, q in zip(point, other)]
    return (np.sqrt(sum((a - b) * (a - b) for a, b in zip(other, closest))) / F32(2)).astype(F32)


def voronoi_edges(vector, scale, detail, roughness, lacunarity, randomness, dims: int, feature: str,
                  normalize: bool) -> np.ndarray:
    """Cycles' Voronoi Distance to Edge (fractal_voronoi_distance_to_edge) and N-Sphere Radius, 2D/3D."""
    s = np.asarray(scale, F32)
    v = np.asarray(vector, F32) * (s[:, None] if s.ndim else s)
    coord = [v[:, k] for k in range(dims)]
    randomness = np.clip(F32(np.asarray(randomness, F32).ravel()[0]), 0, 1)
    if feature == "N_SPHERE_RADIUS":
        return _voronoi_n_sphere_radius(coord, randomness)
    detail = np.clip(F32(np.asarray(detail, F32).ravel()[0]), 0, 15)
    roughness = np.clip(F32(np.asarray(roughness, F32).ravel()[0]), 0, 1)
    lacunarity = F32(np.asarray(lacunarity, F32).ravel()[0])
    max_distance = F32(0.5) + F32(0.5) * randomness
    amplitude, max_amp, sc = F32(1), max_distance, F32(1)
    n = coord[0].shape
    distance = np.full(n, F32(8))
    zero_input = detail == 0 or roughness == 0
    for i in range(int(np.ceil(detail)) + 1):
        octave = _voronoi_distance_to_edge([x * sc for x in coord], randomness)
        if zero_input:
            distance = octave
            break
        if i <= detail:
            max_amp = _lerp(max_amp, max_distance / sc, amplitude)
            distance = _lerp(distance, np.minimum(distance, octave / sc), amplitude)
            sc = sc * lacunarity
            amplitude = amplitude * roughness
        else:
            rem = detail - np.floor(detail)
            if rem != 0:
                lerp_amp = _lerp(max_amp, max_distance / sc, amplitude)
                max_amp = _lerp(max_amp, lerp_amp, rem)
                lerp_d = _lerp(distance, np.minimum(distance, octave / sc), amplitude)
                distance = _lerp(distance, np.minimum(distance, lerp_d), rem)
    if normalize:
        distance = distance / max_amp
    return np.where(np.isfinite(distance), distance, 0).astype(F32)
