"""ReSTIR GI end to end: reuse off equals the path tracer, unbiasedness against path-traced references
(t-tests over independent seeds, never over consecutive frames), furnace, thin wall, moving objects,
lights switching off, determinism, long-run stability, effects parity."""
import numpy as np
import pytest
from scipy import stats

from restir_gi_core import RenderSettings, render_frame
from restir_gi_core.effects import EffectsPlan
from scenes import animate, cornell_box, furnace_sphere, moving_block_box, thin_wall
from stats_helpers import ALPHA, assert_same_mean, assert_unbiased, reservoirs_finite, t_test_p


def restir(w=16, h=16, **kw):
    base = dict(samples=1, max_bounces=2, integrator="restir")
    base.update(kw)
    return RenderSettings(w, h, **base)


def img(r):
    return r.passes["Combined"][..., :3].astype(np.float64)


def test_reuse_off_equals_the_path_tracer():
    s = restir(24, 24, samples=3, restir_temporal=False, restir_spatial_passes=0, seed=5, restir_direct_samples=1)
    a = render_frame(cornell_box("area"), s)
    b = render_frame(cornell_box("area"), RenderSettings(24, 24, samples=3, max_bounces=2, seed=5))
    assert np.allclose(img(a), img(b), rtol=1e-4, atol=1e-6)
    assert a.stats["effects"] == [e for e in b.stats["effects"]]


def test_reuse_off_equals_the_path_tracer_with_emitters_and_world():
    sc = lambda: cornell_box("mesh")  # noqa: E731
    s = restir(16, 16, samples=2, restir_temporal=False, restir_spatial_passes=0, seed=2, restir_direct_samples=1)
    a, b = render_frame(sc(), s), render_frame(sc(), RenderSettings(16, 16, samples=2, max_bounces=2, seed=2))
    # The same paths; the reservoir holds its sample in float32, which moves one pixel of 256 by
    # 4.8e-4 (relative, measured), all others by less than 1e-4.
    assert np.allclose(img(a), img(b), rtol=1e-3, atol=1e-6)
    close = np.isclose(img(a), img(b), rtol=1e-4, atol=1e-6).all(axis=2)
    assert close.mean() >= 0.99


# The unbiasedness tests compare image means over independent seeds with a path-traced reference.
# Per frame the cost is mostly fixed, so larger images buy precision cheaply: at this size every
# test below can see a 2 % bias (stats_helpers.assert_unbiased checks that it could).
SIZE = 48
REF_SPP = 256


@pytest.fixture(scope="module")
def cornell_reference():
    r = render_frame(cornell_box("area"), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=2, seed=1000))
    return img(r)


@pytest.mark.slow
@pytest.mark.parametrize("spatial,direct", [(0, 1), (1, 1), (1, 4)])
def test_frame_averaged_restir_converges_to_the_path_tracer(cornell_reference, spatial, direct):
    """K independent seeds x F frames of a static scene: the per-seed frame average's image mean
    matches the path-traced reference (one-sample t-test over the seeds, with its power control)."""
    K, F = 20, 8
    means = []
    for k in range(K):
        res = animate(lambda f: cornell_box("area"), restir(SIZE, SIZE, seed=100 + k, restir_spatial_passes=spatial,
                                                            restir_direct_samples=direct), F)
        assert res[-1].stats["reused_temporal"] > 0
        means.append(np.mean([img(r).mean() for r in res]))
    assert_unbiased(np.array(means) / cornell_reference.mean() - 1)


@pytest.mark.parametrize("di", [False, True])
def test_light_passes_change_no_pixel_of_the_image(di):
    """The Diffuse Light passes are written only with light_passes (the view layer's flags in the
    add-on), and computing them changes nothing else: frames 1-2 of the glass box (direct-light
    paths traced whole on glass, light through specular x_s, temporal reuse), with and without DI."""
    from scenes import glass_box
    runs = {}
    for passes in (False, True):
        s = restir(24, 24, max_bounces=3, seed=3, restir_di=di, light_passes=passes)
        runs[passes] = animate(glass_box, s, 2)
    assert not {"Diffuse Direct", "Diffuse Indirect", "Diffuse Color"} & set(runs[False][-1].passes)
    assert {"Diffuse Direct", "Diffuse Indirect", "Diffuse Color"} <= set(runs[True][-1].passes)
    assert runs[True][-1].passes["Diffuse Direct"].max() > 0
    for a, b in zip(runs[False], runs[True]):
        assert np.array_equal(a.passes["Combined"], b.passes["Combined"])


