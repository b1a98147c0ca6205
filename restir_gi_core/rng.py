"""Counter-based random numbers: every uniform is a hash of (path key, bounce, purpose, dimension).

Why counter-based: (1) a stage that the effects plan switches off cannot shift the numbers of any
other stage, so forcing every effect on reproduces the image exactly; (2) the numbers of a path do
not depend on which other paths are still alive (compaction); (3) ReSTIR GI can replay a path suffix
with the random numbers it was created with (a deterministic shift, as ReSTIR PT's stored seeds),
which keeps refreshing L_o on moving geometry unbiased.  The mixer is SplitMix64's finaliser.
"""
from __future__ import annotations

import numpy as np

PURPOSES = {name: i for i, name in enumerate((
    "pixel_jitter", "bsdf", "light_sample", "russian_roulette", "restir_select", "restir_neighbours",
    "restir_age", "misc", "light_strata", "lens", "transparency", "di_candidate", "di_select", "di_neighbours"))}
# Sample indices of the key streams that are not a path of the "samples" loop.
PIXEL_STREAM = 0xFFFFFFFF           # one key per pixel, shared by all its samples
DIRECT_STREAM = 1 << 24             # ReSTIR GI's extra direct-light camera paths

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
    with np.errstate(over="ignore"):
        base = mix64(np.array([np.uint64(seed) ^ (np.uint64(sample) * _GOLDEN)], np.uint64))[0]
        return mix64(base + np.arange(first, n, dtype=np.uint64) * _GOLDEN)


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


def stratum(phase: np.ndarray, index: int, count: int) -> np.ndarray:
    """Sample `index` of `count` per pixel, stratified: frac(phase + index / count) (a Cranley-Patterson
    rotated grid).  Each value alone is uniform -- a partial (cancelled) set stays unbiased -- and the
    set of `count` values puts exactly one in each stratum."""
    x = phase + np.float32(index / count)
    return np.where(x >= 1, x - 1, x).astype(np.float32)
