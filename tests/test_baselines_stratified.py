"""Stratified: one sample per stratum at every complete level, and a 6 % prefix as well spread as a fresh jittered grid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage, spatial

from baselines.stratified import StratifiedSampler, stratified_order
from oracle.core import PixelOracle, Reference


def side_of(shape):
    s = 1
    while s < max(shape):
        s *= 2
    return s


@pytest.mark.parametrize("shape", [(64, 64), (37, 53), (1, 13), (100, 7), (400, 600)])
def test_order_is_a_permutation_with_one_sample_per_stratum_at_every_level(shape):
    H, W = shape
    order, ends = stratified_order(shape, np.random.default_rng(3))
    np.testing.assert_array_equal(np.sort(order), np.arange(H * W))
    side = side_of(shape)
    assert ends[-1] == H * W and len(ends) == int(np.log2(side)) + 1
    for k, end in enumerate(ends):
        s = side >> k
        r, c = np.divmod(order[:end], W)
        strata = (r // s) * (-(-W // s)) + c // s
        n_strata = (-(-H // s)) * (-(-W // s))
        np.testing.assert_array_equal(np.bincount(strata, minlength=n_strata), 1)


def jittered_grid(shape, frac, rng):
    """A fresh jittered grid: one uniform pixel in each cell of a grid of about ``frac`` of the pixels."""
    H, W = shape
    step = 1 / np.sqrt(frac)
    re = np.linspace(0, H, int(round(H / step)) + 1).astype(int)
    ce = np.linspace(0, W, int(round(W / step)) + 1).astype(int)
    r = re[:-1, None] + (rng.random((re.size - 1, ce.size - 1)) * np.diff(re)[:, None]).astype(int)
    c = ce[None, :-1] + (rng.random((re.size - 1, ce.size - 1)) * np.diff(ce)[None, :]).astype(int)
    return r.ravel(), c.ravel()


def spread(rows, cols, shape):
    """99th percentile of the distance to the nearest sample, and the mean nearest-neighbour distance."""
    m = np.zeros(shape, bool)
    m[rows, cols] = True
    gap = np.percentile(ndimage.distance_transform_edt(~m), 99)
    pts = np.column_stack([rows, cols])
    nn = spatial.cKDTree(pts).query(pts, k=2)[0][:, 1]
    return gap, nn.mean()


@pytest.mark.parametrize("frac", [0.02, 0.06])
def test_a_prefix_is_as_well_spread_as_a_fresh_jittered_grid(frac):
    shape = (200, 300)
    rng = np.random.default_rng(0)
    r, c = jittered_grid(shape, frac, rng)
    n = r.size
    gap_j, nn_j = spread(r, c, shape)
    order, _ = stratified_order(shape, rng)
    gap_s, nn_s = spread(*np.divmod(order[:n], shape[1]), shape)
    rand = rng.permutation(shape[0] * shape[1])[:n]
    gap_r, nn_r = spread(*np.divmod(rand, shape[1]), shape)
    assert gap_s <= 1.15 * gap_j
    assert nn_s >= 0.95 * nn_j
    # And the check can fail: a random prefix of the same size is clearly worse.
    assert gap_r > 1.3 * gap_j and nn_r < 0.9 * nn_j


def test_sampler_follows_the_order_and_reconstructs_linearly(ramp):
    H, W = 30, 45
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    # Delaunay-linear is exact on a plane inside the hull
    ref = Reference(ramp((H, W), offset=(1.0,) * 3, d_row=(0.1,) * 3, d_col=(0.05,) * 3))
    s = StratifiedSampler().bind(PixelOracle(ref), seed=4)
    order, ends = stratified_order((H, W), np.random.default_rng(4))
    s.run_to(ends[4])
    np.testing.assert_array_equal(np.flatnonzero(s.oracle.mask), np.sort(order[: ends[4]]))
    img = s.reconstruct()
    rows, cols = s.sample_set()
    inside = (r >= rows.min()) & (r <= rows.max()) & (c >= cols.min()) & (c <= cols.max())
    assert np.isfinite(img).all()
    hull = spatial.Delaunay(np.column_stack([rows, cols])).find_simplex(np.column_stack([r.ravel(), c.ravel()]) + 1e-6)
    hull = (hull >= 0).reshape(H, W) & inside
    np.testing.assert_allclose(img[hull], ref.radiance[hull], rtol=1e-5)