def test_diffuse_direct_pass_has_the_same_expectation_for_any_number_of_direct_paths():
    """Each direct-light path splits its own light by its own surface's colour; several paths per
    chain must average to the same Diffuse Direct as one.  The scene puts many pixels on the edge of
    a camera-visible emitter in front of a coloured wall, where a path can land on either."""
    from scenes import panel_before_a_wall

    def mean_pass(direct, seed):
        s = restir(48, 48, max_bounces=0, restir_temporal=False, restir_spatial_passes=0, seed=seed,
                   restir_direct_samples=direct, light_passes=True)
        return render_frame(panel_before_a_wall(), s).passes["Diffuse Direct"][..., :3].astype(np.float64).mean()
    one = [mean_pass(1, 300 + k) for k in range(24)]
    four = [mean_pass(4, 400 + k) for k in range(24)]
    assert_same_mean(one, four)


@pytest.mark.slow
def test_biased_mode_bias_is_measured(cornell_reference):
    """The 1/M mode without visibility rays is biased: the t-test of the unbiasedness test above, at
    the same sample count, rejects it (a power control that is not a synthetic shift); the bias it
    prints is the figure the README quotes."""
    rel = [np.mean([img(r).mean() for r in animate(lambda f: cornell_box("area"),
                                                    restir(SIZE, SIZE, seed=100 + k, restir_unbiased=False), 8)])
           / cornell_reference.mean() - 1 for k in range(20)]
    bias, se = np.mean(rel), np.std(rel, ddof=1) / np.sqrt(len(rel))
    print(f"biased mode: relative bias of the image mean {bias:+.4f} +- {se:.4f}")
    assert t_test_p(rel) < ALPHA and -0.03 < bias < -0.005     # about 2 % darker


def test_furnace_holds_with_reuse():
    res = animate(lambda f: furnace_sphere(albedo=0.5, emission=0.5, subdivisions=3),
                  restir(10, 10, samples=4, max_bounces=3, seed=3), 6)
    expected = 0.5 * sum(0.5 ** k for k in range(5))
    for r in res:
        assert abs(img(r).mean() - expected) < 0.025
    assert res[-1].stats["reused_temporal"] > 0 and res[-1].stats["reused_spatial"] > 0


def test_no_light_leaks_through_a_thin_wall():
    res = animate(lambda f: thin_wall(), restir(32, 32, samples=2, seed=4, restir_neighbours=8, restir_radius=0.5), 4)
    for r in res:
        im = img(r)
        assert im[:, :15].max() == 0.0          # the dark side (x < 0)
        assert im[:, 17:].mean() > 0.01         # the lit side
    assert res[-1].stats["reused_spatial"] > 0


def test_thin_wall_test_can_fail(monkeypatch):
    """Negative control: without visibility (resampling and final), reused samples leak through the wall."""
    import restir_gi_core.restir_gi as rg
    import restir_gi_core.spatial_reuse as sp
    always = lambda tracer, recv, xs, ns, rows=None: np.ones(len(xs), bool)  # noqa: E731
    monkeypatch.setattr(rg, "visible", always)
    monkeypatch.setattr(sp, "clear_between", lambda tracer, o, q, ok=None: np.ones(len(o), bool))
    res = animate(lambda f: thin_wall(), restir(32, 32, samples=2, seed=4, restir_neighbours=8, restir_radius=0.5), 2)
    assert img(res[-1])[:, :15].max() > 0.0


def _held_sample_visibility(monkeypatch, unbiased, passes):
    """Fraction of the samples final shading takes as they are that a visibility ray finds visible:
    those reaching shade() (no spatial pass), or the pixels' own samples entering the last spatial
    pass (shaded over all candidates, spatial_reuse.py), W > 0."""
    import restir_gi_core.restir_gi as rg
    seen = []
    shade, spatial = rg.shade, rg.spatial_reuse

    def check(ctx, gbuf, res):
        rows = np.flatnonzero(res.has_sample & gbuf.valid & (res.W > 0))
        seen.append(rg.visible(ctx.tracer, gbuf.recv.take(rows), res.xs[rows], res.ns[rows]))

    def checking_shade(ctx, gbuf, res):
        check(ctx, gbuf, res)
        return shade(ctx, gbuf, res)

    def checking_spatial(ctx, gbuf, res, *a, shade_all=False):
        if shade_all:
            check(ctx, gbuf, res)
        return spatial(ctx, gbuf, res, *a, shade_all=shade_all)
    monkeypatch.setattr(rg, "shade", checking_shade)
    monkeypatch.setattr(rg, "spatial_reuse", checking_spatial)
    animate(lambda f: thin_wall(), restir(32, 32, samples=2, seed=4, restir_neighbours=8, restir_radius=0.5,
                                          restir_unbiased=unbiased, restir_spatial_passes=passes), 3)
    assert len(seen) == 6
    return np.concatenate(seen).mean()


