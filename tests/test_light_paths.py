"""Cycles' Light Paths controls in the core: Clamp Direct / Indirect (per contribution, on the sum
of RGB, 3 x the limit), the transmission bounce limit, the caustics switches and Filter Glossy.
Their agreement with Cycles is in test_glass.py; these check the semantics without bpy."""
import numpy as np
import pytest

from restir_gi_core import RenderSettings, render_frame
from restir_gi_core.path_tracer import Accumulator
from scenes import glass_box, glossy_box


def test_accumulator_clamps_each_contribution_by_its_rgb_sum():
    acc = Accumulator(3, clamp_direct=0.5, clamp_indirect=0.1)
    acc.at_bounce(0)
    acc.add(np.array([0, 1]), np.array([[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]]))
    acc.at_bounce(2)
    acc.add(np.array([1, 2]), np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.1]]))
    # 1.5 = 3 x 0.5 keeps the colour's proportions; sums below the limit pass unchanged.
    assert np.allclose(acc.L[0], [0.25, 0.5, 0.75])
    assert np.allclose(acc.L[1], [0.1 + 0.05, 0.2 + 0.1, 0.3 + 0.15]) and np.allclose(acc.L[2], [0, 0, 0.1])


def test_accumulator_without_clamps_adds_everything():
    acc = Accumulator(1)
    for b in (-1, 0, 5):
        acc.at_bounce(b)
        acc.add(np.array([0]), np.array([[1e6, 0, 0]]))
    assert acc.L[0, 0] == 3e6


def _render(builder, **kw):
    s = RenderSettings(24, 24, samples=4, seed=3, max_bounces=kw.pop("max_bounces", 4), integrator="pt", **kw)
    return render_frame(builder(), s).passes["Combined"][..., :3].astype(np.float64)


def test_clamps_that_never_bind_change_nothing():
    assert np.array_equal(_render(glossy_box), _render(glossy_box, clamp_direct=1e9, clamp_indirect=1e9))


def test_clamp_indirect_leaves_direct_light_alone():
    """With no bounces all light is direct: Clamp Indirect changes nothing, Clamp Direct does."""
    free = _render(glossy_box, max_bounces=0)
    assert np.array_equal(free, _render(glossy_box, max_bounces=0, clamp_indirect=1e-3))
    assert _render(glossy_box, max_bounces=0, clamp_direct=0.05).mean() < 0.8 * free.mean()


def test_clamp_indirect_removes_indirect_light_only():
    direct = _render(glossy_box, max_bounces=0).mean()
    full = _render(glossy_box).mean()
    clamped = _render(glossy_box, clamp_indirect=1e-4).mean()
    assert direct - 0.01 * direct < clamped < direct + 0.1 * (full - direct), (direct, clamped, full)


@pytest.mark.parametrize("keep", [(False, True), (True, False), (False, False)])
def test_caustics_switches_only_darken_the_glass_scene(keep):
    full = _render(glass_box)
    off = _render(glass_box, caustics_reflective=keep[0], caustics_refractive=keep[1])
    assert off.mean() < full.mean() and np.isfinite(off).all()


def test_no_transmission_bounces_keeps_glass_dark():
    """Transmission limit 0: a refraction's next surface only emits, so nothing is seen through glass."""
    full = _render(glass_box)
    none = _render(glass_box, transmission_bounces=0)
    one = _render(glass_box, transmission_bounces=1)
    assert none.mean() < one.mean() < full.mean() * 1.001


def test_filter_glossy_blurs_but_keeps_finite():
    free, blurred = _render(glass_box), _render(glass_box, filter_glossy=1.0)
    assert not np.array_equal(free, blurred) and np.isfinite(blurred).all()
    assert abs(blurred.mean() / free.mean() - 1) < 0.2
