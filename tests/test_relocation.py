"""Confidence relocation as a sampler setting: variance ~ 1/c, samples counted c*n per pixel, the stopping rule."""

from __future__ import annotations

import numpy as np
import pytest

from bench.run import registry
from oracle.core import OracleError, PixelOracle
from oracle.noisy import NoisyStack, NoisyStackOracle, ci_passes
from oracle.protocol import SamplerError
from oracle.stats import LUMA_709_F64 as LUMINANCE_WEIGHTS

SIGMA = 0.05
K = 8
N_SPP = 4


@pytest.fixture(scope="module")
def noisy_stack(scene_like):
    """Builds (stack, truth): ``scene_like`` plus independent Gaussian noise of std ``sigma`` per pass and channel."""

    def build(shape=(64, 96), sigma=SIGMA, passes=K, seed=3):
        truth = scene_like(shape, seed=seed)
        rng = np.random.default_rng(seed)
        noise = sigma * rng.standard_normal((passes,) + truth.radiance.shape)
        stack = NoisyStack((truth.radiance[None] + noise).astype(np.float32), N_SPP, truth.radiance,
                           ids=truth.ids, lines=truth.lines, meta={"scene": "synthetic"})
        return stack, truth.radiance

    return build


def _run(spec, stack, fraction):
    oracle = NoisyStackOracle(stack)
    sampler = registry.make_sampler(spec).bind(oracle, seed=1)
    sampler.run_to(int(fraction * oracle.n_pixels))
    return sampler, oracle


def _evaluated(oracle):
    rows, cols = np.nonzero(oracle.mask)
    return rows, cols, oracle.recall(rows, cols)


@pytest.mark.parametrize("name", ["dcm", "stratified"])
@pytest.mark.parametrize("c", [1, 4, 8])
def test_fixed_confidence_divides_variance_and_counts_samples(name, c, noisy_stack):
    stack, truth = noisy_stack()
    sampler, oracle = _run(f"{name}[confidence={c}]", stack, 0.3)
    rows, cols, vals = _evaluated(oracle)
    assert rows.size > 1000
    # Every evaluated pixel paid exactly c passes of n spp, the others nothing.
    np.testing.assert_array_equal(oracle.samples_at(rows, cols), c * N_SPP)
    assert oracle.n_samples == c * N_SPP * oracle.n_evaluated
    free = np.nonzero(~oracle.mask)
    np.testing.assert_array_equal(oracle.samples_at(*free), 0)
    # The value is the mean of the first c passes, so its error variance is sigma^2 / c.
    np.testing.assert_allclose(vals, stack.passes[:c, rows, cols].mean(axis=0), rtol=1e-6, atol=1e-6)
    err = vals - truth[rows, cols]
    np.testing.assert_allclose(err.var(), SIGMA**2 / c, rtol=0.12)


@pytest.mark.parametrize("name", ["dcm", "stratified"])
def test_relocated_pixels_are_less_noisy_than_plain_ones(name, noisy_stack):
    stack, truth = noisy_stack()
    _, o1 = _run(name, stack, 0.2)
    _, o8 = _run(f"{name}[confidence=8]", stack, 0.2)
    v1 = (_evaluated(o1)[2] - truth[_evaluated(o1)[:2]]).var()
    v8 = (_evaluated(o8)[2] - truth[_evaluated(o8)[:2]]).var()
    np.testing.assert_allclose(v1 / v8, 8.0, rtol=0.2)


@pytest.mark.parametrize("name", ["dcm", "stratified"])
def test_auto_confidence_follows_the_stopping_rule(name, noisy_stack):
    stack, truth = noisy_stack(shape=(72, 108))
    sampler, oracle = _run(f"{name}[confidence=auto]", stack, 0.5)
    rows, cols, vals = _evaluated(oracle)
    paid = oracle.samples_at(rows, cols) // N_SPP
    # The documented test decides each pixel's passes, from the passes it pays for.
    Y = stack.passes[:, rows, cols] @ LUMINANCE_WEIGHTS
    np.testing.assert_array_equal(paid, ci_passes(Y, c_min=2, c_max=K))
    assert set(np.unique(paid)) <= {2, 4, 8}
    assert oracle.n_samples == N_SPP * int(paid.sum())
    # A mix of levels on this image: bright pixels stop early, dim ones go to K.
    counts = {c: int((paid == c).sum()) for c in (2, 4, 8)}
    assert counts[4] > 300 and counts[8] > 300, counts
    for c, n in counts.items():
        sel = paid == c
        np.testing.assert_allclose(vals[sel], stack.passes[:c, rows[sel], cols[sel]].mean(axis=0), rtol=1e-6,
                                   atol=1e-6)
        if n > 300:
            err = vals[sel] - truth[rows[sel], cols[sel]]
            np.testing.assert_allclose(err.var(), SIGMA**2 / c, rtol=0.2)


@pytest.mark.parametrize("name", ["dcm", "stratified"])
def test_confidence_beyond_the_stack_is_a_clear_error(name, noisy_stack):
    stack, _ = noisy_stack(passes=4)
    oracle = NoisyStackOracle(stack)
    sampler = registry.make_sampler(f"{name}[confidence=5]").bind(oracle, seed=0)
    with pytest.raises(OracleError, match=r"between 1 and the stack's K=4 passes, got 5"):
        sampler.step(100)
    assert oracle.n_evaluated == 0


@pytest.mark.parametrize("name", ["dcm", "stratified"])
def test_relocation_needs_a_noisy_oracle(name, scene_like):
    ref = scene_like((24, 36))
    fixed = registry.make_sampler(f"{name}[confidence=2]").bind(PixelOracle(ref), seed=0)
    with pytest.raises(OracleError, match="needs a noisy oracle"):
        fixed.step(10)
    auto = registry.make_sampler(f"{name}[confidence=auto]")
    with pytest.raises(SamplerError, match="confidence=auto needs an oracle with evaluate_adaptive"):
        auto.bind(PixelOracle(ref), seed=0)


@pytest.mark.parametrize("name", ["dcm", "stratified"])
@pytest.mark.parametrize("bad", [0, -1, 1.5, "high", True])
def test_bad_confidence_values_are_rejected_when_the_sampler_is_built(name, bad):
    with pytest.raises(SamplerError, match=rf"{name}: parameter confidence must be an integer >= 1 or 'auto'"):
        registry.make_sampler(registry.SamplerSpec(name, (("confidence", bad),)))


def test_relocation_keeps_the_pixel_schedule_of_a_converged_run(scene_like):
    # On a noise-free stack relocation changes only the cost: the same pixels in the same order.
    ref = scene_like((48, 72))
    stack = NoisyStack(np.repeat(ref.radiance[None], 4, axis=0), N_SPP, ref.radiance, ids=ref.ids, lines=ref.lines)
    _, plain = _run("dcm", stack, 0.25)
    _, reloc = _run("dcm[confidence=4]", stack, 0.25)
    np.testing.assert_array_equal(plain.mask, reloc.mask)
    assert reloc.n_samples == 4 * plain.n_samples
