"""Alpha against Cycles: a cut-out (Principled Alpha from an image's alpha), a tinted sheet mixing
a Diffuse with a Transparent BSDF, a pure Transparent BSDF, their shadows (transparent shadows),
the Alpha pass with Film > Transparent, and the transparent bounce limit."""
import math

import bpy
import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import rel_mse
from bpy_builders import material, quad
from test_textures import light_rig, new_image, tex

pytestmark = [pytest.mark.bpy, pytest.mark.slow]


def mask_image():
    """RGBA 16 x 16: green, with alpha 1 on a ring and a bar and 0 elsewhere (a leaf-like cut-out)."""
    y, x = (np.mgrid[0:16, 0:16] + 0.5) / 16
    r = np.hypot(x - 0.5, y - 0.5)
    a = ((r > 0.2) & (r < 0.42)) | (np.abs(x - 0.5) < 0.08)
    img = new_image("mask", 16, 16)
    px = np.stack([0.2 + 0 * x, 0.6 + 0 * x, 0.15 + 0 * x, a.astype(float)], -1).astype(np.float32)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def alpha_scene(opaque=False):
    """opaque: the same scene with every alpha and Transparent BSDF left out (negative control)."""
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 40, 100
    img = mask_image()

    def floor(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.7, 0.7, 0.7, 1)
        return d.outputs[0]

    def cutout(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        t = tex(nt, img, "Closest")
        nt.links.new(t.outputs["Color"], p.inputs["Base Color"])
        if not opaque:
            nt.links.new(t.outputs["Alpha"], p.inputs["Alpha"])
        p.inputs["Roughness"].default_value = 0.8
        return p.outputs[0]

    def tinted(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.8, 0.8, 0.2, 1)
        if opaque:
            return d.outputs[0]
        tr = nt.nodes.new("ShaderNodeBsdfTransparent")
        tr.inputs["Color"].default_value = (0.9, 0.3, 0.2, 1)
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.6
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(tr.outputs[0], mix.inputs[2])
        return mix.outputs[0]

    def glass_like(nt):
        if opaque:
            d = nt.nodes.new("ShaderNodeBsdfDiffuse")
            return d.outputs[0]
        tr = nt.nodes.new("ShaderNodeBsdfTransparent")
        tr.inputs["Color"].default_value = (0.3, 0.5, 0.9, 1)
        return tr.outputs[0]

    quad(sc, "floor", [(-3, -2, 0), (3, -2, 0), (3, 4, 0), (-3, 4, 0)], material("floor", floor))
    quad(sc, "cutout", [(-1.6, 0.3, 0.1), (-0.2, 0.3, 0.1), (-0.2, 0.3, 1.5), (-1.6, 0.3, 1.5)],
         material("cutout", cutout))
    quad(sc, "tinted", [(0.0, -0.2, 0.1), (1.1, 0.2, 0.1), (1.1, 0.2, 1.2), (0.0, -0.2, 1.2)],
         material("tinted", tinted))
    quad(sc, "blue", [(0.9, 1.0, 0.3), (1.9, 1.2, 0.3), (1.9, 1.2, 1.3), (0.9, 1.0, 1.3)],
         material("blue", glass_like))
    light_rig(sc, (0.7, 0.1, 0.5), ((0.4, -0.8, 2.2), (0.4, -0.2, 0)),
              ((0.2, -4.0, 1.4), (math.radians(80), 0, math.radians(2))))
    return sc


def render_ours(sc, spp, bounces):
    sc.render.engine = "RESTIR_GI"
    sc.restir_gi.integrator, sc.restir_gi.samples, sc.restir_gi.max_bounces = "PT", spp, bounces
    return bh.render_still(sc)["Combined"].astype(np.float64)


def render_cycles(sc, spp, bounces):
    transparent = sc.render.film_transparent
    bh.configure_cycles(sc, spp, bounces, seed=3)
    sc.render.film_transparent = transparent
    return bh.render_still(sc)["Combined"].astype(np.float64)


@pytest.fixture(scope="module")
def renders():
    sc = alpha_scene()
    from addon.export import export_scene
    warnings = export_scene(bpy.context.evaluated_depsgraph_get()).warnings
    ours, cycles = render_ours(sc, 256, 3), render_cycles(sc, 256, 3)
    opaque = render_ours(alpha_scene(opaque=True), 256, 3)
    return ours, cycles, opaque, warnings


def test_cut_outs_and_transparent_bsdfs_match_cycles(renders):
    ours, cycles, _, warnings = renders
    assert warnings == []
    a, b = ours[..., :3], cycles[..., :3]
    means = a.mean(axis=(0, 1)) / b.mean(axis=(0, 1))
    assert rel_mse(a, b) < 0.005 and np.all(np.abs(means - 1) < 0.01), (rel_mse(a, b), means)


def test_the_check_sees_opaque_surfaces(renders):
    _, cycles, opaque, _ = renders
    assert rel_mse(opaque[..., :3], cycles[..., :3]) > 0.02


def test_alpha_pass_with_film_transparent_matches_cycles():
    sc = alpha_scene()
    sc.world = None
    sc.render.film_transparent = True
    ours, cycles = render_ours(sc, 64, 1), render_cycles(sc, 64, 1)
    assert np.abs(ours[..., 3] - cycles[..., 3]).mean() < 0.01 and ours[..., 3].min() == 0.0
    assert abs(ours[..., 3].mean() - cycles[..., 3].mean()) < 0.005


@pytest.mark.parametrize("limit", [3, 4])
def test_transparent_bounce_limit_matches_cycles(limit):
    """Four tinted Transparent sheets in a row in front of a lit wall, limits 3 and 4: past the
    limit paths and shadow rays end, as in Cycles (limit 3 darkens what 4 lets through)."""
    bh.ensure_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 32, 24, 100

    def sheet(nt):
        tr = nt.nodes.new("ShaderNodeBsdfTransparent")
        tr.inputs["Color"].default_value = (0.9, 0.85, 0.8, 1)
        return tr.outputs[0]

    def wall(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        return d.outputs[0]
    quad(sc, "wall", [(-3, 3, -2), (3, 3, -2), (3, 3, 3), (-3, 3, 3)], material("wall", wall))
    m = material("sheet", sheet)
    for k in range(4):
        quad(sc, f"sheet{k}", [(-0.6, 0.3 * k, 0), (0.6, 0.3 * k, 0), (0.6, 0.3 * k, 1), (-0.6, 0.3 * k, 1)], m)
    light_rig(sc, (1.4, 0, 0), ((0, -2, 0.5), (math.radians(90), 0, 0)),
              ((0, -4, 0.5), (math.radians(90), 0, 0)))
    sc.restir_gi.transparent_max_bounces = limit
    ours = render_ours(sc, 64, 1)
    bh.configure_cycles(sc, 64, 1, seed=3)
    sc.cycles.transparent_max_bounces = limit
    cycles = bh.render_still(sc)["Combined"].astype(np.float64)
    a, b = ours[..., :3], cycles[..., :3]
    # One bounce more or less moves the mean by 1.2-5 %; the right limit scores 0.0005 here.
    assert rel_mse(a, b) < 0.003 and abs(a.mean() / b.mean() - 1) < 0.006, (rel_mse(a, b), a.mean() / b.mean())
