"""Camera model: the image plane follows Blender's viewplane maths (checked against Blender's own
``Camera.view_frame`` in test_addon.py); here the closed-form cases."""
import numpy as np
import pytest

from restir_gi_core import Camera
from restir_gi_core.camera import generate_rays, view_plane


def test_horizontal_fit_perspective():
    cam = Camera(lens=50, sensor_width=36)
    xmin, xmax, ymin, ymax = view_plane(cam, 1920, 1080)
    assert xmax == pytest.approx(18 / 50) and ymax == pytest.approx(18 / 50 * 1080 / 1920)


def test_auto_fit_portrait_uses_sensor_width_on_the_long_side():
    cam = Camera(lens=50, sensor_width=36, sensor_fit="AUTO")
    xmin, xmax, ymin, ymax = view_plane(cam, 1080, 1920)
    assert ymax == pytest.approx(18 / 50) and xmax == pytest.approx(18 / 50 * 1080 / 1920)


def test_vertical_fit_uses_sensor_height():
    cam = Camera(lens=50, sensor_width=36, sensor_height=24, sensor_fit="VERTICAL")
    _, xmax, _, ymax = view_plane(cam, 1920, 1080)
    assert ymax == pytest.approx(12 / 50) and xmax == pytest.approx(12 / 50 * 1920 / 1080)


def test_shift_is_in_units_of_the_fitted_side():
    cam = Camera(lens=50, sensor_width=36, shift_x=0.1, shift_y=-0.2)
    xmin, xmax, ymin, ymax = view_plane(cam, 200, 100)
    w = 36 / 50
    assert (xmin + xmax) / 2 == pytest.approx(0.1 * w) and (ymin + ymax) / 2 == pytest.approx(-0.2 * w)


def test_ortho_scale():
    cam = Camera(type="ORTHO", ortho_scale=4.0)
    xmin, xmax, ymin, ymax = view_plane(cam, 400, 200)
    assert (xmax - xmin, ymax - ymin) == pytest.approx((4.0, 2.0))
    r = generate_rays(cam, 4, 2, None)
    assert np.allclose(r.dir, [0, 0, -1]) and np.allclose(r.origin[:, 2], -cam.clip_start)


def test_planar_clipping_and_row_order():
    cam = Camera(lens=20, clip_start=0.5, clip_end=10)
    r = generate_rays(cam, 8, 4, None)
    # Origins sit on the plane z = -clip_start, ray ends on z = -clip_end (Cycles' planar clipping).
    assert np.allclose(r.origin[:, 2], -0.5, atol=1e-6)
    assert np.allclose(r.origin[:, 2] + r.dir[:, 2] * r.tmax, -10, atol=1e-4)
    # Row 0 is the top of the image: +Y in camera space.
    assert r.dir[0, 1] > 0 and r.dir[-1, 1] < 0 and r.dir[0, 0] < 0 and r.dir[7, 0] > 0


# -- depth of field ----------------------------------------------------------------------------------
def _lens_uniforms(n, seed=0):
    return np.random.default_rng(seed).uniform(size=(n, 2))


@pytest.mark.parametrize("blades,ratio", [(0, 1.0), (0, 2.0), (5, 1.0), (6, 0.5)])
def test_aperture_points_fill_the_aperture_uniformly(blades, ratio):
    from restir_gi_core.camera import aperture_points
    cam = Camera(aperture_size=0.2, aperture_blades=blades, aperture_rotation=0.3, aperture_ratio=ratio)
    p = aperture_points(cam, _lens_uniforms(200000))
    q = p / 0.2 * [ratio, 1]                        # undo the size and the anamorphic squeeze
    assert np.abs(q.mean(axis=0)).max() < 0.01
    r2 = (q * q).sum(axis=1)
    if blades == 0:
        # Uniform on the unit disk: E[r^2] = 1/2, nothing outside.
        assert r2.max() <= 1 + 1e-9 and abs(r2.mean() - 0.5) < 0.005
    else:
        # Uniform on the regular polygon with unit circumradius, corners at rotation + pi (2k + 1) / n
        # (Cycles' regular_polygon_sample):
        # inside every edge, and E[r^2] = (1 + 2 cos^2(pi/n)) / 6 (the polar moment over the area).
        n = blades
        angles = 0.3 + np.pi * (2 * np.arange(n) + 1) / n
        corners = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        for a, b in zip(corners, np.roll(corners, -1, axis=0)):
            edge, rel = b - a, q - a
            assert (edge[0] * rel[:, 1] - edge[1] * rel[:, 0]).min() > -1e-9
        want = (1 + 2 * np.cos(np.pi / n) ** 2) / 6
        assert abs(r2.mean() - want) < 0.005


@pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
def test_lens_rays_of_a_pixel_meet_on_the_plane_of_focus(kind):
    cam = Camera(type=kind, lens=35, clip_start=0.3, aperture_size=0.05, focus_distance=4.0,
                 matrix=np.array([[1, 0, 0, 0.5], [0, 0, -1, -3], [0, 1, 0, 1], [0, 0, 0, 1]], float))
    w, h, n = 6, 4, 24
    jitter = np.full((w * h, 2), 0.5)
    pin = generate_rays(cam, w, h, jitter)
    forward = -cam.matrix[:3, 2]
    for k in range(n):
        r = generate_rays(cam, w, h, jitter, lens=_lens_uniforms(w * h, k))
        # Distance along each ray to the plane of focus; the point there is the pinhole ray's.
        t_lens = (4.0 - (r.origin - cam.matrix[:3, 3]) @ forward) / (r.dir @ forward)
        t_pin = (4.0 - (pin.origin - cam.matrix[:3, 3]) @ forward) / (pin.dir @ forward)
        p_lens = r.origin + r.dir * t_lens[:, None]
        p_pin = pin.origin + pin.dir * t_pin[:, None]
        assert np.allclose(p_lens, p_pin, atol=1e-4)
        # The Depth pass of the point on the plane is the focus distance; rays start on the near clip.
        assert np.allclose(r.depth(np.arange(w * h), t_lens), 4.0, atol=1e-4)
        if kind == "ORTHO":
            assert np.allclose((r.origin - cam.matrix[:3, 3]) @ forward, 0.3, atol=1e-5)


def test_a_closed_aperture_is_the_pinhole():
    cam = Camera(lens=35)
    jitter = np.random.default_rng(1).uniform(size=(12, 2))
    a = generate_rays(cam, 4, 3, jitter)
    b = generate_rays(cam, 4, 3, jitter, lens=_lens_uniforms(12))
    assert np.array_equal(a.origin, b.origin) and np.array_equal(a.dir, b.dir)


def test_several_samples_of_a_pixel_in_one_call_are_the_ones_of_a_call_each():
    """sample_rays_at with a sample and a stratum per row (rows repeating: the adaptive direct
    light's extra paths of a pixel, restir_gi.render_chains) gives each row the keys and the ray of
    its own call, bit for bit, lens and stratified point set included."""
    from types import SimpleNamespace
    from restir_gi_core.camera import sample_rays_at
    cam = Camera(lens=35, aperture_size=0.05, focus_distance=3.0)
    settings = SimpleNamespace(width=16, height=9, pixel_aspect=1.0)
    rows = np.array([0, 5, 17, 60, 143])
    size, count = 3, 6
    one = [sample_rays_at(cam, settings, 11, 900 + i, (0, 144), rows, count, 3 + i, point_set=size)
           for i in range(size)]
    i = np.repeat(np.arange(size), len(rows))
    keys, rays = sample_rays_at(cam, settings, 11, 900 + i, (0, 144), np.tile(rows, size), count, 3 + i,
                                point_set=size)
    assert np.array_equal(keys, np.concatenate([k for k, _ in one]))
    for f in ("origin", "dir", "tmax", "z_per_t", "z_offset"):
        assert np.array_equal(getattr(rays, f), np.concatenate([getattr(r, f) for _, r in one])), f
    assert len(np.unique(rays.origin, axis=0)) == len(rays.origin)    # every path its own lens point
    from restir_gi_core import rng
    phase = np.random.default_rng(2).uniform(size=len(rows)).astype(np.float32)
    assert np.array_equal(rng.stratum(np.tile(phase, size), 3 + i, count),
                          np.concatenate([rng.stratum(phase, 3 + j, count) for j in range(size)]))
