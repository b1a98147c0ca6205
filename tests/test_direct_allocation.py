"""Adaptive direct-light paths (restir_gi_core/direct_allocation.py): the counts follow the written
rule, the images stay unbiased whatever the counts, and the extra paths at shadow edges lower the
error against the same render with D paths everywhere."""
import numpy as np
import pytest

from restir_gi_core import Light, RenderSettings, render_frame
from restir_gi_core import direct_allocation as da
from scenes import animate, cornell_box, glass_box, look_at
from stats_helpers import assert_unbiased

SIZE = 32


def sun_box(frame=1):
    """The Cornell box lit by a small sun through its open front: sharp shadows of the blocks on
    the floor and the walls, the case the extra paths are for."""
    sc = cornell_box("area")
    sc.lights.clear()
    sc.lights.append(Light("SUN", (3, 3, 3), look_at((0, -3, 3), (0, 0, 0)), angle=0.02))
    return sc


def test_counts_follow_the_rule():
    """No history: D everywhere.  A variance the same everywhere: every ideal count is D.  One hot
    pixel in a 30 x 30 frame: its 3 x 3 spread holds all the variance, so their ideal count is
    D sqrt(900 / 9) = 10 D, which rounds to 8 D (from 5.66 D to 11.3 D, geometrically); the rest, quiet (ideal 0 <= D / 2),
    take D / 2, except where the variance is unknown (NaN: nothing reprojected there), which keeps D."""
    w = h = 30
    assert np.all(da.counts(None, w, h, 4) == 4)
    assert np.all(da.counts(np.full(w * h, 2.5), w, h, 4) == 4)
    v = np.zeros(w * h)
    v[10 * w + 20] = 7.0
    v[0] = np.nan
    c = da.counts(v, w, h, 4).reshape(h, w)
    assert np.all(c[9:12, 19:22] == 32)
    assert c[0, 0] == 4
    c[9:12, 19:22] = 2
    c[0, 0] = 2
    assert np.all(c == 2)
    # Four hot pixels far apart: the ideal count is D sqrt(900 / 36) = 5 D, so 4 D; 25
    # of them (225 pixels of spread) give D sqrt(4) = 2 D.
    v = np.zeros((h, w))
    v[3::6, 3::6] = 1.0
    assert set(np.unique(da.counts(v.ravel(), w, h, 4)).tolist()) == {2, 8}
    # A third of the frame at variance a, the rest at 1 (the 3 x 3 spread takes column 9 to 1):
    # a = 0.35 gives those pixels the ideal 4 sqrt(0.35 / 0.805) = 2.6 paths, between D / 2 and D,
    # so D; a = 0.15 gives 4 sqrt(0.15 / 0.745) = 1.8 <= D / 2.  The rest (ideal 4.6) keep D.
    for a, quiet in ((0.35, 4), (0.15, 2)):
        v = np.ones((h, w))
        v[:, :10] = a
        c = da.counts(v.ravel(), w, h, 4).reshape(h, w)
        assert np.all(c[:, :9] == quiet) and np.all(c[:, 9:] == 4)
    # Never below two paths: with D = 2 or 3 a quiet pixel keeps D (one path gives no variance).
    v = np.zeros(w * h)
    v[10 * w + 20] = 7.0
    for d in (2, 3):
        assert da.counts(v, w, h, d).min() == d


def test_a_few_extreme_pixels_leave_the_rest_at_d():
    """A glint: one pixel of a 40 x 40 frame at variance 1e4, the rest at 1.  Its 3 x 3 spread (9
    pixels, under 1 %) raises the frame's rms to sqrt((1591 + 9e4) / 1600) = 7.6, so against it every
    other pixel would be quiet (ideal 4 / 7.6 = 0.5 paths <= D / 2).  The quiet test takes the rms of
    the pixels at or below the 99th percentile (1), so they keep D; the glint's ideal count
    4 x 100 / 7.6 = 53 paths (13 D) takes the top level, 16 D, against the whole frame's rms."""
    w = h = 40
    v = np.ones((h, w))
    v[20, 30] = 1e4
    c = da.counts(v.ravel(), w, h, 4).reshape(h, w)
    assert np.all(c[19:22, 29:32] == 64)
    c[19:22, 29:32] = 4
    assert np.all(c == 4)
    # Columns 0-18 at 0.05 (the spread takes column 19 to 1): the typical rms is
    # sqrt((760 x 0.05 + 831) / 1591) = 0.74, and 4 sqrt(0.05) = 0.89 <= 2 x 0.74, so those are quiet.
    v[:, :20] = 0.05
    c = da.counts(v.ravel(), w, h, 4).reshape(h, w)
    assert np.all(c[:, :19] == 2) and np.all(c[19:22, 29:32] == 64)
    c[:, :19] = 4
    c[19:22, 29:32] = 4
    assert np.all(c == 4)


