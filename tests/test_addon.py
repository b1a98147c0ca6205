"""The add-on inside bpy: registration, rendering every bundled scene through bpy.ops.render.render,
export (camera, instancing, modifiers, materials, world), bad input and cancelling."""
import math
import os

import numpy as np
import pytest

import bpy

from addon.devtools import harness as bh
from addon.devtools.images import read_exr

pytestmark = pytest.mark.bpy

SCENES = sorted(f[:-6] for f in os.listdir(bh.SCENES_DIR) if f.endswith(".blend"))


@pytest.fixture
def empty_scene():
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "RESTIR_GI"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 24, 16, 100
    sc.restir_gi.samples = 2
    return sc


def add_camera(sc, location=(0, -5, 1), rotation=(math.radians(90), 0, 0)):
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location, cam.rotation_euler = location, rotation
    sc.collection.objects.link(cam)
    sc.camera = cam
    return cam


def add_mesh(sc, name, verts, faces, material=None, location=(0, 0, 0)):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    if material is not None:
        me.materials.append(material)
    sc.collection.objects.link(ob)
    return ob


def test_register_unregister():
    addon = bh.ensure_addon()
    addon.unregister()
    assert not hasattr(bpy.types.Scene, "restir_gi")
    engines = lambda: bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()  # noqa: E731
    assert not addon.engine.RestirGIRenderEngine.is_registered and "RESTIR_GI" not in engines()
    addon.register()
    assert hasattr(bpy.types.Scene, "restir_gi") and addon.engine.RestirGIRenderEngine.is_registered
    assert "RESTIR_GI" in bpy.types.RENDER_PT_format.COMPAT_ENGINES


@pytest.mark.parametrize("name", SCENES)
def test_every_bundled_scene_renders(name):
    sc = bh.open_scene(name)
    sc.render.resolution_x, sc.render.resolution_y = 32, 18
    sc.restir_gi.samples = 2
    passes = bh.render_still(sc)
    assert set(passes) >= {"Combined", "Depth", "Normal"}
    assert passes["Combined"].shape == (18, 32, 4) and passes["Depth"].shape == (18, 32, 1)
    assert all(np.isfinite(p).all() for p in passes.values())
    assert passes["Combined"][..., :3].mean() > 0


def test_camera_matches_blenders_view_frame(empty_scene):
    """Our image plane equals Blender's own Camera.view_frame for every fit, shift and ortho."""
    from restir_gi_core.camera import view_plane
    from addon.export import camera_to_core
    sc = empty_scene
    cam = add_camera(sc)
    cases = [dict(sensor_fit="AUTO"), dict(sensor_fit="HORIZONTAL", shift_x=0.2),
             dict(sensor_fit="VERTICAL", shift_y=-0.1, lens=35), dict(type="ORTHO", ortho_scale=3.0, shift_x=0.1)]
    for res in ((320, 180), (180, 320)):
        sc.render.resolution_x, sc.render.resolution_y = res
        for case in cases:
            for k, v in {"type": "PERSP", "shift_x": 0.0, "shift_y": 0.0, "lens": 50.0, **case}.items():
                setattr(cam.data, k, v)
            frame = np.array([tuple(v) for v in cam.data.view_frame(scene=sc)])   # TR, BR, BL, TL
            if cam.data.type == "PERSP":
                frame = frame[:, :2] / -frame[:, 2:3]
            else:
                frame = frame[:, :2]
            xmin, xmax, ymin, ymax = view_plane(camera_to_core(cam), *res)
            assert np.allclose(frame, [[xmax, ymax], [xmax, ymin], [xmin, ymin], [xmin, ymax]], atol=1e-6), case


def test_instances_share_geometry_and_modifiers_are_applied(empty_scene):
    from addon.export import export_scene
    sc = empty_scene
    add_camera(sc)
    ob = add_mesh(sc, "Quad", [(-1, 0, 0), (1, 0, 0), (1, 0, 1), (-1, 0, 1)], [(0, 1, 2, 3)])
    twin = bpy.data.objects.new("Twin", ob.data)       # linked duplicate: same mesh data
    twin.location = (3, 0, 0)
    sc.collection.objects.link(twin)
    sub = add_mesh(sc, "Sub", [(-1, 1, 0), (1, 1, 0), (1, 1, 1), (-1, 1, 1)], [(0, 1, 2, 3)])
    sub.modifiers.new("Subsurf", "SUBSURF").levels = 2
    cs = export_scene(bpy.context.evaluated_depsgraph_get())
    quads = [i for i in cs.instances if i.name in ("Quad", "Twin")]
    assert len(quads) == 2 and quads[0].mesh == quads[1].mesh
    sub_inst = [i for i in cs.instances if i.name == "Sub"][0]
    assert len(cs.meshes[sub_inst.mesh].triangles) == 32
    assert np.allclose(quads[1].matrix[:3, 3], (3, 0, 0))


