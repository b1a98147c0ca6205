"""ReSTIR DI (restir_gi_core/restir_di.py): resampled light candidates and their spatial reuse keep
the direct light unbiased for every light type (image means over independent seeds against a
path-traced reference, with the power control of stats_helpers), mixed with the path tracer's
direct light where a pixel is not eligible (glossy surfaces); the effects plan reports the stage;
the option off leaves images as they were."""
import numpy as np
import pytest

from restir_gi_core import Light, RenderSettings, render_frame
from restir_gi_core.effects import EffectsPlan
from scenes import cornell_box, glossy_box, look_at, translate
from stats_helpers import assert_unbiased

SIZE = 32
REF_SPP = 2048     # its noise is common to every seed: at 512 it decided some t-tests (sphere: ref +0.1 %)
SEEDS = 12


def lit_box(light):
    """The Cornell box of tests/scenes.py lit by one light of each kind."""
    if light in ("area", "mesh"):
        return cornell_box(light)
    if light == "mesh_and_sphere":
        # An emissive quad and a sphere lamp: the BSDF candidate may find either kind.
        sc = cornell_box("mesh")
        sc.lights.append(Light("POINT", (10, 10, 10), translate(0.4, 0.2, 1.2), radius=0.2))
        return sc
    if light == "several":
        # A bright small light, a dim large one and a point light: RIS picks among them per pixel.
        sc = cornell_box("area")
        sc.lights.clear()
        sc.lights += [Light("AREA", (60, 60, 60), translate(-0.6, 0.3, 1.98), shape="DISK", size=0.2),
                      Light("AREA", (10, 10, 10), translate(0.5, -0.3, 1.98), shape="RECTANGLE", size=0.8, size_y=0.5),
                      Light("POINT", (5, 5, 5), translate(0.7, 0.6, 0.3))]
        return sc
    sc = cornell_box("area")
    sc.lights.clear()
    at = translate(0.2, -0.2, 1.5)
    if light == "sun":
        # Shining in through the open front, down onto the floor and the block.
        m = look_at((0, -3, 3), (0, 0, 0))
        sc.lights.append(Light("SUN", (3, 3, 3), m, angle=0.1))
    else:
        sc.lights.append({"point": Light("POINT", (20, 20, 20), at),
                          "sphere": Light("POINT", (20, 20, 20), at, radius=0.3),
                          "spot": Light("SPOT", (60, 60, 60), translate(0, 0, 1.9), spot_size=2.0, spot_blend=0.6),
                          "disk": Light("AREA", (40, 40, 40), translate(0, 0, 1.98), shape="DISK", size=0.6),
                          "rectangle": Light("AREA", (40, 40, 40), translate(0.3, 0, 1.98), shape="RECTANGLE",
                                             size=0.8, size_y=0.3)}[light])
    return sc


# The mean is taken below the ceiling: the lamp the camera sees there is the same estimate with or
# without DI, and its edges would cost the test its power.
LIT = slice(SIZE // 3, None)


def direct_mean(sc, seed, **kw):
    kw = {"restir_direct_samples": 1, **kw}     # the first path's share is all DI then
    s = RenderSettings(SIZE, SIZE, samples=4, max_bounces=0, seed=seed, integrator="restir", restir_di=True, **kw)
    r = render_frame(sc, s)
    assert r.stats["nonfinite"] == 0 and "direct_reuse" in r.stats["effects"]
    return r.passes["Combined"][LIT, :, :3].astype(np.float64).mean()


def reference_mean(sc):
    return render_frame(sc, RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=0, seed=999)).passes[
        "Combined"][LIT, :, :3].astype(np.float64).mean()


@pytest.mark.parametrize("spatial", [0, 1])
@pytest.mark.parametrize("light", ["area", "mesh", "rectangle", "disk", "point", "sphere", "spot", "sun", "several",
                                   "mesh_and_sphere"])
def test_resampled_direct_light_is_unbiased(light, spatial):
    """Twice the usual seeds: 18 cases at alpha = 0.01 would otherwise see a chance failure often
    (the disk with spatial reuse gave p = 0.004 on 12 seeds, p = 0.89 on 36; the sphere p = 0.19 on
    48 seeds against a 4096-spp reference)."""
    ref = reference_mean(lit_box(light))
    rel = [direct_mean(lit_box(light), 200 + k, restir_di_spatial_passes=spatial) / ref - 1 for k in range(2 * SEEDS)]
    assert_unbiased(rel)


