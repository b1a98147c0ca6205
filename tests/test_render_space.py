"""Camera-relative rendering (restir_gi_core/render_space.py): the image does not depend on where the
scene is, the origin follows the camera, and the ReSTIR history survives a move of the origin."""
import numpy as np
import pytest

from restir_gi_core import Light, Material, RenderSettings, render_frame, render_space
from restir_gi_core import nodes as N
from restir_gi_core.camera import project
from restir_gi_core.history_io import load, save
from restir_gi_core.restir_di import SURFACE
from restir_gi_core.scene import Camera
from restir_gi_core.temporal_reuse import interpolate
from scenes import animate, assign_materials, divided_room, divided_room_means, look_at, moved, moving_block_box, translate

W, H = 64, 48
SETTINGS = {"pt": dict(samples=64), "restir": dict(samples=16)}


def means(result, scene, offset=(0, 0, 0)):
    return divided_room_means(result, scene, offset)


def render(integrator, offset, seed=0):
    sc = divided_room(offset)
    s = RenderSettings(W, H, max_bounces=3, integrator=integrator, seed=seed, **SETTINGS[integrator])
    r = render_frame(sc, s)
    assert r.stats["nonfinite"] == 0 and all(np.isfinite(v).all() for v in r.passes.values())
    return means(r, sc, offset)


_BASE = {}


def at_origin(integrator):
    if integrator not in _BASE:
        _BASE[integrator] = render(integrator, (0, 0, 0))
    return _BASE[integrator]


@pytest.mark.parametrize("integrator", ["pt", "restir"])
@pytest.mark.parametrize("distance", [1e3, 1e4, 1e5])
def test_a_far_scene_renders_as_at_the_origin(integrator, distance):
    """Issue 14's scene (1 cm emitter of strength 2e4, 1 mm gap under a 1 cm divider, light 3
    degrees above the floor) moved off the origin along all three axes.  Same seed, so the two
    images share most paths: measured 0.2-0.6 % apart (seed-to-seed noise is 0.6-0.7 %).  In world
    space (before render_space) the same scene measured +10 % at 1e4 with both integrators, and
    +56 % (PT) and +72 % (ReSTIR GI) at 1e5, 48x32 pixels, unmasked means."""
    offset = (distance, 0.7 * distance, -0.3 * distance)
    far = render(integrator, offset)
    base = at_origin(integrator)
    assert abs(far[0] / base[0] - 1) < 0.01, (far, base)
    assert abs(far[1] / base[1] - 1) < 0.02 and abs(far[2] / base[2] - 1) < 0.02, (far, base)


def test_without_the_camera_relative_space_the_far_scene_is_wrong(monkeypatch):
    """The negative control: rendered in world space (the origin forced to zero), the scene at 1e5
    is far off, so the test above can fail."""
    monkeypatch.setattr(render_space, "choose_origin", lambda camera, previous=None: np.zeros(3))
    far = render("pt", (1e5, 7e4, -3e4))
    assert abs(far[0] / at_origin("pt")[0] - 1) > 0.05


def test_the_origin_follows_the_camera_on_a_grid():
    cam = Camera(matrix=np.eye(4), clip_start=0.1)
    assert render_space.cell_size(cam) == 128.0          # 1024 clip starts, rounded up to a power of two
    cam.matrix[:3, 3] = (5, -40, 63)
    assert np.array_equal(render_space.choose_origin(cam), np.zeros(3))   # near the origin: world space
    cam.matrix[:3, 3] = (1000.0, -2e4, 0.5)
    o = render_space.choose_origin(cam)
    assert np.array_equal(o, [1024.0, -19968.0, 0.0]) and np.all(np.abs(o - cam.matrix[:3, 3]) <= 64)
    # The history's origin is kept while the camera stays within a cell of it, on every axis.
    cam.matrix[:3, 3] = (1024 + 127.0, -19968.0, 0.5)
    assert np.array_equal(render_space.choose_origin(cam, o), o)
    cam.matrix[:3, 3] = (1024 + 129.0, -19968.0, 0.5)
    assert np.array_equal(render_space.choose_origin(cam, o), [1152.0, -19968.0, 0.0])
    # The grid scales with the clip start; a zero or non-finite one still gives a grid.
    assert render_space.cell_size(Camera(clip_start=1e-4)) == 0.125
    assert render_space.cell_size(Camera(clip_start=0.0)) > 0
    cam.matrix[:3, 3] = np.nan
    assert np.array_equal(render_space.choose_origin(cam, o), np.zeros(3))