def test_corner_triangles_are_blenders_triangulation(empty_scene):
    """export.corner_triangles copies Blender's triangle array in one go; it must give exactly what
    loop_triangles.foreach_get gives, for triangles, quads (convex and concave: Blender flips the
    split of a concave quad), n-gons and a subdivided mesh, and for one triangle."""
    from addon.export import corner_triangles
    concave = [(0, 2, 0), (0.4, 0.4, 0), (2, 0, 0), (0, 0, 0)]     # reflex at corner 1
    ngon = [(math.cos(a), math.sin(a) * (1 + 0.5 * (k % 2)), 0.1 * k) for k, a in
            enumerate(np.linspace(0, 2 * math.pi, 9)[:-1])]
    add_mesh(empty_scene, "concave", concave, [(0, 1, 2, 3)])
    add_mesh(empty_scene, "ngon", ngon, [tuple(range(8))])
    add_mesh(empty_scene, "one", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    bpy.ops.mesh.primitive_monkey_add()
    bpy.context.object.modifiers.new("s", "SUBSURF").levels = 2
    dg = bpy.context.evaluated_depsgraph_get()
    for ob in empty_scene.objects:
        me = ob.evaluated_get(dg).data
        want = np.empty(len(me.loop_triangles) * 3, np.int32)
        me.loop_triangles.foreach_get("loops", want)
        got = corner_triangles(me)
        assert got.dtype == np.int32 and np.array_equal(got, want), ob.name
        assert got.flags.owndata or got.base is not None and got.base.flags.owndata   # not Blender's memory
    # The concave quad's split is Blender's flipped one (its 0-2 diagonal lies outside the quad).
    me = empty_scene.objects["concave"].evaluated_get(dg).data
    assert sorted(map(tuple, corner_triangles(me).reshape(-1, 3))) != [(0, 1, 2), (0, 2, 3)]


def node_material(name, build):
    m = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):          # 5.0 always uses nodes (use_nodes is deprecated)
        m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(build(nt), out.inputs["Surface"])
    return m


def diffuse_of(m):
    """The Lambertian colour of a converted material: its diffuse closures' weights times colours."""
    if m.closures is None:
        return m.diffuse
    total = np.zeros(3)
    for c in m.closures:
        if c.kind == "diffuse":
            total += np.asarray(c.weight, float) * np.asarray(c.param("color"), float)
    return tuple(total)


