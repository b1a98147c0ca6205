"""Chi-square goodness of fit of every sampling routine against its pdf (alpha = 0.01, Sidak-corrected)."""
import numpy as np
import pytest

from restir_gi_core import Light, Material, Mesh, Instance, Scene, sampling as s
from restir_gi_core.bsdf import MaterialTable
from restir_gi_core.lights import LightSet
from stats_helpers import ALPHA, chi2_directions, sidak

N = 200_000
TESTS = 16
LEVEL = sidak(ALPHA, TESTS)


def rng(seed):
    return np.random.default_rng(seed)


def test_cosine_hemisphere():
    u = rng(1).random((2, N))
    d = s.cosine_hemisphere(u[0], u[1])
    p = chi2_directions(d, lambda w: s.cosine_hemisphere_pdf(w[:, 2]), cos_min=0.0)
    assert p > LEVEL


def test_uniform_sphere():
    u = rng(2).random((2, N))
    p = chi2_directions(s.uniform_sphere(u[0], u[1]), lambda w: np.full(len(w), 1 / (4 * np.pi)))
    assert p > LEVEL


def test_uniform_cone():
    u = rng(3).random((2, N))
    cm = np.cos(0.4)
    p = chi2_directions(s.uniform_cone(u[0], u[1], cm), lambda w: np.where(w[:, 2] >= cm, s.uniform_cone_pdf(np.array(cm)), 0),
                        cos_min=cm)
    assert p > LEVEL


@pytest.mark.parametrize("roughness,theta_o", [(0.3, 0.2), (0.6, 1.0), (1.0, 0.5)])
def test_ggx_vndf_reflection(roughness, theta_o):
    u = rng(4).random((2, N)).astype(np.float32)
    wo = np.tile(np.array([np.sin(theta_o), 0, np.cos(theta_o)], np.float32), (N, 1))
    alpha = np.full(N, s.ggx_alpha(roughness), np.float32)
    m = s.ggx_sample_vndf(wo, alpha, u[0], u[1])
    wi = s.reflect(wo, m)
    keep = wi[:, 2] > 0   # directions below the surface carry pdf mass that the estimator drops
    frac = keep.mean()

    def pdf(w):
        k = len(w)
        return s.ggx_reflect_pdf(np.tile(wo[:1], (k, 1)).astype(float), w, np.full(k, alpha[0], float)) / frac
    assert chi2_directions(wi[keep], pdf, cos_min=0.0, n_theta=30, n_phi=40) > LEVEL


def test_ggx_pdf_integrates_to_the_mass_above_the_surface():
    # The pdf integrates, over the upper hemisphere, to the fraction of VNDF samples whose reflection
    # stays above the surface (the rest are dropped by the estimator).
    g = np.linspace(0, 1, 401)
    C, P = np.meshgrid(0.5 * (g[1:] + g[:-1]), np.linspace(0, 2 * np.pi, 801)[:-1] + np.pi / 800, indexing="ij")
    st = np.sqrt(1 - C ** 2)
    w = np.stack([st * np.cos(P), st * np.sin(P), C], -1).reshape(-1, 3)
    wo = np.tile([np.sin(0.5), 0, np.cos(0.5)], (len(w), 1))
    pdf = s.ggx_reflect_pdf(wo, w, np.full(len(w), 0.36))
    integral = pdf.sum() * (1 / 400) * (2 * np.pi / 800)
    u = rng(13).random((2, N)).astype(np.float32)
    wo32 = np.tile(np.array([np.sin(0.5), 0, np.cos(0.5)], np.float32), (N, 1))
    wi = s.reflect(wo32, s.ggx_sample_vndf(wo32, np.full(N, 0.36, np.float32), u[0], u[1]))
    above = float((wi[:, 2] > 0).mean())
    assert integral <= 1.0 + 1e-3
    assert abs(integral - above) < 0.005


