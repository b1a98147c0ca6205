"""pbrt-v4's closed-sphere furnace (pbrt-v4 ``cpu/integrators_test.cpp``), with Cycles' bounce counting:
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


def test_stratified_light_choice_lowers_direct_light_noise():
    """Four samples of one render stratify their light choice (rng.stratum); four 1-sample renders with
    different seeds do not.  Same paths, same cost: with an area light and an emissive quad of
    different power, the stratified average must be less noisy (and both unbiased).  The lights are
    small, so which light a sample picks is most of the noise."""
    from restir_gi_core import Light, RenderSettings, render_frame
    from scenes import cornell_box, translate

    def scene():
        sc = cornell_box("area")
        sc.lights[0].size = 0.05
        sc.lights.append(Light("AREA", (8, 8, 8), translate(0.6, 0.3, 1.97), shape="SQUARE", size=0.05))
        return sc

    def img(r):
        return r.passes["Combined"][..., :3].astype(np.float64)
    # A constant light choice (Light Tree off): the light tree makes the choice follow each light's
    # contribution, which leaves stratification little to remove here (measured: 0.00251 against
    # 0.00259 with the tree on).
    s = dict(width=16, height=16, max_bounces=0, light_tree=False)
    ref = img(render_frame(scene(), RenderSettings(samples=1024, seed=999, **s)))
    strat, plain = [], []
    for k in range(12):
        strat.append(img(render_frame(scene(), RenderSettings(samples=4, seed=10 + k, **s))))
        plain.append(np.mean([img(render_frame(scene(), RenderSettings(samples=1, seed=1000 + 4 * k + j, **s)))
                              for j in range(4)], axis=0))
    mse_strat = np.mean([(a - ref) ** 2 for a in strat])
    mse_plain = np.mean([(a - ref) ** 2 for a in plain])
    assert mse_strat < 0.8 * mse_plain, (mse_strat, mse_plain)
    # Unbiased either way: the image means agree with the reference within noise.
    for runs in (strat, plain):
        m = np.array([a.mean() for a in runs]) / ref.mean() - 1
        assert abs(m.mean()) < 4 * m.std(ddof=1) / np.sqrt(len(m)) + 0.01
