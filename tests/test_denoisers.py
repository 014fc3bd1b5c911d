"""Denoisers (``dcm_bench.denoisers``): known answers of ``oidn`` and ``nlmeans``, bad input, conformance.

The ``oidn`` tests run the real OIDN 2.5 (``mitsuba-oidn``, CPU device) on
small images; the tolerances were measured on it (see each test).
"""

import sys

import numpy as np
import pytest

from bench.run.denoisers import describe_denoisers, denoiser_names, make_denoiser
from oracle.errors import DcmBenchError, SamplerError

SHAPE = (48, 64)


def _smooth_with_edge(shape=SHAPE):
    """A noise-free HDR-ish image: a smooth coloured shading with a step of x3 down the middle."""
    H, W = shape
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = (0.3 + 0.2 * np.sin(x / 9) * np.cos(y / 7))[..., None] * np.array([1.0, 0.8, 0.6], np.float32)
    img[:, W // 2:] *= 3
    return img.astype(np.float32)


def _ramp(shape=SHAPE, lo=0.1, hi=1.0):
    H, W = shape
    return np.broadcast_to(np.linspace(lo, hi, W, dtype=np.float32)[None, :, None], (H, W, 3)).copy()


def _noisy(clean, sigma, seed):
    rng = np.random.default_rng(seed)
    return (clean + rng.normal(0.0, sigma, clean.shape)).astype(np.float32)


def _aux(shape=SHAPE):
    """Albedo and normal as a renderer's AOVs would be: two flat materials, normals facing the camera."""
    H, W = shape
    albedo = np.full((H, W, 3), 0.6, np.float32)
    albedo[:, W // 2:] = 0.2
    normal = np.zeros((H, W, 3), np.float32)
    normal[..., 2] = 1.0
    return albedo, normal


# -- known answers ---------------------------------------------------------------------------------------------


def test_oidn_passes_a_noise_free_image_nearly_unchanged():
    # Measured on OIDN 2.5.1 (CPU, high): mean relative change 0.0015, 99th percentile 0.011, largest 0.16,
    # in a corner pixel (the network's border handling); 4 px inside the border the largest is 0.009.
    img = _smooth_with_edge()
    out = make_denoiser("oidn").denoise(img)
    rel = np.abs(out - img) / img
    assert rel.mean() < 0.005
    assert np.quantile(rel, 0.99) < 0.03
    assert rel[4:-4, 4:-4].max() < 0.03


def test_nlmeans_passes_a_noise_free_image_unchanged():
    # The noise estimate of a clean image is close to 0, so almost only identical patches get weight.
    # Measured: mean relative change 5e-5, largest 0.0032 (in the first row, whose mirrored patches look alike).
    img = _smooth_with_edge()
    rel = np.abs(make_denoiser("nlmeans").denoise(img) - img) / img
    assert rel.mean() < 5e-4
    assert rel.max() < 0.01


@pytest.mark.parametrize("name", ["oidn", "nlmeans"])
def test_noisy_constant_comes_out_much_flatter_and_unbiased(name):
    # Measured: variance 0.0100 in, 0.00015 out (oidn) and 0.00014 (nlmeans); mean 0.503 and 0.501.
    clean = np.full(SHAPE + (3,), 0.5, np.float32)
    noisy = _noisy(clean, 0.1, seed=0)
    out = make_denoiser(name).denoise(noisy)
    assert out.var() < noisy.var() / 20
    assert abs(out.mean() - 0.5) < 0.01


@pytest.mark.parametrize("name", ["oidn", "nlmeans"])
def test_noisy_ramp_comes_out_much_closer_to_the_ramp(name):
    # Measured: residual variance 0.0025 in, 0.00006 out (oidn), 0.00024 (nlmeans); bias below 0.002.
    clean = _ramp()
    noisy = _noisy(clean, 0.05, seed=1)
    out = make_denoiser(name).denoise(noisy)
    assert (out - clean).var() < (noisy - clean).var() / 5
    assert abs((out - clean).mean()) < 0.01


def test_oidn_uses_the_auxiliary_images_it_is_asked_for():
    noisy = _noisy(_smooth_with_edge(), 0.05, seed=2)
    albedo, normal = _aux()
    plain = make_denoiser("oidn").denoise(noisy, albedo=albedo, normal=normal)  # aux=none: both ignored
    np.testing.assert_array_equal(plain, make_denoiser("oidn").denoise(noisy))
    with_albedo = make_denoiser("oidn", aux="albedo").denoise(noisy, albedo=albedo, normal=normal)
    with_both = make_denoiser("oidn", aux="albedo+normal").denoise(noisy, albedo=albedo, normal=normal)
    assert not np.array_equal(plain, with_albedo)
    assert not np.array_equal(with_albedo, with_both)
    clean_aux = make_denoiser("oidn", aux="albedo+normal", cleanaux=True).denoise(noisy, albedo=albedo,
                                                                                    normal=normal)
    assert not np.array_equal(with_both, clean_aux)


# -- bad input -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["oidn", "nlmeans"])
@pytest.mark.parametrize("which", ["albedo", "normal"])
@pytest.mark.parametrize("bad, words", [
    (lambda a: a[:-1], "shape"),
    (lambda a: a[..., :2], "shape"),
    (lambda a: a.astype(np.float64), "float32"),
    (lambda a: a.tolist(), "numpy array"),
])
def test_wrong_auxiliary_image_is_one_clear_error_naming_it(name, which, bad, words):
    color = _smooth_with_edge()
    albedo, normal = _aux()
    given = {"albedo": albedo, "normal": normal}
    given[which] = bad(given[which])
    den = make_denoiser(name, **({"aux": "albedo+normal"} if name == "oidn" else {}))
    with pytest.raises(DcmBenchError, match=rf"^{which} must .*{words}"):
        den.denoise(color, **given)


@pytest.mark.parametrize("name", ["oidn", "nlmeans"])
def test_wrong_colour_is_refused_not_converted(name):
    den = make_denoiser(name)
    with pytest.raises(SamplerError, match="^color must be float32, got float64"):
        den.denoise(_smooth_with_edge().astype(np.float64))
    with pytest.raises(SamplerError, match=r"^color must have shape \(M, N, 3\)"):
        den.denoise(_smooth_with_edge()[..., 0])
    nan = _smooth_with_edge()
    nan[3, 4, 1] = np.nan
    with pytest.raises(SamplerError, match="^color must be finite"):
        den.denoise(nan)


def test_oidn_options_are_checked_when_built():
    with pytest.raises(SamplerError, match="uses albedo and normal images; normal not given"):
        make_denoiser("oidn", aux="albedo+normal").denoise(_smooth_with_edge(), albedo=_aux()[0])
    with pytest.raises(SamplerError, match="cleanaux=true needs aux=albedo"):
        make_denoiser("oidn", cleanaux=True)
    with pytest.raises(SamplerError, match="parameter aux must be one of 'none', 'albedo', 'albedo\\+normal'"):
        make_denoiser("oidn", aux="normal")
    with pytest.raises(SamplerError, match="parameter quality must be one of"):
        make_denoiser("oidn", quality="medium")
    with pytest.raises(SamplerError, match="unknown denoiser 'bm3d'; valid denoisers: nlmeans, oidn"):
        make_denoiser("bm3d")


def test_a_missing_binding_is_one_line_naming_the_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "mitsuba_oidn", None)  # what Python does for a package not installed
    with pytest.raises(SamplerError, match=r"^oidn needs the OIDN binding: pip install mitsuba-oidn==") as exc:
        make_denoiser("oidn")
    assert "\n" not in str(exc.value)
    line = next(li for li in describe_denoisers() if li.strip().startswith("oidn"))
    assert "unavailable" in line and "pip install mitsuba-oidn" in line


# -- conformance: every registered denoiser ---------------------------------------------------------------------


def test_both_denoisers_are_registered_and_listed():
    assert {"oidn", "nlmeans"} <= set(denoiser_names())
    listed = "\n".join(describe_denoisers())
    for name in denoiser_names():
        assert f"  {name} " in listed


@pytest.mark.parametrize("name", denoiser_names())
def test_conformance(name):
    shape = (23, 37)  # odd sides
    color = _noisy(_smooth_with_edge(shape), 0.05, seed=3)
    color = np.maximum(color, 0.0)
    albedo, normal = _aux(shape)
    keep = [a.copy() for a in (color, albedo, normal)]
    den = make_denoiser(name)
    assert den.name == name and isinstance(den.config, dict) and set(den.aux) <= {"albedo", "normal"}
    outs = [den.denoise(color, albedo=albedo, normal=normal) for _ in range(2)]
    out = outs[0]
    assert out.dtype == np.float32 and out.shape == color.shape and out.flags.c_contiguous
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(outs[0], outs[1])  # deterministic
    np.testing.assert_array_equal(make_denoiser(name).denoise(color, albedo=albedo, normal=normal), out)
    for a, b in zip(keep, (color, albedo, normal)):
        np.testing.assert_array_equal(a, b)  # inputs untouched
    assert den.last_s is not None and den.last_s > 0
    assert out is not color