def test_uniform_triangle_is_uniform():
    u = rng(5).random((2, N))
    b1, b2 = s.uniform_triangle(u[0], u[1])
    assert np.all((b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1 + 1e-12))
    # Uniform on the triangle: counts in a 10 x 10 grid of the unit square's lower half are ∝ area.
    h, _, _ = np.histogram2d(b1, b2, bins=10, range=[[0, 1], [0, 1]])
    i, j = np.meshgrid(np.arange(10), np.arange(10), indexing="ij")
    full = (i + j) <= 8
    diag = (i + j) == 9
    exp = np.where(full, 1.0, np.where(diag, 0.5, 0.0)) / 50 * N
    from scipy import stats
    m = exp > 0
    assert stats.chisquare(h[m], exp[m] * h[m].sum() / exp[m].sum()).pvalue > LEVEL
    assert h[~m].sum() == 0


def _light_chi2(light, p, axis, cos_min, seed):
    ls = LightSet([light], _empty_geom(), MaterialTable.from_materials([]), (0, 0, 0), 10.0)
    pts = np.tile(np.asarray(p, np.float32), (N, 1))
    smp = ls.sample(pts, rng(seed).random((N, 3)).astype(np.float32))
    assert np.all(smp.pdf > 0)

    def pdf(w):
        o = np.tile(np.asarray(p, np.float32), (len(w), 1))
        out = np.zeros(len(w))
        for rows, _Le, lpdf in ls.emitted_analytic(o, w.astype(np.float32), np.full(len(w), np.inf), camera=False):
            out[rows] = lpdf
        return out
    return chi2_directions(smp.wi, pdf, axis=axis, cos_min=cos_min, n_theta=12, n_phi=24, sub=10)


def _empty_geom():
    return Scene().flatten()


def test_area_light_square_sampling():
    m = np.eye(4)
    m[:3, 3] = (0.3, -0.2, 2.0)
    L = Light("AREA", (10, 10, 10), m, shape="RECTANGLE", size=1.0, size_y=0.6)
    assert _light_chi2(L, (0, 0, 0), (0.3, -0.2, 2.0), 0.9, 6) > LEVEL


def test_area_light_disk_sampling():
    m = np.eye(4)
    m[:3, 3] = (0, 0, 1.5)
    L = Light("AREA", (10, 10, 10), m, shape="DISK", size=1.2)
    assert _light_chi2(L, (0, 0, 0), (0, 0, 1), 0.85, 7) > LEVEL


def test_sphere_light_sampling():
    m = np.eye(4)
    m[:3, 3] = (1, 1, 1)
    L = Light("POINT", (10, 10, 10), m, radius=0.5)
    c = np.sqrt(1 - 0.25 / 3)
    assert _light_chi2(L, (0, 0, 0), (1, 1, 1), c - 1e-3, 8) > LEVEL


def test_sun_disk_sampling():
    L = Light("SUN", (3, 3, 3), np.eye(4), angle=0.3)    # shines along -Z: wi = +Z
    assert _light_chi2(L, (0, 0, 0), (0, 0, 1), np.cos(0.15) - 1e-4, 9) > LEVEL


