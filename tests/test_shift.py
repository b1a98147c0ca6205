"""The reconnection shift (restir_gi_core/shift.py): the Jacobian the resampling passes use -- float32
terms from ``reconnection`` and their ratio -- and reuse from neighbours only is unbiased with it."""
import numpy as np
import pytest

from restir_gi_core import Material
from restir_gi_core import geometry as g
from restir_gi_core import sampling as s
from restir_gi_core.bsdf import Lobes, MaterialTable
from restir_gi_core.gbuffer import Receivers
from restir_gi_core.shift import jacobian_from_terms, reconnection

rng = np.random.default_rng(0)
MT = MaterialTable.from_materials([Material()])


def unit(v):
    with np.errstate(invalid="ignore"):      # zero rows (masked by the callers) become NaN
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def term(xs, ns, xv):
    """cos phi / d^2 at x_s towards receivers xv, as the resampling passes get it (shift.reconnection)."""
    n = len(xv)
    xv32 = np.asarray(xv, np.float32)
    ng = g.safe_normalize(np.asarray(xs, np.float64) - xv).astype(np.float32)   # receivers facing x_s
    recv = Receivers(xv32, np.zeros(n, np.float32), ng, ng, None, None, np.ones((n, 1), np.float32),
                     np.zeros(n, np.int32), np.ones(n, bool), Lobes.of_materials(MT, np.zeros(n, np.int32), False))
    return reconnection(recv, xs, np.ones((n, 3)), False, ns=np.asarray(ns, np.float32), want_fcos=False)[2]


def jacobian(xs, ns, xv_src, xv_dst):
    """|J| of the shift of samples x_s (oriented normals ns) from receivers xv_src to xv_dst."""
    return jacobian_from_terms(term(xs, ns, xv_dst), term(xs, ns, xv_src))


def random_config(n=1000):
    xs = rng.normal(size=(n, 3))
    ns = unit(rng.normal(size=(n, 3)))
    a = xs + unit(rng.normal(size=(n, 3))) * rng.uniform(0.5, 3, (n, 1))
    b = xs + unit(rng.normal(size=(n, 3))) * rng.uniform(0.5, 3, (n, 1))
    ns = np.where((np.sum((a - xs) * ns, axis=1) < 0)[:, None], -ns, ns)   # oriented towards a
    return xs.astype(np.float32), ns, a, b


def test_identity_and_inverse():
    xs, ns, a, b = random_config()
    assert np.all(jacobian(xs, ns, a, a) == 1.0)
    jab = jacobian(xs, ns, a, b)
    jba = jacobian(xs, ns, b, a)
    front_b = np.sum((b - xs) * ns, axis=1) > 0
    assert np.all(jab[~front_b] == 0) and np.all(jba[~front_b] == 0)      # b behind x_s: no shift
    ok = front_b
    assert ok.mean() > 0.3 and np.allclose(jab[ok] * jba[ok], 1.0, rtol=1e-12)


def test_matches_finite_difference_solid_angle_ratio():
    """J = (solid angle of a tiny patch around x_s seen from dst) / (seen from src)."""
    xs = np.array([[0.2, -0.1, 0.0]])
    ns = np.array([[0.0, 0.0, 1.0]])
    src = np.array([[1.0, 0.5, 2.0]])
    dst = np.array([[-1.5, 0.3, 0.8]])
    h = 1e-3
    tri = xs[0] + np.array([[0, 0, 0], [h, 0, 0], [0, h, 0]])

    def solid_angle(p):
        a, b, c = (tri - p)
        la, lb, lc = np.linalg.norm(a), np.linalg.norm(b), np.linalg.norm(c)
        num = abs(np.dot(a, np.cross(b, c)))
        den = la * lb * lc + np.dot(a, b) * lc + np.dot(a, c) * lb + np.dot(b, c) * la
        return 2 * np.arctan2(num, den)   # Van Oosterom & Strackee
    expect = solid_angle(dst[0]) / solid_angle(src[0])
    assert jacobian(xs, ns, src, dst)[0] == pytest.approx(expect, rel=1e-3)


def test_grazing_and_degenerate_give_zero_not_nan():
    xs = np.zeros((4, 3), np.float32)
    ns = np.tile([0, 0, 1.0], (4, 1))
    src = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 0], [0, 0, 1.0]])       # 3rd: receiver on the sample
    dst = np.array([[1.0, 0, 0], [0, 0, 1e-30], [0, 0, 1.0], [0, 0, -1.0]])   # grazing, ~coincident, fine, behind
    J = jacobian(xs, ns, src, dst)
    assert np.all(np.isfinite(J)) and J[0] == 0 and J[2] == 0 and J[3] == 0


