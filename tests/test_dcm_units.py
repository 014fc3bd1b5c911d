"""Known-answer tests of the DCM building blocks: contour, LDD, elements, simplicity tests."""

import numpy as np
import pytest

from dcm.contour import boundary_pixels, boundary_values
from dcm.elements import bilinear_image, coons_image, element_image
from dcm.ldd import discrepancies, least_discrepancy_direction
from dcm.simplicity import object_test, tangent_difference, zero_order

# Step edges through a point near the centre of a 9x9 block, off the pixel grid: no pixel on the edge.
EDGE_POINT = (4.3, 3.79)


def boundary_mask(n, r0=0, r1=None, c0=0, c1=None):
    r1 = n - 1 if r1 is None else r1
    c1 = n - 1 if c1 is None else c1
    m = np.zeros((n, n), bool)
    br, bc = boundary_pixels(r0, r1, c0, c1)
    m[br, bc] = True
    return m


def test_boundary_order_is_clockwise_and_closed():
    r, c = boundary_pixels(2, 5, 10, 14)
    assert r.size == 2 * (3 + 4)
    assert (r[0], c[0]) == (2, 10)
    steps = np.abs(np.diff(np.r_[r, r[0]])) + np.abs(np.diff(np.r_[c, c[0]]))
    np.testing.assert_array_equal(steps, 1)  # neighbours all the way round, back to the start
    assert (r[4], c[4]) == (2, 14) and (r[7], c[7]) == (5, 14)


def test_unevaluated_boundary_pixels_are_linear_along_the_contour():
    vals = np.zeros((9, 9, 3), np.float32)
    mask = np.zeros((9, 9), bool)
    for (r, c), v in {(0, 0): 0.0, (0, 8): 8.0, (8, 8): 16.0, (8, 0): 8.0}.items():
        vals[r, c] = v
        mask[r, c] = True
    seq = boundary_values(vals, mask, 0, 8, 0, 8)
    np.testing.assert_allclose(seq[:9, 0], np.arange(9.0), atol=1e-6)  # top row 0 -> 8
    np.testing.assert_allclose(seq[8:17, 1], np.arange(8.0, 17.0), atol=1e-6)  # right column 8 -> 16
    np.testing.assert_allclose(seq[28:, 2], [4.0, 3.0, 2.0, 1.0], atol=1e-6)  # left column back up to 0


@pytest.mark.parametrize("i", range(8))
@pytest.mark.parametrize("delta", [0.0, np.pi / 32, -np.pi / 32])
def test_step_edge_ldd_is_nearest_discretized_direction(i, delta, slanted_step):
    img = slanted_step((9, 9), i * np.pi / 8 + delta, EDGE_POINT, lo=0.2)
    br, bc = boundary_pixels(0, 8, 0, 8)
    assert least_discrepancy_direction(img[br, bc, 0], 0, 8, 0, 8, h=8) == i


@pytest.mark.parametrize("i", range(8))
@pytest.mark.parametrize("delta", [0.0, np.pi / 32])
def test_step_edge_element_error_small(i, delta, slanted_step):
    img = slanted_step((9, 9), i * np.pi / 8 + delta, EDGE_POINT, lo=0.2)
    mask = boundary_mask(9)
    el = element_image(img, mask, 0, 8, 0, 8)
    bl = bilinear_image(img, mask, 0, 8, 0, 8)
    e_el = np.abs(el - img)[1:8, 1:8].mean()
    e_bl = np.abs(bl - img)[1:8, 1:8].mean()
    assert e_el < 0.12 * 0.8  # mean interior error about a tenth of the step
    assert e_el < 0.45 * e_bl
    if delta == 0.0 and i % 2 == 0:
        assert e_el < 1e-6  # axis-aligned and diagonal edges are reproduced exactly


def test_element_keeps_boundary_and_reproduces_a_linear_ramp(ramp):
    img = ramp((13, 11), offset=(0.1, 0.5, 0.2), d_row=(0.03, 0.0, 0.0), d_col=(0.02, -0.01, 0.0))
    mask = np.zeros((13, 11), bool)
    br, bc = boundary_pixels(1, 12, 2, 9)  # a clipped, non-square block
    mask[br, bc] = True
    for ldd in range(8):
        el = element_image(img, mask, 1, 12, 2, 9, ldd=ldd)
        np.testing.assert_allclose(el[1:13, 2:10], img[1:13, 2:10], atol=2e-6)


def test_constant_block_ties_go_to_lowest_index():
    y = np.full(32, 0.7)
    d = discrepancies(y, 0, 8, 0, 8)
    np.testing.assert_allclose(d, 0.0)
    assert least_discrepancy_direction(y, 0, 8, 0, 8) == 0


