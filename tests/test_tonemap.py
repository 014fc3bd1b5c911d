"""The one tone map (bench/measure/tonemap.py): known answers, and the metrics' bits kept through it."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from bench.measure import metrics
from bench.measure.tonemap import exposure_scale, luminance, srgb8, srgb_encode, tonemap


def test_srgb_encoder_known_answers():
    # IEC 61966-2-1: the linear segment ends at 0.0031308 -> 0.04045, 18% grey is sRGB 118 of 255.
    lin = np.array([0.0, 0.0031308, 0.18, 0.5, 1.0])
    np.testing.assert_allclose(srgb_encode(lin), [0.0, 0.040449936, 0.461356129, 0.735356983, 1.0], atol=1e-9)
    np.testing.assert_array_equal(srgb8(np.full((1, 1, 3), 0.18), exposure=1.0), [[[118, 118, 118]]])


def test_tonemap_clips_and_shows_nonfinite_values():
    img = np.array([[[0.5, 0.0, np.nan], [2.0, -1.0, np.inf], [0.25, 0.25, -np.inf]]], np.float32)
    out = tonemap(img, exposure=2.0)
    assert out.dtype == np.float32 and out.shape == (1, 3, 3)
    half = np.float32(srgb_encode(0.5))
    np.testing.assert_array_equal(out, np.array([[[1, 0, 0], [1, 0, 1], [half, half, 0]]], np.float32))
    with pytest.raises(ValueError, match="exposure must be a positive finite number"):
        tonemap(img, exposure=0)
    with pytest.raises(ValueError, match=r"image must be an \(M, N, 3\) RGB image"):
        srgb8(np.zeros((4, 4)))


def test_exposure_maps_99th_percentile_luminance_to_white():
    ref = np.zeros((10, 10, 3), np.float32)
    ref[:] = np.linspace(0.0, 4.0, 100, dtype=np.float32).reshape(10, 10, 1)
    assert exposure_scale(ref) == pytest.approx(1 / np.percentile(ref[..., 0], 99))
    np.testing.assert_allclose(luminance(np.array([1.0, 0.5, 0.25])), 0.58825)
    # Mostly black: the percentile is 0, so the brightest pixel is white; a black image keeps 1.
    sparse = np.zeros((20, 20, 3))
    sparse[3, 4] = 4.0
    assert exposure_scale(sparse) == 0.25
    assert exposure_scale(np.zeros((2, 2, 3))) == 1.0
    # Non-finite pixels (inspect shows such files) are left out of the percentile.
    with_nan = ref.copy()
    with_nan[0, 0, 0], with_nan[0, 1] = np.nan, np.inf
    assert exposure_scale(with_nan) == pytest.approx(exposure_scale(ref[1:]), rel=0.03)
    assert exposure_scale(np.full((2, 2, 3), np.nan)) == 1.0


def test_srgb8_default_exposure_is_the_images_own():
    img = np.linspace(0, 3, 2 * 5 * 3, dtype=np.float32).reshape(2, 5, 3)
    np.testing.assert_array_equal(srgb8(img), srgb8(img * 10))
    np.testing.assert_array_equal(srgb8(img), srgb8(img, exposure=exposure_scale(img)))


def test_metrics_keep_their_bits():
    # Expected values were written by the metrics before the tone map moved here (float.hex). numpy's SIMD
    # paths differ by CPU (de2000's last bit moves on AVX-512), so a value is kept to 1e-12, not to the bit.
    rng = np.random.default_rng(22)
    ref = rng.gamma(0.6, 1.5, size=(24, 32, 3)).astype(np.float32)
    app = (ref * rng.normal(1.0, 0.15, size=ref.shape)).astype(np.float32)
    k = exposure_scale(ref)
    assert k == pytest.approx(float.fromhex("0x1.f980082c7ff15p-3"), rel=1e-12)
    assert metrics.psnr(ref, app) == pytest.approx(float.fromhex("0x1.e249b5aa5177ep+4"), rel=1e-12)
    assert metrics.ssim(ref, app) == pytest.approx(float.fromhex("0x1.fc49d00000000p-1"), rel=1e-12)
    assert metrics.de2000(ref, app) == pytest.approx(float.fromhex("0x1.be5b1cc8c2a51p+1"), rel=1e-12)
    digest = hashlib.sha256(tonemap(app, exposure=k).tobytes()).hexdigest()
    assert digest == "b503abca843ac448e1e0da2ce5ded3f10a23adb0299647ee67848b7487b13147"