def test_the_scale_comes_from_the_direct_light_alone():
    """(N, 2) variances: of the paths' whole value (column 0) and of their direct light (column 1).
    Light through glass in a 3 x 3 block of a 30 x 30 frame (whole-value variance 400 there, 1
    elsewhere; direct light 1 everywhere): the block and its spread (5 x 5), ideal 20 D, take the top
    level, 16 D, against the direct light's scale, and every other pixel keeps D.  With the whole value as the
    scale too, its rms, sqrt((875 + 25 x 400) / 900) = 3.5 (the block is over 1 % of the frame, so
    the typical one is the same), would make every other pixel quiet (4 x 1 <= D / 2 x 3.5) and give
    the block 20 / 3.5 = 5.75 D, so 8 D."""
    w = h = 30
    full = np.ones((h, w))
    full[10:13, 20:23] = 400.0
    v = np.stack([full.ravel(), np.ones(w * h)], axis=1)
    c = da.counts(v, w, h, 4).reshape(h, w)
    assert np.all(c[9:14, 19:24] == 64)
    c[9:14, 19:24] = 4
    assert np.all(c == 4)
    both = da.counts(full.ravel(), w, h, 4).reshape(h, w)
    assert np.all(both[9:14, 19:24] == 32) and np.sum(both == 2) == w * h - 25


def test_the_variance_holds_the_light_through_glass():
    """Frame 1 of the glass box (smooth glass ball, frosted block, caustics on the floor): the
    whole-value variance differs from the direct light's only where a path took light past x_v that
    no reservoir holds -- the pixels that see glass (traced whole) and those whose BSDF ray found a
    specular x_s -- and is larger there on the whole; elsewhere the two are the same numbers."""
    s = RenderSettings(SIZE, SIZE, samples=1, max_bounces=3, seed=11, integrator="restir")
    r = render_frame(glass_box(1), s)
    v = r.history.chains[0].direct_variance.astype(np.float64)
    assert v.shape == (SIZE * SIZE, 2)
    differs = v[:, 0] != v[:, 1]
    assert 30 < differs.sum() < 0.6 * SIZE * SIZE
    assert v[differs, 0].sum() > 2 * v[differs, 1].sum()


def test_the_variance_moves_with_the_camera():
    """reprojected: the previous frame's visible points (the centres of its pixels, at several
    depths, made by generate_rays) through this frame's camera (camera.project).  The same camera:
    every pixel keeps its variance.  The camera moved one pixel to the right (orthographic): the
    variance moves one pixel left, and the right column, where no point lands, is unknown (NaN);
    so is the pixel that saw nothing."""
    from restir_gi_core.camera import Camera, generate_rays, project
    w, h = 12, 8
    cam = Camera(matrix=look_at((0, -5, 0), (0, 0, 0)), type="ORTHO", ortho_scale=3.0, clip_start=0.01)
    n = w * h
    rays = generate_rays(cam, w, h, np.full((n, 2), 0.5, np.float32), 1.0, np.arange(n))
    depth = 1.0 + (np.arange(n) % 5).astype(np.float32)
    xv = (rays.origin + rays.dir * depth[:, None]).astype(np.float32)
    seen = np.delete(np.arange(n), 7)
    var = np.arange(n, dtype=np.float32) + 1.0

    def moved(camera):
        return da.reprojected(var, seen, *project(camera, w, h, xv[seen]), w, h)
    same = moved(cam)
    assert np.isnan(same[7]) and np.array_equal(np.delete(same, 7), np.delete(var, 7))
    shifted = Camera(matrix=cam.matrix.copy(), type="ORTHO", ortho_scale=3.0, clip_start=0.01)
    shifted.matrix[:3, 3] += shifted.matrix[:3, 0] * (3.0 / w)      # one pixel along the camera's x
    got = moved(shifted).reshape(h, w)
    expect = var.reshape(h, w).astype(np.float64).copy()
    expect[0, 7] = np.nan
    assert np.all(np.isnan(got[:, -1]))
    assert np.array_equal(got[:, :-1], expect[:, 1:], equal_nan=True)