def test_glossy_pixels_keep_the_path_tracers_direct_light_and_the_mixture_is_unbiased():
    ref = reference_mean(glossy_box())
    rel = [direct_mean(glossy_box(), 300 + k) / ref - 1 for k in range(SEEDS)]
    assert_unbiased(rel)


def test_the_check_sees_a_biased_reuse():
    """Negative control: the biased mode's 1/M normalisation (with its Jacobian-rejected and
    one-sided neighbours) is measurably off on the rectangle light; the test above would reject it."""
    sc = lit_box("rectangle")
    ref = reference_mean(sc)
    rel = [direct_mean(lit_box("rectangle"), 400 + k, restir_unbiased=False, restir_di_spatial_passes=2) / ref - 1
           for k in range(SEEDS)]
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(rel)


def test_more_candidates_and_chains_lower_the_error():
    sc = lit_box("several")
    ref = render_frame(sc, RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=0, seed=999)).passes["Combined"]

    def err(**kw):
        out = []
        for k in range(4):
            s = RenderSettings(SIZE, SIZE, max_bounces=0, seed=500 + k, integrator="restir", restir_di=True,
                               restir_di_spatial_passes=0, restir_direct_samples=1, **kw)
            out.append(np.mean((render_frame(lit_box("several"), s).passes["Combined"] - ref)[..., :3] ** 2))
        return np.mean(out)
    one = err(samples=1, restir_di_candidates=1)
    assert err(samples=1, restir_di_candidates=8) < 0.8 * one
    assert err(samples=4, restir_di_candidates=8) < 0.5 * err(samples=1, restir_di_candidates=8)


def test_the_plan_runs_direct_reuse_only_when_asked_and_something_emits():
    sc = cornell_box("area")
    off = render_frame(sc, RenderSettings(16, 16, samples=1, max_bounces=1, integrator="restir", seed=3))
    assert "direct_reuse" not in off.stats["effects"]
    dark = cornell_box("area")
    dark.lights.clear()
    r = render_frame(dark, RenderSettings(16, 16, samples=1, max_bounces=1, integrator="restir", restir_di=True))
    assert "direct_reuse" not in r.stats["effects"]
    assert "direct_reuse" in EffectsPlan.everything().names()


def test_option_off_leaves_the_image_unchanged_by_forcing_the_stage():
    """Forcing every effect on (direct_reuse included) with the option off changes nothing."""
    s = dict(samples=1, max_bounces=1, integrator="restir", seed=4)
    a = render_frame(cornell_box("area"), RenderSettings(16, 16, **s))
    b = render_frame(cornell_box("area"), RenderSettings(16, 16, force_all_effects=True, **s))
    assert np.allclose(a.passes["Combined"], b.passes["Combined"], rtol=1e-5, atol=1e-6)


def test_direct_and_indirect_resampling_together_stay_unbiased_over_frames():
    """ReSTIR DI with ReSTIR GI (temporal and spatial) over 4 frames of the Cornell box: the
    per-seed frame average's image mean matches the path tracer's."""
    from scenes import animate
    ref = render_frame(cornell_box("area"), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=2, seed=998)).passes[
        "Combined"][..., :3].astype(np.float64).mean()
    s = dict(samples=2, max_bounces=2, integrator="restir", restir_di=True, restir_direct_samples=1)
    rel = []
    for k in range(SEEDS):
        res = animate(lambda f: cornell_box("area"), RenderSettings(SIZE, SIZE, seed=600 + k, **s), 4)
        assert res[-1].stats["reused_temporal"] > 0 and all(r.stats["nonfinite"] == 0 for r in res)
        rel.append(np.mean([r.passes["Combined"][..., :3].astype(np.float64).mean() for r in res]) / ref - 1)
    assert_unbiased(rel)


def _moving_camera_box(frame):
    sc = cornell_box("area")
    sc.camera.matrix = look_at((0.05 * frame, -3.9, 1.0), (0, 0, 1.0))
    return sc