def _neighbour_only_estimate(jacobian_mode, n=400_000, seed=1):
    """Irradiance/pi at receiver A (origin, normal +z) from a unit-radiance square at z = 1, estimated
    only from samples generated at receiver B (tilted, elsewhere) and shifted to A."""
    r = np.random.default_rng(seed)
    A, nA = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    B = np.array([0.6, -0.3, 0.2])
    nB = unit(np.array([0.3, 0.1, 1.0]))
    t = unit(np.cross(nB, [1.0, 0, 0]))
    b = np.cross(nB, t)
    local = s.cosine_hemisphere(r.random(n), r.random(n))
    d = local[:, :1] * t + local[:, 1:2] * b + local[:, 2:3] * nB
    pdf = local[:, 2] / np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = (1.0 - B[2]) / d[:, 2]
    xs = B + tt[:, None] * d
    on = (d[:, 2] > 0) & (np.abs(xs[:, 0]) <= 0.5) & (np.abs(xs[:, 1]) <= 0.5)
    xs = np.where(on[:, None], xs, 0.0).astype(np.float32)
    ns = np.tile([0, 0, -1.0], (n, 1))
    W_B = np.where(on, 1 / np.where(pdf > 0, pdf, 1), 0)
    J = jacobian(xs, ns, np.tile(B, (n, 1)), np.tile(A, (n, 1)))
    J = {"right": J, "none": np.ones(n), "inverted": np.where(J > 0, 1 / np.where(J > 0, J, 1), 0)}[jacobian_mode]
    wA = unit(xs.astype(np.float64) - A)
    cosA = np.maximum(wA @ nA, 0)
    est = np.where(on, (1 / np.pi) * cosA * 1.0 * W_B * J, 0)
    return est.mean(), est.std() / np.sqrt(n)


def test_reuse_from_neighbours_only_is_unbiased_and_needs_the_jacobian():
    # Analytic value: Lambert's polygon formula for the square seen from A, over pi.
    corners = np.array([[-0.5, -0.5, 1], [0.5, -0.5, 1], [0.5, 0.5, 1], [-0.5, 0.5, 1]])
    r = unit(corners)
    total = 0.0
    for i in range(4):
        a, b = r[i], r[(i + 1) % 4]
        c = np.cross(a, b)
        total += np.arccos(np.clip(a @ b, -1, 1)) * c[2] / np.linalg.norm(c)
    expect = abs(total) / 2 / np.pi
    m, se = _neighbour_only_estimate("right")
    assert abs(m - expect) < 4 * se
    for wrong in ("none", "inverted"):
        mw, sew = _neighbour_only_estimate(wrong)
        assert abs(mw - expect) > 10 * max(se, sew), wrong


def test_target_is_the_norm_of_the_rgb_contribution():
    """p_hat = |f cos L_o| (shift.py): light a receiver absorbs has no target (green light on a red
    wall), light of one colour counts by its size whatever its colour (blue light on a white wall
    as much as green), and every value is the norm of albedo/pi cos L_o computed here."""
    mt = MaterialTable.from_materials([Material(diffuse=(0.8, 0.0, 0.0)), Material(diffuse=(0.5, 0.5, 0.5))])
    n = 6
    mat = np.array([0, 0, 1, 1, 1, 1], np.int32)
    nrm = np.tile(np.float32([0, 0, 1]), (n, 1))
    recv = Receivers(np.zeros((n, 3), np.float32), np.zeros(n, np.float32), nrm, nrm, None, None,
                     np.ones((n, 1), np.float32), mat, np.ones(n, bool), Lobes.of_materials(mt, mat, False))
    xs = np.float32([[0, 0, 2], [0, 0, 2], [0, 0, 2], [0, 0, 2], [1, 0, 1], [0, 3, 4]])
    Lo = np.array([[0, 1, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 1, 0.5], [0.3, 0.2, 0.1]])
    p, fcos, _ = reconnection(recv, xs, Lo, False, ns=-xs / np.linalg.norm(xs, axis=1, keepdims=True))
    albedo = np.array([[0.8, 0, 0], [0.5, 0.5, 0.5]])[mat]
    cos = xs[:, 2] / np.linalg.norm(xs, axis=1)
    expected = np.linalg.norm(albedo / np.pi * cos[:, None] * Lo, axis=1)
    assert p[0] == 0 and p[1] > 0
    assert p[2] == pytest.approx(p[3], rel=1e-6)
    np.testing.assert_allclose(p, expected, rtol=1e-5)
    np.testing.assert_allclose(fcos, albedo / np.pi * cos[:, None], rtol=1e-5)
