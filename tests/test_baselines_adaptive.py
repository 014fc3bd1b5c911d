"""Adaptive supersampling: Mitchell's contrast, subdivision only across edges, bilinear cells, contrast order."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.adaptive import AdaptiveSampler, corner_contrast
from oracle.core import PixelOracle, Reference


def run(ref, n, seed=0, **params):
    # The contrast test's own behaviour on the 8-pixel grid; the base grid has its own tests below.
    params.setdefault("base", 0)
    s = AdaptiveSampler(**params).bind(PixelOracle(ref), seed=seed)
    s.run_to(n)
    return s


def grid_mask(shape, spacing):
    H, W = shape
    rows = sorted(set(range(0, H, spacing)) | {H - 1})
    cols = sorted(set(range(0, W, spacing)) | {W - 1})
    m = np.zeros(shape, bool)
    m[np.ix_(rows, cols)] = True
    return m


def test_mitchell_contrast_known_values():
    corners = np.ones((3, 4, 3), np.float32)
    corners[0, 3] = [1.0, 3.0, 1.0]  # green (3 - 1) / (3 + 1) = 0.5 against 0.3
    corners[1, 3] = [2.0, 1.0, 1.0]  # red 1/3 against 0.4: passes
    corners[2] *= 37.0  # flat, in any units
    score = corner_contrast(corners)
    np.testing.assert_allclose(score, [0.5 / 0.3, (1 / 3) / 0.4, 0.0], rtol=1e-6)
    # Contrast is a ratio: scaling the radiance changes nothing.
    np.testing.assert_allclose(corner_contrast(corners * 1000.0), score, rtol=1e-6)
    lum = corner_contrast(corners, contrast="luminance", ty=0.1)
    y = 0.2126 + 0.7152 * 3 + 0.0722
    np.testing.assert_allclose(lum[0], (y - 1) / (y + 1) / 0.1, rtol=1e-5)
    zero = corner_contrast(np.zeros((1, 4, 3)))
    np.testing.assert_array_equal(zero, [0.0])


def test_grid_comes_first_and_is_spread_when_cut_short():
    ref = Reference(np.full((33, 49, 3), 0.5, np.float32))
    g = grid_mask((33, 49), 8)
    s = run(ref, g.sum())
    np.testing.assert_array_equal(s.oracle.mask, g)
    assert s.stage_marks["grid"] == g.sum()
    # A quarter of the grid already covers every quadrant of the image.
    s = run(ref, g.sum() // 4)
    m = s.oracle.mask
    for rows in (slice(0, 17), slice(17, 33)):
        for cols in (slice(0, 25), slice(25, 49)):
            assert m[rows, cols].any()


@pytest.mark.parametrize("edge", [21, 35])
def test_only_cells_that_cross_the_edge_are_subdivided(edge, step_edge):
    H, W = 40, 57
    img = step_edge((H, W), edge, 0.1, 0.9)
    ref = Reference(img)
    s = run(ref, H * W)
    mark = s.stage_marks["contrast_done"]
    s = run(ref, mark)
    extra = s.oracle.mask & ~grid_mask((H, W), 8)
    assert extra.any()
    # The grid cell across the edge spans columns [8k, 8k + 8] with 8k < edge <= 8k + 8.
    lo = ((edge - 1) // 8) * 8
    cols = np.nonzero(extra.any(axis=0))[0]
    assert cols.min() >= lo and cols.max() <= lo + 8
    # Whitted's test is passed when the edge is bracketed at pixel level in every row.
    np.testing.assert_array_equal(s.oracle.mask[:, edge - 1], True)
    np.testing.assert_array_equal(s.oracle.mask[:, edge], True)
    np.testing.assert_allclose(s.reconstruct(), img, atol=1e-6)


def test_cells_are_bilinear_between_their_corners():
    H, W = 25, 41
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    # A bilinear function is reproduced exactly by bilinear cells; contrast stays under threshold.
    val = 10.0 + 0.05 * r + 0.03 * c + 0.001 * r * c
    ref = Reference(np.repeat(val[..., None], 3, axis=2))
    s = run(ref, grid_mask((H, W), 8).sum())
    assert s.stage_marks["contrast_done"] == s.stage_marks["grid"]
    np.testing.assert_allclose(s.reconstruct(), ref.radiance, rtol=1e-5)


def test_higher_contrast_is_refined_first():
    H, W = 561, 48  # 70 cells along each edge: more than one batch of 64
    img = np.full((H, W, 3), 0.5, np.float32)
    img[:, 12:24] = 2.0  # edge at 12: contrast 0.6, score 2.0 (green)
    img[:, 24:36] = 0.8  # edge at 24: contrast 0.43, score 1.43
    img[:, 36:] = 0.55  # edge at 36: contrast 0.19, passes every threshold
    ref = Reference(img)
    grid = grid_mask((H, W), 8)
    s = run(ref, grid.sum() + 100)
    cols = np.nonzero((s.oracle.mask & ~grid).any(axis=0))[0]
    assert cols.size and cols.min() >= 8 and cols.max() <= 16
    s = run(ref, H * W)
    mark = s.stage_marks["contrast_done"]
    s = run(ref, mark)
    cols = np.nonzero((s.oracle.mask & ~grid).any(axis=0))[0]
    assert cols.min() >= 8 and cols.max() <= 24 + 8
    assert not (s.oracle.mask & ~grid)[:, 33:].any()


def test_after_the_test_passes_it_continues_to_every_pixel():
    ref = Reference(np.full((13, 18, 3), 3.0, np.float32))
    s = run(ref, 13 * 18)
    assert s.finished and s.oracle.n_evaluated == 13 * 18
    assert s.stage_marks["contrast_done"] == s.stage_marks["grid"]


def test_spacing_one_is_the_full_grid():
    ref = Reference(np.random.default_rng(0).random((6, 7, 3)).astype(np.float32))
    s = run(ref, 42, spacing=1)
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


def spot_image(H=41, W=57, r=20, c=28):
    """A flat image with a 2x2 bright spot on the 4-pixel lattice, inside an 8-pixel cell whose corners are flat."""
    img = np.full((H, W, 3), 0.2, np.float32)
    img[r : r + 2, c : c + 2] = 50.0
    return img


def test_base_grid_is_sampled_whatever_the_contrast():
    img = spot_image()
    ref = Reference(img)
    H, W = img.shape[:2]
    s = run(ref, H * W, base=4)
    mark = s.stage_marks["contrast_done"]
    s = run(ref, mark, base=4)
    # Whitted samples every corner of the base grid before the test decides anything.
    assert s.oracle.mask[grid_mask((H, W), 4)].all()
    # The spot sits on a base-grid node: found, then bracketed by the contrast test.
    assert s.oracle.mask[19:23, 27:31].sum() > 4
    assert np.abs(s.reconstruct() - img).sum() < 0.05 * np.abs(img).sum()


def test_without_base_grid_agreeing_corners_hide_the_spot():
    img = spot_image()
    ref = Reference(img)
    H, W = img.shape[:2]
    s = run(ref, H * W, base=0)
    mark = s.stage_marks["contrast_done"]
    assert mark == grid_mask((H, W), 8).sum()
    s = run(ref, mark, base=0)
    assert not s.oracle.mask[20:22, 28:30].any()



def test_size_order_splits_every_large_failing_cell_before_any_smaller_one():
    H, W = 561, 48  # 70 cells along each edge: more than one batch of 64
    img = np.full((H, W, 3), 0.5, np.float32)
    img[:, 12:] = 2.0  # strong edge in the cells of columns 8-16
    img[:, 36:] = 0.9  # weaker edge (still failing) in the cells of columns 32-40

    def odd_strong_cols_when_weak_band_starts(order):
        s = AdaptiveSampler(base=0, order=order).bind(PixelOracle(Reference(img)), seed=0)
        grid = grid_mask((H, W), 8).sum()
        s.run_to(grid)
        while not s.oracle.mask[:, 33:40].any():
            s.step(20)
        return s.oracle.mask[:, 9:16:2].any()

    assert odd_strong_cols_when_weak_band_starts("contrast")  # the strong edge drilled to pixels first
    assert not odd_strong_cols_when_weak_band_starts("size")
