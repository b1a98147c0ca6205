"""RTXDI's boiling filter: reservoirs far brighter than their neighbourhood are dropped before they
are reused.

Boiling is a rare, very bright sample (a caustic path, a light found by an unlikely candidate) that
temporal and spatial reuse copy into the pixels around it, where it persists for frames as a
growing blotch.  RTXDI (RTXDI_BoilingFilter, applied at the end of its temporal pass) averages the
nonzero reservoir weights over 16 x 16 pixel groups and empties every reservoir whose weight is
above that average times 10 / strength - 9 (strength in (0, 1]: 1 drops everything above the
average, 0.2, RTXDI's default, drops what is 41x above).  The weight here is the luminance of the
reservoir's estimate without the receiver's BSDF: lum(L_o) W for GI (as RTXDI's GI filter), p_hat W
for DI.  An emptied reservoir has confidence M = 0 too (RTXDI's empty reservoir): the pixel refills
from its neighbours in spatial reuse, and on the next frame its fresh candidates get the whole
weight (with M kept, the history's M / (M + 1) share would keep it dark for many frames).

The filter is biased: it removes energy.  Whether it pays is measured (the study's boiling-filter
row); it is off by default (strength 0).
"""
from __future__ import annotations

import numpy as np

GROUP = 16     # RTXDI_BOILING_FILTER_GROUP_SIZE


def multiplier(strength: float) -> float:
    """The threshold over the group's average nonzero weight (RTXDI)."""
    return 10.0 / float(np.clip(strength, 1e-6, 1.0)) - 9.0


def boiling(weight: np.ndarray, width: int, height: int, strength: float) -> np.ndarray:
    """(N,) bool: the pixels (row-major, N = width x height) whose weight is above their 16 x 16
    group's average nonzero weight times multiplier(strength).  Non-finite weights always boil."""
    w = np.asarray(weight, np.float64)
    finite = np.isfinite(w)
    w = np.where(finite, w, 0.0)
    pix = np.arange(width * height)
    gx = (width + GROUP - 1) // GROUP
    group = (pix // width) // GROUP * gx + (pix % width) // GROUP
    groups = gx * ((height + GROUP - 1) // GROUP)
    total = np.bincount(group, w, minlength=groups)
    count = np.bincount(group, w > 0, minlength=groups)
    average = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    return ~finite | (w > average[group] * multiplier(strength))
