"""The texture lookup maths without Blender: colour curves, interpolation and wrapping identities
that any correct sampler satisfies (the per-node agreement with Cycles is tests/test_textures.py)."""
import numpy as np
import pytest

from restir_gi_core import textures


def test_srgb_curves_are_inverse_and_hit_known_points():
    x = np.linspace(0, 1, 1001, dtype=np.float32)
    assert np.allclose(textures.linear_to_srgb(textures.srgb_to_linear(x)), x, atol=2e-6)
    # The standard curve: encoded 0.5 is 0.214 linear; the linear toe ends at 0.04045 / 12.92.
    assert textures.srgb_to_linear(np.float32([0.5]))[0] == pytest.approx(0.21404, abs=1e-5)
    assert textures.linear_to_srgb(np.float32([0.0031308]))[0] == pytest.approx(0.04045, abs=1e-5)


@pytest.mark.parametrize("interpolation", textures.INTERPOLATIONS)
@pytest.mark.parametrize("extension", ("REPEAT", "EXTEND", "MIRROR"))
def test_a_constant_image_reads_constant_everywhere(interpolation, extension):
    tex = np.full((5, 7, 4), 0.3, np.float32)
    rng = np.random.default_rng(1)
    u, v = rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500)
    assert np.allclose(textures.interpolate(tex, u, v, interpolation, extension), 0.3, atol=1e-6)


@pytest.mark.parametrize("interpolation", ("Closest", "Linear"))
def test_texel_centres_return_the_texel(interpolation):
    rng = np.random.default_rng(2)
    tex = rng.uniform(0, 1, (4, 6, 4)).astype(np.float32)
    iy, ix = np.mgrid[0:4, 0:6]
    u, v = (ix.ravel() + 0.5) / 6, (iy.ravel() + 0.5) / 4
    assert np.allclose(textures.interpolate(tex, u, v, interpolation, "REPEAT"), tex.reshape(-1, 4), atol=1e-6)


def test_repeat_is_periodic_and_clip_is_black_outside():
    rng = np.random.default_rng(3)
    tex = rng.uniform(0, 1, (4, 4, 4)).astype(np.float32)
    u, v = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
    for interpolation in textures.INTERPOLATIONS:
        a = textures.interpolate(tex, u, v, interpolation, "REPEAT")
        b = textures.interpolate(tex, u + 2, v - 1, interpolation, "REPEAT")
        assert np.allclose(a, b, atol=1e-5)
        assert not textures.interpolate(tex, u + 3, v, interpolation, "CLIP").any()


def test_bytes_read_as_their_value_over_255():
    tex = np.full((2, 2, 4), 51, np.uint8)
    assert np.allclose(textures.interpolate(tex, [0.3], [0.6], "Linear", "EXTEND"), 0.2)


def test_udim_tiles_are_chosen_by_the_integer_part_of_uv():
    tiles = {1001: np.full((2, 2, 4), 0.1, np.float32), 1002: np.full((2, 2, 4), 0.2, np.float32),
             1011: np.full((2, 2, 4), 0.4, np.float32)}
    img = textures.Image("t", tiles[1001], tiles=tiles)
    out = textures.lookup(img, [0.5, 1.5, 0.5, -0.5, 2.5, -1.5], [0.5, 0.5, 1.5, 0.5, 0.5, 0.5],
                          "Linear", "EXTEND", False)
    # int() truncates toward zero (u = -0.5 is still tile 1001); tile 1003 and u < -1 have no tile.
    assert np.allclose(out[:4, 0], [0.1, 0.2, 0.4, 0.1])
    assert np.array_equal(out[4:], np.tile(textures.MISSING, (2, 1)))


def test_alpha_is_unassociated_only_when_asked():
    tex = np.array([[[0.2, 0.1, 0.05, 0.5]]], np.float32)
    img = textures.Image("a", tex)
    assert np.allclose(textures.lookup(img, [0.5], [0.5], "Closest", "EXTEND", True)[0], [0.4, 0.2, 0.1, 0.5])
    assert np.allclose(textures.lookup(img, [0.5], [0.5], "Closest", "EXTEND", False)[0], tex[0, 0])