def test_material_conversion():
    from addon.materials import convert_material
    bh.ensure_addon()

    def principled(nt):
        n = nt.nodes.new("ShaderNodeBsdfPrincipled")
        n.inputs["Base Color"].default_value = (1.0, 0.5, 0.25, 1)
        n.inputs["Metallic"].default_value = 1.0
        n.inputs["Roughness"].default_value = 0.3
        return n.outputs[0]
    m, w = convert_material(node_material("Metal", principled))
    (c,) = m.closures
    assert c.kind == "principled" and c.distribution == "MULTI_GGX" and not w
    assert c.param("base_color") == pytest.approx((1.0, 0.5, 0.25)) and c.param("metallic") == 1.0
    assert c.param("roughness") == pytest.approx(0.3) and diffuse_of(m) == pytest.approx((0, 0, 0))

    def glass(nt):
        n = nt.nodes.new("ShaderNodeBsdfGlass")
        n.inputs["IOR"].default_value = 1.33
        n.distribution = "BECKMANN"
        return n.outputs[0]
    m, w = convert_material(node_material("Glass", glass))
    (c,) = m.closures
    assert (c.kind, c.distribution, c.param("ior")) == ("glass", "BECKMANN", pytest.approx(1.33)) and not w

    def mix(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1)
        e = nt.nodes.new("ShaderNodeEmission")
        e.inputs["Strength"].default_value = 4.0
        mx = nt.nodes.new("ShaderNodeMixShader")
        mx.inputs["Fac"].default_value = 0.25
        nt.links.new(d.outputs[0], mx.inputs[1])
        nt.links.new(e.outputs[0], mx.inputs[2])
        return mx.outputs[0]
    m, _ = convert_material(node_material("Mix", mix))
    assert diffuse_of(m) == pytest.approx((0.6,) * 3) and m.emission == pytest.approx((1.0,) * 3)

    def glowing_coat(nt, coat=1.0):
        n = nt.nodes.new("ShaderNodeBsdfPrincipled")
        n.inputs["Emission Strength"].default_value = 2.0
        n.inputs["Coat Weight"].default_value = coat
        return n.outputs[0]
    m, w = convert_material(node_material("Glow", glowing_coat))
    assert len(w) == 1 and "not dimmed by the coat and sheen" in w[0], w
    assert convert_material(node_material("Glow", lambda nt: glowing_coat(nt, 0.0)))[1] == []

    def toon(nt):
        n = nt.nodes.new("ShaderNodeBsdfToon")
        n.inputs["Color"].default_value = (0.2, 0.4, 0.6, 1)
        return n.outputs[0]
    m, w = convert_material(node_material("Toon", toon))
    assert diffuse_of(m) == pytest.approx((0.2, 0.4, 0.6)) and len(w) == 1 and "not supported" in w[0]

    def textured(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(nt.nodes.new("ShaderNodeTexGabor").outputs[0], d.inputs["Color"])
        return d.outputs[0]
    m, w = convert_material(node_material("Tex", textured))
    assert len(w) == 1 and "ShaderNodeTexGabor" in w[0] and "not supported" in w[0], w

    m, _ = convert_material(None)
    assert m.diffuse == pytest.approx((0.8, 0.8, 0.8))


def test_a_material_without_nodes_uses_its_viewport_colour(monkeypatch):
    """Cycles renders a material without nodes as Diffuse with its viewport colour.  bpy 5.0 always
    gives materials a node tree, so the two ways 4.x has to lose them are stand-ins here: no node
    tree, and a node tree with use_nodes off (then the tree must be ignored)."""
    from types import SimpleNamespace

    from addon import materials
    bh.ensure_addon()
    red = node_material("Red", lambda nt: _diffuse(nt, (1.0, 0.0, 0.0)))
    nodes = SimpleNamespace(name="Nodes", node_tree=red.node_tree, diffuse_color=(0.4, 0.5, 0.6, 1.0), use_nodes=True)
    no_tree = SimpleNamespace(name="NoTree", node_tree=None, diffuse_color=(0.1, 0.2, 0.3, 1.0), use_nodes=False)
    nodes_off = SimpleNamespace(name="NodesOff", node_tree=red.node_tree, diffuse_color=(0.4, 0.5, 0.6, 1.0),
                                use_nodes=False)
    assert materials.convert_material(no_tree)[0].diffuse == pytest.approx((0.1, 0.2, 0.3))
    monkeypatch.setattr(materials, "bpy", SimpleNamespace(app=SimpleNamespace(version=(4, 2, 0))))   # as in 4.x
    assert materials.convert_material(nodes_off)[0].diffuse == pytest.approx((0.4, 0.5, 0.6))
    assert diffuse_of(materials.convert_material(nodes)[0]) == pytest.approx((1.0, 0.0, 0.0))


def _diffuse(nt, color):
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    d.inputs["Color"].default_value = (*color, 1)
    return d.outputs[0]


def test_world_conversion():
    from addon.materials import convert_world
    bh.ensure_addon()
    assert convert_world(None)[0].color == (0, 0, 0)
    w = bpy.data.worlds.new("W")
    if bpy.app.version < (5, 0, 0):
        w.use_nodes = True
    bg = w.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.5, 0.25, 1.0, 1)
    bg.inputs["Strength"].default_value = 2.0
    assert convert_world(w)[0].color == pytest.approx((1.0, 0.5, 2.0))


def test_light_units_exported(empty_scene):
    from addon.export import export_scene
    sc = empty_scene
    add_camera(sc)
    ld = bpy.data.lights.new("L", "POINT")
    ld.energy, ld.color = 10.0, (1.0, 0.5, 0.0)
    if hasattr(ld, "exposure"):
        ld.exposure = 1.0
    else:                                   # older Blender: no exposure, the same strength by energy
        ld.energy = 20.0
    sc.collection.objects.link(bpy.data.objects.new("L", ld))
    cs = export_scene(bpy.context.evaluated_depsgraph_get())
    assert cs.lights[0].strength == pytest.approx((20.0, 10.0, 0.0))
    assert cs.lights[0].visible_camera is False


def test_motion_blur_warns_and_depth_of_field_does_not(empty_scene):
    from addon.export import export_scene
    sc = empty_scene
    cam = add_camera(sc)
    assert not [w for w in export_scene(bpy.context.evaluated_depsgraph_get()).warnings if "not supported" in w]
    cam.data.dof.use_dof = True
    sc.render.use_motion_blur = True
    warnings = export_scene(bpy.context.evaluated_depsgraph_get()).warnings
    assert any("motion blur" in w for w in warnings) and not any("depth of field" in w for w in warnings)