def test_light_samples_are_reused_over_frames_without_bias():
    """Temporal reuse of light samples (the camera moves, the lights stay): the previous frame's
    sample is taken in many pixels, and the per-seed frame average's mean matches the path tracer."""
    from scenes import animate
    frames = 5
    ref = np.mean([render_frame(_moving_camera_box(f), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=0,
                                                                      seed=990 + f)).passes["Combined"][LIT, :, :3]
                   .astype(np.float64).mean() for f in range(1, frames + 1)])
    s = dict(samples=2, max_bounces=0, integrator="restir", restir_di=True, restir_direct_samples=1)
    rel = []
    for k in range(SEEDS):
        res = animate(_moving_camera_box, RenderSettings(SIZE, SIZE, seed=700 + k, **s), frames)
        assert res[-1].stats["reused_temporal_direct"] > SIZE * SIZE // 4
        rel.append(np.mean([r.passes["Combined"][LIT, :, :3].astype(np.float64).mean() for r in res]) / ref - 1)
    assert_unbiased(rel)


@pytest.mark.parametrize("unbiased", [True, False])
def test_unbiased_direct_shading_needs_no_final_visibility_ray(monkeypatch, unbiased):
    """Final shading casts no visibility ray in unbiased mode (restir_di.shade, tested): every sample
    it is given there is seen from its pixel, after temporal reuse (the camera moves) and a spatial
    pass.  The check traces the ray anyway.  Biased mode, whose reuse tests nothing, is the negative
    control: there some samples are occluded, and shading still casts its ray."""
    from scenes import animate
    from restir_gi_core import restir_di
    seen, flags = [], []
    original = restir_di.shade

    def checked(ctx, gbuf, res, active, tested=False):
        rows = np.flatnonzero(active & (res.kind != restir_di.NONE) & (res.W > 0))
        recv, smp = gbuf.recv.take(rows), res.take(rows)
        _F, _p, _t, wi, dist = restir_di.evaluate(ctx, recv, smp)
        seen.append(restir_di.visibility(ctx, recv, smp, wi, dist).max(axis=1))
        flags.append(tested)
        return original(ctx, gbuf, res, active, tested)
    monkeypatch.setattr(restir_di, "shade", checked)
    s = RenderSettings(SIZE, SIZE, samples=2, max_bounces=0, seed=5, integrator="restir", restir_di=True,
                       restir_direct_samples=1, restir_di_spatial_passes=1, restir_unbiased=unbiased)
    res = animate(_moving_camera_box, s, 4)
    assert res[-1].stats["reused_temporal_direct"] > 0
    v = np.concatenate(seen)
    assert len(v) > SIZE * SIZE and all(f == unbiased for f in flags)
    if unbiased:
        assert np.all(v == 1)
    else:
        assert np.mean(v == 0) > 0.005


def _changing_lights(frame):
    """The several-lights box, the camera moving, and every light changing strength or colour from
    frame to frame: the small bright disk is off on frames 1-2 (so the other lights' entry numbers
    change when it comes on), the large one changes colour, the point light dims."""
    sc = lit_box("several")
    sc.camera.matrix = look_at((0.05 * frame, -3.9, 1.0), (0, 0, 1.0))
    disk, panel, point = sc.lights
    disk.strength = (0.0, 0.0, 0.0) if frame < 3 else (60.0, 60.0, 60.0)
    k = (1.0, 0.5, 1.5, 0.8, 1.2, 0.6)[frame - 1]
    panel.strength = (10.0, 10.0 * k, 10.0 / k)
    point.strength = (5.0 * k,) * 3
    return sc


def _changing_lights_error(ref, seeds, base_seed):
    """Per seed: the mean over frames 3-6 (the disk on) of frame mean / reference - 1, and each
    frame's count of pixels that took the previous light sample."""
    from scenes import animate
    s = dict(samples=2, max_bounces=0, integrator="restir", restir_di=True, restir_direct_samples=1)
    rel, reused = [], []
    for k in range(seeds):
        res = animate(_changing_lights, RenderSettings(SIZE, SIZE, seed=760 + base_seed + k, **s), 6)
        reused.append([r.stats["reused_temporal_direct"] for r in res])
        means = np.array([r.passes["Combined"][LIT, :, :3].astype(np.float64).mean() for r in res[2:]])
        rel.append(np.mean(means / ref) - 1)
    return rel, np.array(reused)


