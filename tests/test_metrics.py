"""Metrics against hand-computed values on tiny synthetic images.

The flip-evaluator 1.7 wheel ships no example images or expected means (only
its Python API and the compiled module), so FLIP is checked by its defining
properties instead of a published number.
"""

import numpy as np
import pytest

from bench.measure import metrics


def const(value, shape=(6, 8)):
    return np.full(shape + (3,), value, np.float32)


def srgb_decode(v):
    return ((v + 0.055) / 1.055) ** 2.4


def test_rel_l1_hand_case():
    ref = np.zeros((1, 2, 3), np.float32)
    ref[0, 0] = 1.0
    ref[0, 1] = 3.0
    app = ref.copy()
    app[0, 0, 0] = 2.0  # one channel off by 1; sum|F| = 12
    assert metrics.rel_l1(ref, app) == pytest.approx(1 / 12)
    np.testing.assert_allclose(metrics.rel_l1(const(1.0), const(1.1)), 0.1, rtol=1e-6)


def test_rel_l2_hand_case():
    ref = const(1.0, (2, 2))  # 12 values, ||F|| = sqrt(12)
    app = ref.copy()
    app[1, 1, 2] = 3.0
    assert metrics.rel_l2(ref, app) == pytest.approx(2 / np.sqrt(12))


def test_relmse_hand_case():
    # (0.2 - 0.1)^2 / (0.1^2 + 0.01) = 0.01 / 0.02
    assert metrics.relmse(const(0.1), const(0.2)) == pytest.approx(0.5)
    assert metrics.relmse(const(0.1), const(0.2), eps=0.03) == pytest.approx(0.25)


def test_relative_errors_of_black_reference():
    assert metrics.rel_l1(const(0.0), const(0.0)) == 0.0
    assert metrics.rel_l1(const(0.0), const(0.5)) == np.inf


def test_psnr_hand_case():
    # Encoded 0.5 against encoded 0: MSE 0.25, PSNR = 10 log10(4).
    ref = const(srgb_decode(0.5))
    assert metrics.psnr(ref, const(0.0), exposure=1.0) == pytest.approx(10 * np.log10(4), abs=1e-4)
    assert metrics.psnr(ref, ref) == np.inf


def test_default_exposure_maps_99th_percentile_to_white():
    ref = np.zeros((10, 10, 3), np.float32)
    ref[:] = np.linspace(0.0, 4.0, 100, dtype=np.float32).reshape(10, 10, 1)
    expected = 1 / np.percentile(ref[..., 0], 99)
    assert metrics.exposure_scale(ref) == pytest.approx(expected)
    # Scaling both images together leaves the exposure-normalized metrics unchanged.
    app = ref * 0.9
    assert metrics.psnr(ref * 5, app * 5) == pytest.approx(metrics.psnr(ref, app), rel=1e-5)


def test_ssim_of_constant_images():
    # For constant images only the luminance term is left: (2ab + C1) / (a^2 + b^2 + C1), C1 = (0.01 * 1)^2.
    a, b = 0.5, 0.25
    got = metrics.ssim(const(srgb_decode(a), (9, 9)), const(srgb_decode(b), (9, 9)), exposure=1.0)
    c1 = 1e-4
    assert got == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), rel=1e-4)


def test_ssim_small_image_and_identity():
    img = np.random.default_rng(0).random((4, 5, 3)).astype(np.float32)
    assert metrics.ssim(img, img) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least 3x3"):
        metrics.ssim(img[:2], img[:2])


def test_de2000_neutral_greys():
    # For neutral colours CIEDE2000 reduces to |dL| / S_L with S_L = 1 at mean L* = 50.
    def grey(L):
        return const(((L + 16) / 116) ** 3, (3, 3))

    assert metrics.de2000(grey(45), grey(55), exposure=1.0) == pytest.approx(10.0, abs=1e-3)
    s_l = 1 + 0.015 * 15**2 / np.sqrt(20 + 15**2)
    assert metrics.de2000(grey(60), grey(70), exposure=1.0) == pytest.approx(10 / s_l, abs=1e-3)
    assert metrics.de2000(grey(60), grey(60)) == pytest.approx(0.0, abs=1e-9)


