"""Cycles' microfacet closures (restir_gi_core.microfacet): the albedo tables against the ones
Cycles ships, white furnaces for smooth and rough glass, sample / evaluate consistency and chi^2
tests of the dielectric samplers (pbrt-v4's chi2 test: sampled directions binned on the sphere
against the bins' integrated pdf)."""
import numpy as np
import pytest
from scipy import stats

from restir_gi_core import microfacet as mf
from restir_gi_core import microfacet_lut as lut
from restir_gi_core import microfacet_tables as tables

# Entries (flat index: value) of the tables Cycles 5.0 ships (intern/cycles/scene/shader.tables),
# values between 0.05 and 0.97 drawn at random.  Reference data, not output of the code under test.
CYCLES_TABLES = {
    "ggx_E": {564: 0.745814, 606: 0.446831, 669: 0.455768, 782: 0.928572, 912: 0.895172, 955: 0.465607},
    "ggx_Eavg": {11: 0.959321, 13: 0.930937, 20: 0.761345, 24: 0.631068, 26: 0.564165, 27: 0.531311},
    "ggx_glass_E": {1372: 0.800394, 1467: 0.939056, 1726: 0.855596, 2141: 0.777356, 3158: 0.951661, 4063: 0.355802},
    "ggx_glass_Eavg": {108: 0.892406, 175: 0.718503, 191: 0.680887, 215: 0.947900, 216: 0.920380, 250: 0.753069},
    "ggx_glass_inv_E": {391: 0.966212, 428: 0.895690, 790: 0.811951, 2026: 0.770472, 2649: 0.791566, 3561: 0.815571},
    "ggx_glass_inv_Eavg": {85: 0.962128, 123: 0.676340, 140: 0.605085, 168: 0.851322, 213: 0.966579, 232: 0.857927},
    "ggx_gen_schlick_ior_s": {833: 0.068694, 1289: 0.111851, 1298: 0.585635, 2330: 0.100852, 2657: 0.076458,
                              2900: 0.056564},
    "ggx_gen_schlick_s": {2119: 0.136636, 2599: 0.349152, 3214: 0.127850, 3463: 0.463467, 3762: 0.623009,
                          4033: 0.921898},
}


@pytest.mark.parametrize("name", sorted(CYCLES_TABLES))
def test_stored_tables_match_the_ones_cycles_ships(name):
    stored = lut.load_tables()[name].ravel()
    idx = np.array(sorted(CYCLES_TABLES[name]))
    want = np.array([CYCLES_TABLES[name][i] for i in idx])
    assert np.abs(stored[idx] - want).max() < 2e-3, (stored[idx], want)


def test_the_generator_reproduces_stored_entries():
    """A few entries regenerated from microfacet.sample (build.py tables) agree with the stored file."""
    name = "ggx_E"
    idx = np.array(sorted(CYCLES_TABLES[name]))
    fresh = tables.generate_entries(name, idx, samples=1 << 12, threads=1)
    assert np.abs(fresh - lut.load_tables()[name].ravel()[idx]).max() < 5e-3


def _glass(n, rough, ior, beckmann=False, multiscatter=True, cos_v=0.5):
    lobe = mf.MicrofacetLobe.make(n, kind=mf.GLASS, alpha=rough * rough, ior=ior, beckmann=beckmann,
                                  fresnel=mf.FRESNEL_GENERALIZED_SCHLICK, f0=mf.f0_from_ior(ior), f90=1.0,
                                  exponent=-ior, refl_tint=1.0, trans_tint=1.0)
    if multiscatter and not beckmann:
        scale, _ = mf.preserve_energy(lobe, np.full(n, cos_v), np.ones((n, 3)))
        lobe.energy_scale = scale.astype(np.float32)
    return lobe


def _view(n, cos_v):
    return np.tile([np.sqrt(1 - cos_v * cos_v), 0.0, cos_v], (n, 1))


