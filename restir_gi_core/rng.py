"""Counter-based random numbers: every uniform is a hash of (path key, bounce, purpose, dimension).

Why counter-based: (1) a stage that the effects plan switches off cannot shift the numbers of any
other stage, so forcing every effect on reproduces the image exactly; (2) the numbers of a path do
not depend on which other paths are still alive (compaction); (3) ReSTIR GI can replay a path suffix
with the random numbers it was created with (a deterministic shift, as ReSTIR PT's stored seeds),
which keeps refreshing L_o on moving geometry unbiased.  The mixer is SplitMix64's finaliser.
"""
from __future__ import annotations

import functools

import numpy as np

PURPOSES = {name: i for i, name in enumerate((
    "pixel_jitter", "bsdf", "light_sample", "russian_roulette", "restir_select", "restir_neighbours",
    "restir_age", "misc", "light_strata", "lens", "transparency", "di_candidate", "di_select", "di_neighbours",
    "strata_order"))}
# Sample indices of the key streams that are not a path of the "samples" loop.
PIXEL_STREAM = 0xFFFFFFFF           # one key per pixel, shared by all its samples
DIRECT_STREAM = 1 << 24             # ReSTIR GI's extra direct-light camera paths
ADAPTIVE_STREAM = 1 << 25           # and those only some pixels trace (direct_allocation.py)

_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint64(30))
        x = x * _C1
        x = x ^ (x >> np.uint64(27))
        x = x * _C2
        return x ^ (x >> np.uint64(31))


def frame_seed(seed: int, frame: int, animated: bool) -> int:
    """Cycles' use_animated_seed: a different pattern every frame, derived from (seed, frame)."""
    s = np.uint64(int(seed) & 0xFFFFFFFF)
    if animated:
        with np.errstate(over="ignore"):
            s = mix64(np.array([s * _GOLDEN + np.uint64(int(frame) & 0xFFFFFFFF)], np.uint64))[0]
    return int(s)


def path_keys(seed: int, sample: int, n: int, first: int = 0) -> np.ndarray:
    """One 64-bit key per path: hash(seed, sample, pixel), for pixels first..n-1."""
    return path_keys_at(seed, sample, np.arange(first, n, dtype=np.uint64))


def path_keys_at(seed: int, sample, pixels: np.ndarray) -> np.ndarray:
    """path_keys of the given pixels only; sample: one number, or one per pixel."""
    with np.errstate(over="ignore"):
        base = mix64(np.uint64(seed) ^ (np.atleast_1d(np.asarray(sample).astype(np.uint64)) * _GOLDEN))
        if np.ndim(sample) == 0:
            base = base[0]
        return mix64(base + np.asarray(pixels).astype(np.uint64) * _GOLDEN)


