"""Luminance/chroma EXRs in colour: the conversion's known answers, and Rec709_YC.exr against its RGB original."""

from pathlib import Path

import numpy as np
import pytest
from test_exr import write_raw

from oracle.io.exr import read_reference
from oracle.io.yca import luminance_weights, upsample_chroma, yca_to_rgb

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openexr-images"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="third-party test data (../shared/data) is not present")


def rel_l1(a, b):
    return float(np.abs(a - b).sum() / np.abs(b).sum())


def test_rec709_weights_are_the_luma_coefficients():
    np.testing.assert_allclose(luminance_weights(), [0.2126, 0.7152, 0.0722], atol=2e-4)
    # Other primaries give other weights (CIE XYZ as RGB: Y is the G channel).
    np.testing.assert_allclose(luminance_weights((1, 0, 0, 1, 0, 0, 1 / 3, 1 / 3)), [0, 1, 0], atol=1e-12)


def test_upsampling_keeps_stored_samples_and_reproduces_a_ramp():
    rows, cols = 40, 50
    r, c = np.mgrid[0:rows, 0:cols].astype(np.float32)
    ramp = 0.01 * r + 0.02 * c
    full = upsample_chroma(ramp[::2, ::2], (rows, cols))
    np.testing.assert_array_equal(full[::2, ::2], ramp[::2, ::2])
    # The filter's taps sum to 1 and are symmetric: linear chroma comes back exactly away from the edges.
    np.testing.assert_allclose(full[14:-14, 14:-14], ramp[14:-14, 14:-14], atol=1e-4)
    # An odd origin moves the stored samples to odd absolute positions, i.e. even local ones shifted by one.
    shifted = upsample_chroma(ramp[1::2, 1::2], (rows, cols), origin=(1, 1))
    np.testing.assert_array_equal(shifted[1::2, 1::2], ramp[1::2, 1::2])
    with pytest.raises(ValueError, match=r"sub must have shape \(20, 25\)"):
        upsample_chroma(ramp, (rows, cols))


def test_constant_colour_and_grey_come_back_exactly():
    rgb = np.array([0.8, 0.3, 0.1], np.float32)
    yw = luminance_weights()
    y = np.full((10, 12), rgb @ yw, np.float32)
    ry = np.full((5, 6), (rgb[0] - y[0, 0]) / y[0, 0], np.float32)
    by = np.full((5, 6), (rgb[2] - y[0, 0]) / y[0, 0], np.float32)
    out = yca_to_rgb(y, ry, by)
    assert out.dtype == np.float32 and out.shape == (10, 12, 3)
    np.testing.assert_allclose(out, np.broadcast_to(rgb, out.shape), rtol=1e-4)
    grey = yca_to_rgb(y, ry * 0, by * 0)
    np.testing.assert_array_equal(grey, np.repeat(y[..., None], 3, axis=-1))


def test_full_resolution_chroma_file_reads_in_colour(tmp_path):
    rgb = np.array([0.2, 0.5, 0.9], np.float32)
    yv = float(rgb @ luminance_weights())
    ones = np.ones((8, 10), np.float32)
    path = write_raw(tmp_path / "yc.exr", {"Y": ones * yv, "RY": ones * (rgb[0] - yv) / yv,
                                           "BY": ones * (rgb[2] - yv) / yv})
    np.testing.assert_allclose(read_reference(path).radiance, np.broadcast_to(rgb, (8, 10, 3)), rtol=1e-4)


@needs_data
def test_rec709_yc_matches_its_rgb_original():
    yc = read_reference(DATA / "Chromaticities" / "Rec709_YC.exr").radiance
    rgb = read_reference(DATA / "Chromaticities" / "Rec709.exr").radiance
    assert yc.shape == rgb.shape == (406, 610, 3) and yc.dtype == np.float32
    # What 2x2 chroma subsampling of a picture with sharp colour edges costs (measured 0.024); reading
    # the luminance as grey would be 0.48 and nearest-neighbour chroma 0.035.
    assert rel_l1(yc, rgb) < 0.027
    grey = np.repeat(rgb @ luminance_weights().astype(np.float32), 3).reshape(rgb.shape)
    assert rel_l1(grey, rgb) > 10 * rel_l1(yc, rgb)
    # Luminance is stored at full resolution, so it is kept to half precision.
    np.testing.assert_allclose(yc @ luminance_weights(), rgb @ luminance_weights(), atol=0.02)


@needs_data
@pytest.mark.parametrize("name", ["Flowers", "MtTamNorth", "StarField"])
def test_luminance_chroma_photographs_load_in_colour(name):
    ref = read_reference(DATA / "LuminanceChroma" / f"{name}.exr")
    rad = ref.radiance
    assert np.isfinite(rad).all() and rad.dtype == np.float32
    assert np.abs(rad[..., 0] - rad[..., 2]).mean() > 0.01 * np.abs(rad).mean()