def test_flip_properties():
    rng = np.random.default_rng(1)
    ref = rng.random((16, 16, 3)).astype(np.float32)
    assert metrics.flip(ref, ref) == pytest.approx(0.0, abs=1e-7)
    small = metrics.flip(ref, ref * 1.05)
    large = metrics.flip(ref, ref * 1.5)
    assert 0 < small < large <= 1


def test_flip_rejects_what_would_make_it_exit():
    with pytest.raises(ValueError, match="black"):
        metrics.flip(const(0.0), const(1.0))
    bad = const(1.0)
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        metrics.flip(const(1.0), bad)


@pytest.mark.parametrize("name", list(metrics.METRICS))
def test_metrics_validate_shapes(name):
    fn = metrics.METRICS[name]
    with pytest.raises(ValueError, match="same shape"):
        fn(const(1.0, (4, 4)), const(1.0, (4, 5)))
    with pytest.raises(ValueError, match=r"\(M, N, 3\)"):
        fn(np.ones((4, 4), np.float32), np.ones((4, 4), np.float32))


def test_compute_metrics_names():
    ref = np.random.default_rng(2).random((8, 8, 3)).astype(np.float32)
    got = metrics.compute_metrics(ref, ref * 1.1, names=["rel_l1", "relmse"])
    assert list(got) == ["rel_l1", "relmse"]
    assert got["rel_l1"] == pytest.approx(0.1, rel=1e-5)
    assert set(metrics.compute_metrics(ref, ref)) == set(metrics.METRICS)
    with pytest.raises(ValueError, match="valid metrics: rel_l1"):
        metrics.compute_metrics(ref, ref, names=["rel_l3"])


def test_noise_floor_of_symmetric_halves():
    rng = np.random.default_rng(3)
    ref = (rng.random((8, 8, 3)) + 0.5).astype(np.float32)
    d = (rng.standard_normal((8, 8, 3)) * 0.05).astype(np.float32)
    halves = np.stack([ref + d, ref - d])
    floor = metrics.noise_floor(ref, halves, names=["rel_l1", "rel_l2"])
    assert floor["rel_l1"] == pytest.approx(np.abs(d).sum() / np.abs(ref).sum(), rel=1e-5)
    assert floor["rel_l2"] == pytest.approx(np.sqrt((d.astype(np.float64) ** 2).sum() / (ref.astype(np.float64) ** 2).sum()), rel=1e-5)
    with pytest.raises(ValueError, match="halves must have shape"):
        metrics.noise_floor(ref, halves[:1])


# Sharma, Wu and Dalal (2005), "The CIEDE2000 color-difference formula: implementation notes,
# supplementary test data", Table 1: the pairs whose colours lie inside the sRGB gamut (D65).
SHARMA_2005 = [
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, -1.0, 2.0), (50.0, 0.0, 0.0), 2.3669),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
    ((50.0, 2.5, 0.0), (61.0, -5.0, 29.0), 22.8977),
    ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
    ((63.0109, -31.0961, -5.8663), (62.8187, -29.7946, -4.0864), 1.2630),
    ((61.2901, 3.7196, -5.3901), (61.4292, 2.2480, -4.9620), 1.8731),
    ((22.7233, 20.0904, -46.6940), (23.0331, 14.9730, -42.5619), 2.0373),
    ((36.4612, 47.8580, 18.3852), (36.2715, 50.5065, 21.2231), 1.4146),
    ((90.8027, -2.0831, 1.4410), (91.1528, -1.6435, 0.0447), 1.4441),
    ((90.9257, -0.5406, -0.9208), (88.6381, -0.8985, -0.7239), 1.5381),
    ((6.7747, -0.2908, -2.4247), (5.8714, -0.0985, -2.2286), 0.6377),
    ((2.0776, 0.0795, -1.1350), (0.9033, -0.0636, -0.5514), 0.9082),
]


@pytest.mark.parametrize("lab1, lab2, expected", SHARMA_2005)
def test_de2000_published_pairs(lab1, lab2, expected):
    import colour

    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]

    def linear_srgb(lab):
        xyz = colour.Lab_to_XYZ(np.array(lab), white)
        return colour.XYZ_to_RGB(xyz, "sRGB", apply_cctf_encoding=False).reshape(1, 1, 3)

    got = metrics.de2000(linear_srgb(lab1), linear_srgb(lab2), exposure=1.0)
    # Four published decimals; the round trip through RGB costs a relative 1e-4 at large differences.
    assert got == pytest.approx(expected, abs=5e-4, rel=1e-4)