def uniform(keys: np.ndarray, purpose: str, bounce: int, dims: int) -> np.ndarray:
    """(len(keys), dims) float32 uniforms in [0, 1) for these path keys.

    One SplitMix64 hash gives two dimensions, bits 40-63 and 16-39 (24 bits each: every float32 in
    [0, 1) on the 2^-24 grid); SplitMix64's output bits are independent to the statistical tests'
    precision (tests/test_sampling.py).  A 64-bit hash costs ~2 ns per row in numpy (no vectorised
    64-bit multiply), half of it saved this way on the 2- and 3-dimensional draws."""
    tag = (np.uint64(PURPOSES[purpose]) << np.uint64(56)) ^ (np.uint64(bounce & 0xFFFF) << np.uint64(40))
    out = np.empty((len(keys), dims), np.float32)
    scale = np.float32(1.0 / (1 << 24))
    with np.errstate(over="ignore"):
        k = mix64(keys ^ tag)
        x = k
        for d in range(dims):
            if d % 2 == 0:
                if d:
                    x = mix64(k + np.uint64(d // 2) * _GOLDEN)
                bits = x >> np.uint64(40)
            else:
                bits = (x >> np.uint64(16)) & np.uint64(0xFFFFFF)
            np.multiply(bits.astype(np.float32), scale, out=out[:, d])
    return out


def pixel_phase(seed: int, n: int) -> np.ndarray:
    """One uniform per pixel, shared by all of its samples (the offset of stratified light choice)."""
    return uniform(path_keys(seed, PIXEL_STREAM, n), "light_strata", 0, 1)[:, 0]


def stratum(phase: np.ndarray, index, count: int) -> np.ndarray:
    """Sample `index` of `count` per pixel, stratified: frac(phase + index / count) (a Cranley-Patterson
    rotated grid).  Each value alone is uniform -- a partial (cancelled) set stays unbiased -- and the
    set of `count` values puts exactly one in each stratum.  index: one number, or one per pixel."""
    x = phase + (np.asarray(index) / count).astype(np.float32)
    return np.where(x >= 1, x - 1, x).astype(np.float32)


# Sobol's second dimension: direction numbers v_b = v_{b-1} ^ (v_{b-1} >> 1) from v_0 = 2^31 (the
# Pascal matrix mod 2); the first dimension is the van der Corput sequence (bit reversal).
_SOBOL2 = [np.uint32(0x80000000)]
for _ in range(31):
    _SOBOL2.append(np.uint32(int(_SOBOL2[-1]) ^ (int(_SOBOL2[-1]) >> 1)))


def _sobol02(j: np.ndarray):
    """The j-th point (uint32 arrays) of the (0, 2)-sequence of Sobol's first two dimensions."""
    j = j.astype(np.uint32)
    x = np.zeros_like(j)
    y = np.zeros_like(j)
    for b in range(32):
        bit = (j >> np.uint32(b)) & np.uint32(1)
        if not bit.any():
            break
        on = bit.astype(bool)
        x[on] ^= np.uint32(1 << (31 - b))
        y[on] ^= _SOBOL2[b]
    return x, y


@functools.lru_cache(maxsize=32)
def _sobol02_table(count: int):
    """The first `count` points of _sobol02, computed once: stratified_2d gathers from them (a
    gather per pixel instead of a masked XOR per bit)."""
    x, y = _sobol02(np.arange(count, dtype=np.uint32))
    x.flags.writeable = y.flags.writeable = False
    return x, y


def _permute(i: np.ndarray, length: int, p: np.ndarray) -> np.ndarray:
    """Kensler's hashed permutation of [0, length) ("Correlated Multi-Jittered Sampling", 2013),
    per row: element i of the permutation keyed by p (uint32 arrays), by cycle-walking a bijection of
    the next power of two.  Random orders per purpose keep the strata of different dimensions from
    lining up (a fixed or affine order correlates them)."""
    w = np.uint32(max(length - 1, 0))
    for sh in (1, 2, 4, 8, 16):
        w |= w >> np.uint32(sh)
    i = i.astype(np.uint32).copy()
    out = np.zeros_like(i)
    todo = np.arange(len(i))
    p_all = p.astype(np.uint32)
    with np.errstate(over="ignore"):
        x = i
        for _ in range(64):
            p = p_all[todo]
            x = x ^ p
            x = x * np.uint32(0xE170893D)
            x ^= p >> np.uint32(16)
            x ^= (x & w) >> np.uint32(4)
            x ^= p >> np.uint32(8)
            x = x * np.uint32(0x0929EB3F)
            x ^= p >> np.uint32(23)
            x ^= (x & w) >> np.uint32(1)
            x = x * (np.uint32(1) | p >> np.uint32(27))
            x = x * np.uint32(0x6935FA69)
            x ^= (x & w) >> np.uint32(11)
            x = x * np.uint32(0x74DCB303)
            x ^= (x & w) >> np.uint32(2)
            x = x * np.uint32(0x9E501CC3)
            x ^= (x & w) >> np.uint32(2)
            x = x * np.uint32(0xC860A3DF)
            x &= w
            x ^= x >> np.uint32(5)
            done = x < np.uint32(length)
            out[todo[done]] = (x[done] + p[done]) % np.uint32(length)
            todo, x = todo[~done], x[~done]
            if len(todo) == 0:
                break
    return out


@functools.lru_cache(maxsize=12)
def _pixel_scrambles(seed: int, purpose: str, bounce: int, n: int, first: int):
    """stratified_2d's per-pixel digital shifts (x, y) and permutation keys (uint32), the same for
    every sample index of a (seed, purpose, bounce, pixel range): computed once for all of them."""
    keys = path_keys(seed, PIXEL_STREAM, n, first)
    shift = uniform(keys, purpose, bounce, 2)
    order = uniform(keys, "strata_order", (PURPOSES[purpose] << 8) | (bounce & 0xFF), 2)
    out = ((shift[:, 0] * (1 << 24)).astype(np.uint32), (shift[:, 1] * (1 << 24)).astype(np.uint32),
           (order[:, 0] * (1 << 24)).astype(np.uint32) << np.uint32(8) | (order[:, 1] * 256).astype(np.uint32))
    for a in out:
        a.flags.writeable = False
    return out


def release_scrambles():
    """Drop the cached per-pixel scrambles (the renderer calls this at the end of each frame: a
    whole 4K frame's entries take about 100 MB each)."""
    _pixel_scrambles.cache_clear()


def stratified_2d(seed: int, purpose: str, bounce: int, index: int, count: int, n: int, first: int = 0,
                  rows: np.ndarray | None = None) -> np.ndarray:
    """(n - first, 2) float32: sample `index` of `count` of each pixel first..n-1, a 2D point set
    stratified across the pixel's samples: the first `count` points of Sobol's (0, 2)-sequence, in
    an order permuted per pixel and purpose (so that different dimensions' strata do not line up),
    each digitally shifted by a random 24-bit XOR per pixel and purpose.  The shift makes every
    value alone uniform (a cancelled, partial set of samples stays unbiased); the set of `count`
    puts one point in each elementary interval of a (0, 2)-net when count is a power of two.
    Cycles stratifies across a pixel's samples with Sobol points the same way (its sampler).
    rows: only these of the pixels first..n-1 (indices from first), the same values as theirs.
    index: one number, or one per pixel (of rows)."""
    sx, sy, perm = _pixel_scrambles(int(seed), purpose, int(bounce), int(n), int(first))
    if rows is not None:
        sx, sy, perm = sx[rows], sy[rows], perm[rows]
    j = _permute(np.broadcast_to(np.asarray(index, np.int64) % max(int(count), 1), (len(perm),)).astype(np.uint32),
                 int(count), perm)
    tx, ty = _sobol02_table(max(int(count), 1))
    x, y = tx[j], ty[j]
    bx = (x >> np.uint32(8)) ^ sx
    by = (y >> np.uint32(8)) ^ sy
    scale = np.float32(1.0 / (1 << 24))
    return np.stack([bx.astype(np.float32) * scale, by.astype(np.float32) * scale], axis=1)
