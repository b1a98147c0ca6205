"""The effects plan: detection per scene, and "forcing every effect on must not change the image"."""
import numpy as np
import pytest

from restir_gi_core import Material, RenderSettings, World, render_frame
from restir_gi_core.effects import EffectsPlan
from scenes import cornell_box, furnace_sphere, glass_box


def plan(scene, bounces=4):
    return render_frame(scene, RenderSettings(4, 4, samples=1, max_bounces=bounces)).stats["effects"]


def test_detection():
    assert plan(cornell_box("area")) == ["analytic_lights", "indirect", "russian_roulette"]
    assert plan(cornell_box("mesh")) == ["emitter_sampling", "indirect", "russian_roulette"]
    assert plan(cornell_box("mesh"), bounces=0) == ["emitter_sampling"]
    sc = cornell_box("area")
    sc.materials[0] = Material("shiny", diffuse=(0.5, 0.5, 0.5), specular=(0.04, 0.04, 0.04), roughness=0.3)
    assert "glossy" in plan(sc)
    sc = cornell_box("area")
    sc.world = World((0.1, 0.1, 0.1))
    assert "world_lighting" in plan(sc)
    assert plan(glass_box()) == ["analytic_lights", "glossy", "transmission", "indirect", "russian_roulette"]


def test_unused_glossy_material_does_not_enable_glossy():
    sc = cornell_box("area")
    sc.materials.append(Material("unused shiny", specular=(1, 1, 1)))
    assert "glossy" not in plan(sc)


@pytest.mark.parametrize("builder", [lambda: cornell_box("area"), lambda: cornell_box("mesh"),
                                     lambda: furnace_sphere(emission=0.5), glass_box])
def test_forcing_every_effect_on_gives_the_same_image(builder):
    s = RenderSettings(24, 24, samples=4, seed=7, max_bounces=5)
    auto = render_frame(builder(), s)
    forced = render_frame(builder(), RenderSettings(**{**s.as_dict(), "force_all_effects": True}))
    assert forced.stats["effects"] == EffectsPlan.everything().names()
    assert len(auto.stats["effects"]) < len(forced.stats["effects"])
    assert np.array_equal(auto.passes["Combined"], forced.passes["Combined"])


def test_parity_check_can_fail():
    """Negative control: the comparison above sees a real change (a different seed)."""
    a = render_frame(cornell_box(), RenderSettings(24, 24, samples=2, seed=1))
    b = render_frame(cornell_box(), RenderSettings(24, 24, samples=2, seed=2))
    assert not np.array_equal(a.passes["Combined"], b.passes["Combined"])


def test_a_scene_without_lights_traces_no_shadow_rays():
    """A scene without lights skips NEE entirely: not one shadow ray (occlusion query) is traced.
    Negative control: a light far too dim to see still switches NEE on, and its shadow rays count."""
    s = RenderSettings(16, 16, samples=1, max_bounces=2)
    dark = cornell_box("area")
    dark.lights = []
    r = render_frame(dark, s)
    assert r.stats["effects"] == ["indirect"] and r.stats["occlusion_rays"] == 0 and r.stats["rays"] > 0
    dim = cornell_box("area")
    dim.lights[0].strength = (1e-30, 1e-30, 1e-30)
    d = render_frame(dim, s)
    assert "analytic_lights" in d.stats["effects"] and d.stats["occlusion_rays"] > 0
