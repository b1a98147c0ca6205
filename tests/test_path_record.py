"""Skipping temporal replays that cannot differ (path_record.py), and direct light from a light
sample alone on the extra ReSTIR GI direct paths (path_tracer nee_only)."""
import numpy as np
import pytest
from scipy import stats

from restir_gi_core import Camera, Instance, Light, Material, Mesh, RenderSettings, Scene, render_frame
from restir_gi_core.bsdf import Lobes, MaterialTable
from restir_gi_core.camera import sample_rays
from restir_gi_core.history import instance_keys, lighting_signature
from restir_gi_core.path_record import DIRECTION, POINT, PathRecord, SceneChange
from restir_gi_core.path_tracer import nee_alone_suffices, trace_paths
from restir_gi_core.renderer import RenderContext, StageTimer
from scenes import cornell_box, glossy_box, moving_block_box, translate
from stats_helpers import assert_same_mean


def restir(**kw):
    base = dict(samples=1, max_bounces=3, integrator="restir", seed=4)
    base.update(kw)
    return RenderSettings(24, 24, **base)


def animate(builder, settings, frames):
    out, hist = [], None
    for f in range(1, frames + 1):
        r = render_frame(builder(f), settings, history=hist)
        hist = r.history
        out.append(r)
    return out


def combined(r):
    return r.passes["Combined"][..., :3]


# -- the skip changes no image ------------------------------------------------------------------

def test_skipping_unchanged_replays_gives_the_same_images():
    on = animate(moving_block_box, restir(), 4)
    off = animate(moving_block_box, restir(restir_skip_unchanged_replays=False), 4)
    assert sum(r.stats["replays_skipped"] for r in on) > 0          # the skip happens ...
    assert sum(r.stats["replays"] for r in on) > 0                  # ... but not everywhere: the block moves
    assert all(r.stats["replays_skipped"] == 0 for r in off)
    for a, b in zip(on, off):
        np.testing.assert_allclose(combined(a), combined(b), rtol=1e-6, atol=1e-7)


def test_skip_test_can_fail(monkeypatch):
    """Negative control: declaring every path unchanged (stale radiance next to the moving block)
    changes the image, so the test above would see a wrong skip."""
    off = animate(moving_block_box, restir(restir_skip_unchanged_replays=False), 4)
    monkeypatch.setattr(SceneChange, "unchanged", lambda self, pt, kind, tri, pt_rows=None: np.ones(len(tri), bool))
    wrong = animate(moving_block_box, restir(), 4)
    assert any(np.abs(combined(a) - combined(b)).max() > 1e-3 for a, b in zip(wrong, off))


def _changed_lighting(mod):
    """Frame 1 as is; frame 2 changes only a light's size or a wall's colour (no geometry); frame 3
    also moves the block."""
    def build(f):
        sc = moving_block_box(1 if f < 3 else 2)
        sc.frame = f
        if f >= 2 and mod == "light":
            sc.lights[0].size = 1.0
        if f >= 2 and mod == "material":
            sc.materials[1].diffuse = (0.05, 0.05, 0.65)
        return sc
    return build


@pytest.mark.parametrize("mod", ["light", "material"])
def test_a_lighting_or_material_change_makes_the_history_stale(mod):
    """Regression (found in review): a change that moves no geometry must still replay every L_o,
    or the stored radiance of the old lighting survives every later skip."""
    on = animate(_changed_lighting(mod), restir(), 3)
    off = animate(_changed_lighting(mod), restir(restir_skip_unchanged_replays=False), 3)
    assert on[1].stats["replays"] > 0 and on[1].stats["replays_skipped"] == 0
    assert on[2].stats["replays_skipped"] > 0
    for a, b in zip(on, off):
        np.testing.assert_allclose(combined(a), combined(b), rtol=1e-6, atol=1e-7)


def _tilted_normals(f):
    """The moving block box with the room's faces smooth-shaded by normals tilted ~40 degrees."""
    sc = moving_block_box(f)
    for name in ("floor", "back", "left", "right", "ceiling"):
        m = sc.meshes[name]
        ng = np.cross(m.positions[1] - m.positions[0], m.positions[2] - m.positions[0])
        ng /= np.linalg.norm(ng)
        t = np.cross(ng, [0.3, 0.5, 0.8])
        n = 0.75 * ng + 0.66 * t / np.linalg.norm(t)
        m.corner_normals = np.broadcast_to(n / np.linalg.norm(n), (2, 3, 3)).astype(np.float32).copy()
        m.smooth = np.ones(2, bool)
    return sc