def test_path_variance_is_the_sample_variance():
    vals = np.array([[1.0, 3.0, 2.0, 6.0], [5.0, 5.0, 5.0, 5.0]])
    got = da.path_variance(vals.sum(axis=1), (vals ** 2).sum(axis=1), np.array([4, 4]))
    assert np.allclose(got, vals.var(axis=1, ddof=1))
    assert da.path_variance(np.array([2.0]), np.array([4.0]), np.array([1]))[0] == 0.0
    # The carried variance decays: half of the last frame's, unless this frame's is larger.
    assert np.allclose(da.carried(np.array([4.0, 1.0]), np.array([1.0, 3.0])), [2.0, 3.0])
    # Where the last frame's is unknown (nothing reprojected there), this frame's alone.
    assert np.allclose(da.carried(np.array([np.nan, 4.0]), np.array([1.0, 1.0])), [1.0, 2.0])
    # Two columns (whole value, direct light) after a one-column history (an older cache file).
    assert np.allclose(da.carried(np.array([4.0, 1.0]), np.array([[1.0, 1.0], [3.0, 0.0]])), [[2.0, 2.0], [3.0, 0.5]])


def _frames(sc_builder, seed, adaptive, frames=3, bounces=1):
    s = RenderSettings(SIZE, SIZE, samples=1, max_bounces=bounces, seed=seed, integrator="restir",
                       restir_adaptive_direct=adaptive)
    return animate(sc_builder, s, frames)


@pytest.mark.parametrize("builder, bounces", [(sun_box, 1), (lambda f: cornell_box("area"), 0)], ids=["sun", "area"])
def test_adaptive_direct_light_is_unbiased(builder, bounces):
    """The per-seed mean over 3 frames matches the path tracer's, with extra paths from frame 2 on
    (none on frame 1, which has no history).  The area-lit box without bounces: its indirect light
    would cost the test its power."""
    ref = render_frame(builder(1), RenderSettings(SIZE, SIZE, samples=2048, max_bounces=bounces, seed=999)).passes[
        "Combined"][..., :3].astype(np.float64).mean()
    rel = []
    for k in range(16):
        res = _frames(builder, 300 + k, True, bounces=bounces)
        assert res[0].stats["extra_direct_paths"] == 0 and res[-1].stats["extra_direct_paths"] > 0
        assert res[0].stats["fewer_direct_paths"] == 0 and res[-1].stats["fewer_direct_paths"] > 0
        assert all(r.stats["nonfinite"] == 0 for r in res)
        rel.append(np.mean([r.passes["Combined"][..., :3].astype(np.float64).mean() for r in res]) / ref - 1)
    assert_unbiased(rel)


def test_adaptive_direct_light_is_unbiased_with_glass():
    """The glass box (its ball moving; caustics, glass traced whole): counts from the light through
    glass too.  Against the same seeds with D paths everywhere (unbiased: the tests above and
    test_restir's), the per-seed difference of the 3 frames' mean has mean 0; the two share most of
    their paths, so the difference has a fifth of either's spread (measured 0.008 against 0.039
    over 8 seeds), which gives the test its power at 16 seeds."""
    scale = render_frame(glass_box(1), RenderSettings(SIZE, SIZE, samples=64, max_bounces=3, seed=999)).passes[
        "Combined"][..., :3].astype(np.float64).mean()
    diff = []
    for k in range(16):
        mean = {}
        for adaptive in (True, False):
            res = _frames(glass_box, 300 + k, adaptive, bounces=3)
            if adaptive:
                assert res[-1].stats["extra_direct_paths"] > 0 and all(r.stats["nonfinite"] == 0 for r in res)
            mean[adaptive] = np.mean([r.passes["Combined"][..., :3].astype(np.float64).mean() for r in res])
        diff.append((mean[True] - mean[False]) / scale)
    assert_unbiased(diff)


def test_extra_paths_lower_the_error_at_shadow_edges():
    """Frame 3 of the sun box's direct light (no bounces) against a 4096-spp path-traced reference,
    over 6 seeds: the mean squared error with adaptive paths is well below that with D paths
    everywhere."""
    ref = render_frame(sun_box(), RenderSettings(SIZE, SIZE, samples=4096, max_bounces=0, seed=998)).passes[
        "Combined"][..., :3].astype(np.float64)
    err = {True: [], False: []}
    for k in range(6):
        for adaptive in (True, False):
            img = _frames(sun_box, 400 + k, adaptive, bounces=0)[-1].passes["Combined"][..., :3].astype(np.float64)
            err[adaptive].append(np.mean((img - ref) ** 2))
    ratio = np.mean(err[True]) / np.mean(err[False])
    print("adaptive / uniform error", ratio)
    assert ratio < 0.8, ratio


def test_the_variance_survives_the_disk_cache(tmp_path):
    from restir_gi_core import history_io
    s = RenderSettings(16, 16, samples=1, max_bounces=0, integrator="restir", seed=5)
    r = render_frame(sun_box(), s)
    v = r.history.chains[0].direct_variance
    assert v is not None and v.max() > 0
    history_io.save(str(tmp_path), ("k",), r.history)
    back = history_io.load(str(tmp_path), ("k",), r.history.frame, s)
    assert np.array_equal(back.chains[0].direct_variance, v)
