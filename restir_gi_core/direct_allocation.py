"""How many direct-light camera paths each pixel of a ReSTIR GI chain traces (restir_gi.initial_candidates).

Every pixel traces ``restir_direct_samples`` (D) paths on a chain's first frame.  With
``restir_adaptive_direct``, pixels whose direct light varied a lot between their paths in the
previous frame trace 2 D, 4 D, 8 D or 16 D -- the edges of sunlit patches, of visible emitters and of sharp
shadows, where the camera ray's position in the pixel decides between lit and unlit (pixel-coverage
aliasing), and D paths leave most of a directly lit frame's error -- and quiet pixels D / 2.

The ideal count.  A frame's error is sum_p sigma_p^2 / D_p over the direct light of its pixels plus
the rest (indirect light), E; its time is T, of which a path costs c per pixel.  Minimising E x T over
the D_p gives D_p = sigma_p sqrt(T / (c E)) (a Lagrange multiplier).  With the direct paths taking a
share psi of the time (c N D = psi T) and their variance a share phi of the error
(sum sigma_p^2 / D = phi E), that is D_p = D sqrt(phi / psi) sigma_p / sigma_rms, sigma_rms the root
mean square of sigma over the frame; we take sqrt(phi / psi) = 1 (KAPPA).  It is rounded to the
nearest of LEVELS x D, geometrically (up to 16 D: glass traced whole and caustics want far more
than 4 D; one-off, the study's scenes at 160 x 90, frame 8: the top level 16 D against 4 D cut
features' mean relMSE over seeds 16-27 from 0.222 to 0.185 (8 D: 0.200; 32 D: 0.181) for about
4 % more time, the sun room's and the animation's over seeds 0-7 by a tenth for 5-8 % more,
and left the Cornell box's unchanged), except that a pixel takes D / 2 (FEWER) only where the ideal
is D / 2 or fewer, and only where D / 2 is at least two paths (one path gives no variance for the
next frame).  The rule leans to more paths there because a quiet pixel's variance comes from few
paths, so its estimate is often too low, and because phi / psi varies: rounding down from
D / sqrt 2 already lost on the many-lights scene, where direct light is most of the error (relMSE
+11 % for 6 % less time), while on the Cornell box the direct light at D = 4 holds a tenth of the
error (relMSE 0.0296 with D = 4 everywhere, 0.0273 with 32) for over a third of the time.

The quiet test takes sigma_rms over the typical pixels only: those whose (spread) variance is at
or below the frame's 99th percentile (TYPICAL).  A few extreme pixels -- glints and caustics seen
through glass -- raise sigma_rms over the whole frame so far that most pixels would count as quiet
and the budget would shrink where nothing was learnt (``build.py acceptance``, the features scene
with 4 chains against Cycles: relMSE 0.0946 against the whole frame's sigma_rms, 0.0738 with the
typical scale; a one-off count put 74 % of one of its frames' pixels at D / 2, 6 % with the typical
scale).  The extra levels keep the whole frame's sigma_rms: those are the extreme pixels.

Quiet pixels trace the first D / 2 paths of their stratified set of D: a partial set, each of whose
paths stays uniform over the pixel and the light choice (rng.stratified_2d, rng.stratum).  The extra
paths of busy pixels are a stratified set of their own (D, 3 D, 7 D or 15 D paths: restir_gi.render_chains),
so that each pixel's paths are two whole stratified sets; more paths drawn from a larger set would
be a partial set, which adds noise where the first D are well stratified (measured).

Unbiased: the count of a pixel depends only on the previous frame's samples, never on this frame's,
so each path is an unbiased sample whatever the count, and so is their mean.

sigma_p^2 is the sample variance of one path's value (the sum of its RGB) over the pixel's paths:
of everything the D paths estimate -- their direct light, the light through a specular x_s (the
caustics seen on a floor) and, where a path is traced whole (glass, mirrors), all of its light.
The scales (sigma_rms and the typical one) come from the variance of the paths' direct light
alone: light through glass adds to a pixel's share of the error phi and to sigma_rms alike, so
with the scale taken from it the quiet pixels would trace fewer paths wherever glass is in view
and the light through glass would take paths from the rest of the frame.  One-off, the study's
features scene (160 x 90, frame 8, mean relMSE of seeds 16-39): 0.335 with the direct light
alone for both (the caustics beside the glass ball 0.104 of it, the rest of the frame outside the
ball 0.115), 0.309 with the whole value for both (0.029, 0.147), 0.233 as here (0.020, 0.099).
Both variances are kept as a decaying maximum over frames (max(this frame's, DECAY x the last
one's)).  The next frame moves them to its own pixels (reprojected: the visible points through its camera), since with
a moving camera the edges move across the pixels, and a pixel that was quiet where an edge arrives
would trace D / 2 paths at an edge; pixels no point lands on (disocclusions, the frame's new
border) take D.  They are spread over 3 x 3 pixels at allocation: a few samples often agree by chance
at an edge, and edges move with the objects too.
"""
from __future__ import annotations

