import numpy as np
import pytest

from oracle import BudgetExceeded, InvalidReference, OracleError, PixelOracle, Reference


def test_counts_distinct_pixels_and_requests(scene_like):
    o = PixelOracle(scene_like())
    rgb, ids = o.evaluate(np.array([1, 1, 2]), np.array([3, 3, 4]))
    assert rgb.shape == (3, 3) and rgb.dtype == np.float32
    assert ids.dtype == np.uint32
    assert (o.n_evaluated, o.n_requests, o.n_calls) == (2, 3, 1)
    o.evaluate(np.array([2]), np.array([4]))  # repeat: free
    assert (o.n_evaluated, o.n_requests) == (2, 4)
    assert o.mask.sum() == 2 and o.mask[1, 3] and o.mask[2, 4]


def test_values_are_the_reference(scene_like):
    ref = scene_like()
    o = PixelOracle(ref)
    rows, cols = np.array([0, 5, 36]), np.array([0, 52, 7])
    rgb, ids = o.evaluate(rows, cols)
    np.testing.assert_array_equal(rgb, ref.radiance[rows, cols])
    np.testing.assert_array_equal(ids, ref.ids[rows, cols])
    np.testing.assert_array_equal(o.recall(rows, cols), rgb)


@pytest.mark.parametrize(
    "rows, cols, match",
    [
        (np.array([0.5]), np.array([1]), "integers"),
        (np.array([True]), np.array([1]), "integers"),
        (np.array([-1]), np.array([1]), "rows out of range"),
        (np.array([37]), np.array([1]), "rows out of range"),
        (np.array([0]), np.array([53]), "cols out of range"),
        (np.array([0, 1]), np.array([1]), "same shape"),
    ],
)
def test_refuses_bad_coordinates(rows, cols, match, scene_like):
    o = PixelOracle(scene_like())
    with pytest.raises(OracleError, match=match):
        o.evaluate(rows, cols)
    assert o.n_evaluated == 0 and o.n_requests == 0


def test_budget_and_limit(scene_like):
    o = PixelOracle(scene_like(), budget=5)
    o.evaluate(np.arange(3), np.zeros(3, int))
    assert o.remaining == 2
    with pytest.raises(BudgetExceeded):
        o.evaluate(np.arange(3, 6), np.zeros(3, int))
    assert o.n_evaluated == 3  # nothing evaluated by a refused request
    o.evaluate(np.arange(3), np.zeros(3, int))  # repeats cost nothing
    with o.limit(1):
        assert o.remaining == 1
        with pytest.raises(BudgetExceeded):
            o.evaluate(np.array([10, 11]), np.array([0, 0]))
        o.evaluate(np.array([10]), np.array([0]))
    assert o.remaining == 1


def test_frozen_refuses_and_recall_needs_evaluated_pixels(scene_like):
    o = PixelOracle(scene_like())
    with o.frozen():
        with pytest.raises(OracleError, match="reconstruct"):
            o.evaluate(np.array([0]), np.array([0]))
    with pytest.raises(OracleError, match="never evaluated"):
        o.recall(np.array([0]), np.array([0]))


def test_mask_is_read_only_and_reference_hidden(scene_like):
    o = PixelOracle(scene_like())
    with pytest.raises(ValueError):
        o.mask[0, 0] = True
    assert not any(isinstance(v, Reference) for k, v in vars(o).items() if not k.startswith("_"))


def test_nonfinite_reference_refused_with_count():
    img = np.ones((4, 5, 3), np.float32)
    img[0, 0, 0] = np.nan
    img[1, 1] = np.inf
    with pytest.raises(InvalidReference, match=r"1 NaN, 3 Inf, in 2 pixels"):
        PixelOracle(Reference(img))


def test_confidence_needs_noisy_oracle(scene_like):
    o = PixelOracle(scene_like())
    with pytest.raises(OracleError, match="noisy oracle"):
        o.evaluate(np.array([0]), np.array([0]), confidence=4)


def test_reference_shape_checks():
    with pytest.raises(InvalidReference, match="radiance must be"):
        Reference(np.zeros((4, 5)))
    with pytest.raises(InvalidReference, match="lines must have shape"):
        Reference(np.zeros((4, 5, 3)), lines=np.zeros((5, 4), bool))
