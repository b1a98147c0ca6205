"""Generator of Cycles' microfacet albedo lookup tables, computed with our own microfacet.sample.

Each table is the quantity cycles_precompute.cpp defines, on exactly its grid and layout:

    ggx_E[mu, rough]              albedo of a GGX reflection closure without Fresnel (32 x 32)
    ggx_Eavg[rough]               its cosine-weighted average over mu: mean of 2 mu E (32)
    ggx_glass_E[z, mu, rough]     albedo of a GGX glass closure, dielectric Fresnel, ior(z) > 1 (16^3)
    ggx_glass_Eavg[z, rough]      its average over mu (16 x 16)
    ggx_glass_inv_E, _inv_Eavg    the same for 1 / ior(z)
    ggx_gen_schlick_ior_s         mean F0..F90 interpolation factor s of the generalised Schlick
                                  Fresnel in its "real Fresnel" mode (exponent < 0), ior(z) (16^3)
    ggx_gen_schlick_s             the same for exponent 5 (1 - z) / z, ior 1 (16^3)

Grid (Cycles): rough = clamp(x / (nx - 1), 1e-4, 1), mu = clamp(y / (ny - 1), 1e-4, 1) (the
averages draw mu as a fourth random number instead), z = clamp(k / (nz - 1), 1e-4, 0.99), and
ior(z) = ior_from_F0(z^4).  The view direction is (sqrt(1 - mu^2), 0, mu); an entry is the mean
over samples of value/pdf (avg. over channels) or value.x/value.y (the s tables), 0 where sample
returns pdf 0, saturated.  Cycles uses 2^20..2^26 Owen-scrambled Sobol samples per entry; here a
digitally shifted Sobol net of SAMPLES[name] points per entry (the same points for every entry),
which reaches about 1e-3 of the converged value.  The tables are read through microfacet_lut.lookup
(re-exported here) from data/microfacet_tables.npz, written by `main` (`python3 build.py tables`).
"""
from __future__ import annotations

import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import microfacet as mf
from .microfacet_lut import TABLE_SHAPES, TABLES_PATH, clear_cache, load_tables, lookup, lookup_array

__all__ = ["TABLE_SHAPES", "TABLES_PATH", "SAMPLES", "lookup", "lookup_array", "load_tables",
           "generate", "generate_entries", "generate_all", "main", "ior_parametrization", "sobol"]

# Samples per entry (powers of two: complete Sobol nets).
SAMPLES = {
    "ggx_E": 1 << 14,
    "ggx_Eavg": 1 << 16,
    "ggx_glass_E": 1 << 15,
    "ggx_glass_Eavg": 1 << 17,
    "ggx_glass_inv_E": 1 << 15,
    "ggx_glass_inv_Eavg": 1 << 17,
    "ggx_gen_schlick_ior_s": 1 << 13,
    "ggx_gen_schlick_s": 1 << 13,
}
# Count refractions that leave on the viewer's side, as the Cycles code that computed the shipped
# tables did (see the module docstring); False gives the albedo of the current microfacet.sample.
LEGACY_REFRACTION = True
ROWS_PER_BATCH = 1 << 18   # sample rows per call of microfacet.sample
THREADS = 2


def ior_parametrization(z):
    """cycles_precompute.cpp: ior_from_F0(z^4), covering 1..inf with most entries at 1..2."""
    return mf.ior_from_f0(np.asarray(z, np.float64) ** 4)


# --- Sobol points ----------------------------------------------------------------------------
# (degree s, coefficients a, initial m) of dimensions 2..4 from Joe & Kuo (new-joe-kuo-6.21201);
# dimension 1 is the van der Corput sequence.
_SOBOL_PARAMS = [(1, 0, (1,)), (2, 1, (1, 3)), (3, 1, (1, 3, 1))]
_BITS = 32


def _direction_numbers(dim: int) -> np.ndarray:
    v = np.zeros((dim, _BITS), np.uint64)
    v[0] = [1 << (_BITS - 1 - k) for k in range(_BITS)]
    for d in range(1, dim):
        s, a, m0 = _SOBOL_PARAMS[d - 1]
        m = list(m0)
        for k in range(s, _BITS):
            new = m[k - s] ^ (m[k - s] << s)
            for j in range(1, s):
                if (a >> (s - 1 - j)) & 1:
                    new ^= m[k - j] << j
            m.append(new)
        v[d] = [m[k] << (_BITS - 1 - k) for k in range(_BITS)]
    return v


