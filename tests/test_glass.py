"""Glass, refraction and the microfacet BSDFs against Cycles: Glass BSDF (smooth and rough),
Refraction BSDF, Principled Transmission, Glossy BSDF (GGX and Multiscatter GGX), the Principled
BSDF's metallic, specular and coat layers; Cycles' transmission bounce limit, caustics switches,
Clamp Direct / Indirect and Filter Glossy with Cycles' meaning."""
import math

import bpy
import bmesh  # noqa: E402  (bpy first: the module provides bmesh)
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse
from bpy_builders import material, quad

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def sphere(sc, name, centre, radius, mat, smooth=True):
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=32, v_segments=16, radius=radius)
    bm.to_mesh(me)
    bm.free()
    for p in me.polygons:
        p.use_smooth = smooth
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    ob.location = centre
    sc.collection.objects.link(ob)
    return ob


def node_bsdf(kind, **inputs):
    """A material builder: one BSDF node of bl_idname kind with these inputs (and distribution)."""
    def build(nt):
        n = nt.nodes.new(kind)
        for k, v in inputs.items():
            if k == "distribution":
                n.distribution = v
            else:
                n.inputs[k].default_value = v
        return n.outputs[0]
    return build


def diffuse(color):
    return node_bsdf("ShaderNodeBsdfDiffuse", Color=(*color, 1))


def room(sc, width=64, height=40, sun=True):
    """A floor with coloured strips and a back wall, an area light, a sun and a dim world."""
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = width, height, 100
    quad(sc, "floor", [(-4, -3, 0), (4, -3, 0), (4, 4, 0), (-4, 4, 0)], material("floor", diffuse((0.7, 0.7, 0.7))))
    quad(sc, "wall", [(-4, 2.5, 0), (4, 2.5, 0), (4, 2.5, 4), (-4, 2.5, 4)], material("wall", diffuse((0.6, 0.5, 0.3))))
    for k, col in enumerate(((0.8, 0.1, 0.1), (0.1, 0.6, 0.1), (0.1, 0.2, 0.8))):
        x = -1.5 + k
        quad(sc, f"strip{k}", [(x, 2.4, 0.01), (x + 0.5, 2.4, 0.01), (x + 0.5, 2.4, 2.5), (x, 2.4, 2.5)],
             material(f"strip{k}", diffuse(col)))
    area = bpy.data.objects.new("area", bpy.data.lights.new("area", "AREA"))
    area.data.energy, area.data.size = 120.0, 1.5
    area.location, area.rotation_euler = (0.5, -1.0, 3.5), (math.radians(20), 0, 0)
    sc.collection.objects.link(area)
    if sun:
        ob = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
        ob.data.energy, ob.rotation_euler = 2.0, (math.radians(50), 0, math.radians(30))
        sc.collection.objects.link(ob)
    world = bpy.data.worlds.new("world")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.06, 0.08, 1)
    sc.world = world
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location, cam.rotation_euler = (0, -5.5, 1.6), (math.radians(80), 0, 0)
    sc.collection.objects.link(cam)
    sc.camera = cam


def new_scene():
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def render_ours(sc, spp, bounces, integrator="PT"):
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = integrator, spp, bounces
    return bh.render_still(sc)["Combined"].astype(np.float64)[..., :3]


def render_cycles(sc, spp, bounces, **cycles):
    bh.configure_cycles(sc, spp, bounces, seed=5)
    for k, v in cycles.items():
        setattr(sc.cycles, k, v)
    return bh.render_still(sc)["Combined"].astype(np.float64)[..., :3]


def export_warnings():
    from addon.export import export_scene
    return export_scene(bpy.context.evaluated_depsgraph_get()).warnings


def blocks(img, k=8):
    """Means over k x k pixel blocks: the comparison looks at where light goes, not at the
    per-pixel noise of caustics (Cycles' own 1024-spp image is noisy there)."""
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    return img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def gate(ours, cycles):
    """(relMSE of the block means, per-channel mean ratios) of ours against Cycles."""
    return rel_mse(blocks(ours), blocks(cycles)), ours.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))


def agree(ours, cycles, rel, mean):
    r, means = gate(ours, cycles)
    assert r < rel and np.all(np.abs(means - 1) < mean), (r, means)