def test_light_samples_are_reused_across_changes_of_strength_and_colour():
    """restir_di.Relight: with every light changing strength or colour on every frame (and one coming
    on), light samples are still reused from the previous frame, and the frames' means match the
    path tracer's.  Before, any change of a light restarted every pixel's light reservoir.
    Negative control (sharing the references, the costly part): reusing the previous samples with
    the radiance they had (entries matched, radiance not updated) is rejected as biased."""
    from restir_gi_core import restir_di
    ref = np.array([render_frame(_changing_lights(f), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=0,
                                                                     seed=990 + f)).passes["Combined"][LIT, :, :3]
                    .astype(np.float64).mean() for f in range(3, 7)])
    rel, reused = _changing_lights_error(ref, SEEDS, 0)
    # Frame 3, where the bright disk comes on, takes fewer previous samples (its fresh candidates win).
    assert (reused[:, [1, 3, 4, 5]] > SIZE * SIZE // 4).all() and (reused[:, 2] > 0).all(), reused
    assert_unbiased(rel)

    relit = restir_di.Relight.previous_to_current

    def stale(self, R):
        out = relit(self, R)
        out.Le = np.where((out.kind != restir_di.NONE)[:, None], R.Le, out.Le)
        return out
    with pytest.MonkeyPatch.context() as m:
        m.setattr(restir_di.Relight, "previous_to_current", stale)
        rel_stale, _ = _changing_lights_error(ref, SEEDS, 100)
    with pytest.raises(AssertionError, match="biased"):
        assert_unbiased(rel_stale)


def _back_wall(frame=1):
    """The several-lights box seen close up on its back wall: no edges in the picture, so the error
    left is the light sampling's (not the pixel footprint's)."""
    sc = lit_box("several")
    sc.camera.matrix = look_at((0, -0.5, 1.0), (0, 1, 1.0))
    return sc


def test_temporal_reuse_lowers_the_error_of_a_still_scene():
    ref = render_frame(_back_wall(), RenderSettings(SIZE, SIZE, samples=REF_SPP, max_bounces=0, seed=999)).passes[
        "Combined"][..., :3]
    from scenes import animate
    # Two light candidates: with the light tree's choice, eight already leave little for history to add
    # here (measured, frame 6: 0.0142 with the history against 0.0157 without; with two, below).
    s = dict(samples=1, max_bounces=0, integrator="restir", restir_di=True, restir_direct_samples=1,
             restir_di_candidates=2)

    def err(temporal):
        out = []
        for k in range(4):
            res = animate(_back_wall, RenderSettings(SIZE, SIZE, seed=800 + k, restir_temporal=temporal, **s), 6)
            assert (res[-1].stats["reused_temporal_direct"] > 0) == temporal
            out.append(np.mean((res[-1].passes["Combined"][..., :3] - ref) ** 2))
        return np.mean(out)
    # Measured: 0.0215 with the history, 0.0392 without (frame 6).
    with_history, without = err(True), err(False)
    assert with_history < 0.75 * without, (with_history, without)


def test_a_pixel_in_a_bright_lights_shadow_keeps_the_dim_light_it_sees():
    """Visibility is in the initial target (restir_di.initial_reservoirs): on the floor behind the
    thin wall (tests/scenes.py), hidden from a bright point light and lit by a dim one, every
    reservoir holds the dim light.  With the bright light's candidate chosen before its test (the
    target without V), most of those pixels would be left black; here (one frame, no reuse) every
    pixel the dim light reaches keeps some light, and the half's mean matches the path tracer."""
    from scenes import thin_wall

    def scene():
        sc = thin_wall()
        sc.lights.append(Light("POINT", (3, 3, 3), translate(-1.0, 0, 1.0)))
        return sc
    s = dict(samples=1, max_bounces=0, integrator="restir", restir_di=True, restir_direct_samples=1,
             restir_di_candidates=4)
    dark = slice(None), slice(2, SIZE // 2 - 2)        # the -x floor, away from the wall's pixels
    r = render_frame(scene(), RenderSettings(SIZE, SIZE, seed=11, **s))
    assert "direct_reuse" in r.stats["effects"]
    lum = r.passes["Combined"][dark][..., :3].sum(axis=-1)
    assert np.mean(lum > 0) > 0.99, np.mean(lum > 0)
    ref = render_frame(scene(), RenderSettings(SIZE, SIZE, samples=256, max_bounces=0, seed=999)).passes[
        "Combined"][dark][..., :3].astype(np.float64).mean()
    rel = [render_frame(scene(), RenderSettings(SIZE, SIZE, seed=20 + k, **s)).passes["Combined"][dark][..., :3]
           .astype(np.float64).mean() / ref - 1 for k in range(SEEDS)]
    assert_unbiased(rel)


def test_resampled_direct_light_through_transparent_surfaces_is_unbiased():
    """A cut-out and a tinted half-transparent sheet in the box (tests/scenes.py screened_box): a
    light candidate behind either counts as seen where some of its light passes (the initial
    target's visibility), and shading weighs it by the transmittance."""
    from scenes import screened_box
    ref = reference_mean(screened_box(1))
    rel = [direct_mean(screened_box(1), 600 + k) / ref - 1 for k in range(SEEDS)]
    assert_unbiased(rel)


def test_light_reservoirs_survive_the_disk_cache(tmp_path):
    from restir_gi_core import history_io
    s = RenderSettings(16, 16, samples=1, max_bounces=0, integrator="restir", restir_di=True, seed=5)
    r = render_frame(cornell_box("area"), s)
    path = history_io.save(str(tmp_path), ("k",), r.history)
    back = history_io.load(str(tmp_path), ("k",), r.history.frame, s)
    assert path and back is not None
    a, b = r.history.chains[0].direct, back.chains[0].direct
    assert b is not None and np.array_equal(a.y, b.y) and np.array_equal(a.W, b.W) and np.array_equal(a.kind, b.kind)


@pytest.mark.parametrize("light", ["emission", "point"])
def test_furnace_with_direct_reuse(light):
    """pbrt-v4's closed-sphere furnace (tests/test_furnace.py) with ReSTIR DI and GI on, over three
    frames of history: the sphere's own emission (emitter triangles as DI candidates) or a point
    light at its centre gives the closed-form radiance."""
    from scenes import furnace_sphere
    sc = furnace_sphere(albedo=0.5, emission=0.5) if light == "emission" else \
        furnace_sphere(albedo=0.5, point_intensity=np.pi)
    s = RenderSettings(10, 10, samples=16, max_bounces=3, seed=3, integrator="restir", restir_di=True)
    hist = None
    for f in range(1, 4):
        sc.frame = f
        r = render_frame(sc, s, history=hist)
        hist = r.history
        assert r.stats["nonfinite"] == 0 and "direct_reuse" in r.stats["effects"]
    expected = 0.5 * sum(0.5 ** k for k in range(5)) if light == "emission" else sum(0.5 ** (k + 1) for k in range(4))
    assert r.stats["reused_temporal_direct"] > 0
    assert abs(r.passes["Combined"][..., :3].mean() - expected) < 0.025 * expected / 0.5


def _switching_lights(frame, at=4):
    """The Cornell box whose ceiling light goes off at frame `at` while a point light comes on."""
    sc = cornell_box("area")
    if frame >= at:
        sc.lights[0].strength = (0.0, 0.0, 0.0)
    sc.lights.append(Light("POINT", (25.0, 25.0, 25.0) if frame >= at else (0.0, 0.0, 0.0), translate(0.5, -0.5, 1.0)))
    return sc


@pytest.mark.parametrize("policy,settled_from", [("every_frame", 4), ("every_n", 6)])
def test_lights_switched_on_and_off_reach_their_new_level(policy, settled_from):
    """ReSTIR DI + GI over 7 frames, the ceiling light off and a point light on from frame 4: every
    frame's mean is that frame's path-traced level within the noise, from the first refresh of L_o
    after the switch on (at once when refreshing every frame; from frame 6 when every 3rd).  The
    light reservoirs are reused across the switch with each frame's radiance (restir_di.Relight);
    GI's reused paths carry the old L_o until their refresh, as the paper's policy does."""
    from scenes import animate
    frames, size = 7, 20
    s = dict(samples=4, max_bounces=1, integrator="restir", restir_di=True, restir_refresh=policy,
             restir_refresh_period=3)
    refs = np.array([render_frame(_switching_lights(f), RenderSettings(size, size, samples=256, max_bounces=1, seed=99))
                     .passes["Combined"][..., :3].astype(np.float64).mean() for f in range(1, frames + 1)])
    assert refs[4] < 0.8 * refs[1] or refs[4] > 1.25 * refs[1]     # the switch changes the level
    means = np.mean([[r.passes["Combined"][..., :3].astype(np.float64).mean()
                      for r in animate(_switching_lights, RenderSettings(size, size, seed=40 + k, **s), frames)]
                     for k in range(3)], axis=0)
    ratio = means / refs
    print(policy, "frame mean / reference:", np.round(ratio, 3).tolist())
    settled = np.r_[0:3, settled_from - 1:frames]
    assert np.all(np.abs(ratio[settled] - 1) < 0.06), ratio
    if policy == "every_n":
        # The check sees stale light: before the refresh, the old ceiling light lingers (11 %, measured).
        assert np.max(np.abs(ratio[3:5] - 1)) > 0.06, ratio