def test_skip_with_smooth_normals_facing_away_from_a_receiver():
    """Regression (found in review): a Lambertian x_s whose interpolated normal faces away from one
    of the receivers has an L_o that depends on the receiver, so it must be replayed."""
    s = dict(max_bounces=2)
    on = animate(_tilted_normals, restir(**s), 4)
    off = animate(_tilted_normals, restir(restir_skip_unchanged_replays=False, **s), 4)
    assert sum(r.stats["replays_skipped"] for r in on) > 0
    for a, b in zip(on, off):
        np.testing.assert_allclose(combined(a), combined(b), rtol=1e-6, atol=1e-7)


def test_a_static_scene_replays_nothing():
    res = animate(lambda f: cornell_box("area"), restir(), 3)
    assert all(r.stats["replays"] == 0 for r in res)


# -- SceneChange on hand-made paths -----------------------------------------------------------------

def _frames():
    """Flat geometry and lighting of two frames of the moving block (block x in [-0.6, 0.0], then +0.08)."""
    s = restir()
    out = []
    for f in (1, 2):
        sc = moving_block_box(f)
        ctx = RenderContext(sc, s, StageTimer())
        out.append((sc, ctx, lighting_signature(ctx, sc)))
    return out


def _change(frames=None):
    (s1, c1, l1), (s2, c2, l2) = frames or _frames()
    emissive = np.asarray(c2.mt.emission).max(axis=1) > 0
    return SceneChange.between(c1.geom, c2.geom, instance_keys(s1.instances), instance_keys(s2.instances), l1, l2,
                               emissive), c2.geom


def _record(points, kinds, shadow=None, tris=None):
    """One path: vertices (kind POINT / DIRECTION) and optional shadow-ray ends (point or direction)."""
    k = 4
    rec = PathRecord.empty(1, k)
    for j, (p, kd) in enumerate(zip(points, kinds)):
        rec.pt[0, j], rec.kind[0, j] = p, kd
    for j, (p, kd) in (shadow or {}).items():
        rec.pt[0, k + j], rec.kind[0, k + j] = p, kd
    rec.tri[0, :len(points)] = tris if tris is not None else 0      # triangle 0: the floor
    return rec


def _unchanged(change, rec):
    return bool(change.unchanged(rec.pt, rec.kind, rec.tri)[0])


def test_scene_change_holds_only_the_moved_block():
    change, geom = _change()
    block = np.flatnonzero(np.array([geom.instance[t] for t in range(geom.count)]) == 5)
    assert change.changed_tri.sum() == len(block) == 12
    assert change.changed_tri[block].all()
    assert change.triangles == 24        # the block's triangles in both frames


@pytest.mark.parametrize("path,expect", [
    # floor -> back wall, far to the right of the block (x > 0.5): untouched
    ((((0.8, -0.8, 0.0), (0.8, 1.0, 1.5)), (POINT, POINT)), True),
    # floor -> left wall straight through the block's old (and new) position at z = 0.5
    ((((0.5, 0.2, 0.5), (-1.0, 0.2, 0.5)), (POINT, POINT)), False),
    # through x = 0.04 only: inside the new block (x up to 0.08), clear of the old one (x up to 0.0)
    ((((0.04, -0.9, 0.6), (0.04, -0.2, 0.6)), (POINT, POINT)), True),
    ((((0.04, -0.9, 0.6), (0.04, 0.9, 0.6)), (POINT, POINT)), False),
    # an escaping ray aimed at the block
    ((((0.5, 0.2, 0.5), (-1.0, 0.0, 0.0)), (POINT, DIRECTION)), False),
    ((((0.5, 0.2, 0.5), (1.0, 0.0, 0.0)), (POINT, DIRECTION)), True),
])
def test_segments_that_meet_the_moved_block_are_changed(path, expect):
    change, _ = _change()
    assert _unchanged(change, _record(*path)) is expect


