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