def sobol(n: int, dim: int, seed: int = 0) -> np.ndarray:
    """The first n points (n a power of two: a (t, m, s)-net) of the dim-dimensional (<= 4) Sobol
    sequence, digitally shifted by a random 32-bit word per dimension from `seed`; (n, dim) in [0, 1)."""
    if dim > 1 + len(_SOBOL_PARAMS):
        raise ValueError("sobol: at most 4 dimensions")
    v = _direction_numbers(dim)
    i = np.arange(n, dtype=np.uint64)
    x = np.zeros((n, dim), np.uint64)
    for bit in range(max(1, int(n - 1).bit_length())):
        on = ((i >> np.uint64(bit)) & np.uint64(1)).astype(bool)
        x[on] ^= v[:, bit]
    shift = np.random.default_rng(seed).integers(0, 1 << _BITS, size=dim, dtype=np.uint64)
    return (x ^ shift).astype(np.float64) / float(1 << _BITS)


# --- Entries ---------------------------------------------------------------------------------

def _kind(name: str) -> str:
    return {"ggx_E": "E", "ggx_Eavg": "Eavg", "ggx_glass_E": "E", "ggx_glass_Eavg": "Eavg",
            "ggx_glass_inv_E": "E", "ggx_glass_inv_Eavg": "Eavg", "ggx_gen_schlick_ior_s": "s",
            "ggx_gen_schlick_s": "s"}[name]


def _grid(name: str):
    """(nx, ny, nz) of a table, as Cycles' PrecomputeTerm."""
    shape = TABLE_SHAPES[name]
    if name.endswith("Eavg"):
        return (shape[0], 1, 1) if len(shape) == 1 else (shape[1], 1, shape[0])
    return (shape[1], shape[0], 1) if len(shape) == 2 else (shape[2], shape[1], shape[0])


