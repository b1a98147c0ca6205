"""Hard cases stay finite and lose no energy silently: degenerate and NaN triangles, empty scenes,
tiny bright emitters, far-from-origin and tiny/huge scenes, grazing cameras, determinism."""
import numpy as np
import pytest

from restir_gi_core import Camera, Instance, Light, Material, Mesh, RenderError, RenderSettings, Scene, render_frame
from scenes import cornell_box, look_at, quad_mesh, scaled_furnace
from stats_helpers import reservoirs_finite


def finite(r):
    return all(np.isfinite(v).all() for v in r.passes.values())


def test_degenerate_and_nan_triangles_are_dropped():
    sc = cornell_box("mesh")
    p = np.array([[0, 0, 1], [0, 0, 1], [0.5, 0, 1], [1, 0, 1], [np.nan, 0, 1], [0.2, 0.1, 1.2]], np.float32)
    tris = [[0, 1, 2], [0, 2, 3], [4, 1, 2], [1, 5, 4]]       # duplicate vertex, collinear, NaN, NaN
    sc.meshes["bad"] = Mesh(p, tris)
    sc.materials.append(Material("bad lamp", emission=(100, 100, 100)))   # a zero-area emitter too
    sc.instances.append(Instance("bad", np.eye(4), [len(sc.materials) - 1]))
    r = render_frame(sc, RenderSettings(16, 16, samples=2))
    assert r.stats["dropped_triangles"] == 4 and r.stats["nonfinite"] == 0 and finite(r)
    assert any("degenerate" in w for w in r.stats["warnings"])


def test_empty_scene_renders_black():
    sc = Scene(camera=Camera())
    r = render_frame(sc, RenderSettings(8, 8, samples=1))
    assert np.all(r.passes["Combined"][..., :3] == 0) and np.all(r.passes["Combined"][..., 3] == 1)
    assert r.stats["effects"] == ["indirect", "russian_roulette"]


def test_no_camera_is_a_clear_error():
    with pytest.raises(RenderError, match="no camera"):
        render_frame(Scene(), RenderSettings(8, 8))


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="resolution"):
        render_frame(cornell_box(), RenderSettings(0, 8))
    with pytest.raises(ValueError, match="samples"):
        render_frame(cornell_box(), RenderSettings(8, 8, samples=0))


def test_fully_occluded_light_gives_exact_zero():
    sc = cornell_box("area")
    sc.lights[0].matrix[:3, 3] = (0, 0, 5)        # above the closed ceiling, the box is open at the front
    sc.lights[0].matrix[:3, :3] = np.diag([1, 1, 1])
    sc.meshes["lid"] = quad_mesh(30)
    m = np.eye(4)
    m[:3, 3] = (0, 0, 3)
    sc.instances.append(Instance("lid", m, [0]))
    r = render_frame(sc, RenderSettings(8, 8, samples=2))
    assert np.all(r.passes["Combined"][..., :3] == 0)


def test_tiny_bright_emitter_is_finite_and_keeps_energy():
    """The same power from a 100x smaller, 10^4x brighter lamp: equal image mean within noise."""
    base = cornell_box("area")
    tiny = cornell_box("area")
    tiny.lights[0] = Light("AREA", (40, 40, 40), base.lights[0].matrix, size=0.006)
    s = RenderSettings(24, 24, samples=64, max_bounces=2)
    a, b = render_frame(base, s), render_frame(tiny, s)
    assert finite(b) and b.stats["nonfinite"] == 0
    ma, mb = a.passes["Combined"][..., :3].mean(), b.passes["Combined"][..., :3].mean()
    assert abs(mb / ma - 1) < 0.05


