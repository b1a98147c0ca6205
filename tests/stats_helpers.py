"""Statistics of the tests: chi-square goodness of fit of direction samplers (the pbrt-v4 and
Mitsuba 3 recipe), unbiasedness t-tests with their power controls, and reservoir sanity."""
from __future__ import annotations

import numpy as np
from scipy import stats

ALPHA = 0.01


def sidak(alpha: float, tests: int) -> float:
    return 1 - (1 - alpha) ** (1 / tests)


def frame(axis):
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    t = np.cross(a, [1, 0, 0] if abs(a[0]) < 0.9 else [0, 1, 0])
    t /= np.linalg.norm(t)
    return t, np.cross(a, t), a


def chi2_directions(dirs, pdf_fn, axis=(0, 0, 1), cos_min=-1.0, n_theta=20, n_phi=40, sub=6):
    """p-value of directions (N, 3) against pdf_fn(dirs) (solid angle) over a (cos theta, phi) grid
    around axis restricted to cos theta >= cos_min.  Cells with expected count < 5 are pooled; samples in
    cells whose expected count is zero fail outright (returns 0)."""
    t, b, a = frame(axis)
    d = np.asarray(dirs, float)
    ct = np.clip(d @ a, -1, 1)
    phi = np.mod(np.arctan2(d @ b, d @ t), 2 * np.pi)
    ce = np.linspace(cos_min, 1, n_theta + 1)
    pe = np.linspace(0, 2 * np.pi, n_phi + 1)
    obs, _, _ = np.histogram2d(ct, phi, bins=[ce, pe])
    # Expected: midpoint rule on a sub-grid; dω = d(cos θ) dφ.
    cs = np.linspace(cos_min, 1, n_theta * sub + 1)
    ps = np.linspace(0, 2 * np.pi, n_phi * sub + 1)
    cm = 0.5 * (cs[1:] + cs[:-1])
    pm = 0.5 * (ps[1:] + ps[:-1])
    C, P = np.meshgrid(cm, pm, indexing="ij")
    st = np.sqrt(np.maximum(0, 1 - C ** 2))
    w = (st * np.cos(P))[..., None] * t + (st * np.sin(P))[..., None] * b + C[..., None] * a
    pdf = np.asarray(pdf_fn(w.reshape(-1, 3)), float).reshape(C.shape)
    cell = pdf * (cs[1] - cs[0]) * (ps[1] - ps[0])
    exp = cell.reshape(n_theta, sub, n_phi, sub).sum(axis=(1, 3)) * len(d)
    obs = obs.ravel()
    exp = exp.ravel()
    # A cell the quadrature sees as empty may still be grazed by the support: allow a sliver of mass.
    if np.any((exp == 0) & (obs > max(10, len(d) * 1e-4))):
        return 0.0
    order = np.argsort(exp)
    o, e = [], []
    acc_o = acc_e = 0.0
    for i in order:
        acc_o += obs[i]
        acc_e += exp[i]
        if acc_e >= 5:
            o.append(acc_o)
            e.append(acc_e)
            acc_o = acc_e = 0.0
    if acc_e > 0 and e:
        o[-1] += acc_o
        e[-1] += acc_e
    o, e = np.array(o), np.array(e)
    e *= o.sum() / e.sum()   # the pdf integral over the grid is ~1; renormalise the quadrature error
    return float(stats.chisquare(o, e).pvalue)


# -- unbiasedness tests with a power control ----------------------------------------------------
POWER_BIAS = 0.02   # every unbiasedness test must be able to see a bias this large


def t_test_p(x) -> float:
    """p-value of the one-sample t-test that the mean of x is 0."""
    return float(stats.ttest_1samp(np.asarray(x, np.float64), 0.0).pvalue)


def assert_unbiased(rel_errors, alpha: float = ALPHA, power_bias: float = POWER_BIAS):
    """One-sample t-test that independent relative errors (estimate / reference - 1, one per seed)
    have mean 0, with its power control: with this spread and count, a mean error of `power_bias`
    would be rejected at the same level (t_crit x standard error < power_bias).  Otherwise a bias
    that large could pass unseen."""
    rel = np.asarray(rel_errors, np.float64)
    n = len(rel)
    se = rel.std(ddof=1) / np.sqrt(n)
    resolution = stats.t.ppf(1 - alpha / 2, n - 1) * se
    assert resolution < power_bias, (f"no power: only a mean error beyond {resolution:.4f} is rejected, not "
                                     f"{power_bias} (sd {rel.std(ddof=1):.4f}, n = {n})")
    assert t_test_p(rel) > alpha, (f"biased: mean relative error {rel.mean():+.4f} (p = {t_test_p(rel):.4f}, "
                                   f"sd {rel.std(ddof=1):.4f}, n = {n})")


def assert_same_mean(a, b, alpha: float = ALPHA, power_bias: float = POWER_BIAS):
    """Welch's two-sample t-test that two sets of independent estimates have the same mean, with its
    power control: a relative difference of `power_bias` would be rejected at the same level."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))     # Welch-Satterthwaite
    resolution = stats.t.ppf(1 - alpha / 2, df) * np.sqrt(va + vb) / abs(b.mean())
    assert resolution < power_bias, (f"no power: only a relative difference beyond {resolution:.4f} is "
                                     f"rejected, not {power_bias} (means {a.mean():.5g} / {b.mean():.5g})")
    p = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert p > alpha, f"means differ: {a.mean():.6g} / {b.mean():.6g} (p = {p:.4f})"


def reservoirs_finite(res) -> bool:
    """Every float field of a Reservoirs (restir_gi_core.reservoir) is finite."""
    return all(np.isfinite(a).all() for a in vars(res).values() if isinstance(a, np.ndarray) and a.dtype.kind == "f")
