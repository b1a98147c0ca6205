"""Closed-form irradiance from each light type in Cycles' units (Cycles ``scene/light.cpp``).

The estimate is E = mean(Le cos / pdf) over NEE samples at an unoccluded point: it checks the
sampling, the pdf and the unit conversion together against formulas derived independently here.
"""
import numpy as np
import pytest

from restir_gi_core import Light, Scene
from restir_gi_core.bsdf import MaterialTable
from restir_gi_core.lights import LightSet

N = 400_000


def irradiance(light, p, n, seed=0, world=(0, 0, 0)):
    ls = LightSet([light] if light else [], Scene().flatten(), MaterialTable.from_materials([]), world, 10.0)
    pts = np.tile(np.asarray(p, np.float32), (N, 1))
    smp = ls.sample(pts, np.random.default_rng(seed).random((N, 3)).astype(np.float32))
    cos = np.maximum(smp.wi.astype(float) @ np.asarray(n, float), 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where((smp.pdf > 0)[:, None], smp.Le.astype(float) * (cos / np.where(smp.pdf > 0, smp.pdf, 1))[:, None], 0)
    return e.mean(axis=0), e.std(axis=0) / np.sqrt(N)


def at(x, y, z, rot=None):
    m = np.eye(4)
    if rot is not None:
        m[:3, :3] = rot
    m[:3, 3] = (x, y, z)
    return m


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def polygon_irradiance(verts, p, n):
    """Lambert's formula: irradiance from a uniform unit-radiance polygon, over pi (form factor * pi)."""
    r = [np.asarray(v, float) - p for v in verts]
    r = [v / np.linalg.norm(v) for v in r]
    total = 0.0
    for i in range(len(r)):
        a, b = r[i], r[(i + 1) % len(r)]
        c = np.cross(a, b)
        total += np.arccos(np.clip(a @ b, -1, 1)) * (n @ c) / np.linalg.norm(c)
    return abs(total) / 2


def test_point_light_inverse_square_and_cosine():
    P, d, theta = 100.0, 2.0, 0.6
    L = Light("POINT", (P, P, P), at(0, 0, d))
    n = np.array([np.sin(theta), 0, np.cos(theta)])
    e, _ = irradiance(L, (0, 0, 0), n)
    assert e == pytest.approx([P / (4 * np.pi * d * d) * np.cos(theta)] * 3, rel=1e-5)


def test_sphere_light_far_field_equals_point():
    # A sphere of radiance P / (4 pi^2 r^2) gives exactly P / (4 pi d^2) on a facing surface.
    P, d, r = 100.0, 3.0, 0.4
    e, se = irradiance(Light("POINT", (P, 0, 0), at(0, 0, d), radius=r), (0, 0, 0), (0, 0, 1))
    assert abs(e[0] - P / (4 * np.pi * d * d)) < 4 * se[0] + 1e-4


def test_spot_light_cone_and_blend():
    P, d = 80.0, 2.0
    size, blend = np.radians(60), 0.3
    spot = Light("SPOT", (P, P, P), at(0, 0, d), spot_size=size, spot_blend=blend)   # points down (-Z)
    on_axis, _ = irradiance(spot, (0, 0, 0), (0, 0, 1))
    assert on_axis[0] == pytest.approx(P / (4 * np.pi * d * d), rel=1e-5)
    outside, _ = irradiance(spot, (d * np.tan(np.radians(35)), 0, 0), (0, 0, 1))
    assert outside[0] == 0
    # Inside the blend band: Cycles' smoothstep((cos a - cos(size/2)) / ((1 - cos(size/2)) blend)).
    a = np.radians(28)
    x = d * np.tan(a)
    e, _ = irradiance(spot, (x, 0, 0), (0, 0, 1))
    c = np.cos(size / 2)
    t = np.clip((np.cos(a) - c) / ((1 - c) * blend), 0, 1)
    mask = t * t * (3 - 2 * t)
    dist2 = x * x + d * d
    expect = P / (4 * np.pi * dist2) * mask * np.cos(a)
    assert 0 < mask < 1 and e[0] == pytest.approx(expect, rel=1e-5)


@pytest.mark.parametrize("angle", [0.0, np.radians(10)])
def test_sun_irradiance_is_strength(angle):
    E = 3.0
    sun = Light("SUN", (E, E, E), at(5, 5, 5, rot_x(0.5)), angle=angle)
    axis = -rot_x(0.5)[:, 2]
    n = np.array([0, 0, 1.0])
    e, se = irradiance(sun, (0, 0, 0), n)
    # Disk of directions around -axis: irradiance = E (n . -axis) while the disk is above the horizon.
    assert abs(e[0] - E * (n @ -axis)) < 4 * se[0] + 1e-6


def test_area_square_matches_lambert_polygon_formula():
    P, s = 50.0, 0.8
    rot = rot_x(0.3)
    pos = np.array([0.2, -0.1, 1.5])
    light = Light("AREA", (P, P, P), at(*pos, rot), shape="SQUARE", size=s)
    u, v = rot[:, 0] * s / 2, rot[:, 1] * s / 2
    corners = [pos - u - v, pos + u - v, pos + u + v, pos - u + v]
    p, n = np.zeros(3), np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0, 1])
    Lr = P / (np.pi * s * s)    # Cycles: one-sided Lambertian, L = P / (pi A)
    e, se = irradiance(light, p, n)
    assert abs(e[0] - Lr * polygon_irradiance(corners, p, n)) < 4 * se[0]


def test_area_disk_on_axis():
    P, R, d = 30.0, 0.5, 1.2
    light = Light("AREA", (P, P, P), at(0, 0, d), shape="DISK", size=2 * R)
    e, se = irradiance(light, (0, 0, 0), (0, 0, 1))
    # L = P / (pi * pi R^2); disk on axis: E = L pi R^2 / (d^2 + R^2) = P / (pi (d^2 + R^2)).
    assert abs(e[0] - P / (np.pi * (d * d + R * R))) < 4 * se[0]


def test_area_light_is_one_sided():
    light = Light("AREA", (50, 50, 50), at(0, 0, 1.0), size=0.5)   # faces down
    e, _ = irradiance(light, (0, 0, 2.0), (0, 0, -1))                # above it, facing it
    assert e[0] == 0


def test_area_spread_keeps_power_and_narrows():
    wide = Light("AREA", (50, 50, 50), at(0, 0, 1.0), size=0.3)
    narrow = Light("AREA", (50, 50, 50), at(0, 0, 1.0), size=0.3, spread=np.radians(30))
    e_w, _ = irradiance(wide, (0, 0, 0), (0, 0, 1))
    e_n, _ = irradiance(narrow, (0, 0, 0), (0, 0, 1))
    off_n, _ = irradiance(narrow, (1.5, 0, 0), (0, 0, 1))   # 56 degrees off the axis: outside 15
    assert e_n[0] > 2 * e_w[0] and off_n[0] == 0


def test_normalize_off_uses_unit_area():
    P = 10.0
    light = Light("AREA", (P, P, P), at(0, 0, 1.0), shape="DISK", size=1.0, normalize=False)
    e, se = irradiance(light, (0, 0, 0), (0, 0, 1))
    # radiance P / pi regardless of the area (Cycles 5.0, normalize = False).
    assert abs(e[0] - (P / np.pi) * np.pi * 0.25 / (1 + 0.25)) < 4 * se[0]


def test_world_irradiance():
    e, se = irradiance(None, (0, 0, 0), (0, 0, 1), world=(0.5, 0.5, 0.5))
    assert abs(e[0] - 0.5 * np.pi) < 4 * se[0]
