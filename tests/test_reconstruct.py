import numpy as np
import pytest

from oracle import SamplerError
from oracle.reconstruct import linear_fill, nearest_fill

PLANE = {"offset": (0.5, 2.0, 0.1), "d_row": (0.01, -0.03, 0.0), "d_col": (0.02, 0.0, 0.005)}


def test_linear_reproduces_a_plane_inside_the_hull_and_never_nan(ramp):
    shape = (40, 57)
    img = ramp(shape, **PLANE)
    rng = np.random.default_rng(0)
    flat = rng.choice(shape[0] * shape[1], 150, replace=False)
    # The four corners make the hull the whole image, so every pixel is interpolated.
    flat = np.union1d(flat, [0, shape[1] - 1, (shape[0] - 1) * shape[1], shape[0] * shape[1] - 1])
    rows, cols = np.divmod(flat, shape[1])
    out = linear_fill(rows, cols, img[rows, cols], shape)
    assert out.dtype == np.float32 and np.isfinite(out).all()
    np.testing.assert_allclose(out, img, atol=2e-5)


def test_linear_on_a_regular_grid_is_bilinear_exact_for_planes(ramp):
    shape = (33, 41)
    img = ramp(shape, **PLANE)
    g = np.zeros(shape, bool)
    g[::4, ::4] = True
    g[-1, ::4] = g[::4, -1] = g[-1, -1] = True
    rows, cols = np.nonzero(g)
    np.testing.assert_allclose(linear_fill(rows, cols, img[rows, cols], shape), img, atol=2e-5)


def test_outside_the_hull_takes_the_nearest_sample():
    shape = (10, 10)
    rows, cols = np.array([2, 2, 5]), np.array([2, 5, 2])
    vals = np.array([[1, 1, 1], [2, 2, 2], [3, 3, 3]], np.float32)
    out = linear_fill(rows, cols, vals, shape)
    np.testing.assert_array_equal(out[0, 0], vals[0])
    np.testing.assert_array_equal(out[9, 0], vals[2])
    np.testing.assert_array_equal(out[0, 9], vals[1])
    np.testing.assert_allclose(out[3, 3], [2.0] * 3, atol=1e-6)  # inside: weights 1/3 each


def test_known_pixels_kept_exactly_and_degenerate_sets_fall_back():
    shape = (6, 7)
    rows, cols = np.array([1, 3, 5]), np.array([1, 3, 5])  # collinear
    vals = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    for fill in (linear_fill, nearest_fill):
        out = fill(rows, cols, vals, shape)
        np.testing.assert_array_equal(out[rows, cols], vals)
        assert np.isfinite(out).all()
    np.testing.assert_array_equal(linear_fill(rows, cols, vals, shape), nearest_fill(rows, cols, vals, shape))


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.array([0.5]), np.array([0]), np.ones((1, 3)), (4, 4)), "integer"),
        ((np.array([0]), np.array([0]), np.ones((2, 3)), (4, 4)), "same length"),
        ((np.array([4]), np.array([0]), np.ones((1, 3)), (4, 4)), "outside"),
        ((np.array([], int), np.array([], int), np.ones((0, 3)), (4, 4)), "zero samples"),
        ((np.array([0]), np.array([0]), np.ones((1, 3)), (0, 4)), "positive sides"),
    ],
)
def test_bad_input_is_named(args, match):
    with pytest.raises(SamplerError, match=match):
        linear_fill(*args)