def _albedo(lobe, cos_v, seed=1):
    n = len(lobe)
    l, value, pdf, singular, transmit = mf.sample(lobe, _view(n, cos_v), np.random.default_rng(seed).uniform(size=(n, 3)))
    w = np.where(pdf > 0, value[:, 0] / np.where(pdf > 0, pdf, 1), 0)
    return w.mean(), w.std() / np.sqrt(n), transmit.mean()


@pytest.mark.parametrize("ior", [1.5, 1 / 1.5, 1.01])
@pytest.mark.parametrize("cos_v", [0.95, 0.4, 0.1])
def test_smooth_glass_white_furnace_is_exact(ior, cos_v):
    """Reflection and refraction of a smooth dielectric sum to 1 in every sample (Fresnel R + T)."""
    lobe = _glass(20000, 0.0, ior)
    n = len(lobe)
    _l, value, pdf, singular, _t = mf.sample(lobe, _view(n, cos_v), np.random.default_rng(2).uniform(size=(n, 3)))
    assert singular.all()
    assert np.allclose(value[:, 0] / pdf, 1.0, atol=1e-5)


@pytest.mark.parametrize("rough", [0.2, 0.5, 1.0])
@pytest.mark.parametrize("cos_v", [0.9, 0.4])
def test_rough_glass_white_furnace_from_outside(rough, cos_v):
    """Multiscatter GGX glass (Cycles' energy compensation) keeps all the light entering it."""
    a, err, _ = _albedo(_glass(300000, rough, 1.5, cos_v=cos_v), cos_v)
    assert abs(a - 1) < 0.01 + 3 * err, a


@pytest.mark.parametrize("rough", [0.2, 0.5, 1.0])
def test_rough_glass_white_furnace_from_inside(rough):
    """From inside (ior < 1) the tables compensate most of the lost energy; plain single-scattering
    GGX loses more, so the compensation is doing its job."""
    a, err, _ = _albedo(_glass(300000, rough, 1 / 1.5, cos_v=0.9), 0.9)
    single, _, _ = _albedo(_glass(300000, rough, 1 / 1.5, multiscatter=False), 0.9)
    assert 0.97 < a < 1.01 + 3 * err and single <= a + 3 * err, (a, single)


def test_single_scattering_rough_glass_loses_energy():
    a, err, _ = _albedo(_glass(300000, 1.0, 1.5, multiscatter=False), 0.4)
    assert a < 0.97, a


def _sphere_bins(n_theta, n_phi):
    return np.linspace(-1, 1, n_theta + 1), np.linspace(-np.pi, np.pi, n_phi + 1)


def _physical(lobe, v, l):
    """Direction pairs a microfacet can produce: for a refraction, a half vector above the surface
    that faces v and not l.  Cycles' eval does not check this (a TODO in bsdf_microfacet_eval), and
    neither do we, to converge to what Cycles renders; its sampler never produces the others."""
    eta = np.asarray(lobe.ior, np.float64)[:, None]
    t = l[:, 2] < 0
    # Walter et al. 2007 eq. 16: -(v + ior l) points into the medium of lower index.
    h = np.where(t[:, None], -(eta * l + v) * np.where(eta < 1, -1, 1), v + l)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return ~t | ((h[:, 2] > 0) & ((h * v).sum(axis=1) > 0) & ((h * l).sum(axis=1) < 0))


