"""Shading normals set by materials (Normal Map, Bump), without Blender: the identities each piece
must satisfy.  The agreement with Cycles is tests/test_surface_detail.py."""
import numpy as np
import pytest

from restir_gi_core import bsdf, layering, nodes as N
from restir_gi_core.closures import Closure
from restir_gi_core.geometry import orthonormal_basis, to_local
from restir_gi_core.shading import ensure_valid_specular_reflection


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def random_cases(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    i = unit(rng.normal(size=(n, 3)) * [1, 1, 0.3] + [0, 0, 0.05])
    i[:, 2] = np.abs(i[:, 2]) + 1e-4
    i = unit(i)
    nn = unit(rng.normal(size=(n, 3)) * [0.8, 0.8, 1] + [0, 0, 0.5])
    nn[:, 2] = np.abs(nn[:, 2])
    return ng.astype(np.float32), i.astype(np.float32), unit(nn).astype(np.float32)


def test_ensure_valid_reflection_lifts_the_reflection_just_to_the_threshold():
    ng, i, n = random_cases()
    out = ensure_valid_specular_reflection(ng, i, n).astype(np.float64)
    r = 2 * (out * i).sum(1)[:, None] * out - i
    iz = (i * ng).sum(1)
    threshold = np.minimum(0.9 * iz, 0.01)
    r_in = 2 * (n * i).sum(1)[:, None] * n - i
    fixed = (r_in * ng).sum(1) < threshold
    assert fixed.sum() > 100 and (~fixed).sum() > 100
    assert np.allclose(np.linalg.norm(out, axis=1), 1, atol=1e-5)
    # Normals that already reflect above the threshold are kept; the others reflect onto it.
    assert np.array_equal(out[~fixed], n[~fixed].astype(np.float64))
    assert np.allclose((r[fixed] * ng[fixed]).sum(1), threshold[fixed], atol=2e-4)
    # The new normal lies between the old one and Ng (the plane they span).
    assert np.allclose((np.cross(n[fixed], ng[fixed]) * out[fixed]).sum(1), 0, atol=1e-5)


def _points(n, normal, steps):
    """Points on the plane z = 0 at random (x, y), with the given normal and steps dPdx, dPdy."""
    rng = np.random.default_rng(1)
    p = np.zeros((n, 3), np.float32)
    p[:, :2] = rng.uniform(-1, 1, (n, 2))
    dx, dy = steps

    def at(pos):
        attrs = {"position": pos, "normal": np.tile(np.float32(normal), (n, 1)), "dPdx": dx, "dPdy": dy}
        return N.Points(n, attrs, [], lambda k: at(pos + (dx if k == 0 else dy)))
    return p, at(p)


@pytest.mark.parametrize("steps", [((1e-3, 0, 0), (0, 1e-3, 0)), ((2e-4, 1e-4, 0), (-5e-5, 3e-4, 0))])
def test_bump_of_a_linear_height_tilts_the_normal_by_its_gradient(steps):
    """h = a.p on a plane: the bumped normal is normalize(n - distance * grad h), for any steps."""
    n = 64
    dx, dy = (np.tile(np.float32(s), (n, 1)) for s in steps)
    p, at = _points(n, (0, 0, 1), (dx, dy))
    a = (0.7, -0.4, 0.0)
    height = N.node("vector_math", N.Attribute("position"), N.const(a), N.const((0.0, 0.0, 0.0)), N.const(1.0),
                    params=(("operation", "DOT_PRODUCT"),), kind="f")
    out = N.evaluate(N.Bump(height, N.const(1.0), N.const(0.3), N.Attribute("normal")), at)
    want = unit(np.array([0, 0, 1]) - 0.3 * np.array(a))
    assert np.allclose(out, want, atol=2e-3)
    inverted = N.evaluate(N.Bump(height, N.const(1.0), N.const(0.3), N.Attribute("normal"), invert=True), at)
    assert np.allclose(inverted, unit(np.array([0, 0, 1]) + 0.3 * np.array(a)), atol=2e-3)
    half = N.evaluate(N.Bump(height, N.const(0.0), N.const(0.3), N.Attribute("normal")), at)
    assert np.allclose(half, [0, 0, 1])          # strength 0: the normal it was given


def test_flat_normal_map_colour_gives_the_interpolated_normal():
    n = 16
    rng = np.random.default_rng(2)
    smooth = unit(rng.normal(size=(n, 3)) + [0, 0, 3]).astype(np.float32)
    tangent = unit(np.cross(smooth, [0, 1, 0])).astype(np.float32)
    attrs = {"normal": smooth, "facing": np.ones(n, np.float32), "smooth_normal": smooth,
             "tangent:": tangent, "tangent_sign:": np.ones(n, np.float32)}
    at = N.Points(n, attrs)
    e = N.node("normal_map", N.const((0.5, 0.5, 1.0)), N.const(1.0), N.Attribute("normal"), N.Attribute("facing"),
               N.Attribute("smooth_normal"), N.Attribute("tangent:"), N.Attribute("tangent_sign:"),
               params=(("space", "TANGENT"),))
    assert np.allclose(N.evaluate(e, at), smooth, atol=1e-5)
    # Red 1: tilted towards the tangent by 45 degrees; flipped on a back face.
    e = N.node("normal_map", N.const((1.0, 0.5, 1.0)), N.const(1.0), N.Attribute("normal"), N.Attribute("facing"),
               N.Attribute("smooth_normal"), N.Attribute("tangent:"), N.Attribute("tangent_sign:"),
               params=(("space", "TANGENT"),))
    assert np.allclose(N.evaluate(e, at), unit(smooth + tangent), atol=1e-5)
    attrs["facing"] = -np.ones(n, np.float32)
    attrs["normal"] = -smooth
    assert np.allclose(N.evaluate(e, N.Points(n, attrs)), -unit(smooth + tangent), atol=1e-5)


def _schlick_lobes(diffuse, f0, roughness, cos_v):
    """Lobes of a diffuse closure plus a Schlick GGX one, per row."""
    n = len(diffuse)
    built = layering.Built(n)
    layering.build(Closure("diffuse"), {"color": diffuse}, 1.0, cos_v, np.zeros(n, bool), built)
    layering.build(Closure("schlick"), {"f0": f0, "roughness": roughness}, 1.0, cos_v, np.zeros(n, bool), built)
    lob = bsdf.Lobes.zeros(n, 1)
    built.into(lob, np.arange(n))
    return lob


def _lobes(n, rng, detail_normals=None, cos_v=None):
    lob = _schlick_lobes(rng.uniform(0, 0.8, (n, 3)), rng.uniform(0, 0.9, (n, 3)), rng.uniform(0.2, 0.9, n),
                         np.ones(n) if cos_v is None else cos_v)
    if detail_normals is not None:
        lob.detail = np.ones(n, bool)
        lob.n_base, lob.n_spec = detail_normals
    return lob


def test_untilted_detail_lobes_evaluate_like_plain_ones():
    """A mapped normal equal to the interpolated one changes nothing but the diffuse lobe's test of
    wo (Cycles does not test it): on directions above the surface, the same values."""
    rng = np.random.default_rng(3)
    n = 3000
    z = np.tile(np.float32([0, 0, 1]), (n, 1))
    wo = unit(rng.normal(size=(n, 3)) + [0, 0, 1.2]).astype(np.float32)
    wi = unit(rng.normal(size=(n, 3)) + [0, 0, 0.3]).astype(np.float32)
    plain, mapped = _lobes(n, np.random.default_rng(4)), _lobes(n, np.random.default_rng(4), (z, z))
    f0, p0 = bsdf.evaluate(plain, wo, wi)
    f1, p1 = bsdf.evaluate(mapped, wo, wi)
    up = wo[:, 2] > 0
    assert np.allclose(f0[up], f1[up], rtol=1e-5, atol=1e-7) and np.allclose(p0[up], p1[up], rtol=1e-5, atol=1e-7)


def test_tilted_ggx_lobe_samples_match_its_pdf():
    """Directions sampled from a lobe with a tilted GGX normal have the density evaluate() reports
    (the mean of value / pdf over samples equals the integral of the value by quadrature; value:
    Cycles' eval, f times |cos| to each lobe's own normal)."""
    rng = np.random.default_rng(5)
    n = 400000
    tilt = unit(np.array([0.5, 0.2, 1.0])).astype(np.float32)
    wo = np.tile(unit(np.array([-0.3, 0.1, 1.0])).astype(np.float32), (n, 1))
    lob = _schlick_lobes(np.full((n, 3), 0.3), np.full((n, 3), 0.8), np.full(n, 0.5), np.full(n, float(tilt @ wo[0])))
    lob.detail = np.ones(n, bool)
    lob.n_base, lob.n_spec = np.tile(np.float32([0, 0, 1]), (n, 1)), np.tile(tilt, (n, 1))
    wi, f, pdf, _delta, _transmit, _diffuse = bsdf.sample(lob, wo, rng.uniform(size=(n, 3)).astype(np.float32))
    ok = pdf > 0
    est = np.where(ok[:, None], f / np.where(ok, pdf, 1)[:, None], 0).mean(axis=0)    # f: BSDF times |cos|
    # Quadrature of f cos over the sphere (uniform directions).
    m = 2000000
    d = unit(rng.normal(size=(m, 3))).astype(np.float32)
    fq, _ = bsdf.evaluate(lob.take(np.zeros(m, np.int64)), np.repeat(wo[:1], m, axis=0), d)
    quad = fq.mean(axis=0) * 4 * np.pi
    assert np.allclose(est, quad, rtol=0.02), (est, quad)