@pytest.mark.parametrize("passes", [0, 1, 2])
def test_unbiased_shading_needs_no_final_visibility_ray(monkeypatch, passes):
    """Unbiased mode casts no final ray for a pixel's own sample (shade(), and the canonical sample of
    the last spatial pass): every held sample was traced from, or tested visible from, the pixel's
    x_v.  The biased mode (no visibility in reuse) is the negative control."""
    assert _held_sample_visibility(monkeypatch, True, passes) == 1.0
    assert _held_sample_visibility(monkeypatch, False, passes) < 1.0     # 0.998 with 0 or 1 pass, 0.71 with 2


@pytest.mark.parametrize("builder", [moving_block_box, lambda f: __import__("scenes").glossy_box()])
def test_stored_targets_match_the_targets_at_their_holders(monkeypatch, builder):
    """Each reservoir's stored p_hat and Jacobian term (set by whichever stage gave it its sample)
    equal the target and term re-evaluated at its pixel, at the entry of every spatial pass (after
    temporal reuse and after a first spatial pass)."""
    import restir_gi_core.restir_gi as rg
    from restir_gi_core.shift import reconnection
    checked = []
    spatial = rg.spatial_reuse

    def checking(ctx, gbuf, res, *a, **k):
        rows = np.flatnonzero(res.has_sample & gbuf.valid)
        p, _, term = reconnection(gbuf.recv.take(rows), res.xs[rows], res.Lo[rows], ctx.plan.glossy,
                                  ctx.settings.restir_target == "radiance", res.ns[rows])
        np.testing.assert_array_equal(res.p_hat[rows], p)
        np.testing.assert_array_equal(res.jterm[rows], term)
        checked.append(len(rows))
        return spatial(ctx, gbuf, res, *a, **k)
    monkeypatch.setattr(rg, "spatial_reuse", checking)
    res = animate(builder, restir(restir_spatial_passes=2, seed=21), 4)
    assert res[-1].stats["reused_temporal"] > 0 and res[-1].stats["reused_spatial"] > 0
    assert len(checked) == 8 and min(checked) > 0


@pytest.mark.slow
def test_moving_object_matches_the_path_tracer_on_each_frame():
    K, F = 12, 5
    refs = [img(render_frame(moving_block_box(f), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=2,
                                                                 seed=50 + f))).mean() for f in range(1, F + 1)]
    rel = []
    for k in range(K):
        res = animate(moving_block_box, restir(SIZE, SIZE, seed=300 + k), F)
        assert res[-1].stats["reused_temporal"] > 0
        rel.append(np.mean([img(r).mean() / ref - 1 for r, ref in zip(res, refs)]))
    assert_unbiased(rel)


def _light_off(frame, off_at=4):
    sc = cornell_box("area")
    if frame >= off_at:
        sc.lights[0].strength = (0.0, 0.0, 0.0)
    sc.lights.append(__import__("restir_gi_core").Light("POINT", (5.0, 5.0, 5.0), sc.lights[0].matrix.copy()))
    if frame >= off_at:
        sc.lights[1].strength = (0.0, 0.0, 0.0)
    sc.lights[1].matrix[:3, 3] = (0.5, -0.5, 1.0)
    return sc


@pytest.mark.parametrize("policy,dark_from_frame", [("every_frame", 4), ("every_n", 6)])
def test_a_light_switched_off_stops_contributing(policy, dark_from_frame):
    """Lights off from frame 4: with refresh every frame the image is black at once; replaying every
    3rd frame it is black from frame 6, the first refresh after the change, and stays black."""
    res = animate(_light_off, restir(16, 16, seed=8, restir_refresh=policy, restir_refresh_period=3), 8)
    assert img(res[2]).mean() > 0
    dark_from = dark_from_frame - 1
    for r in res[dark_from:]:
        assert img(r).max() == 0.0


def test_without_refresh_a_switched_off_light_lingers():
    """Negative control (the paper's behaviour): stale L_o keeps shining after the light is off."""
    res = animate(_light_off, restir(16, 16, seed=8, restir_refresh="never"), 6)
    assert img(res[4]).max() > 0.0


def test_determinism():
    a = animate(lambda f: cornell_box("area"), restir(seed=11), 3)
    b = animate(lambda f: cornell_box("area"), restir(seed=11), 3)
    for x, y in zip(a, b):
        assert np.array_equal(x.passes["Combined"], y.passes["Combined"])


