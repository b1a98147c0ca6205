"""Depth of field against Cycles: emissive checkers and spheres at several depths, seen through
lenses of several f-stops, blade counts, ratios, a focus object and an orthographic lens."""
import math

import bpy
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse
from test_textures import new_image, render_ours_and_cycles, tex

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def emissive(name, build):
    m = bpy.data.materials.new(name)
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    em = nt.nodes.new("ShaderNodeEmission")
    build(nt, em)
    nt.links.new(em.outputs[0], out.inputs["Surface"])
    return m


def dof_scene(camera_type="PERSP", **dof):
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 40, 100
    sc.world = None
    img = new_image("checker", 8, 8, colorspace="sRGB", seed=4)
    img.pixels.foreach_set(np.kron((np.indices((4, 4)).sum(0) % 2)[..., None] * np.ones(4) * 0.9 + 0.05,
                                   np.ones((2, 2, 1))).astype(np.float32).ravel())

    def checker(nt, em):
        t = tex(nt, img, "Closest")
        nt.links.new(t.outputs["Color"], em.inputs["Color"])
    me = bpy.data.meshes.new("floor")
    me.from_pydata([(-3, -2, 0), (3, -2, 0), (3, 16, 0), (-3, 16, 0)], [], [(0, 1, 2, 3)])
    layer = me.uv_layers.new(name="UVMap")
    for loop, co in zip(me.loops, [(0, 0), (4, 0), (4, 12), (0, 12)]):
        layer.data[loop.index].uv = co
    me.materials.append(emissive("checker", checker))
    sc.collection.objects.link(bpy.data.objects.new("floor", me))
    for k, (loc, col) in enumerate((((-0.5, 0.0, 0.3), (4, 1, 0.5)), ((0.3, 4.0, 0.4), (0.5, 2, 4)),
                                    ((0.9, 10.0, 0.6), (3, 3, 1)))):
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.25 + 0.15 * k, location=loc)
        ob = bpy.context.object
        ob.data.materials.append(emissive(f"ball{k}", lambda nt, em, col=col: em.inputs["Color"].default_value.foreach_set((*col, 1))))
    # Small bright lamps out of focus in front and behind: their bokeh shows the aperture's shape.
    for k, loc in enumerate(((-0.6, -2.5, 1.2), (0.5, -1.0, 0.9), (-0.9, 7.0, 1.5), (1.1, 13.0, 1.4))):
        bpy.ops.mesh.primitive_uv_sphere_add(radius=0.04 + 0.02 * k, location=loc, segments=12, ring_count=6)
        bpy.context.object.data.materials.append(emissive(f"lamp{k}", lambda nt, em: em.inputs["Strength"].__setattr__(
            "default_value", 30.0)))
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location, cam.rotation_euler = (0.2, -6.0, 1.6), (math.radians(82), 0, math.radians(2))
    cam.data.type, cam.data.lens = camera_type, 100
    cam.data.ortho_scale = 3.0
    sc.collection.objects.link(cam)
    sc.camera = cam
    d = cam.data.dof
    d.use_dof = bool(dof)
    for key, value in dof.items():
        if key == "focus_object":
            target = bpy.data.objects.new("focus", None)
            target.location = value
            sc.collection.objects.link(target)
            d.focus_object = target
        else:
            setattr(d, key, value)
    return sc


CASES = {
    "f/0.25, focus 8": dict(aperture_fstop=0.25, focus_distance=8.0),
    "f/1, focus 12": dict(aperture_fstop=1.0, focus_distance=12.0),
    "f/4, focus 6": dict(aperture_fstop=4.0, focus_distance=6.0),
    "f/0.3, 5 blades turned, ratio 1.6": dict(aperture_fstop=0.3, focus_distance=9.0, aperture_blades=5,
                                              aperture_rotation=0.4, aperture_ratio=1.6),
    "f/0.25, focus object": dict(aperture_fstop=0.25, focus_object=(0.3, 4.0, 0.4)),
}


def blocks(img, k=2):
    """Means over k x k pixels: the bokeh of the small lamps is noisy in both renders."""
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    return img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def compare(sc, spp=512):
    ours, cycles = render_ours_and_cycles(sc, spp, 0)
    return rel_mse(blocks(ours), blocks(cycles)), ours.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))


# The tolerance: the correct lens scores at most half of it (fixed seeds); an aperture 10 % too
# large or too small scores 3-4x it on the f/0.25 cases, the ratio applied to the wrong axis 15x on
# the anamorphic case (measured by swapping camera.aperture_points).  The blade rotation is checked
# in tests/test_camera.py: its effect is below the noise here.
TOLERANCE = 0.002


@pytest.mark.parametrize("case", list(CASES))
def test_depth_of_field_matches_cycles(case):
    err, means = compare(dof_scene(**CASES[case]))
    assert err < TOLERANCE and np.all(np.abs(means - 1) < 0.01), (err, means)


def test_orthographic_depth_of_field_matches_cycles():
    err, means = compare(dof_scene("ORTHO", aperture_fstop=5.0, focus_distance=9.0))
    assert err < TOLERANCE and np.all(np.abs(means - 1) < 0.01), (err, means)


def test_the_check_sees_a_pinhole():
    """A pinhole render fails the comparison with Cycles' f/0.25 lens (negative control)."""
    sc = dof_scene(**CASES["f/0.25, focus 8"])
    cycles = render_ours_and_cycles(sc, 64, 0)[1]
    sc.camera.data.dof.use_dof = False
    sc.render.engine = "RESTIR_GI"
    ours = bh.render_still(sc)["Combined"][..., :3].astype(np.float64)
    assert rel_mse(ours, cycles) > 0.015, rel_mse(ours, cycles)
