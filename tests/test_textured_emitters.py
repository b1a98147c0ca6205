"""Textured emission (Emission Color / Strength linked) is sampled by next-event estimation like
constant emission: its triangles are chosen by their mean emission and the light sample carries
the texture's value at the sampled point."""
import numpy as np

from restir_gi_core import RenderSettings, render_frame
from restir_gi_core import nodes as N
from scenes import cornell_box


def lamp_box(emission):
    """The Cornell box lit by its emissive ceiling quad, with this emission on the lamp."""
    sc = cornell_box("mesh")
    lamp = [m for m in sc.materials if m.name == "lamp"][0]
    lamp.emission = emission
    return sc


def constant_as_expression(value):
    """An expression that varies nowhere: value + 0 * (object x)."""
    x = N.node("separate_xyz", N.Attribute("object"), params=(("index", 0),), kind="f")
    k = N.node("math", N.const(value), N.node("math", x, N.const(0.0), N.const(0.0), params=(("operation", "MULTIPLY"),),
                                               kind="f"), N.const(0.0), params=(("operation", "ADD"),), kind="f")
    return N.node("combine_xyz", k, k, k)


def render(sc, **kw):
    s = RenderSettings(24, 24, samples=8, seed=4, max_bounces=2, integrator="pt", **kw)
    return render_frame(sc, s)


def test_textured_emission_is_light_sampled_as_constant_emission_is():
    const = render(lamp_box((12.0, 12.0, 12.0)))
    textured = render(lamp_box(constant_as_expression(12.0)))
    assert "emitter_sampling" in textured.stats["effects"] and "textures" in textured.stats["effects"]
    a, b = const.passes["Combined"][..., :3], textured.passes["Combined"][..., :3]
    assert np.allclose(a, b, rtol=1e-4, atol=1e-5), np.abs(a - b).max()


def test_a_texture_varying_over_the_lamp_stays_unbiased():
    """A lamp emitting only where object x > 0 (a step), against the same step as two constant
    lamps (the left half black): equal images within noise, and both finite."""
    x = N.node("separate_xyz", N.Attribute("object"), params=(("index", 0),), kind="f")
    step = N.node("math", x, N.const(0.0), N.const(0.0), params=(("operation", "GREATER_THAN"),), kind="f")
    k = N.node("math", step, N.const(24.0), N.const(0.0), params=(("operation", "MULTIPLY"),), kind="f")
    textured = render(lamp_box(N.node("combine_xyz", k, k, k)), ).passes["Combined"][..., :3].astype(np.float64)
    half = lamp_box((24.0, 24.0, 24.0))
    # The same lamp cut to its x > 0 half.
    mesh = half.meshes["lamp"]
    mesh.positions = np.array([[0.0, -0.3, 1.98], [0.0, 0.3, 1.98], [0.3, 0.3, 1.98], [0.3, -0.3, 1.98]], np.float32)
    reference = render(half).passes["Combined"][..., :3].astype(np.float64)
    assert np.isfinite(textured).all()
    assert abs(textured.mean() / reference.mean() - 1) < 0.05, textured.mean() / reference.mean()