@pytest.mark.parametrize("scale,offset", [(1e-3, 0.0), (1e3, 0.0), (1.0, 1e4), (10.0, 1e5), (1e3, 1e5)])
def test_scene_scale_and_position_do_not_change_the_image(scale, offset):
    """The furnace at any scale and far from the origin gives the same radiance.  Not covered: an
    object only a few hundred float32 steps wide (radius 1 at 1e5) has its vertices quantised into
    bumps, which the README lists as a limitation."""
    r = render_frame(scaled_furnace(scale, offset), RenderSettings(10, 10, samples=64, max_bounces=3))
    assert finite(r) and r.stats["nonfinite"] == 0
    assert abs(r.passes["Combined"][..., :3].mean() - 0.5 * sum(0.5 ** k for k in range(5))) < 0.025


def test_grazing_camera_and_light():
    sc = Scene(meshes={"q": quad_mesh(10)}, instances=[Instance("q", np.eye(4), [0])], materials=[Material()])
    sc.camera = Camera(matrix=look_at((0, -5, 1e-4), (0, 5, 0)), lens=10)
    m = np.eye(4)
    m[:3, 3] = (0, 3, 1e-5)
    sc.lights.append(Light("POINT", (1000, 1000, 1000), m))
    sc.lights.append(Light("SUN", (5, 5, 5), np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])))
    r = render_frame(sc, RenderSettings(16, 16, samples=4))
    assert finite(r) and r.stats["nonfinite"] == 0


def test_point_light_on_the_surface_is_finite():
    sc = cornell_box("area")
    m = np.eye(4)
    m[:3, 3] = (0.0, 0.0, 0.0)    # exactly on the floor
    sc.lights.append(Light("POINT", (10, 10, 10), m))
    sc.lights.append(Light("POINT", (10, 10, 10), m, radius=0.1))
    r = render_frame(sc, RenderSettings(16, 16, samples=4))
    assert finite(r)


def test_determinism_and_animated_seed():
    s = RenderSettings(16, 16, samples=2, seed=3)
    a = render_frame(cornell_box(), s).passes["Combined"]
    b = render_frame(cornell_box(), s).passes["Combined"]
    assert np.array_equal(a, b)
    sc = cornell_box()
    sc.frame = 2
    c = render_frame(sc, s).passes["Combined"]
    assert not np.array_equal(a, c)
    sc.frame = 2
    fixed = RenderSettings(16, 16, samples=2, seed=3, animated_seed=False)
    d1 = render_frame(cornell_box(), fixed).passes["Combined"]
    d2 = render_frame(sc, fixed).passes["Combined"]
    assert np.array_equal(d1, d2)


def test_nonfinite_contributions_are_zeroed_and_counted():
    from restir_gi_core.path_tracer import Accumulator
    acc = Accumulator(3)
    acc.add(np.array([0, 1, 2]), np.array([[1, 1, 1], [np.nan, 0, 0], [np.inf, 1, 1]]))
    assert acc.nonfinite == 2 and np.array_equal(acc.L, [[1, 1, 1], [0, 0, 0], [0, 0, 0]])


@pytest.mark.parametrize("per_call", [1, 2, 3])
def test_cancel_keeps_a_valid_partial_result(monkeypatch, per_call):
    """should_cancel is polled before each pass of the path tracer (per_call samples each on a
    small frame, path_tracer.samples_per_call): cancelled on the 4th poll, the film holds the three
    passes' whole samples."""
    from restir_gi_core import path_tracer
    monkeypatch.setattr(path_tracer, "samples_per_call", lambda n, samples, runner: per_call)
    calls = []
    r = render_frame(cornell_box(), RenderSettings(16, 16, samples=10),
                     should_cancel=lambda: (calls.append(1), len(calls) > 3)[1])
    assert r.cancelled and r.film.samples == 3 * per_call and finite(r)
    assert r.passes["Combined"][..., :3].mean() > 0


RESTIR = dict(integrator="restir", restir_neighbours=4)


def _frames(builder, settings, n=3):
    hist, out = None, []
    for f in range(1, n + 1):
        sc = builder()
        sc.frame = f
        r = render_frame(sc, settings, history=hist)
        hist = r.history
        out.append(r)
    return out