def test_translation_leaves_the_input_scene_alone():
    sc = divided_room((1e4, 0, 0))
    before = [i.matrix.copy() for i in sc.instances] + [sc.camera.matrix.copy()]
    out = render_space.translated(sc, np.array([1e4, 0, 0]))
    assert np.allclose(out.camera.matrix[:3, 3], (0, 0, 3.2)) and np.array_equal(out.origin, (1e4, 0, 0))
    after = [i.matrix for i in sc.instances] + [sc.camera.matrix]
    assert all(np.array_equal(a, b) for a, b in zip(before, after)) and not np.any(sc.origin)


def checker_floor(offset):
    """moving_block_box whose floor is a checker in world coordinates (Geometry > Position), moved."""
    sc = moving_block_box(1)
    pattern = N.node("checker", N.Attribute("position"), N.const((0.9, 0.9, 0.9)), N.const((0.1, 0.1, 0.1)),
                     N.const(3.0), params=(("output", "color"),))
    sc.materials.append(Material("world checker", diffuse=pattern))
    return moved(assign_materials(sc, floor=len(sc.materials) - 1), offset)


def test_world_position_textures_stay_in_world_coordinates(monkeypatch):
    """A texture on the world position gives the same image whatever the render-space origin: the
    scene 300 m away, where world-space float32 is still fine, rendered camera-relative and with the
    origin forced to zero.  Read in render space, the checker would move by the origin's offset."""
    offset = (300.37, -200.21, 0.0)
    s = RenderSettings(32, 32, samples=8, max_bounces=1, seed=2)
    assert np.any(render_space.choose_origin(checker_floor(offset).camera))
    relative = render_frame(checker_floor(offset), s).passes["Combined"][..., :3]
    monkeypatch.setattr(render_space, "choose_origin", lambda camera, previous=None: np.zeros(3))
    world = render_frame(checker_floor(offset), s).passes["Combined"][..., :3]
    shifted = render_frame(checker_floor((300.0, -200.0, 0.0)), s).passes["Combined"][..., :3]
    diff = np.abs(relative - world).mean() / world.mean()
    assert diff < 0.03
    assert np.abs(shifted - world).mean() / world.mean() > 5 * max(diff, 0.01)   # the pattern shows


def moving_camera_room(clip_start, distance=1e4):
    """divided_room far away, its camera gliding 0.35 m per frame along y; the clip start sets the
    origin grid's cell (1 m at 5e-4: the origin moves twice in 8 frames; 128 m at 0.1: never)."""
    def build(f):
        sc = divided_room()
        y = -1.2 + 0.35 * (f - 1)
        sc.camera = Camera(matrix=look_at((0, y, 3.2), (0, y, 0), up=(0, 1, 0)), lens=18, clip_start=clip_start)
        # An area lamp too: ReSTIR DI's points on it are stored as positions (on emissive
        # triangles, as barycentrics as well).
        sc.lights.append(Light("AREA", (40, 40, 40), translate(-0.5, -0.3, 1.5), size=0.1))
        return moved(sc, (distance, 0.7 * distance, 0.0))
    return build


