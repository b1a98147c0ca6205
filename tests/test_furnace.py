"""pbrt-v4's closed-sphere furnace (testing reference §1.1), with Cycles' bounce counting:
``max_bounces = N`` keeps paths with up to N scattering events before the emitted light counts, so an
emissive sphere (Le, albedo a) gives Le * sum_{k=0}^{N+1} a^k and a point light of intensity pi at the
centre gives sum_{k=0}^{N} a^{k+1}.  Checked against Cycles itself by the agreement tests."""
import numpy as np
import pytest

from restir_gi_core import RenderSettings, render_frame
from scenes import furnace_sphere


@pytest.mark.parametrize("bounces", [0, 1, 3, 8])
def test_emissive_furnace(bounces):
    r = render_frame(furnace_sphere(albedo=0.5, emission=0.5), RenderSettings(10, 10, samples=256, max_bounces=bounces))
    expected = 0.5 * sum(0.5 ** k for k in range(bounces + 2))
    assert abs(r.passes["Combined"][..., :3].mean() - expected) < 0.025
    assert r.stats["nonfinite"] == 0


def test_point_light_furnace():
    r = render_frame(furnace_sphere(albedo=0.5, point_intensity=np.pi), RenderSettings(10, 10, samples=256, max_bounces=8))
    expected = sum(0.5 ** (k + 1) for k in range(9))
    assert abs(r.passes["Combined"][..., :3].mean() - expected) < 0.025


def test_furnace_detects_energy_loss():
    """Negative control: a furnace that loses energy (albedo 0.45 instead of 0.5) must fail the bound."""
    r = render_frame(furnace_sphere(albedo=0.45, emission=0.5), RenderSettings(10, 10, samples=256, max_bounces=8))
    assert abs(r.passes["Combined"][..., :3].mean() - 0.5 * sum(0.5 ** k for k in range(10))) > 0.025
