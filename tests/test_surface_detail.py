"""Normal Map and Bump against Cycles: a lit scene of Diffuse surfaces whose shading normals come
from a tangent-space normal map (on a plane and on a mirrored copy of it), an object-space normal
map, and a Bump node on a procedural height."""
import math

import bpy
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse
from test_textures import light_rig, mapping, render_ours_and_cycles, tex

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def normal_image(n=32):
    """A tangent-space normal map of the height 0.08 sin(6 pi x) cos(4 pi y), Non-Color, packed."""
    y, x = np.mgrid[0:n, 0:n] / n
    h = 0.08 * np.sin(2 * np.pi * 3 * x) * np.cos(2 * np.pi * 2 * y)
    nn = np.stack([-np.gradient(h, 1 / n, axis=1), -np.gradient(h, 1 / n, axis=0), np.ones_like(h)], -1)
    nn /= np.linalg.norm(nn, axis=-1, keepdims=True)
    img = bpy.data.images.new("normal map", n, n, alpha=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(np.concatenate([nn * 0.5 + 0.5, np.ones((n, n, 1))], -1).astype(np.float32).ravel())
    img.pack()
    return img


def material(name, build):
    m = bpy.data.materials.new(name)
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    d = nt.nodes.new("ShaderNodeBsdfDiffuse")
    d.inputs["Color"].default_value = (0.7, 0.6, 0.5, 1)
    normal = build(nt)
    if normal is not None:
        nt.links.new(normal, d.inputs["Normal"])
    nt.links.new(d.outputs[0], out.inputs["Surface"])
    return m


def plane(sc, name, verts, mat):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], [(0, 1, 2, 3)])
    layer = me.uv_layers.new(name="UVMap")
    for loop, co in zip(me.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        layer.data[loop.index].uv = co
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    sc.collection.objects.link(ob)
    return ob


def detail_scene(mapped=True):
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 40, 100
    img = normal_image()

    def tangent_map(nt):
        t = tex(nt, img, "Linear", "REPEAT", mapping(nt, scale=(3, 3, 1), rotation=(0, 0, 0.3)))
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.inputs["Strength"].default_value = 1.5
        nt.links.new(t.outputs["Color"], nm.inputs["Color"])
        return nm.outputs[0] if mapped else None

    def object_map(nt):
        t = tex(nt, img, "Linear", "REPEAT", mapping(nt, scale=(2, 2, 1), rotation=(0, 0, 0)))
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.space = "OBJECT"
        nt.links.new(t.outputs["Color"], nm.inputs["Color"])
        return nm.outputs[0] if mapped else None

    def bump(nt):
        """Height sin(9x) sin(9z) of object coordinates."""
        tc = nt.nodes.new("ShaderNodeTexCoord")
        k = nt.nodes.new("ShaderNodeVectorMath")
        k.operation, k.inputs["Scale"].default_value = "SCALE", 9.0
        sin = nt.nodes.new("ShaderNodeVectorMath")
        sin.operation = "SINE"
        sep = nt.nodes.new("ShaderNodeSeparateXYZ")
        mul = nt.nodes.new("ShaderNodeMath")
        mul.operation = "MULTIPLY"
        b = nt.nodes.new("ShaderNodeBump")
        b.inputs["Distance"].default_value = 0.05
        for a, z in ((tc.outputs["Object"], k.inputs[0]), (k.outputs[0], sin.inputs[0]), (sin.outputs[0], sep.inputs[0]),
                     (sep.outputs[0], mul.inputs[0]), (sep.outputs[2], mul.inputs[1]), (mul.outputs[0], b.inputs["Height"])):
            nt.links.new(a, z)
        return b.outputs[0] if mapped else None

    plane(sc, "floor", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], material("tangent", tangent_map))
    # A mirrored copy (negative scale) flips the bitangent: the tangent sign must follow.
    mirror = plane(sc, "mirrored", [(-0.5, 0, 0), (0.5, 0, 0), (0.5, 0, 1), (-0.5, 0, 1)], material("tangent", tangent_map))
    mirror.location, mirror.scale = (-1.2, 0.9, 0), (-1, 1, 1)
    wall = plane(sc, "wall", [(-0.6, 0, 0), (0.6, 0, 0), (0.6, 0, 1.2), (-0.6, 0, 1.2)], material("object", object_map))
    wall.location, wall.rotation_euler = (1.3, 0.8, 0), (0, 0, -0.5)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(0.1, 0.2, 0.7), segments=48, ring_count=24)
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    sphere.data.materials.append(material("bump", bump))
    light_rig(sc, (0.9, 0.2, 0.4), ((0.8, -0.9, 1.6), (0.5, -0.4, 0)), ((0.3, -3.4, 1.6), (math.radians(70), 0, math.radians(5))))
    return sc


@pytest.fixture(scope="module")
def renders():
    sc = detail_scene()
    from addon.export import export_scene
    warnings = export_scene(bpy.context.evaluated_depsgraph_get()).warnings
    ours, cycles = render_ours_and_cycles(sc, 256, 2)
    sc = detail_scene(mapped=False)
    flat = render_ours_and_cycles(sc, 256, 2)[0]
    return ours, cycles, flat, warnings


def test_normal_and_bump_maps_match_cycles(renders):
    ours, cycles, _, warnings = renders
    assert warnings == []
    means = ours.mean(axis=(0, 1)) / cycles.mean(axis=(0, 1))
    assert rel_mse(ours, cycles) < 0.004 and np.all(np.abs(means - 1) < 0.01), (rel_mse(ours, cycles), means)


def test_the_check_sees_unmapped_normals(renders):
    """The same comparison fails when the maps are not applied (negative control)."""
    _, cycles, flat, _ = renders
    assert rel_mse(flat, cycles) > 0.02