def _chi2(lobe_fn, cos_v, n=400000, n_theta=24, n_phi=48, seed=3):
    """(chi^2 p-value, fraction of samples that are valid) of sampled directions against the pdf
    evaluate() reports, integrated over (cos theta, phi) bins by a midpoint rule."""
    lobe = lobe_fn(n)
    v = _view(n, cos_v)
    l, value, pdf, singular, _t = mf.sample(lobe, v, np.random.default_rng(seed).uniform(size=(n, 3)))
    assert not singular.any()
    ok = pdf > 0
    ct, ph = _sphere_bins(n_theta, n_phi)
    obs, _, _ = np.histogram2d(np.clip(l[ok, 2], -1, 1), np.arctan2(l[ok, 1], l[ok, 0]), bins=[ct, ph])
    # Expected: integrate the pdf over each bin (solid angle: d(cos theta) d(phi)), 16x16 points per bin.
    k = 16
    cz = (np.arange(n_theta * k) + 0.5) / (n_theta * k) * 2 - 1
    pz = (np.arange(n_phi * k) + 0.5) / (n_phi * k) * 2 * np.pi - np.pi
    CZ, PZ = np.meshgrid(cz, pz, indexing="ij")
    s = np.sqrt(np.maximum(1 - CZ ** 2, 0))
    dirs = np.stack([s * np.cos(PZ), s * np.sin(PZ), CZ], axis=-1).reshape(-1, 3)
    m = len(dirs)
    lobe_q = lobe_fn(m)
    v_q = _view(m, cos_v)
    _val, p = mf.evaluate(lobe_q, v_q, dirs)
    p = np.where(_physical(lobe_q, v_q, dirs), p, 0)
    cell = (2 / (n_theta * k)) * (2 * np.pi / (n_phi * k))
    expected = (p.astype(np.float64) * cell).reshape(n_theta, k, n_phi, k).sum(axis=(1, 3)) * n
    obs, expected = obs.ravel(), expected.ravel()
    # pbrt-v4: pool the bins with few expected samples into one.
    small = expected < 5
    o = np.append(obs[~small], obs[small].sum())
    e = np.append(expected[~small], expected[small].sum())
    e = e * o.sum() / e.sum()       # the pdf integrates to the valid fraction (rejected samples excluded)
    return stats.chisquare(o, e).pvalue, ok.mean(), expected.sum() / n


@pytest.mark.parametrize("beckmann", [False, True])
@pytest.mark.parametrize("rough,ior,cos_v", [(0.3, 1.5, 0.8), (0.6, 1.5, 0.3), (0.4, 1 / 1.5, 0.7), (0.8, 1.33, 0.5)])
def test_dielectric_sampler_chi2(beckmann, rough, ior, cos_v):
    p, valid, mass = _chi2(lambda n: _glass(n, rough, ior, beckmann=beckmann, multiscatter=False), cos_v)
    assert p > 1e-3, p
    # The pdf integrates to the share of samples the sampler returns (rejected ones are lost energy).
    assert abs(mass - valid) < 0.01, (mass, valid)


@pytest.mark.parametrize("beckmann", [False, True])
def test_refraction_only_sampler_chi2(beckmann):
    lobe_fn = lambda n: mf.MicrofacetLobe.make(n, kind=mf.REFRACT, alpha=0.25, ior=1.45, beckmann=beckmann)  # noqa: E731
    p, valid, mass = _chi2(lobe_fn, 0.6)
    assert p > 1e-3 and abs(mass - valid) < 0.01, (p, mass, valid)


def test_a_wrong_pdf_fails_the_chi2_test(monkeypatch):
    """The chi^2 test can fail: scaling the GGX distribution's tails in evaluate() is caught."""
    real = mf.D

    def skewed(alpha, cos_nh, beckmann=False):
        return real(alpha, cos_nh, beckmann) * (1 + 0.3 * (1 - np.asarray(cos_nh)))
    monkeypatch.setattr(mf, "D", skewed)
    p, _, _ = _chi2(lambda n: _glass(n, 0.5, 1.5, multiscatter=False), 0.6)
    assert p < 1e-6


def test_sample_and_evaluate_agree_on_value_and_pdf():
    n = 50000
    rng = np.random.default_rng(4)
    lobe = _glass(n, 0.5, 1.5)
    lobe.alpha = rng.uniform(0.01, 1, n).astype(np.float32)
    lobe.ior = rng.choice([1.33, 1.5, 1 / 1.5, 2.0], n).astype(np.float32)
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    l, value, pdf, singular, _t = mf.sample(lobe, v, rng.uniform(size=(n, 3)))
    ev, ep = mf.evaluate(lobe, v, l)
    ok = (pdf > 1e-3) & ~singular
    assert ok.mean() > 0.8
    assert np.allclose(ep[ok], pdf[ok], rtol=2e-3) and np.allclose(ev[ok], value[ok], rtol=2e-3, atol=1e-6)
    assert np.isfinite(value).all() and np.isfinite(pdf).all()