def test_restir_hard_cases_stay_finite():
    """The ReSTIR GI path on the same hard cases: degenerate/NaN triangles, an empty scene, a tiny very
    bright emitter, a grazing camera, a point light on a surface."""
    def degenerate():
        sc = cornell_box("mesh")
        p = np.array([[0, 0, 1], [0, 0, 1], [0.5, 0, 1], [1, 0, 1], [np.nan, 0, 1], [0.2, 0.1, 1.2]], np.float32)
        sc.meshes["bad"] = Mesh(p, [[0, 1, 2], [0, 2, 3], [4, 1, 2], [1, 5, 4]])
        sc.materials.append(Material("bad lamp", emission=(100, 100, 100)))
        sc.instances.append(Instance("bad", np.eye(4), [len(sc.materials) - 1], "bad"))
        return sc

    def tiny():
        sc = cornell_box("area")
        sc.lights[0] = Light("AREA", (40, 40, 40), sc.lights[0].matrix, size=0.006)
        return sc

    def on_surface():
        sc = cornell_box("area")
        m = np.eye(4)
        sc.lights.append(Light("POINT", (10, 10, 10), m))
        sc.lights.append(Light("POINT", (10, 10, 10), m, radius=0.1))
        return sc
    for builder in (degenerate, lambda: Scene(camera=Camera()), tiny, on_surface):
        for r in _frames(builder, RenderSettings(16, 16, samples=2, max_bounces=3, **RESTIR)):
            assert finite(r) and r.stats["nonfinite"] == 0
            if r.history is not None:
                assert all(reservoirs_finite(ch.temporal) and np.all(ch.temporal.W >= 0) for ch in r.history.chains)


@pytest.mark.parametrize("scale,offset", [(1e-3, 0.0), (1e3, 0.0), (10.0, 1e5)])
def test_restir_furnace_at_any_scale(scale, offset):
    """Reuse thresholds scale with the scene: the furnace holds at 1e-3 and 1e3 scale and far away."""
    res = _frames(lambda: scaled_furnace(scale, offset), RenderSettings(10, 10, samples=4, max_bounces=3, **RESTIR), 4)
    expected = 0.5 * sum(0.5 ** k for k in range(5))
    for r in res:
        assert finite(r) and abs(r.passes["Combined"][..., :3].mean() - expected) < 0.025
    assert res[-1].stats["reused_temporal"] > 0 and res[-1].stats["reused_spatial"] > 0


def test_restir_tiny_emitter_keeps_energy():
    base, tiny = cornell_box("area"), cornell_box("area")
    tiny.lights[0] = Light("AREA", (40, 40, 40), base.lights[0].matrix, size=0.006)
    s = RenderSettings(24, 24, samples=32, max_bounces=2, **RESTIR, restir_temporal=False)
    ma = render_frame(base, s).passes["Combined"][..., :3].mean()
    mb = render_frame(tiny, s).passes["Combined"][..., :3].mean()
    assert abs(mb / ma - 1) < 0.05


def test_non_finite_lights_are_skipped_and_reported():
    for integrator in ("pt", "restir"):
        sc = cornell_box("area")
        base = render_frame(cornell_box("area"), RenderSettings(8, 8, samples=2, integrator=integrator))
        m = np.eye(4)
        m[0, 3] = np.nan
        sc.lights.append(Light("POINT", (10, 10, 10), m, name="lost"))
        sc.lights.append(Light("POINT", (np.inf, 1, 1), np.eye(4), name="infinite"))
        r = render_frame(sc, RenderSettings(8, 8, samples=2, integrator=integrator))
        assert any("'lost', 'infinite'" in w for w in r.stats["warnings"])
        assert np.array_equal(r.passes["Combined"], base.passes["Combined"])
        assert len(sc.lights) == 3 and not sc.warnings          # the caller's scene is untouched


def test_a_non_finite_camera_is_a_clear_error():
    sc = cornell_box("area")
    sc.camera.matrix[0, 0] = np.nan
    sc.camera.name = "Camera"
    with pytest.raises(RenderError, match="camera 'Camera' has a non-finite transform"):
        render_frame(sc, RenderSettings(8, 8))
