"""Colour-blob detection: classification by hue, sub-pixel centroids, bad inputs."""

import numpy as np
import pytest

from vsgym.envs.detect import PALETTE, PALETTE_RGBA, Detection, detect_blobs, palette_hues


def _canvas(h=120, w=160, grey=180):
    return np.full((h, w, 3), grey, dtype=np.uint8)


def _disc(img, u, v, r, colour):
    """Paint the pixels whose centres lie within r of (u, v)."""
    i, j = np.mgrid[: img.shape[0], : img.shape[1]]
    inside = (j + 0.5 - u) ** 2 + (i + 0.5 - v) ** 2 <= r * r
    img[inside] = colour
    return inside


def test_palette_has_eight_distinct_saturated_hues():
    assert PALETTE.shape == (8, 3) and PALETTE.dtype == np.uint8
    hues = np.degrees(palette_hues(PALETTE))
    np.testing.assert_allclose(hues, np.arange(0, 360, 45), atol=0.5)
    np.testing.assert_allclose(PALETTE_RGBA[:, :3] * 255, PALETTE, atol=1e-9)
    np.testing.assert_array_equal(PALETTE_RGBA[:, 3], 1.0)
    assert not PALETTE.flags.writeable and not PALETTE_RGBA.flags.writeable


def test_shaded_discs_are_found_and_board_ignored():
    img = _canvas()
    img[:, :80] = 255  # white background beside a grey board
    img[:10] = 20  # dark strip
    centres = np.array([[15 + 18 * k + 0.3 * k, 20 + 10 * (k % 2) + 0.37 * k] for k in range(8)])
    shade = np.linspace(0.35, 1.0, 8)
    areas = []
    for k, (u, v) in enumerate(centres):
        # diffuse shading scales the colour; a little specular white is added on top
        colour = np.clip(PALETTE[k] * shade[k] + 25 * (k % 3), 0, 255).astype(np.uint8)
        areas.append(_disc(img, u, v, 4.0, colour).sum())
    det = detect_blobs(img)
    assert isinstance(det, Detection)
    assert det.found.all()
    np.testing.assert_array_equal(det.pixels, areas)
    np.testing.assert_allclose(det.uv, centres, atol=0.15)


def test_subpixel_centroid_of_a_large_disc():
    img = _canvas(200, 200)
    _disc(img, 101.37, 88.81, 20.0, PALETTE[3])
    det = detect_blobs(img)
    np.testing.assert_allclose(det.uv[3], [101.37, 88.81], atol=0.05)
    assert det.found.sum() == 1


def test_pixel_centre_convention():
    img = _canvas()
    img[7, 11] = PALETTE[5]
    det = detect_blobs(img, min_pixels=1)
    np.testing.assert_array_equal(det.uv[5], [11.5, 7.5])
    assert detect_blobs(img).found[5] == np.False_  # default needs 3 pixels


def test_missing_colours_are_nan_and_rgba_is_accepted():
    img = np.zeros((50, 60, 4), dtype=np.uint8)
    img[..., 3] = 255
    img[10:14, 20:24, :3] = PALETTE[0]
    det = detect_blobs(img)
    assert det.found.tolist() == [True] + [False] * 7
    np.testing.assert_array_equal(det.uv[0], [22.0, 12.0])
    assert np.isnan(det.uv[1:]).all()
    np.testing.assert_array_equal(det.pixels, [16] + [0] * 7)


def test_custom_palette_and_hue_tolerance():
    palette = np.array([[255, 0, 0], [0, 0, 255]], dtype=np.uint8)
    img = _canvas()
    img[5:10, 5:10] = [255, 0, 0]
    img[20:25, 20:25] = [255, 120, 0]  # orange: 28 deg from red
    img[40:45, 40:45] = [0, 0, 200]
    wide = detect_blobs(img, palette)
    assert wide.pixels.tolist() == [50, 25]
    tight = detect_blobs(img, palette, hue_tolerance=np.radians(10))
    assert tight.pixels.tolist() == [25, 25]
    np.testing.assert_allclose(tight.uv, [[7.5, 7.5], [42.5, 42.5]])


def test_pale_colours_are_ignored():
    img = _canvas()
    img[0:10, 0:10] = [200, 170, 170]  # pinkish grey: saturation 0.15
    img[20:30, 20:30] = [30, 10, 10]  # dark red: chroma 20
    assert not detect_blobs(img).found.any()
    assert detect_blobs(img, min_chroma=10).found[0]


def test_bad_inputs_raise():
    img = _canvas()
    with pytest.raises(TypeError, match="uint8"):
        detect_blobs(img.astype(float))
    with pytest.raises(ValueError, match="shape"):
        detect_blobs(img[..., 0])
    with pytest.raises(ValueError, match="palette"):
        detect_blobs(img, PALETTE[:, :2])
    with pytest.raises(TypeError, match="palette"):
        detect_blobs(img, PALETTE.astype(float))
    with pytest.raises(ValueError, match=r"colour\(s\) \[1\]"):
        detect_blobs(img, np.array([[255, 0, 0], [128, 128, 128]], dtype=np.uint8))
    with pytest.raises(ValueError, match="min_pixels"):
        detect_blobs(img, min_pixels=0)
    with pytest.raises(ValueError, match="min_saturation"):
        detect_blobs(img, min_saturation=1.5)
    with pytest.raises(ValueError, match="hue_tolerance"):
        detect_blobs(img, hue_tolerance=float("nan"))
