"""Per-pixel accumulation of samples into Blender's passes (float64 sums, top row first)."""
from __future__ import annotations

import numpy as np

from .geometry import luminance

BACKGROUND_DEPTH = 1e10  # what Cycles writes into the Depth pass where nothing was hit


class Film:
    def __init__(self, width: int, height: int):
        self.width, self.height = width, height
        n = width * height
        self.radiance = np.zeros((n, 3), np.float64)
        self.radiance_sq = np.zeros(n, np.float64)   # luminance^2 sum, for per-pixel variance
        self.alpha = np.zeros(n, np.float64)
        self.normal = np.zeros((n, 3), np.float64)
        self.depth = np.full(n, np.inf, np.float64)
        self.samples = 0
        self.extra = {}   # extra per-pixel passes (n,) or (n, c), already averaged
        self.sums = {}    # extra per-pixel passes summed over samples (averaged by passes())

    def add_rows(self, a: int, b: int, radiance, alpha, depth, normal):
        """Pixels a..b-1 of one sample.  Both integrators write a sample this way, chunk by chunk from
        the chunks' own threads, and count it with end_sample once all rows are in."""
        r = np.where(np.isfinite(radiance), radiance, 0.0)
        self.radiance[a:b] += r
        lum = luminance(r)
        self.radiance_sq[a:b] += lum * lum
        self.alpha[a:b] += alpha
        self.normal[a:b] += normal
        np.minimum(self.depth[a:b], depth, out=self.depth[a:b])

    def add_sum_rows(self, name: str, a: int, b: int, values):
        """Pixels a..b-1 of one sample of an extra pass that is averaged over samples."""
        v = np.asarray(values, np.float64)
        if name not in self.sums:
            self.sums[name] = np.zeros((self.width * self.height,) + v.shape[1:], np.float64)
        self.sums[name][a:b] += np.where(np.isfinite(v), v, 0.0)

    def end_sample(self):
        """Every pixel of one more sample is in."""
        self.samples += 1

    def _img(self, a, c):
        return a.reshape(self.height, self.width, c).astype(np.float32)

    def passes(self) -> dict:
        """{'Combined': (H, W, 4), 'Depth': (H, W, 1), 'Normal': (H, W, 3)}; row 0 is the image top."""
        k = max(self.samples, 1)
        comb = np.concatenate([self.radiance / k, (self.alpha / k)[:, None]], axis=1)
        depth = np.where(np.isfinite(self.depth), self.depth, BACKGROUND_DEPTH)
        out = {"Combined": self._img(comb, 4), "Depth": self._img(depth, 1), "Normal": self._img(self.normal / k, 3)}
        for name, a in self.extra.items():
            a = np.asarray(a)
            out[name] = self._img(a, 1 if a.ndim == 1 else a.shape[1])
        for name, a in self.sums.items():
            out[name] = self._img(a / k, 1 if a.ndim == 1 else a.shape[1])
        return out

    def luminance_variance(self) -> np.ndarray:
        """Per-pixel variance of the mean luminance estimate, (H, W); needs >= 2 samples."""
        k = self.samples
        if k < 2:
            return np.zeros((self.height, self.width), np.float32)
        lum = luminance(self.radiance) / k
        var = np.maximum(self.radiance_sq / k - lum * lum, 0) * k / (k - 1) / k
        return var.reshape(self.height, self.width).astype(np.float32)
