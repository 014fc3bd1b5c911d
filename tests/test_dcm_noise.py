"""The oracle's noise estimate and DCM's Monte Carlo noise guard, edge-block order and chunks."""

import numpy as np
import pytest

from dcm import DCMSampler
from dcm.elements import EDGE
from dcm.simplicity import zero_order
from oracle import OracleError, PixelOracle, Reference, SamplerError
from oracle.noisy import NoisyStack, NoisyStackOracle

LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)


def noisy_reference(truth, sigma, seed=0):
    """Two independent halves of ``truth`` plus Gaussian noise of std ``sigma * sqrt(2)`` each.

    The noise is the same in the three channels (as for Monte Carlo noise
    under white light), so the reference (the halves' mean) carries
    luminance noise of std ``sigma``, which ``|Y(h0) - Y(h1)| / 2`` estimates.
    """
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((2,) + truth.shape[:2] + (1,))
    halves = (truth[None] + sigma * np.sqrt(2) * noise).astype(np.float32)
    return Reference(halves.mean(axis=0), halves=halves)


def grey(v):
    return np.repeat(np.asarray(v, np.float32)[..., None], 3, axis=-1)


def edge_blocks_after_classification(ref, **params):
    s = DCMSampler(**params).bind(PixelOracle(ref), seed=0)
    while "end_subdivision" not in s.stage_marks:
        s.step(50)
    s.step(1)  # the 8x8 pool is classified before its first boundary pixel
    return s, int(np.count_nonzero(s._levels[0].kind == EDGE))


# -- the oracle's estimate ----------------------------------------------------------------
def test_noise_from_halves_is_half_their_luminance_difference():
    truth = grey(np.full((16, 24), 0.5))
    ref = noisy_reference(truth, 0.05)
    o = PixelOracle(ref)
    rows, cols = np.divmod(np.arange(16 * 24), 24)
    o.evaluate(rows, cols)
    sig = o.noise(rows, cols)
    expect = 0.5 * np.abs((ref.halves[0] - ref.halves[1]) @ LUMA)[rows, cols]
    np.testing.assert_allclose(sig, expect, rtol=1e-5, atol=1e-7)
    # pooled, it is the reference's own noise (std of the mean of the halves, on grey light)
    assert np.sqrt(np.mean(sig**2)) == pytest.approx(0.05, rel=0.15)


def test_noise_refuses_unevaluated_pixels_and_is_none_without_halves():
    o = PixelOracle(noisy_reference(grey(np.ones((4, 4))), 0.1))
    with pytest.raises(OracleError, match="never evaluated"):
        o.noise([0], [0])
    bare = PixelOracle(Reference(grey(np.ones((4, 4)))))
    bare.evaluate([1], [2])
    assert bare.noise([1], [2]) is None


def test_noisy_stack_noise_is_the_standard_error_of_the_paid_passes():
    rng = np.random.default_rng(1)
    truth = grey(np.full((8, 8), 1.0))
    passes = (truth[None] + 0.3 * rng.standard_normal((8, 8, 8, 3))).astype(np.float32)
    o = NoisyStackOracle(NoisyStack(passes, 4, truth))
    o.evaluate([0, 1], [0, 0])
    o.evaluate([2], [0], confidence=4)
    sig = o.noise([0, 2], [0, 0])
    assert np.isnan(sig[0])  # one pass: no spread known
    y = passes[:4, 2, 0] @ LUMA
    assert sig[1] == pytest.approx(np.std(y, ddof=1) / 2, rel=1e-5)


# -- the guard in DCM -------------------------------------------------------------------
def test_noise_guard_keeps_a_noisy_flat_image_smooth():
    # 5 % noise per pixel makes about every second 8x8 block pass tc = 0.05 by chance.
    ref = noisy_reference(grey(np.full((96, 128), 0.5)), 0.025)
    _, paper = edge_blocks_after_classification(ref, noise_k=0)
    _, guarded = edge_blocks_after_classification(ref)
    n = 12 * 16
    assert paper > 0.3 * n
    assert guarded <= 0.02 * n


def test_noise_guard_keeps_real_edges(step_edge):
    ref = noisy_reference(step_edge((96, 128), 61, 0.3, 0.9), 0.02)
    s, n_edge = edge_blocks_after_classification(ref)
    lv = s._levels[0]
    crossing = (lv.c0 <= 61) & (lv.c1 >= 61)
    assert np.all(lv.kind[crossing] == EDGE)
    assert n_edge <= crossing.sum() + 2


def test_without_a_noise_estimate_dcm_is_the_paper_exactly():
    rng = np.random.default_rng(3)
    img = grey(rng.uniform(0.2, 1.0, (40, 48)))
    a = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    b = DCMSampler(noise_k=0).bind(PixelOracle(Reference(img)), seed=0)
    a.run_to(500)
    b.run_to(500)
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    np.testing.assert_array_equal(a.reconstruct(), b.reconstruct())
    assert any("no noise estimate" in n for n in a.notes)


def test_zero_order_min_range_silences_noise_spans():
    y = np.array([1.0, 1.0, 1.2, 1.2, 1.2, 1.0, 1.0, 1.0, 1.2, 1.2, 1.2, 1.0])
    assert zero_order(y, tc=0.05)[0] == 4
    assert zero_order(y, tc=0.05, min_range=0.5)[0] == 0


# -- order and chunks ---------------------------------------------------------------------
def test_contrast_order_refines_the_strongest_edge_first():
    truth = np.full((64, 128), 0.5, np.float32)
    truth[:, 20:] = 0.6  # weak edge at column 20
    truth[:, 100:] = 5.0  # strong edge at column 100
    ref = Reference(grey(truth))
    s = DCMSampler(chunks=2).bind(PixelOracle(ref), seed=0)
    while "end_subdivision" not in s.stage_marks:
        s.step(50)
    # the spacing-4 pass of every edge block, then the first chunk's spacing-2 pixels
    s.step(120)
    m = s.oracle.mask
    assert m[:, 96:105].sum() > 2 * m[:, 16:25].sum()


@pytest.mark.parametrize("bad", [{"order": "best"}, {"chunks": 0}, {"chunks": 1.5}, {"noise_k": -1},
                                 {"quads": "half"}])
def test_bad_order_chunks_noise_k(bad):
    with pytest.raises(SamplerError, match=next(iter(bad))):
        DCMSampler(**bad).bind(PixelOracle(Reference(grey(np.ones((9, 9))))))


@pytest.mark.parametrize("params", [{"order": "random", "chunks": 1, "noise_k": 0}, {"chunks": 16},
                                    {"quads": "cross"}])
def test_schedules_still_reach_the_reference(params):
    ref = noisy_reference(grey(np.random.default_rng(2).uniform(0.1, 1, (21, 35))), 0.05)
    s = DCMSampler(**params).bind(PixelOracle(ref), seed=0)
    s.run_to(21 * 35)
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)