def entry_parameters(name: str, flat=None):
    """(rough, mu or None, z) of the entries (flat indices into the stored array, all by default),
    with Cycles' clamps."""
    nx, ny, nz = _grid(name)
    flat = np.arange(nx * ny * nz) if flat is None else np.asarray(flat, np.int64)
    x = flat % nx
    y = (flat // nx) % ny
    k = flat // (nx * ny)
    rough = np.clip(x / (nx - 1), 1e-4, 1.0)
    mu = None if ny == 1 else np.clip(y / (ny - 1), 1e-4, 1.0)
    z = np.zeros(flat.shape) if nz == 1 else np.clip(k / (nz - 1), 1e-4, 0.99)
    return rough, mu, z


def _lobes(name: str, rough: np.ndarray, z: np.ndarray) -> mf.MicrofacetLobe:
    """The closure of cycles_precompute.cpp's precompute_* for each row."""
    n = rough.shape[0]
    alpha = rough * rough
    if name in ("ggx_E", "ggx_Eavg"):
        return mf.MicrofacetLobe.make(n, mf.REFLECT, alpha, ior=1.0, fresnel=mf.FRESNEL_NONE)
    if name.startswith("ggx_glass"):
        ior = ior_parametrization(z)
        if "_inv_" in name:
            ior = 1.0 / ior
        return mf.MicrofacetLobe.make(n, mf.GLASS, alpha, ior=ior, fresnel=mf.FRESNEL_DIELECTRIC)
    if name == "ggx_gen_schlick_ior_s":
        ior, exponent = ior_parametrization(z), -1.0
    else:   # ggx_gen_schlick_s: 0..1 remapped to 0..inf, 0.5 -> 5
        ior, exponent = 1.0, 5.0 * ((1.0 - z) / z)
    return mf.MicrofacetLobe.make(n, mf.REFLECT, alpha, ior=ior, fresnel=mf.FRESNEL_GENERALIZED_SCHLICK,
                                  f0=(0.0, 1.0, 0.0), f90=(1.0, 1.0, 0.0), exponent=exponent)


def _batch_means(name: str, rough, mu, z, pts: np.ndarray, legacy: bool) -> np.ndarray:
    """Mean estimator value of each entry over the points pts (S, 3 or 4)."""
    m, s = rough.shape[0], pts.shape[0]
    rep = lambda a: np.repeat(a, s)          # noqa: E731
    r = rep(rough)
    u = np.tile(pts, (m, 1))
    cos = u[:, 3] if mu is None else rep(mu)
    v = np.stack([np.sqrt(np.maximum(1.0 - cos * cos, 0.0)), np.zeros_like(cos), cos], axis=1)
    _l, value, pdf, _sing, _tr = mf.sample(_lobes(name, r, rep(z)), v, u[:, :3], legacy_refraction=legacy)
    value = value.astype(np.float64)
    pdf = pdf.astype(np.float64)
    ok = pdf != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        if _kind(name) == "s":
            est = np.where(ok, np.clip(np.nan_to_num(value[:, 0] / value[:, 1]), 0.0, 1.0), 0.0)
        else:
            est = np.where(ok, value.mean(axis=1) / np.where(ok, pdf, 1.0), 0.0)
            if mu is None:
                est = 2.0 * cos * est
    est = np.nan_to_num(est, nan=0.0, posinf=0.0, neginf=0.0)
    return est.reshape(m, s).mean(axis=1)


def generate_entries(name: str, flat=None, samples: int | None = None, seed: int | None = None,
                     threads: int = THREADS, legacy_refraction: bool | None = None) -> np.ndarray:
    """The table entries at flat indices (all by default), float64, saturated."""
    legacy = LEGACY_REFRACTION if legacy_refraction is None else legacy_refraction
    samples = samples or SAMPLES[name]
    seed = sum(name.encode()) if seed is None else seed
    rough, mu, z = entry_parameters(name, flat)
    pts = sobol(samples, 4 if mu is None else 3, seed)
    m = rough.shape[0]
    per = max(1, ROWS_PER_BATCH // samples)
    bounds = [(a, min(a + per, m)) for a in range(0, m, per)]
    if samples > ROWS_PER_BATCH:      # one entry per batch, split over its samples
        chunks = [(e, p, min(p + ROWS_PER_BATCH, samples)) for e in range(m)
                  for p in range(0, samples, ROWS_PER_BATCH)]

        def part(job):
            e, a, b = job
            return e, (b - a) * _batch_means(name, rough[e:e + 1], None if mu is None else mu[e:e + 1],
                                             z[e:e + 1], pts[a:b], legacy)[0]
        out = np.zeros(m)
        with ThreadPoolExecutor(threads) as pool:
            for e, total in pool.map(part, chunks):
                out[e] += total
        return np.clip(out / samples, 0.0, 1.0)

    def run(ab):
        a, b = ab
        return _batch_means(name, rough[a:b], None if mu is None else mu[a:b], z[a:b], pts, legacy)
    with ThreadPoolExecutor(threads) as pool:
        parts = list(pool.map(run, bounds))
    return np.clip(np.concatenate(parts), 0.0, 1.0)


def generate(name: str, samples: int | None = None, threads: int = THREADS) -> np.ndarray:
    """The whole table `name`, float32, in Cycles' layout (shape TABLE_SHAPES[name])."""
    return generate_entries(name, None, samples, threads=threads).astype(np.float32).reshape(TABLE_SHAPES[name])


def generate_all(samples_scale: float = 1.0, threads: int = THREADS, log=None) -> dict:
    """name -> table for every table; samples_scale multiplies SAMPLES (tests use less)."""
    out = {}
    for name in TABLE_SHAPES:
        t0 = time.perf_counter()
        n = max(1, int(SAMPLES[name] * samples_scale))
        out[name] = generate(name, n, threads)
        if log:
            log(f"{name}: {out[name].shape} {n} samples/entry, {time.perf_counter() - t0:.1f} s")
    return out


def main(path: str | None = None) -> str:
    """Generate all tables and write them to `path` (default TABLES_PATH) atomically."""
    path = os.path.abspath(path or TABLES_PATH)
    t0 = time.perf_counter()
    tables = generate_all(log=lambda s: print(s, flush=True))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".microfacet_tables.", suffix=".npz", dir=os.path.dirname(path))
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **tables)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    clear_cache()
    print(f"wrote {path} in {time.perf_counter() - t0:.1f} s", flush=True)
    return path


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
