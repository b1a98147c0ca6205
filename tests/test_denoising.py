"""Denoising passes: Denoising Normal and Denoising Albedo with Cycles' meaning, and Blender's
compositor Denoise node (OIDN) on a ReSTIR GI render."""
import math

import bpy
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse
from bpy_builders import material, quad
from test_textures import light_rig, new_image, tex

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def features_scene():
    """A textured Diffuse floor, a Diffuse wall, a near-mirror (seen in it: the wall and floor), a
    lamp panel and a dim world, a sun and an area light."""
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 40, 100
    img = new_image("floor", 8, 8, seed=7)

    def floor(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex(nt, img, "Closest").outputs["Color"], d.inputs["Color"])
        return d.outputs[0]

    def wall(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.2, 0.5, 0.8, 1)
        return d.outputs[0]

    def mirror(nt):
        gl = nt.nodes.new("ShaderNodeBsdfGlossy")
        gl.distribution = "GGX"
        gl.inputs["Roughness"].default_value = 0.2      # GGX alpha 0.04: specular-like for the features
        gl.inputs["Color"].default_value = (0.9, 0.9, 0.9, 1)
        return gl.outputs[0]

    def lamp(nt):
        e = nt.nodes.new("ShaderNodeEmission")
        e.inputs["Color"].default_value = (1.0, 0.8, 0.5, 1)
        e.inputs["Strength"].default_value = 3.0
        return e.outputs[0]
    for name, corners, build in (("floor", [(-3, -2, 0), (3, -2, 0), (3, 4, 0), (-3, 4, 0)], floor),
                                 ("wall", [(-3, 2.5, 0), (3, 2.5, 0), (3, 2.5, 3), (-3, 2.5, 3)], wall),
                                 ("mirror", [(0.2, 0.5, 0.1), (1.4, 1.3, 0.1), (1.4, 1.3, 1.4), (0.2, 0.5, 1.4)], mirror),
                                 ("lamp", [(-1.5, 1.0, 0.3), (-0.6, 1.0, 0.3), (-0.6, 1.0, 1.1), (-1.5, 1.0, 1.1)], lamp)):
        quad(sc, name, corners, material(name, build), uvs=((0, 0), (3, 0), (3, 3), (0, 3)))
    light_rig(sc, (0.7, 0.1, 0.5), ((0.4, -0.8, 2.2), (0.4, -0.2, 0)),
              ((0.2, -4.0, 1.4), (math.radians(80), 0, math.radians(2))))
    # A wide sun: the caustic the mirror throws on the floor stays a soft patch, not fireflies that
    # would dominate every comparison with the reference.
    sc.objects["sun"].data.angle = math.radians(20)
    return sc


def test_denoising_passes_match_cycles():
    sc = features_scene()
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.use_denoising_passes = True
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = "PT", 64, 2
    ours = bh.render_still(sc)
    bh.configure_cycles(sc, 64, 2, seed=3)
    sc.view_layers[0].cycles.denoising_store_passes = True
    cycles = bh.render_still(sc)
    a, b = ours["Denoising Albedo"], cycles["Denoising Albedo"]
    assert rel_mse(a, b) < 0.01 and np.all(np.abs(a.mean(axis=(0, 1)) / b.mean(axis=(0, 1)) - 1) < 0.02), \
        (rel_mse(a, b), a.mean(axis=(0, 1)), b.mean(axis=(0, 1)))
    # Camera-space normals: the same within the noise of the mirror's and the edges' pixels.
    assert np.abs(ours["Denoising Normal"] - cycles["Denoising Normal"]).mean() < 0.02


def test_compositor_denoise_node_improves_a_restir_render():
    sc = features_scene()
    bh.configure_cycles(sc, 1024, 3, seed=5)
    reference = bh.render_still(sc)["Combined"][..., :3]
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = "RESTIR", 2, 3
    bh.use_compositor_denoise(sc)
    out = bh.render_still(sc)
    noisy, denoised = out["Combined"][..., :3], out["Composite"][..., :3]
    assert np.isfinite(denoised).all()
    # Measured: 0.012 against 0.25 noisy.
    assert rel_mse(denoised, reference) < 0.2 * rel_mse(noisy, reference), (rel_mse(denoised, reference),
                                                                            rel_mse(noisy, reference))