def test_ldd_sides_parallel_to_the_direction():
    # a one-pixel-high block: every boundary pixel's horizontal line runs along a
    # side; each is compared with the interpolation between that side's corners
    y = np.array([0.0, 1.0, 2.0, 2.0, 1.0, 0.0])  # top 0,1,2 ; bottom 2,1,0 (right to left)
    d = discrepancies(y, 0, 1, 0, 2)
    # top: (0,1) vs lerp(0, 2) = 1 -> 0; corners vs the other corner of their side -> 2 each
    assert np.isfinite(d).all() and d[0] == pytest.approx(8.0 / 6.0)
    # a thin vertical line entering through the top and bottom rows: horizontal
    # lines cannot carry it, so the vertical direction must win
    y = np.full(32, 0.3)
    y[4] = 1.2  # (0, 4)
    y[20] = 1.2  # (8, 4)
    d = discrepancies(y, 0, 8, 0, 8)
    assert d[4] == pytest.approx(0.0) and d[0] > 0.05
    assert least_discrepancy_direction(y, 0, 8, 0, 8) == 4


def test_ldd_corner_touching_lines_are_excluded():
    # for the diagonal directions, the lines through two opposite corners only
    # touch the block; a difference there is ignored by those directions
    y = np.zeros(32)
    y[8] = 1.0  # corner (0, 8): the 135-degree line through it only touches the block
    d = discrepancies(y, 0, 8, 0, 8)
    assert d[6] == pytest.approx(0.0)
    assert d[2] > 0.0


def test_discrepancies_validate_shape():
    with pytest.raises(ValueError, match="boundary_y must have shape"):
        discrepancies(np.zeros(10), 0, 8, 0, 8)


def seq_step(n=32, a=8, b=24, lo=0.2, hi=1.0):
    y = np.full(n, lo)
    y[a:b] = hi
    return y


def test_zero_order_single_edge_two_transitions():
    n, span, tb = zero_order(seq_step())
    assert n == 2 and span == (8, 23)
    assert tb == pytest.approx(0.6)


def test_zero_order_x_crossing_four_transitions():
    y = np.full(32, 0.2)
    y[2:10] = 1.0
    y[18:26] = 1.0
    n, span, _ = zero_order(y)
    assert n == 4 and span is None


def test_median_removes_one_pixel_spans():
    # spikes strong enough to survive the Bartlett filter above tb, but one pixel wide
    y = seq_step()
    y[30] = 1.7  # a bright one-pixel span in the dark part
    y[15] = -0.2  # a dark one-pixel span in the bright part
    n, span, _ = zero_order(y)
    assert n == 2 and span == (8, 23)


@pytest.mark.parametrize("base, spike", [(0.3, 1.2), (1.0, 0.1), (0.2, 0.9), (0.7, 0.05)])
def test_isolated_one_pixel_span_is_removed_whatever_the_rounding(base, spike):
    # the spike sets the extreme, so its filtered neighbours sit exactly on tb
    y = np.full(32, base, np.float32).astype(np.float64)
    y[5] = spike
    y[21] = spike
    assert zero_order(y)[0] == 0


def test_zero_order_noise_only_boundary_has_no_transitions():
    rng = np.random.default_rng(3)
    y = 0.5 * (1 + 0.02 * rng.standard_normal(32))  # contrast far below tc
    assert zero_order(y, tc=0.05)[0] == 0
    assert zero_order(y, tc=0.0)[0] > 2  # without the floor, noise makes spans


def test_object_test():
    assert object_test(np.array([1, 1, 2, 2, 2, 1]))  # two ids, two cyclic spans
    assert not object_test(np.array([1, 1, 2, 2, 3, 3]))  # three ids
    assert not object_test(np.array([1, 2, 1, 2]))  # two ids, four spans
    assert object_test(np.array([5, 5, 5]))


def test_tangent_difference():
    # straight horizontal edge: tangents along the chord
    assert tangent_difference([4, 0], [4, 1], [4, 8], [4, 7]) == pytest.approx(0.0)
    # a right-angle corner with the chord on the diagonal: each tangent is 45 degrees off
    m = tangent_difference([0, 4], [1, 4], [4, 8], [4, 7])
    assert m == pytest.approx(np.pi / 4)
    # an unknown tangent (NaN) does not contribute
    assert tangent_difference([0, 4], [np.nan, np.nan], [4, 8], [4, 7]) == pytest.approx(np.pi / 4)