import numpy as np

LEVELS = (1, 2, 4, 8, 16)    # the counts, in units of D
KAPPA = 1.0           # sqrt(psi / phi) of the module doc
DECAY = 0.5
FEWER = 2             # quiet pixels trace D // FEWER paths (when that is at least 2)
TYPICAL = 99.0        # percentile of the spread variance below which the quiet test's scale is taken


def reprojected(variance: np.ndarray, pixels: np.ndarray, col: np.ndarray, row: np.ndarray, depth: np.ndarray,
                width: int, height: int) -> np.ndarray:
    """The previous frame's carried variance moved to this frame's pixels: its visible points x_v
    (of its pixels `pixels`) land at (col, row) with view depth `depth` in this frame's camera
    (camera.project), and each pixel keeps the largest variance landing on it (per column of an
    (N, 2) variance).  NaN where none
    landed (disocclusions, the background, the frame's new border): unknown, so D paths there."""
    n = width * height
    ok = np.isfinite(col) & np.isfinite(row) & (depth > 0) & (col >= 0) & (col < width) & (row >= 0) & (row < height)
    out = np.full((n,) + np.shape(variance)[1:], -np.inf)
    at = row[ok].astype(np.int64) * width + col[ok].astype(np.int64)
    np.maximum.at(out, at, np.asarray(variance, np.float64)[pixels[ok]])
    out[out == -np.inf] = np.nan
    return out


def counts(variance: np.ndarray | None, width: int, height: int, base: int) -> np.ndarray:
    """(N,) int32 paths per pixel: `base` everywhere without a previous variance (the first frame),
    else the allocation of the module doc.  variance: the previous frame's per-pixel variances
    (carried, reprojected), NaN where unknown, or None: (N, 2), of one path's whole value and of its
    direct light alone (the scale, module doc), or (N,) for both."""
    n = width * height
    out = np.full(n, base, np.int32)
    if variance is None or len(variance) != n:
        return out
    variance = np.asarray(variance, np.float64)
    if variance.ndim == 1:
        variance = variance[:, None]
    known = np.isfinite(variance[:, 0])
    v = np.where(np.isfinite(variance) & (variance > 0), variance, 0.0).reshape(height, width, -1)
    spread = v.copy()
    padded = np.pad(v, ((1, 1), (1, 1), (0, 0)), mode="edge")
    for dy in (-1, 0, 1):        # 3 x 3 maximum (edge rows and columns repeat)
        for dx in (-1, 0, 1):
            if dx or dy:
                np.maximum(spread, padded[1 + dy:1 + dy + height, 1 + dx:1 + dx + width], out=spread)
    sp, sd = spread.reshape(n, -1)[:, 0], spread.reshape(n, -1)[:, -1]
    rms = np.sqrt(sd.mean())
    if not rms > 0:
        return out
    ideal = base * np.sqrt(sp) / (KAPPA * rms)
    low = base // FEWER
    if low >= 2:                 # two paths at least: one gives no variance for the next frame
        # Quiet against the typical pixel (the module doc): the rms of the spread at or below its
        # 99th percentile; multiplied out, since that rms is 0 where almost every pixel has none.
        typical = np.sqrt(sd[sd <= np.percentile(sd, TYPICAL)].mean())
        out[(base * np.sqrt(sp) <= low * KAPPA * typical) & known] = low
    for k in LEVELS[1:]:         # the nearest level, geometrically
        out[ideal >= np.sqrt(k * (k // 2)) * base] = k * base
    return out


def path_variance(total: np.ndarray, total_sq: np.ndarray, count: np.ndarray) -> np.ndarray:
    """(N,) sample variance of one path's value from the sums of the values and their squares over
    `count` paths (0 where count < 2)."""
    c = count.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        var = (total_sq - total * total / c) / (c - 1)
    return np.where((count >= 2) & np.isfinite(var), np.maximum(var, 0.0), 0.0)


def carried(previous: np.ndarray | None, current: np.ndarray) -> np.ndarray:
    """The variance a frame leaves for the next: the decaying maximum of the module doc, as float32
    (clipped to its largest finite value: a light of extreme strength).  previous: the last frame's,
    reprojected (NaN where unknown: this frame's alone)."""
    if previous is not None and len(previous) == len(current):
        previous = previous.astype(np.float64)
        if previous.ndim < current.ndim:      # a one-column variance (an older history file): both columns
            previous = previous[:, None]
        current = np.fmax(current, DECAY * previous)
    return np.minimum(current, np.finfo(np.float32).max).astype(np.float32)
