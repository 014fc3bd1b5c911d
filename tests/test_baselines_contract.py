"""The sampler contract, checked for every baseline and its variants on small synthetic images."""

from __future__ import annotations

import numpy as np
import pytest

from bench.run.registry import make_sampler
from oracle.core import PixelOracle, Reference
from oracle.protocol import SamplerError

SPECS = [
    "painter",
    "painter[recon=leaf]",
    "painter[recon=linear]",
    "painter[error=var,context=1]",
    "adaptive",
    "adaptive[contrast=luminance,spacing=5]",
    "adaptive[spacing=1]",
    "stratified",
]


def synthetic(shape, seed=0):
    """Shaded background, a bright HDR disc, a dark wedge and a one-pixel line."""
    H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.empty((H, W, 3), np.float32)
    img[...] = (0.2 + 0.5 * r / max(H, 1))[..., None] * np.array([1.0, 0.9, 0.7], np.float32)
    disc = (r - 0.4 * H) ** 2 + (c - 0.35 * W) ** 2 < (0.25 * min(H, W)) ** 2
    img[disc] = [20.0, 15.0, 4.0]
    wedge = (c > 0.6 * W) & (r > 0.5 * H) & (c - 0.6 * W < r - 0.5 * H)
    img[wedge] = [0.05, 0.3, 0.6]
    img[np.abs(c - 0.8 * W - 0.2 * r) < 0.5] = [2.0, 2.0, 2.0]
    img += np.random.default_rng(seed).uniform(0, 0.01, img.shape).astype(np.float32)
    return Reference(img)


def bound(spec, ref, seed=0, budget=None):
    return make_sampler(spec).bind(PixelOracle(ref, budget=budget), seed=seed)


@pytest.mark.parametrize("spec", SPECS)
def test_steps_respect_the_limit_and_reach_the_reference(spec):
    ref = synthetic((37, 53))
    s = bound(spec, ref)
    rng = np.random.default_rng(1)
    last = 0
    steps = 0
    while not s.finished:
        steps += 1
        n = int(rng.integers(0, 90))
        spent = s.step(n)
        assert 0 <= spent <= n
        assert s.oracle.n_evaluated == last + spent
        last = s.oracle.n_evaluated
        if steps % 8 == 3:  # a few reconstructions along the way (Delaunay is the slow part)
            before = (s.oracle.n_evaluated, s.oracle.n_requests, s.oracle.mask.copy())
            img = s.reconstruct()
            assert (s.oracle.n_evaluated, s.oracle.n_requests) == before[:2]
            np.testing.assert_array_equal(s.oracle.mask, before[2])
            assert img.dtype == np.float32 and img.shape == (37, 53, 3)
            assert np.isfinite(img).all()
            m = s.oracle.mask
            np.testing.assert_array_equal(img[m], ref.radiance[m])
    assert s.oracle.n_evaluated == 37 * 53
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


@pytest.mark.parametrize("spec", SPECS)
def test_same_seed_same_mask_and_image_whatever_the_step_schedule(spec):
    ref = synthetic((24, 31))
    n = int(0.3 * 24 * 31)
    a = bound(spec, ref, seed=5)
    a.run_to(n)
    b = bound(spec, ref, seed=5)
    rng = np.random.default_rng(0)
    while b.oracle.n_evaluated < n:
        b.step(min(int(rng.integers(1, 17)), n - b.oracle.n_evaluated))
    assert a.oracle.n_evaluated == b.oracle.n_evaluated == n
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    np.testing.assert_array_equal(a.reconstruct(), b.reconstruct())
    if not spec.startswith("adaptive"):  # adaptive uses its seed only to break exact ties
        c = bound(spec, ref, seed=6)
        c.run_to(n)
        assert not np.array_equal(a.oracle.mask, c.oracle.mask)


@pytest.mark.parametrize("spec", SPECS)
@pytest.mark.parametrize("shape", [(1, 9), (7, 1), (2, 2), (1, 1), (17, 4)])
def test_degenerate_and_odd_shapes(spec, shape):
    ref = synthetic(shape)
    s = bound(spec, ref)
    img0 = s.reconstruct()
    assert img0.shape == shape + (3,) and np.isfinite(img0).all()
    s.run_to(max(1, shape[0] * shape[1] // 3))
    assert np.isfinite(s.reconstruct()).all()
    s.run_to(shape[0] * shape[1])
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


@pytest.mark.parametrize("spec", SPECS)
def test_oracle_budget_is_never_exceeded(spec):
    ref = synthetic((20, 20))
    s = bound(spec, ref, budget=77)
    for _ in range(5):
        s.step(50)
    assert s.oracle.n_evaluated == 77
    assert np.isfinite(s.reconstruct()).all()


@pytest.mark.parametrize("spec", SPECS)
def test_composition_rebuilds_from_the_same_samples(spec):
    ref = synthetic((20, 26))
    s = make_sampler(spec + "+nearest").bind(PixelOracle(ref), seed=0)
    s.run_to(100)
    img = s.reconstruct()
    m = s.oracle.mask
    rows, cols = s.sample_set()
    assert len(rows) == 100 and m[rows, cols].all()
    np.testing.assert_array_equal(img[m], ref.radiance[m])


@pytest.mark.parametrize(
    "spec, word",
    [
        ("painter[recon=spline]", "recon"),
        ("painter[context=0]", "context"),
        ("painter[coverage=-1]", "coverage"),
        ("painter[error=max]", "error"),
        ("adaptive[spacing=0]", "spacing"),
        ("adaptive[spacing=true]", "spacing"),
        ("adaptive[spacing=2.5]", "spacing"),
        ("adaptive[contrast=rgb]", "contrast"),
        ("adaptive[tg=0]", "tg"),
        ("stratified[levels=3]", "levels"),
    ],
)
def test_bad_parameters_are_refused_by_name(spec, word):
    with pytest.raises(SamplerError, match=word):
        make_sampler(spec)