def test_coons_patch_is_bilinear_when_only_the_corners_are_evaluated(ramp):
    rng = np.random.default_rng(3)
    img = rng.uniform(0.1, 2.0, (9, 12, 3)).astype(np.float32)
    mask = np.zeros((9, 12), bool)
    mask[[0, 0, 8, 8], [0, 11, 0, 11]] = True
    np.testing.assert_allclose(coons_image(img, mask, 0, 8, 0, 11), bilinear_image(img, mask, 0, 8, 0, 11),
                               atol=1e-6)


def test_coons_patch_reproduces_a_texture_along_the_columns_from_the_boundary():
    # f(r, c) = a(c) (1 + 0.1 r): linear along every column, so the Coons patch of the exact boundary is f
    c = np.arange(12)
    a = 1.0 + 0.5 * np.sin(c * np.pi / 3)
    r = np.arange(9)[:, None]
    img = np.repeat(((1.0 + 0.1 * r) * a[None, :])[..., None], 3, axis=2).astype(np.float32)
    mask = boundary_mask(12)[:9]
    mask[8] = True
    co = coons_image(img, mask, 0, 8, 0, 11)
    np.testing.assert_allclose(co, img, atol=1e-5)
    bl = bilinear_image(img, mask, 0, 8, 0, 11)
    assert np.abs(bl - img).max() > 0.3  # the corners alone lose the texture


def test_coons_patch_keeps_the_evaluated_boundary_and_interpolates_the_gaps():
    rng = np.random.default_rng(4)
    img = rng.uniform(0.1, 2.0, (9, 9, 3)).astype(np.float32)
    mask = np.zeros((9, 9), bool)
    mask[[0, 0, 8, 8, 0, 4], [0, 8, 0, 8, 4, 8]] = True  # corners, the top midpoint, the right midpoint
    co = coons_image(img, mask, 0, 8, 0, 8)
    np.testing.assert_array_equal(co[mask], img[mask])
    np.testing.assert_allclose(co[0, 2], 0.5 * (img[0, 0] + img[0, 4]), atol=1e-6)
    np.testing.assert_allclose(co[8, 2], 0.75 * img[8, 0] + 0.25 * img[8, 8], atol=1e-6)


@pytest.mark.parametrize("bh, bw", [(8, 8), (4, 4), (2, 2), (5, 8), (1, 3)])
def test_tabulated_geometry_paints_the_same_bits_as_the_direct_path(bh, bw):
    # the painters tabulate the element geometry once per block size; nothing may depend on the table
    from dcm import _kernels as K

    h = 8
    P = 2 * (bh + bw)
    rng = np.random.default_rng(3)
    seq = rng.random((P, 3)) * rng.choice([1e-3, 1.0, 1e3], size=(P, 1))
    sy = np.empty(P)
    K.luminance_seq(seq, P, sy)
    dtab, etab = K.geometry_tables(bh, bw, h)
    assert dtab.shape == (h, P, 8) and etab.shape == (h, max(bh - 1, 0) * max(bw - 1, 0), 7)
    direct = np.empty(h)
    K.discrepancy_kernel(0, bh, 0, bw, sy, h, direct)
    tabbed = np.empty(h)
    K.discrepancies_from(sy, P, h, dtab, tabbed)
    np.testing.assert_array_equal(tabbed, direct)
    assert K.least_index(tabbed, h) == K.ldd_index(0, bh, 0, bw, sy, h, np.empty(h))
    none8, none7 = np.empty((0, 0, 8)), np.empty((0, 0, 7))
    for j in range(h):
        # a block far from the origin: the geometry is block-relative, so the same table serves it
        r0, c0 = 813, 1271
        a = np.zeros((r0 + bh + 1, c0 + bw + 1, 3))
        b = np.zeros_like(a)
        K.paint_oriented(a, r0, r0 + bh, c0, c0 + bw, seq, P, sy, h, np.empty(h), j, bh, bw, dtab, etab)
        K.paint_oriented(b, r0, r0 + bh, c0, c0 + bw, seq, P, sy, h, np.empty(h), j, -1, -1, none8, none7)
        np.testing.assert_array_equal(a, b)
        c = np.zeros((bh + 1, bw + 1, 3))
        K.paint_oriented(c, 0, bh, 0, bw, seq, P, sy, h, np.empty(h), j, -1, -1, none8, none7)
        np.testing.assert_array_equal(a[r0:, c0:], c)


def test_geometry_is_not_tabulated_for_large_blocks():
    from dcm import _kernels as K

    dtab, etab = K.geometry_tables(64, 64, 8)
    assert dtab.shape[0] == 0 and etab.shape[0] == 0