def test_history_from_disk_continues_a_static_animation_exactly(tmp_path):
    """A history saved after frame 2 and loaded back renders frame 3 exactly as the one kept in
    memory: every reservoir field (targets and Jacobian terms included) survives the round trip."""
    from restir_gi_core import history_io
    s = restir(seed=13)
    frames = animate(lambda f: cornell_box("area"), s, 2)
    history_io.save(str(tmp_path), ("cornell",), frames[-1].history)
    loaded = history_io.load(str(tmp_path), ("cornell",), 2, s)
    assert loaded is not None
    sc = cornell_box("area")
    sc.frame = 3
    kept = render_frame(sc, s, history=frames[-1].history)
    resumed = render_frame(sc, s, history=loaded)
    assert kept.stats["reused_temporal"] > 0
    assert np.array_equal(kept.passes["Combined"], resumed.passes["Combined"])


def test_history_resets_on_non_consecutive_frames_and_settings():
    res = animate(lambda f: cornell_box("area"), restir(seed=12), 2)
    sc = cornell_box("area")
    sc.frame = 5                                   # not frame 3: no temporal reuse
    r = render_frame(sc, restir(seed=12), history=res[-1].history)
    assert r.stats["reused_temporal"] == 0 and "temporal_reuse" not in r.stats["effects"]
    sc.frame = 3
    r = render_frame(sc, restir(seed=12, max_bounces=3), history=res[-1].history)
    assert r.stats["reused_temporal"] == 0


@pytest.mark.slow
def test_long_static_run_stays_within_caps_and_finite():
    s = restir(8, 8, seed=13, restir_m_cap=20, restir_max_age=30)
    hist = None
    for f in range(1, 501):
        sc = cornell_box("area")
        sc.frame = f
        r = render_frame(sc, s, history=hist)
        hist = r.history
        for ch in hist.chains:
            t = ch.temporal
            assert t.M.max() <= 20 and t.age.max() <= 30 and reservoirs_finite(t) and np.all(t.W >= 0)
        assert np.isfinite(r.passes["Combined"]).all()
    assert r.stats["reused_temporal"] > 0


def test_forcing_every_effect_on_gives_the_same_restir_image():
    s = restir(16, 16, samples=2, seed=14)
    a = render_frame(cornell_box("area"), s)
    b = render_frame(cornell_box("area"), RenderSettings(**{**s.as_dict(), "force_all_effects": True}))
    assert b.stats["effects"] == EffectsPlan.everything().names()
    assert np.array_equal(a.passes["Combined"], b.passes["Combined"])


def _per_frame_unbiased(builder, frames, seeds, size=SIZE, **kw):
    refs = [img(render_frame(builder(f), RenderSettings(size, size, samples=REF_SPP, max_bounces=2, seed=70 + f))).mean()
            for f in range(1, frames + 1)]
    rel = []
    for k in range(seeds):
        res = animate(builder, restir(size, size, seed=600 + k, **kw), frames)
        rel.append(np.mean([img(r).mean() / ref - 1 for r, ref in zip(res, refs)]))
    return rel, res


@pytest.mark.slow
def test_glossy_scene_stays_unbiased():
    """Reconnection only onto rough x_s and the fade to the pixel's own sample on glossy x_v keep it unbiased."""
    rel, res = _per_frame_unbiased(lambda f: __import__("scenes").glossy_box(), 4, 10)
    assert "glossy" in res[-1].stats["effects"]
    assert_unbiased(rel)


@pytest.mark.slow
def test_moving_bump_mapped_objects_stay_unbiased():
    """Bump-mapped normals (moving with their object, and fixed in the world on a glossy floor):
    receivers keep their mapped lobes and x_s that depend on the direction are replayed."""
    from scenes import moving_bumpy_block_box
    rel, res = _per_frame_unbiased(moving_bumpy_block_box, 4, 10)
    assert "surface_detail" in res[-1].stats["effects"] and res[-1].stats["reused_temporal"] > 0
    assert_unbiased(rel)


@pytest.mark.slow
def test_depth_of_field_stays_unbiased():
    """Receivers found through a lens (a new point every frame and sample) reuse as any other."""
    def builder(f):
        sc = moving_block_box(f)
        sc.camera.aperture_size, sc.camera.focus_distance = 0.08, 2.5
        return sc
    rel, res = _per_frame_unbiased(builder, 4, 10)
    assert "depth_of_field" in res[-1].stats["effects"] and res[-1].stats["reused_temporal"] > 0
    assert_unbiased(rel)