def test_reservoirs_survive_a_move_of_the_origin():
    """The same camera path, once with the origin moving (clip start 5e-4: 1 m cells) and once
    without (128 m cells), through ReSTIR GI with ReSTIR DI and temporal reuse: the rebased
    histories give the same images and as much reuse on the frames where the origin moved.
    Measured: images within 0.3 %, reuse within 1 %.  Each shift is needed (measured by leaving it
    out): G-buffer points unshifted, the frames from the first move on are 22-49 % too bright; the
    geometry unshifted, GI reuse falls to 1/4 on those frames; DI's points on the area lamp
    unshifted, DI reuse falls by 31 % on the second."""
    s = RenderSettings(W, H, samples=4, max_bounces=2, integrator="restir", restir_di=True, seed=5)
    moving, fixed = (animate(moving_camera_room(c), s, 8) for c in (5e-4, 0.1))
    rebased = [f for f, r in enumerate(moving) if "history_rebase" in r.stats["stages"]]
    assert len(rebased) == 2 and not any("history_rebase" in r.stats["stages"] for r in fixed)
    build = moving_camera_room(0.1)
    ratio = [means(a, build(f), (1e4, 7e3, 0))[0] / means(b, build(f), (1e4, 7e3, 0))[0]
             for f, (a, b) in enumerate(zip(moving, fixed), start=1)]
    assert np.all(np.abs(np.array(ratio) - 1) < 0.02), ratio
    for f in rebased:
        for key in ("reused_temporal", "reused_temporal_direct"):
            a, b = moving[f].stats[key], fixed[f].stats[key]
            assert b > 100 and abs(a / b - 1) < 0.03, (f, key, a, b)
        # A new origin is no change of the scene: nothing is replayed (the signatures hash the
        # exported transforms; with render-space ones every movable sample was replayed here).
        assert moving[f].stats["replays"] == fixed[f].stats["replays"] == 0


def test_the_lighting_signature_ignores_the_origin():
    """The same lights seen from two origins (a sun left at the world origin while the scene is
    3 km away: the float64 round trip of its translation is not exact) sign the same."""
    from restir_gi_core.history import lighting_signature
    from restir_gi_core.renderer import RenderContext, StageTimer
    sc = moving_camera_room(5e-4, distance=2928.0)(1)
    sc.lights[0].matrix[:3, 3] = (0.3, 0.7, 5.1)
    s = RenderSettings(8, 8, samples=1, integrator="restir")
    sigs = []
    for origin in ((2928.0, 2048.0, 3.0), (2928.0, 2049.0, 3.0)):
        t = render_space.translated(sc, np.array(origin))
        ctx = RenderContext(t, s, StageTimer())
        sigs.append(lighting_signature(ctx, t))
        ctx.close()
    assert sigs[0] == sigs[1]


def test_a_rebased_history_is_one_consistent_space(tmp_path):
    """Every stored point of a history moved to a new origin lies where its (triangle, barycentrics)
    put it on the moved geometry, and the moved camera still sees each G-buffer point in its pixel;
    the origin is written to disk and read back."""
    s = RenderSettings(24, 16, samples=2, max_bounces=2, integrator="restir", restir_di=True, seed=1)
    build = moving_camera_room(5e-4, distance=3e3)
    hist = animate(build, s, 2)[-1].history
    new_origin = hist.origin + np.array([3.0, -2.0, 1.0])
    moved_hist = render_space.rebased_history(hist, new_origin)
    try:
        assert np.array_equal(moved_hist.origin, new_origin) and not np.array_equal(hist.origin, new_origin)
        scale = 1e-5 * (1 + np.abs(moved_hist.geom.v0).max())
        for ch in moved_hist.chains:
            gb = ch.gbuf
            v = np.flatnonzero(gb.valid)
            assert len(v) > 0
            assert np.abs(interpolate(moved_hist.geom, gb.tri[v], gb.b1[v], gb.b2[v]) - gb.recv.xv[v]).max() < scale
            col, row, _ = project(moved_hist.camera, 24, 16, gb.recv.xv[v], 1.0)
            assert np.mean((np.floor(row) * 24 + np.floor(col)).astype(int) == v) > 0.99
            res = ch.temporal
            have = np.flatnonzero(res.s_inst >= 0)
            tri = moved_hist.geom.flat_index(res.s_inst[have], res.s_prim[have])
            assert len(have) > 0 and np.all(tri >= 0)
            assert np.abs(interpolate(moved_hist.geom, tri, res.s_b1[have], res.s_b2[have]) - res.xs[have]).max() < scale
            di = ch.direct
            on_tri = np.flatnonzero((di.tri >= 0) & (di.kind == SURFACE))
            assert len(on_tri) > 0
            assert np.abs(interpolate(moved_hist.geom, di.tri[on_tri], di.b1[on_tri], di.b2[on_tri])
                          - di.y[on_tri]).max() < scale
        save(str(tmp_path), ("k",), hist)
        back = load(str(tmp_path), ("k",), hist.frame, s)
        assert back is not None and np.array_equal(back.origin, hist.origin)
        back.close()
    finally:
        moved_hist.close()
