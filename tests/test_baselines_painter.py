"""Painter & Sloan: the k-d tree invariants, feature location at a step edge, coverage of flat regions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from baselines.painter import PainterSampler
from oracle.core import PixelOracle, Reference


def run(ref, n, seed=0, **params):
    s = PainterSampler(**params).bind(PixelOracle(ref), seed=seed)
    s.run_to(n)
    return s


def leaf_rects(s):
    lv = s._leaves
    return s._r0[lv], s._r1[lv], s._c0[lv], s._c1[lv], s._samp[lv]


@pytest.mark.parametrize("n", [1, 2, 50, 333, 900])
def test_leaves_partition_the_image_with_one_sample_each(n, step_edge):
    ref = Reference(step_edge((30, 41), 17))
    s = run(ref, n)
    r0, r1, c0, c1, samp = leaf_rects(s)
    cover = np.zeros((30, 41), int)
    for a, b, c, d in zip(r0, r1, c0, c1):
        cover[a:b, c:d] += 1
    np.testing.assert_array_equal(cover, 1)
    sr, sc = np.divmod(samp, 41)
    assert ((sr >= r0) & (sr < r1) & (sc >= c0) & (sc < c1)).all()
    # Every evaluated pixel is the sample of exactly one leaf, and every refinement cost one pixel.
    assert s.oracle.n_evaluated == samp.size == n
    np.testing.assert_array_equal(np.sort(samp), np.flatnonzero(s.oracle.mask))


def test_more_samples_near_a_step_edge_than_in_flat_regions(step_edge):
    H, W, edge = 64, 96, 53
    ref = Reference(step_edge((H, W), edge))
    s = run(ref, int(0.08 * H * W))
    m = s.oracle.mask
    near = np.abs(np.arange(W) - (edge - 0.5)) < 3
    far = np.abs(np.arange(W) - (edge - 0.5)) > 12
    d_near = m[:, near].mean()
    d_far = m[:, far].mean()
    assert d_near > 4 * d_far
    # The edge is found along its whole length: every 8-row band has samples on both sides of it.
    for band in range(0, H, 8):
        rows = slice(band, band + 8)
        assert m[rows, edge - 3 : edge].any() and m[rows, edge : edge + 3].any()


def test_flat_image_is_covered_evenly():
    # With no features, refinement is driven by area alone: the k-d strata stay within a factor 2 of each other.
    H, W = 48, 64
    ref = Reference(np.full((H, W, 3), 0.5, np.float32))
    s = run(ref, 200)
    r0, r1, c0, c1, _ = leaf_rects(s)
    area = (r1 - r0) * (c1 - c0)
    assert area.max() <= 2 * area.min() + 2
    gap = ndimage.distance_transform_edt(~s.oracle.mask).max()
    assert gap < 2.5 * np.sqrt(H * W / 200)


def test_leaf_reconstruction_is_piecewise_constant_over_the_leaves(step_edge):
    ref = Reference(step_edge((20, 30), 11))
    s = run(ref, 60, recon="leaf")
    img = s.reconstruct()
    r0, r1, c0, c1, samp = leaf_rects(s)
    sr, sc = np.divmod(samp, 30)
    for a, b, c, d, rr, cc in zip(r0, r1, c0, c1, sr, sc):
        np.testing.assert_array_equal(img[a:b, c:d], np.broadcast_to(ref.radiance[rr, cc], (b - a, d - c, 3)))


def test_filtered_reconstruction_is_exact_on_a_constant_image_and_keeps_samples(step_edge):
    ref = Reference(np.full((21, 33, 3), 37.0, np.float32))
    s = run(ref, 40, recon="filtered")
    np.testing.assert_allclose(s.reconstruct(), 37.0, rtol=1e-6)
    ref = Reference(step_edge((21, 33), 12))
    s = run(ref, 80, recon="filtered")
    img = s.reconstruct()
    m = s.oracle.mask
    np.testing.assert_array_equal(img[m], ref.radiance[m])
    assert img.min() >= 0.1 - 1e-6 and img.max() <= 1.0 + 1e-6


def test_confidence_stage_mark_comes_once_the_edge_is_located(step_edge):
    H, W, edge = 32, 48, 29
    ref = Reference(step_edge((H, W), edge))
    s = run(ref, H * W)
    mark = s.stage_marks["confident"]
    # Not before the coverage density (one sample per 256 pixels), and well before the end.
    assert H * W / 256 <= mark < 0.3 * H * W

    def wrong(n):
        img = run(ref, n).reconstruct()
        return int((np.abs(img - ref.radiance).max(axis=2) > 0.05).sum())

    assert wrong(mark) < 0.5 * wrong(mark // 3)


def test_default_reconstruction_is_the_toolkit_linear_one(step_edge):
    from bench.run.registry import make_sampler

    ref = Reference(step_edge((23, 31), 10))
    a = run(ref, 90)
    b = make_sampler("painter+linear").bind(PixelOracle(ref), seed=0)
    b.run_to(90)
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    np.testing.assert_allclose(a.reconstruct(), b.reconstruct(), rtol=1e-6)