@pytest.mark.slow
def test_transparent_surfaces_stay_unbiased():
    """A moving cut-out and a half-transparent panel: candidates through them, shifts tested through
    them, shading weighted by what they let through."""
    from scenes import screened_box
    rel, res = _per_frame_unbiased(screened_box, 4, 10)
    assert "alpha" in res[-1].stats["effects"] and res[-1].stats["reused_temporal"] > 0
    assert_unbiased(rel)


@pytest.mark.slow
def test_moving_glass_stays_unbiased():
    """A smooth glass ball moving and a frosted (rough transmission) block: glass x_v keep their own
    path sample, no reconnection lands on glass, specular chains stay path traced."""
    from scenes import glass_box
    rel, res = _per_frame_unbiased(glass_box, 4, 16, size=64)   # caustics: more seeds for the power
    assert "transmission" in res[-1].stats["effects"] and res[-1].stats["reused_temporal"] > 0
    assert_unbiased(rel)


@pytest.mark.slow
def test_deforming_mesh_matches_the_path_tracer():
    from scenes import deforming_block_box
    # The stretching block's light varies more between seeds: a larger image keeps the power.
    rel, res = _per_frame_unbiased(deforming_block_box, 4, 12, size=64)
    assert res[-1].stats["reused_temporal"] > 0
    assert_unbiased(rel)


def test_camera_cut_resets_history():
    res = animate(lambda f: cornell_box("area"), restir(seed=21), 2)
    sc = cornell_box("area")
    sc.frame = 3
    sc.camera.name = "another camera"     # a cut: the scene switched cameras (timeline markers)
    r = render_frame(sc, restir(seed=21), history=res[-1].history)
    assert r.stats["reused_temporal"] == 0


@pytest.mark.slow
def test_light_through_specular_first_bounces_is_path_traced_by_every_direct_light_path(monkeypatch):
    """Where a diffuse pixel's BSDF ray lands on glass (restir_gi.specular_x_s), no reservoir can
    reuse the path: its light is the mean over all D direct-light paths continued from there
    (specular_bounce_light), not the chain's one path.  Over the diffuse pixels of the box with a
    glass ball (caustics on the floor), the mean stays the path tracer's, and the variance over
    seeds falls well below the one-path variance (measured 0.43x over 64 seeds; at most 0.7x)."""
    from restir_gi_core import restir_gi
    from scenes import glass_box
    size = 24
    sc = glass_box(1)
    ref = img(render_frame(sc, RenderSettings(size, size, samples=512, max_bounces=3, seed=5)))
    first = render_frame(sc, restir(size, size, seed=0, max_bounces=3, light_passes=True))
    diffuse = first.passes["Diffuse Color"][..., :3].sum(axis=2) > 0
    assert diffuse.sum() > 150

    def runs(seeds):
        return np.stack([img(render_frame(sc, restir(size, size, seed=700 + k, max_bounces=3)))[diffuse]
                         for k in range(seeds)])
    split = runs(120)
    assert_unbiased(split.mean(axis=(1, 2)) / ref[diffuse].mean() - 1)
    monkeypatch.setattr(restir_gi, "splits_specular_bounces", lambda ctx, paths: False)
    one_path = runs(40)
    assert split.var(axis=0, ddof=1).mean() < 0.7 * one_path.var(axis=0, ddof=1).mean()


@pytest.mark.slow
def test_glass_pixels_trace_every_direct_light_path_whole():
    """Pixels whose surface takes nothing from reuse (glass: reuse_weight 0) trace each of their D
    direct-light paths whole (restir_gi.traced_whole), and the chain's own path counts 1 / D: over
    those pixels the mean stays the path tracer's, and the variance over seeds falls well below the
    one-path variance (D = 4: about a quarter; at most half is required)."""
    size, seeds = 24, 12
    from scenes import glass_ball_in_furnace
    sc = glass_ball_in_furnace()
    ref = img(render_frame(sc, RenderSettings(size, size, samples=512, max_bounces=3, seed=5)))
    first = render_frame(sc, restir(size, size, seed=0, max_bounces=3, light_passes=True))
    glass = first.passes["Diffuse Color"][..., :3].sum(axis=2) == 0
    assert glass.sum() > 60                      # the ball covers enough pixels
    runs = {d: np.stack([img(render_frame(sc, restir(size, size, seed=700 + k, max_bounces=3,
                                                     restir_direct_samples=d)))[glass]
                         for k in range(seeds)]) for d in (1, 4)}
    assert_unbiased(runs[4].mean(axis=(1, 2)) / ref[glass].mean() - 1)
    assert runs[4].var(axis=0, ddof=1).mean() < 0.5 * runs[1].var(axis=0, ddof=1).mean()