def test_no_camera_is_a_clear_error(empty_scene):
    add_mesh(empty_scene, "Quad", [(-1, 0, 0), (1, 0, 0), (1, 0, 1)], [(0, 1, 2)])
    with pytest.raises(RuntimeError, match="(?i)camera"):
        bpy.ops.render.render(write_still=False)


def test_empty_scene_gives_a_valid_black_image(empty_scene):
    add_camera(empty_scene)
    empty_scene.world = None
    p = bh.render_still(empty_scene)
    assert np.all(p["Combined"][..., :3] == 0) and np.all(p["Depth"] == 1e10)


def test_nan_and_zero_area_faces_render(empty_scene):
    from addon import engine
    sc = empty_scene
    add_camera(sc)
    lamp = bpy.data.lights.new("Sun", "SUN")
    sc.collection.objects.link(bpy.data.objects.new("Sun", lamp))
    add_mesh(sc, "Bad", [(-1, 0, 0), (1, 0, 0), (1, 0, 1), (-1, 0, 1), (0, 0, 0), (float("nan"), 0, 0)],
             [(0, 1, 2, 3), (0, 0, 4), (4, 5, 1)])
    engine.FRAME_STATS.clear()
    p = bh.render_still(sc)
    assert all(np.isfinite(v).all() for v in p.values()) and p["Combined"][..., :3].max() > 0
    assert engine.FRAME_STATS[-1]["dropped_triangles"] >= 2