def glass_scene(variant="glass", sun=True):
    sc = new_scene()
    room(sc, sun=sun)
    if variant == "glass":
        sphere(sc, "smooth", (-1.2, 0.5, 0.7), 0.7, material("smooth", node_bsdf("ShaderNodeBsdfGlass", IOR=1.5)))
        sphere(sc, "rough", (0.4, 0.3, 0.6), 0.6, material("rough", node_bsdf(
            "ShaderNodeBsdfGlass", IOR=1.45, Roughness=0.3, Color=(0.9, 0.95, 1.0, 1), distribution="MULTI_GGX")))
        sphere(sc, "refraction", (1.6, 0.6, 0.55), 0.55, material("refraction", node_bsdf(
            "ShaderNodeBsdfRefraction", IOR=1.33, Roughness=0.2, distribution="BECKMANN")))
    elif variant == "principled":
        sphere(sc, "transmission", (-1.2, 0.5, 0.7), 0.7, material("transmission", node_bsdf(
            "ShaderNodeBsdfPrincipled", **{"Transmission Weight": 1.0, "Roughness": 0.1,
                                          "Base Color": (0.8, 0.9, 1.0, 1)})))
        sphere(sc, "coated", (0.4, 0.3, 0.6), 0.6, material("coated", node_bsdf(
            "ShaderNodeBsdfPrincipled", **{"Base Color": (0.6, 0.1, 0.1, 1), "Roughness": 0.6,
                                          "Coat Weight": 1.0, "Coat Roughness": 0.05})))
        sphere(sc, "metal", (1.6, 0.6, 0.55), 0.55, material("metal", node_bsdf(
            "ShaderNodeBsdfPrincipled", **{"Base Color": (0.9, 0.6, 0.3, 1), "Metallic": 1.0, "Roughness": 0.35,
                                          "Specular Tint": (0.8, 0.9, 1.0, 1)})))
    elif variant == "glossy":
        sphere(sc, "default", (-1.2, 0.5, 0.7), 0.7, material("default", node_bsdf("ShaderNodeBsdfPrincipled")))
        sphere(sc, "ggx", (0.4, 0.3, 0.6), 0.6, material("ggx", node_bsdf(
            "ShaderNodeBsdfGlossy", Roughness=0.3, distribution="GGX", Color=(0.8, 0.8, 0.6, 1))))
        sphere(sc, "multi", (1.6, 0.6, 0.55), 0.55, material("multi", node_bsdf(
            "ShaderNodeBsdfGlossy", Roughness=0.7, distribution="MULTI_GGX")))
    return sc


@pytest.mark.parametrize("variant", ["glass", "principled", "glossy"])
def test_microfacet_materials_match_cycles(variant):
    # The principled sphere without the sun: the sun's disc refracted through it is a caustic of a
    # few pixels at radiance ~100-300 that 256 spp do not resolve (measured: two fixed seeds of three
    # put one in the image, relMSE 0.01-0.5; the area light's caustics stay).
    sc = glass_scene(variant, sun=variant != "principled")
    assert export_warnings() == []
    ours, cycles = render_ours(sc, 256, 6), render_cycles(sc, 1024, 6)
    agree(ours, cycles, 0.004, 0.015)


def test_the_check_sees_opaque_glass():
    """Negative control: glass rendered as a diffuse surface fails the comparison above."""
    sc = glass_scene("glass")
    cycles = render_cycles(sc, 256, 6)
    for ob in ("smooth", "rough", "refraction"):
        bpy.data.objects[ob].data.materials[0] = material("opaque", diffuse((0.8, 0.8, 0.8)))
    ours = render_ours(sc, 64, 6)
    r, means = gate(ours, cycles)
    assert r > 0.02 or np.any(np.abs(means - 1) > 0.05), (r, means)


def slabs_scene():
    """Three glass slabs in a row between the camera and a lit wall: each costs two refractions.
    No sun: its disc seen through a chain of refractions is a 1-in-250000 event (Cycles at 256 spp
    puts one such sample of radiance 30000 into this image; its mean then shifts by 30 %)."""
    sc = new_scene()
    room(sc, 40, 24, sun=False)
    m = material("slab", node_bsdf("ShaderNodeBsdfGlass", IOR=1.3))
    for k in range(3):
        y = -1.5 + 0.5 * k
        for face_y in (y, y + 0.1):
            quad(sc, f"slab{k}_{face_y}", [(-1.2, face_y, 0.3), (1.2, face_y, 0.3), (1.2, face_y, 2.6),
                                           (-1.2, face_y, 2.6)], m)
    return sc