def test_emissive_triangle_sampling():
    """Emitter NEE directions vs the pdf the BSDF-hit MIS weight uses (traced against the mesh)."""
    from restir_gi_core.tracer import Tracer
    from restir_gi_core.path_tracer import power_heuristic  # noqa: F401  (same module the integrator uses)
    p = np.array([[-0.5, -0.5, 1], [0.6, -0.4, 1.3], [0.2, 0.7, 1], [-0.6, 0.5, 1.2]], np.float32)
    mesh = Mesh(p, np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    sc = Scene(meshes={"m": mesh}, instances=[Instance("m", np.eye(4), [0])],
               materials=[Material("e", diffuse=(0, 0, 0), emission=(2, 1, 1))])
    geom = sc.flatten()
    mt = MaterialTable.from_materials(geom.materials)
    ls = LightSet([], geom, mt, (0, 0, 0), 10.0)
    tr = Tracer(geom, threads=1)
    o = np.zeros((N, 3), np.float32)
    smp = ls.sample(o, rng(10).random((N, 3)).astype(np.float32))
    assert np.all(smp.pdf > 0)

    def pdf(w):
        w = w.astype(np.float32)
        h = tr.intersect(np.zeros_like(w), w)
        out = np.zeros(len(w))
        k = np.flatnonzero(h.hit)
        if len(k):
            surf = tr.surface(h, k)
            out[k] = ls.emitter_pdf(surf.tri, np.zeros((len(k), 3), np.float32), surf.p, surf.ng)
        return out
    assert chi2_directions(smp.wi, pdf, axis=(0, 0, 1), cos_min=0.55, n_theta=12, n_phi=24, sub=16) > LEVEL
    tr.close()


def test_world_sampling_is_uniform_sphere():
    ls = LightSet([], _empty_geom(), MaterialTable.from_materials([]), (0.5, 0.5, 0.5), 1.0)
    smp = ls.sample(np.zeros((N, 3), np.float32), rng(11).random((N, 3)).astype(np.float32))
    assert np.allclose(smp.pdf, ls.world_pdf())
    assert chi2_directions(smp.wi, lambda w: np.full(len(w), 1 / (4 * np.pi))) > LEVEL


def test_chi2_detects_a_wrong_pdf():
    """Negative control: the test must reject a sampler whose pdf is not the one claimed."""
    u = rng(12).random((2, N))
    d = s.cosine_hemisphere(u[0], u[1])
    p = chi2_directions(d, lambda w: np.full(len(w), 1 / (2 * np.pi)), cos_min=0.0)  # claims uniform
    assert p < 1e-6


def test_stratified_light_choice_covers_every_stratum_and_each_sample_is_uniform():
    from scipy import stats
    from restir_gi_core import rng
    n, count = 20_000, 6
    phase = rng.pixel_phase(11, n)
    u = np.stack([rng.stratum(phase, i, count) for i in range(count)], axis=1)
    assert (u >= 0).all() and (u < 1).all()
    # One value per stratum in every pixel ...
    cells = np.sort(np.floor(u * count).astype(int), axis=1)
    assert (cells == np.arange(count)).all()
    # ... and each sample index alone is uniform (so a cancelled, partial set is unbiased).
    for i in range(count):
        assert stats.kstest(u[:, i], "uniform").pvalue > 0.001
    # The phase differs between pixels and seeds.
    assert stats.kstest(phase, "uniform").pvalue > 0.001
    assert not np.array_equal(phase, rng.pixel_phase(12, n))


@pytest.mark.parametrize("count", [16, 32, 6])
def test_stratified_2d_points_form_nets_and_each_sample_is_uniform(count):
    """rng.stratified_2d: with a power-of-two count every pixel's points put one point in each
    elementary interval of a (0, 2)-net (2^a x 2^b cells, a + b = log2 count); any count: the
    points are distinct Sobol points, each sample index alone is uniform in both dimensions, and
    different purposes get different orders (their strata do not line up)."""
    from scipy import stats
    from restir_gi_core import rng
    n = 4000
    pts = np.stack([rng.stratified_2d(7, "light_sample", 0, k, count, n) for k in range(count)], axis=1)
    assert (pts >= 0).all() and (pts < 1).all()
    m = count.bit_length() - 1
    if 1 << m == count:
        for a in range(m + 1):
            cell = np.floor(pts[..., 0] * (1 << a)).astype(int) * (count >> a) + np.floor(pts[..., 1] * (count >> a)).astype(int)
            assert (np.sort(cell, axis=1) == np.arange(count)).all(), a
    else:
        # Distinct points of the net of the next power of two.
        P = 1 << (m + 1)
        cell = np.floor(pts[..., 0] * P).astype(int)
        assert all(len(set(c)) == count for c in cell)
    for k in range(count):
        for d in range(2):
            assert stats.kstest(pts[:, k, d], "uniform").pvalue > 1e-4
    other = np.stack([rng.stratified_2d(7, "bsdf", 0, k, count, n) for k in range(count)], axis=1)
    order_a = np.argsort(pts[..., 0], axis=1)
    order_b = np.argsort(other[..., 0], axis=1)
    assert np.mean(np.all(order_a == order_b, axis=1)) < 0.05
    # Negative control: plain independent uniforms are not a net.
    if count == 16:
        u = rng.uniform(rng.path_keys(7, 0, n * count), "misc", 0, 2).reshape(n, count, 2)
        cell = np.floor(u[..., 0] * 4).astype(int) * 4 + np.floor(u[..., 1] * 4).astype(int)
        assert np.mean([len(set(c)) == count for c in cell]) < 0.01


def test_stratified_samples_lower_the_path_tracers_error_without_bias():
    """16 samples of one render (stratified jitter, light sample and first bounce) against 16
    single-sample renders averaged (the same estimator without stratification): lower error, and
    image means that agree with a reference."""
    from restir_gi_core import RenderSettings, render_frame
    from scenes import cornell_box
    s = dict(width=16, height=16, max_bounces=1)
    sc = cornell_box("area")
    ref = render_frame(sc, RenderSettings(samples=2048, seed=999, **s)).passes["Combined"][..., :3].astype(np.float64)
    strat, plain = [], []
    for k in range(6):
        strat.append(render_frame(sc, RenderSettings(samples=16, seed=10 + k, **s)).passes["Combined"][..., :3])
        plain.append(np.mean([render_frame(sc, RenderSettings(samples=1, seed=1000 + 16 * k + j, **s))
                              .passes["Combined"][..., :3] for j in range(16)], axis=0))
    mse = [np.mean([(np.asarray(a, np.float64) - ref) ** 2 for a in runs]) for runs in (strat, plain)]
    assert mse[0] < 0.85 * mse[1], mse
    m = np.array([np.asarray(a, np.float64).mean() for a in strat]) / ref.mean() - 1
    assert abs(m.mean()) < 4 * m.std(ddof=1) / np.sqrt(len(m)) + 0.005, m


def test_counter_based_uniforms_are_uniform_and_independent():
    """rng.uniform: each dimension uniform, and no dependence between the dimensions of one draw
    (two of them share a 64-bit hash), between purposes, between bounces, or between neighbouring
    pixels (chi-square on 16 x 16 joint histograms)."""
    from scipy import stats
    from restir_gi_core import rng
    n = 65_536
    keys = rng.path_keys(5, 0, n)
    u = rng.uniform(keys, "bsdf", 1, 4)
    assert u.dtype == np.float32 and (u >= 0).all() and (u < 1).all()
    pairs = [(u[:, 0], u[:, 1]), (u[:, 1], u[:, 2]), (u[:, 2], u[:, 3]), (u[:, 0], u[:, 3]),
             (u[:, 0], rng.uniform(keys, "light_sample", 1, 1)[:, 0]),
             (u[:, 0], rng.uniform(keys, "bsdf", 2, 1)[:, 0]),
             (u[:-1, 0], u[1:, 0])]
    level = sidak(ALPHA, 4 + len(pairs))
    for d in range(4):
        assert stats.kstest(u[:, d], "uniform").pvalue > level, d
    for i, (a, b) in enumerate(pairs):
        h, _, _ = np.histogram2d(a, b, bins=16, range=[[0, 1], [0, 1]])
        assert stats.chisquare(h.ravel()).pvalue > level, i
    # The first dimensions do not depend on how many are drawn (a stage may draw fewer).
    np.testing.assert_array_equal(rng.uniform(keys, "bsdf", 1, 2), u[:, :2])