def test_cancel_keeps_a_valid_partial_image(empty_scene, monkeypatch):
    # The engine's should_cancel reaches the core, polled before each sample here (one per pass;
    # several samples per pass on small frames: test_robustness's cancel test).
    from addon import engine
    from restir_gi_core import path_tracer
    monkeypatch.setattr(path_tracer, "samples_per_call", lambda n, samples, runner: 1)
    sc = empty_scene
    add_camera(sc)
    add_mesh(sc, "Quad", [(-3, 0, -3), (3, 0, -3), (3, 0, 3), (-3, 0, 3)], [(0, 1, 2, 3)])
    sc.collection.objects.link(bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN")))
    sc.restir_gi.samples = 50
    calls = []
    monkeypatch.setattr(engine.RestirGIRenderEngine, "should_cancel",
                        lambda self: (calls.append(1), len(calls) > 4)[1])
    engine.FRAME_STATS.clear()
    p = bh.render_still(sc)
    st = engine.FRAME_STATS[-1]
    assert st["cancelled"] and 0 < st["samples"] < 50
    assert np.isfinite(p["Combined"]).all() and p["Combined"][..., :3].mean() > 0


def _restir_animation(frames=(1, 3), **props):
    from addon import engine
    sc = bh.open_scene("animation")
    sc.render.resolution_x, sc.render.resolution_y = 32, 18
    p = sc.restir_gi
    p.integrator, p.samples = "RESTIR", 1
    for k, v in props.items():
        setattr(p, k, v)
    sc.frame_start, sc.frame_end = frames
    engine.FRAME_STATS.clear()
    engine.HISTORY.clear()
    return sc, engine


@pytest.mark.parametrize("persistent", [False, True])
def test_restir_history_carries_across_animation_frames(tmp_path, persistent):
    sc, engine = _restir_animation()
    sc.render.use_persistent_data = persistent
    vl = sc.view_layers[0]
    vl.use_pass_diffuse_direct = vl.use_pass_diffuse_indirect = vl.use_pass_diffuse_color = True
    bh.configure_output(sc, str(tmp_path / "f_"))
    bpy.ops.render.render(animation=True)
    reused = [f["reused_temporal"] for f in engine.FRAME_STATS]
    assert reused[0] == 0 and reused[1] > 0 and reused[2] > 0
    passes = read_exr(str(tmp_path / "f_0003.exr"))
    assert {"Diffuse Direct", "Diffuse Indirect", "Diffuse Color", "ReSTIR M", "ReSTIR Reused"} <= set(passes)
    assert passes["ReSTIR M"].max() > 1 and all(np.isfinite(v).all() for v in passes.values())


def test_diffuse_light_passes_follow_the_view_layers_flags():
    """As in Cycles, the Diffuse Light passes exist only where the view layer enables them, each on
    its own; the image is the same with or without them (they cost time only when enabled)."""
    sc, engine = _restir_animation(frames=(1, 1))
    vl = sc.view_layers[0]
    vl.use_pass_diffuse_direct = vl.use_pass_diffuse_indirect = vl.use_pass_diffuse_color = False
    off = bh.render_still(sc, 1)
    assert not {"Diffuse Direct", "Diffuse Indirect", "Diffuse Color"} & set(off)
    vl.use_pass_diffuse_direct = vl.use_pass_diffuse_color = True
    engine.HISTORY.clear()
    on = bh.render_still(sc, 1)
    assert {"Diffuse Direct", "Diffuse Color"} <= set(on) and "Diffuse Indirect" not in on
    assert on["Diffuse Color"].max() > 0
    assert np.array_equal(off["Combined"], on["Combined"])


def test_restir_history_resumes_from_disk(tmp_path):
    sc, engine = _restir_animation(frames=(1, 2), history_dir=str(tmp_path / "cache"))
    bh.configure_output(sc, str(tmp_path / "f_"))
    bpy.ops.render.render(animation=True)
    engine.HISTORY.clear()                 # as if Blender had been restarted
    engine.FRAME_STATS.clear()
    sc.frame_start = sc.frame_end = 3
    bpy.ops.render.render(animation=True)
    assert engine.FRAME_STATS[-1]["reused_temporal"] > 0
    engine.HISTORY.clear()
    engine.FRAME_STATS.clear()
    sc.frame_start = sc.frame_end = 6      # not the frame after the saved one: no reuse
    bpy.ops.render.render(animation=True)
    assert engine.FRAME_STATS[-1]["reused_temporal"] == 0


def test_warm_up_frames_build_history_for_a_single_frame(tmp_path):
    sc, engine = _restir_animation(frames=(5, 5), warmup_frames=2)
    bh.configure_output(sc, str(tmp_path / "f_"))
    bpy.ops.render.render(animation=True)
    assert len(engine.FRAME_STATS) == 1 and engine.FRAME_STATS[0]["frame"] == 5
    assert engine.FRAME_STATS[0]["reused_temporal"] > 0


def test_restir_settings_map_to_the_core():
    from addon.properties import to_render_settings
    sc, _ = _restir_animation(spatial_passes=3, neighbours=7, m_cap=12, unbiased=False, refresh="EVERY_N",
                              refresh_period=4, target="RADIANCE", use_temporal=False, direct_samples=3,
                              use_direct_reuse=True, direct_candidates=5, direct_spatial_passes=2)
    s = to_render_settings(sc.restir_gi, 10, 10).validate()
    assert (s.restir_di, s.restir_di_candidates, s.restir_di_spatial_passes) == (True, 5, 2)
    assert (s.restir_spatial_passes, s.restir_neighbours, s.restir_m_cap, s.restir_unbiased) == (3, 7, 12, False)
    assert (s.restir_refresh, s.restir_refresh_period, s.restir_target, s.restir_temporal) == ("every_n", 4, "radiance", False)
    assert s.restir_direct_samples == 3


@pytest.mark.parametrize("name", SCENES)
def test_every_bundled_scene_renders_with_restir(name, tmp_path):
    from addon import engine
    sc = bh.open_scene(name)
    sc.render.resolution_x, sc.render.resolution_y = 32, 18
    sc.restir_gi.integrator, sc.restir_gi.samples = "RESTIR", 1
    sc.frame_end = sc.frame_start + 1
    engine.FRAME_STATS.clear()
    engine.HISTORY.clear()
    bh.configure_output(sc, str(tmp_path / "f_"))
    bpy.ops.render.render(animation=True)
    assert len(engine.FRAME_STATS) == 2 and engine.FRAME_STATS[1]["reused_temporal"] > 0
    for f in os.listdir(tmp_path):
        p = read_exr(str(tmp_path / f))
        assert all(np.isfinite(v).all() for v in p.values()) and p["Combined"][..., :3].mean() > 0


def test_the_renderers_own_warnings_are_reported(empty_scene, capfd):
    """A warning found while rendering, not while exporting (here: a light of negative strength,
    which the renderer treats as off), reaches Blender's report like the export's warnings (in
    background mode Blender prints reports as "Warning: ...")."""
    sc = empty_scene
    add_camera(sc)
    add_mesh(sc, "Quad", [(-1, 0, 0), (1, 0, 0), (1, 0, 1)], [(0, 1, 2)])
    ld = bpy.data.lights.new("Minus", "POINT")
    ld.energy = -20.0
    sc.collection.objects.link(bpy.data.objects.new("Minus", ld))
    capfd.readouterr()
    bh.render_still(sc)
    out = "".join(capfd.readouterr())
    assert "Warning: negative light strength is not supported (treated as 0): 'Minus'" in out, out[-2000:]