@pytest.mark.parametrize("limit", [3, 6])
def test_transmission_bounce_limit_matches_cycles(limit):
    """Three double-sided slabs need six refractions to see the wall: limit 3 darkens it, as in Cycles."""
    sc = slabs_scene()
    sc.restir_gi.transmission_bounces = limit
    ours = render_ours(sc, 64, 10)
    cycles = render_cycles(sc, 256, 10, transmission_bounces=limit)
    agree(ours, cycles, 0.004, 0.02)


@pytest.mark.parametrize("reflective,refractive", [(False, False), (True, False), (False, True)])
def test_caustics_switches_match_cycles(reflective, refractive):
    """Lit by the area light (the sun's refracted disc is a firefly caustic, see above): the switches
    agree with Cycles' within 0.3 % (measured), and the switches left on miss by 2-7 % (the check)."""
    sc = glass_scene("principled", sun=False)
    sc.restir_gi.caustics_reflective, sc.restir_gi.caustics_refractive = reflective, refractive
    ours = render_ours(sc, 64, 6)
    cycles = render_cycles(sc, 256, 6, caustics_reflective=reflective, caustics_refractive=refractive)
    agree(ours, cycles, 0.004, 0.01)
    sc.restir_gi.caustics_reflective, sc.restir_gi.caustics_refractive = True, True
    _r, means = gate(render_ours(sc, 64, 6), cycles)
    assert np.any(np.abs(means - 1) > 0.01), means


def test_filter_glossy_matches_cycles():
    """Filter Glossy 1 on near-mirror spheres: Cycles' blur after blurry bounces.  No sun: its glint
    on a near-mirror is a few pixels of radiance 10^4 that no 1 % check at 64 spp survives."""
    sc = glass_scene("glossy", sun=False)
    for name in ("ggx", "multi"):
        bpy.data.objects[name].data.materials[0].node_tree.nodes["Glossy BSDF"].inputs["Roughness"].default_value = 0.05
    sc.restir_gi.filter_glossy = 1.0
    ours = render_ours(sc, 64, 6)
    cycles = render_cycles(sc, 256, 6, blur_glossy=1.0)
    sc.restir_gi.filter_glossy = 0.0
    unfiltered = render_ours(sc, 64, 6)
    agree(ours, cycles, 0.004, 0.01)
    assert unfiltered.mean() / cycles.mean() - 1 > 0.012, unfiltered.mean() / cycles.mean()


@pytest.mark.parametrize("direct,indirect", [(0.6, 0.0), (0.0, 0.15)])
def test_clamps_take_away_energy_as_in_cycles(direct, indirect):
    """Clamping is per contribution, so what it removes depends on how the light was sampled: our
    lights are chosen half by power, half uniformly, Cycles' by its light tree (issue 13), and our
    direct light loses more to the same clamp.  Measured here (the square area light sampled by solid
    angle in both): Clamp Direct 0.6 keeps 0.82 of Cycles' image and 0.73 of ours; Clamp Indirect
    0.15 keeps 0.87 and 0.85."""
    sc = glass_scene("glossy")
    sc.restir_gi.clamp_direct, sc.restir_gi.clamp_indirect = direct, indirect
    ours = render_ours(sc, 64, 6)
    sc.restir_gi.clamp_direct = sc.restir_gi.clamp_indirect = 0.0
    ours_free = render_ours(sc, 64, 6)
    cycles = render_cycles(sc, 256, 6, sample_clamp_direct=direct, sample_clamp_indirect=indirect)
    cycles_free = render_cycles(sc, 256, 6)
    kept_ours, kept_cycles = ours.mean() / ours_free.mean(), cycles.mean() / cycles_free.mean()
    assert kept_cycles < 0.9 and abs(kept_ours - kept_cycles) < (0.12 if direct else 0.04), (kept_ours, kept_cycles)