def test_unchanged_reads_recorded_points_in_place():
    """pt_rows (points read from the whole store, as the temporal pass does) gives the same verdicts
    as gathering the rows first."""
    change, _ = _change()
    recs = [_record(((0.8, -0.8, 0.0), (0.8, 1.0, 1.5)), (POINT, POINT)),
            _record(((0.5, 0.2, 0.5), (-1.0, 0.2, 0.5)), (POINT, POINT)),
            _record(((0.5, 0.2, 0.5), (1.0, 0.0, 0.0)), (POINT, DIRECTION))]
    store = PathRecord(*(np.concatenate([getattr(r, k) for r in recs]) for k in ("pt", "kind", "tri")))
    sel = np.array([2, 1, 1, 0])
    gathered = change.unchanged(store.pt[sel], store.kind[sel], store.tri[sel])
    assert gathered.tolist() == [True, False, False, True]
    assert change.unchanged(store.pt, store.kind[sel], store.tri[sel], pt_rows=sel).tolist() == gathered.tolist()


def test_shadow_rays_and_vertices_on_the_block_count():
    change, geom = _change()
    floor = ((0.8, -0.8, 0.0),), (POINT,)
    assert _unchanged(change, _record(*floor))
    assert not _unchanged(change, _record(*floor, shadow={0: ((-1.0, 0.2, 0.3), POINT)}))   # through the block
    assert not _unchanged(change, _record(*floor, shadow={0: ((-1.1, 1.0, 0.6), DIRECTION)}))
    block_tri = int(np.flatnonzero(change.changed_tri)[0])
    assert not _unchanged(change, _record(*floor, tris=[block_tri]))


def test_no_scene_change_when_lights_layout_or_emitters_differ():
    frames = _frames()
    assert _change(frames)[0] is not None
    (s1, c1, l1), (s2, c2, l2) = frames
    emissive = np.asarray(c2.mt.emission).max(axis=1) > 0
    keys1, keys2 = instance_keys(s1.instances), instance_keys(s2.instances)
    sc = moving_block_box(2)
    sc.lights[0].strength = (20.0, 20.0, 20.0)
    l_dim = lighting_signature(RenderContext(sc, restir(), StageTimer()), sc)
    assert l_dim != l2
    assert SceneChange.between(c1.geom, c2.geom, keys1, keys2, l1, l_dim, emissive) is None
    assert SceneChange.between(c1.geom, c2.geom, keys1, keys2, None, l2, emissive) is None
    assert SceneChange.between(c1.geom, c2.geom, keys1, keys2[::-1], l1, l2, emissive) is None
    # The moving block made emissive: every light sample may change.
    assert SceneChange.between(c1.geom, c2.geom, keys1, keys2, l1, l2, np.ones_like(emissive)) is None


# -- nee_only direct paths ------------------------------------------------------------------------

def _direct_images(sc, nee_only, samples=48, seed=3, size=12):
    s = RenderSettings(size, size, samples=1, max_bounces=0)
    ctx = RenderContext(sc, s, StageTimer())
    out = []
    for k in range(samples):
        keys, rays = sample_rays(sc.camera, s, seed, k)
        out.append(trace_paths(ctx, rays, keys, max_bounces=0, nee_only=nee_only).radiance)
    return np.array(out)


def _direct_means(sc, nee_only, samples=192, seed=3, size=48):
    """Image means of independent one-sample direct-light images (enough of them, and large enough,
    that the comparisons below can see a 2 % difference)."""
    return _direct_images(sc, nee_only, samples, seed, size).mean(axis=1)


def _lit_everything(sc):
    """Add every kind of emitter a BSDF ray can reach: emissive quad (cornell 'mesh'), area lamp, world."""
    sc.lights.append(Light("AREA", (15, 15, 15), translate(0.5, 0.0, 1.9), shape="DISK", size=0.4))
    sc.world.color = (0.05, 0.08, 0.1)
    return sc


def _sky():
    """A bright world and a small area lamp: most points are far from every emitter, so they use
    the light sample alone (near_area_emitter)."""
    sc = cornell_box("area")
    sc.lights[0].size = 0.1
    sc.world.color = (1.0, 1.0, 1.0)
    return sc


@pytest.mark.parametrize("builder", [lambda: _lit_everything(cornell_box("mesh")), lambda: _lit_everything(glossy_box()),
                                     _sky])
def test_direct_light_from_light_samples_alone_has_the_same_expectation(builder):
    a = _direct_means(builder(), nee_only=True, seed=3)
    b = _direct_means(builder(), nee_only=False, seed=103)
    for c in range(3):
        assert_same_mean(a[:, c], b[:, c])


