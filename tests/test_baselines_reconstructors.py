"""FSR and biharmonic reconstructors: radiance units survive the log-domain round trip, known pixels are exact."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.hdr import fit_log_tonemap
from baselines.reconstructors import (
    BiharmonicReconstructor,
    FSRReconstructor,
    biharmonic_fill,
    fsr_fill,
)
from bench.run.registry import make_reconstructor, make_sampler
from oracle.core import PixelOracle, Reference
from oracle.protocol import SamplerError

FILLS = [fsr_fill, biharmonic_fill]


def scattered(shape, frac, seed=0):
    rng = np.random.default_rng(seed)
    m = rng.random(shape) < frac
    m[0, 0] = True
    return np.nonzero(m)


def test_tonemap_round_trip_in_radiance_units():
    v = np.array([[0.0, 1e-4, 0.3], [2.5, 37.0, 1000.0], [-0.01, 5.0, 12.0]], np.float32)
    tm = fit_log_tonemap(v)
    t = tm.forward(v)
    assert t.min() == 0.0 and t.max() == pytest.approx(1.0)
    np.testing.assert_allclose(tm.inverse(t), v, rtol=2e-5, atol=1e-7)
    const = fit_log_tonemap(np.full((4, 3), 37.0))
    assert const.constant


@pytest.mark.parametrize("fill", FILLS)
def test_constant_hdr_image_comes_back_in_its_units(fill):
    shape = (21, 35)
    rows, cols = scattered(shape, 0.1)
    out = fill(rows, cols, np.full((rows.size, 3), 37.0, np.float32), shape)
    assert out.dtype == np.float32 and out.shape == shape + (3,)
    np.testing.assert_allclose(out, 37.0, rtol=1e-6)


@pytest.mark.parametrize("fill", FILLS)
@pytest.mark.parametrize("shape", [(32, 48), (37, 53)])
def test_two_level_hdr_image_keeps_units_and_known_pixels(fill, shape, step_edge):
    img = step_edge(shape, 30, 0.5, 37.0)
    rows, cols = scattered(shape, 0.25, seed=1)
    vals = img[rows, cols]
    out = fill(rows, cols, vals, shape)
    np.testing.assert_array_equal(out[rows, cols], vals)
    assert np.isfinite(out).all() and out.min() >= 0.5 - 1e-6 and out.max() <= 37.0 + 1e-4
    # Away from the edge each side is its own level, in the original units (FSR rings a little).
    np.testing.assert_allclose(np.median(out[:, :22], axis=(0, 1)), 0.5, rtol=0.05)
    np.testing.assert_allclose(np.median(out[:, 38:], axis=(0, 1)), 37.0, rtol=0.05)
    # The right and bottom strips that OpenCV's FSR leaves empty without padding are filled.
    assert out[-5:, 38:].min() > 10.0


@pytest.mark.parametrize("fill", FILLS)
def test_scaling_the_radiance_scales_the_result(fill):
    shape = (24, 36)
    r, c = np.mgrid[0:24, 0:36].astype(np.float32)
    img = np.stack([0.2 + 0.02 * r, 0.1 + 0.03 * c, 0.5 + 0.01 * r * c / 24], axis=-1)
    img[8:15, 10:20] = [4.0, 3.0, 2.0]
    rows, cols = scattered(shape, 0.2, seed=2)
    a = fill(rows, cols, img[rows, cols], shape)
    b = fill(rows, cols, 1000.0 * img[rows, cols], shape)
    np.testing.assert_allclose(b, 1000.0 * a, rtol=1e-4)


@pytest.mark.parametrize("fill, tol", [(fsr_fill, 0.03), (biharmonic_fill, 0.01)])
def test_smooth_image_is_reconstructed_closely(fill, tol):
    shape = (24, 36)
    r, c = np.mgrid[0:24, 0:36].astype(np.float32)
    img = np.stack([0.2 + 0.02 * r, 0.1 + 0.03 * c, 0.5 + 0.01 * r * c / 24], axis=-1)
    rows, cols = scattered(shape, 0.2, seed=2)
    out = fill(rows, cols, img[rows, cols], shape)
    assert np.abs(out - img).sum() / img.sum() < tol


@pytest.mark.parametrize("fill", FILLS)
def test_all_known_returns_the_values(fill):
    img = np.random.default_rng(0).random((5, 7, 3)).astype(np.float32) * 50
    rows, cols = np.nonzero(np.ones((5, 7), bool))
    np.testing.assert_array_equal(fill(rows, cols, img[rows, cols], (5, 7)), img)


def test_fsr_best_mode_runs_on_a_tiny_image(step_edge):
    shape = (16, 16)
    img = step_edge(shape, 9, 1.0, 8.0)
    rows, cols = scattered(shape, 0.3, seed=3)
    out = FSRReconstructor(mode="best")(rows, cols, img[rows, cols], shape)
    np.testing.assert_array_equal(out[rows, cols], img[rows, cols])
    assert np.isfinite(out).all() and 1.0 - 1e-6 <= out.min() and out.max() <= 8.0 + 1e-5


def test_bad_input_is_refused():
    with pytest.raises(SamplerError, match="mode"):
        FSRReconstructor(mode="slowest")
    with pytest.raises(SamplerError, match="mode"):
        fsr_fill([0], [0], [[1.0, 1.0, 1.0]], (2, 2), mode="x")
    with pytest.raises(SamplerError, match="unknown parameter"):
        BiharmonicReconstructor(mode="fast")
    with pytest.raises(SamplerError, match=r"\(n, 3\)"):
        biharmonic_fill([0, 1], [0, 1], np.ones((2, 4)), (2, 2))
    with pytest.raises(SamplerError, match="finite"):
        fsr_fill([0, 1], [0, 1], [[np.nan, 0, 0], [1, 1, 1]], (2, 2))


@pytest.mark.parametrize("name", ["fsr", "biharmonic"])
def test_registry_composition_with_a_sampler(name, step_edge):
    shape = (19, 27)
    ref = Reference(step_edge(shape, 13, 0.2, 9.0))
    assert isinstance(make_reconstructor(name), (FSRReconstructor, BiharmonicReconstructor))
    s = make_sampler(f"stratified+{name}").bind(PixelOracle(ref), seed=0)
    s.run_to(60)
    before = s.oracle.n_evaluated
    img = s.reconstruct()
    assert s.oracle.n_evaluated == before
    m = s.oracle.mask
    np.testing.assert_array_equal(img[m], ref.radiance[m])
    assert img.dtype == np.float32 and np.isfinite(img).all()


@pytest.mark.parametrize("fill", FILLS)
@pytest.mark.parametrize("shape", [(1, 9), (7, 1), (2, 2), (3, 3), (17, 4)])
def test_thin_and_tiny_images(fill, shape):
    H, W = shape
    img = np.random.default_rng(0).random((H, W, 3)).astype(np.float32) * 5
    rows, cols = np.array([0, H - 1]), np.array([0, W - 1])
    out = fill(rows, cols, img[rows, cols], shape)
    assert out.shape == shape + (3,) and np.isfinite(out).all()
    np.testing.assert_array_equal(out[rows, cols], img[rows, cols])
    # The log-domain clip keeps every value inside the range of the known values.
    lo, hi = img[rows, cols].min(), img[rows, cols].max()
    assert (out >= lo - 1e-5).all() and (out <= hi + 1e-4).all()


@pytest.mark.parametrize("name", ["fsr", "biharmonic"])
def test_composition_at_full_budget_is_the_reference(name, step_edge):
    ref = Reference(step_edge((9, 14), 5, 0.3, 40.0))
    s = make_sampler(f"painter+{name}").bind(PixelOracle(ref), seed=1)
    s.run_to(9 * 14)
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)
