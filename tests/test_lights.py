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


# -- rectangles sampled by solid angle (spherical rectangles) -----------------------------------
def rectangle_solid_angle(corners, p):
    """Van Oosterom and Strackee's solid angle of the triangles (p; corners 0, i, i+1)."""
    r = [np.asarray(c, float) - p for c in corners]
    total = 0.0
    for i in (1, 2):
        a, b, c = r[0], r[i], r[i + 1]
        la, lb, lc = (np.linalg.norm(x) for x in (a, b, c))
        num = abs(a @ np.cross(b, c))
        den = la * lb * lc + (a @ b) * lc + (a @ c) * lb + (b @ c) * la
        total += 2 * np.arctan2(num, den)
    return total


RECT_VIEWS = [((0.2, -0.1, 0.0), 1.5, 0.8, 0.5), ((3.0, 0.5, 0.1), 0.4, 2.0, 0.3),    # oblique
              ((0.0, 0.0, 0.999), 1.0, 1.0, 1.0), ((0.0, 0.0, -40.0), 1e-3, 1e-3, 2e-3)]   # very close, tiny and far


@pytest.mark.parametrize("p,height,len_u,len_v", RECT_VIEWS)
def test_spherical_rectangle_pdf_is_one_over_the_solid_angle(p, height, len_u, len_v):
    from restir_gi_core.lights import spherical_rectangle
    rot = rot_x(0.3)
    centre = np.array([0.0, 0.0, height])
    ax_u, ax_v = rot[:, 0], rot[:, 1]
    corners = [centre + su * 0.5 * len_u * ax_u + sv * 0.5 * len_v * ax_v for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    p = np.asarray(p, float)
    omega = rectangle_solid_angle(corners, p)
    u = np.random.default_rng(7).random((20_000, 2))
    q, pdf = spherical_rectangle(np.tile(p, (len(u), 1)), centre, ax_u, len_u, ax_v, len_v, u[:, 0], u[:, 1])
    assert np.allclose(pdf, 1 / omega, rtol=2e-3), (pdf[:3], 1 / omega)
    # Every sample lies on the rectangle.
    local = q - centre
    assert np.all(np.abs(local @ np.cross(ax_u, ax_v)) < 1e-9 * max(1.0, np.abs(p).max()))
    assert np.all(np.abs(local @ ax_u) <= 0.5 * len_u * (1 + 1e-9)) and np.all(np.abs(local @ ax_v) <= 0.5 * len_v * (1 + 1e-9))


def test_spherical_rectangle_samples_uniformly_in_solid_angle():
    """Chi-square of where the samples land on the rectangle, in an 8 x 8 grid of cells: each cell
    expects its own solid angle's share (exact, from the cell's corners)."""
    from scipy import stats
    from restir_gi_core.lights import spherical_rectangle
    centre, ax_u, ax_v, lu, lv = np.array([0.3, 0.0, 0.6]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 1.6, 0.9
    p = np.zeros(3)
    u = np.random.default_rng(8).random((200_000, 2))
    k = 8
    edges_u, edges_v = np.linspace(-lu / 2, lu / 2, k + 1), np.linspace(-lv / 2, lv / 2, k + 1)
    omega = np.array([[rectangle_solid_angle([centre + a * ax_u + b * ax_v for a, b in
                                              ((edges_u[i], edges_v[j]), (edges_u[i + 1], edges_v[j]),
                                               (edges_u[i + 1], edges_v[j + 1]), (edges_u[i], edges_v[j + 1]))], p)
                       for j in range(k)] for i in range(k)])
    expected = len(u) * omega.ravel() / omega.sum()

    def observed(q):
        h, _, _ = np.histogram2d((q - centre) @ ax_u, (q - centre) @ ax_v, bins=[edges_u, edges_v])
        return h.ravel()
    q, _ = spherical_rectangle(np.tile(p, (len(u), 1)), centre, ax_u, lu, ax_v, lv, u[:, 0], u[:, 1])
    assert stats.chisquare(observed(q), expected).pvalue > 1e-3
    # Negative control: uniform area sampling of the same rectangle is not uniform in solid angle.
    qa = centre + (u[:, :1] - 0.5) * lu * ax_u + (u[:, 1:] - 0.5) * lv * ax_v
    assert stats.chisquare(observed(qa), expected).pvalue < 1e-6


def test_rectangles_are_sampled_by_solid_angle_and_disks_by_area():
    ls = LightSet([Light("AREA", (5, 5, 5), at(0, 0, 1), shape="RECTANGLE", size=1.0, size_y=0.5),
                   Light("AREA", (5, 5, 5), at(0, 0, 1), shape="DISK", size=1.0),
                   Light("AREA", (5, 5, 5), at(0, 0, 1), shape="SQUARE", size=1.0, spread=0.5)],
                  Scene().flatten(), MaterialTable.from_materials([]), (0, 0, 0), 10.0)
    assert [L.solid_angle_sampled for L in ls.analytic] == [True, False, False]


# -- emissive triangles by solid angle -------------------------------------------------------------
def _triangle_emitter(verts, emission=(3.0, 3.0, 3.0)):
    from restir_gi_core.scene import Instance, Material, Mesh
    mesh = Mesh(np.array(verts, np.float32), np.array([[0, 1, 2]], np.int32))
    mats = [Material("glow", diffuse=(0, 0, 0), emission=emission)]
    sc = Scene(meshes={"tri": mesh}, instances=[Instance("tri", np.eye(4), [0])], materials=mats)
    geom = sc.flatten()
    return LightSet([], geom, MaterialTable.from_materials(mats), (0, 0, 0), 10.0), geom


BIG_TRIANGLE = [[-1.0, -0.8, 0.3], [1.2, -0.6, 0.3], [0.1, 1.3, 0.3]]


@pytest.mark.parametrize("p, n", [((0.1, 0.0, 0.0), (0.0, 0.0, 1.0)),       # under it, close: by solid angle
                                  ((0.3, 0.2, 0.0), (0.25, 0.0, 0.97)),    # tilted, the triangle above its horizon
                                  ((3.0, 2.0, 0.0), (0.0, 0.0, 1.0))])      # farther than its longest edge: by area
def test_emissive_triangle_matches_lambert_polygon_formula(p, n):
    ls, geom = _triangle_emitter(BIG_TRIANGLE)
    p, n = np.asarray(p, float), np.asarray(n, float) / np.linalg.norm(n)
    pts = np.tile(p.astype(np.float32), (N, 1))
    smp = ls.sample(pts, np.random.default_rng(4).random((N, 3)).astype(np.float32))
    cos = np.maximum(smp.wi.astype(float) @ n, 0)
    e = smp.Le[:, 0].astype(float) * cos / np.where(smp.pdf > 0, smp.pdf, 1) * (smp.pdf > 0)
    mean, se = e.mean(), e.std() / np.sqrt(N)
    exact = 3.0 * polygon_irradiance(BIG_TRIANGLE, p, n)     # emitted radiance 3 (Cycles' emission strength 1 = 1 W/m^2/sr)
    assert abs(mean - exact) < 4 * se + 1e-4 * exact, (mean, exact, se)
    assert abs(mean / 1.02 - exact) > 4 * se


def test_close_triangles_are_sampled_by_solid_angle_with_less_noise():
    """Under a large emissive triangle, solid-angle samples (Arvo) land uniformly in solid angle,
    their pdf is 1 / solid angle, emitter_pdf gives the same pdf for the points they reach, and the
    irradiance estimate has far less variance than area sampling's (0.031x, measured)."""
    from scipy import stats
    from restir_gi_core import sampling as s
    ls, geom = _triangle_emitter(BIG_TRIANGLE)
    p = np.array([0.05, 0.1, 0.02], np.float32)
    pts = np.tile(p, (N, 1))
    smp = ls.sample(pts, np.random.default_rng(9).random((N, 3)).astype(np.float32))
    v = np.array(BIG_TRIANGLE)
    omega = s.spherical_triangle_solid_angle(*(s.unit_rows((v[k] - p)[None, :]) for k in range(3)))[0]
    assert np.allclose(smp.pdf, 1 / omega, rtol=1e-4)
    ng = np.tile(geom.ng[0], (N, 1))
    back = ls.emitter_pdf(np.zeros(N, np.int64), pts, smp.point, ng)
    assert np.allclose(back, smp.pdf, rtol=1e-4)
    # Uniform in solid angle: the azimuth around the normal's axis splits the solid angle into
    # 8 sectors; each expects its own solid angle (from the sub-triangles of a fan around the foot).
    foot = np.array([p[0], p[1], 0.3])
    ang = np.arctan2(smp.point[:, 1] - foot[1], smp.point[:, 0] - foot[0])
    edges = np.linspace(-np.pi, np.pi, 9)
    hist, _ = np.histogram(ang, edges)
    # Expected shares by Monte Carlo over the triangle's area weighted by the solid-angle density.
    rng = np.random.default_rng(1)
    b1, b2 = s.uniform_triangle(rng.random(2_000_000), rng.random(2_000_000))
    q = (1 - b1 - b2)[:, None] * v[0] + b1[:, None] * v[1] + b2[:, None] * v[2]
    d = q - p
    dens = np.abs(d[:, 2]) / np.linalg.norm(d, axis=1) ** 3        # d omega / dA = cos / d^2
    share, _ = np.histogram(np.arctan2(q[:, 1] - foot[1], q[:, 0] - foot[0]), edges, weights=dens)
    assert stats.chisquare(hist, N * share / share.sum()).pvalue > 1e-3
    area_hist, _ = np.histogram(np.arctan2(q[:N, 1] - foot[1], q[:N, 0] - foot[0]), edges)
    assert stats.chisquare(area_hist, N * share / share.sum()).pvalue < 1e-6    # negative control
    # Less variance than area sampling of the same triangle.
    nrm = np.array([0.0, 0.0, 1.0])
    e_sa = smp.Le[:, 0].astype(float) * np.maximum(smp.wi.astype(float) @ nrm, 0) / smp.pdf
    dq = q[:N] - p
    dl = np.linalg.norm(dq, axis=1)
    e_area = 3.0 * np.abs(dq[:, 2]) / dl * (dq[:, 2] / dl) / dl ** 2 * geom.area[0]
    assert e_sa.var() < 0.5 * e_area.var(), (e_sa.var(), e_area.var())


def test_an_emissive_triangle_sends_no_light_to_its_own_points():
    """Points on the emitter itself (its plane: the corners coplanar with the point) are sampled by
    area, where cos_l = 0 gives nothing; the solid-angle formula would give 2 pi there.  Points just
    off the plane keep solid-angle sampling: test_emissive_triangle_matches_lambert_polygon_formula."""
    for verts in (BIG_TRIANGLE, [[-1.0, -0.8, 0.3], [1.2, -0.6, 0.5], [0.1, 1.3, 0.1]]):
        ls, geom = _triangle_emitter(verts)
        v = np.array(verts)
        b = np.random.default_rng(2).dirichlet((1, 1, 1), 2000)
        pts = (b @ v).astype(np.float32)
        smp = ls.sample(pts, np.random.default_rng(3).random((len(pts), 3)).astype(np.float32))
        n = geom.ng[0].astype(float)
        e = smp.Le[:, 0].astype(float) * np.abs(smp.wi.astype(float) @ n) / np.where(smp.pdf > 0, smp.pdf, 1) * (smp.pdf > 0)
        assert e.mean() < 1e-6, e.mean()      # 0.45 and 1.77 without the guard (measured)