def test_light_sample_alone_test_can_fail(monkeypatch):
    """Negative control: keeping the MIS weight without the BSDF ray that carries the rest loses light
    (most visibly the bright world's, which the BSDF ray finds far more often than the light sampler)."""
    import restir_gi_core.path_tracer as pt
    real = pt.next_event
    monkeypatch.setattr(pt, "next_event", lambda *a, **kw: real(*a, **{**kw, "mis": True}))
    a = _direct_means(_sky(), nee_only=True, seed=3)
    monkeypatch.undo()
    ctx = RenderContext(_sky(), RenderSettings(4, 4), StageTimer())
    assert not ctx.lights.near_area_emitter(ctx.geom.v0).all()      # the control has light-sample-only points
    b = _direct_means(_sky(), nee_only=False, seed=103)
    assert stats.ttest_ind(a.mean(axis=1), b.mean(axis=1), equal_var=False).pvalue < 0.01


def _pixel_variance(imgs):
    return imgs.sum(axis=2).var(axis=0).sum()


def _floor_by_a_light_panel():
    """A floor and an emissive panel standing on it (x = 0, facing +-x); an orthographic camera looks
    straight down at the floor beside the panel's foot (the panel, edge-on, is never seen)."""
    floor = Mesh(np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], np.float32), [[0, 1, 2], [0, 2, 3]])
    panel = Mesh(np.array([[0, -0.5, 0], [0, 0.5, 0], [0, 0.5, 1], [0, -0.5, 1]], np.float32), [[0, 1, 2], [0, 2, 3]])
    sc = Scene(meshes={"floor": floor, "panel": panel},
               instances=[Instance("floor", np.eye(4), [0], "floor"), Instance("panel", np.eye(4), [1], "panel")],
               materials=[Material("white", diffuse=(0.8, 0.8, 0.8)),
                          Material("panel", diffuse=(0, 0, 0), emission=(5, 5, 5))])
    cam = np.eye(4)
    cam[:3, 3] = (0.3, 0.0, 3.0)
    sc.camera = Camera(matrix=cam, type="ORTHO", ortho_scale=0.56, clip_start=0.01, clip_end=100)
    return sc


def test_light_sample_alone_keeps_mis_next_to_an_emitter(monkeypatch):
    """Next to the foot of a large emitter a light sample alone varies without bound (its value
    ~ x z / d^4 over the panel), so such points keep MIS: the per-pixel variance stays that of MIS.
    Negative control: without that rule the variance grows (fireflies): 1.9x, measured, since the
    triangles nearest a point are sampled by solid angle (several times before)."""
    from restir_gi_core.lights import LightSet
    mis = _pixel_variance(_direct_images(_floor_by_a_light_panel(), False, 64, 7, 16))
    alone = _pixel_variance(_direct_images(_floor_by_a_light_panel(), True, 64, 7, 16))
    assert alone < 1.3 * mis, (alone, mis)
    monkeypatch.setattr(LightSet, "near_area_emitter", lambda self, p: np.zeros(len(p), bool))
    unguarded = _pixel_variance(_direct_images(_floor_by_a_light_panel(), True, 64, 7, 16))
    assert unguarded > 1.5 * mis, (unguarded, mis)


def test_near_area_emitter():
    sc = cornell_box("mesh")
    ctx = RenderContext(sc, RenderSettings(4, 4), StageTimer())
    lights = ctx.lights
    p = np.array([[0.0, 0.0, 1.99], [0.0, 0.0, 0.0], [0.9, 0.9, 0.1]])   # under the lamp's centre; floor
    assert lights.near_area_emitter(p).tolist() == [True, False, False]
    lights._spheres = None                                                 # too many emitters to test
    assert lights.near_area_emitter(p).all()


def test_light_sample_alone_is_only_for_diffuse_and_rough_surfaces():
    sc = glossy_box()
    mt = MaterialTable.from_materials(sc.materials)
    names = [m.name for m in sc.materials]
    ok = nee_alone_suffices(Lobes.of_materials(mt, np.arange(len(names))))
    assert ok[names.index("white")] and ok[names.index("metal")]      # diffuse; roughness 0.6
    assert not ok[names.index("glossy floor")]                         # roughness 0.3 keeps its BSDF ray
