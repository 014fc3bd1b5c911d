"""DCM's residual tail (``tail``, :mod:`dcm.tail`): point samples where DCM's own image is furthest off."""

import numpy as np
import pytest

from dcm import DCMSampler
from dcm.blocks import tile_index
from dcm.tail import draw_batch, farthest_points, pull_push, residual_image, tile_range
from oracle import PixelOracle, Reference, SamplerError


def test_draw_batch_follows_the_weights_and_never_draws_a_zero():
    rng = np.random.default_rng(0)
    w = np.array([0.0, 1.0, 3.0, 0.0])
    firsts = np.array([draw_batch(w, 1, rng)[0] for _ in range(4000)])
    assert set(firsts) == {1, 2}
    assert abs(np.mean(firsts == 2) - 0.75) < 0.03
    np.testing.assert_array_equal(np.sort(draw_batch(w, 5, rng)), [1, 2])  # fewer live pixels than k: all of them
    two = draw_batch(np.ones(10), 4, rng)
    assert two.size == 4 and np.unique(two).size == 4


def test_residual_image_reproduces_a_ramp_from_a_wrong_base():
    # Delaunay-linear interpolation of a linear residual is exact, whatever the base was
    r, c = np.mgrid[0:17, 0:23]
    ramp = np.repeat((0.2 + 0.05 * r + 0.03 * c)[..., None], 3, axis=2).astype(np.float32)
    base = np.full_like(ramp, 0.7)
    mask = np.zeros(ramp.shape[:2], bool)
    mask[[0, 0, -1, -1], [0, -1, 0, -1]] = True
    mask[8, 11] = mask[3, 17] = True
    out = residual_image(base, ramp, mask)
    np.testing.assert_allclose(out, ramp, atol=1e-5)
    assert out.dtype == np.float32


def test_residual_image_keeps_evaluated_pixels_and_no_negative_radiance():
    base = np.zeros((9, 9, 3), np.float32)
    vals = np.zeros_like(base)
    mask = np.zeros((9, 9), bool)
    mask[[0, 0, 8, 8, 4], [0, 8, 0, 8, 4]] = True
    vals[0, 0] = -2.0  # a negative sample pulls its neighbours below 0 ...
    vals[4, 4] = 1.0
    out = residual_image(base, vals, mask)
    assert out[0, 0, 0] == -2.0  # ... evaluated pixels keep their values
    assert (np.delete(out.reshape(-1, 3), [0], axis=0) >= 0).all()
    assert out[4, 4, 0] == 1.0 and 0 < out[3, 3, 0] < 1.0


@pytest.mark.parametrize("shape", [(1026, 37), (17, 23), (1, 9), (9, 1), (1, 1), (2, 2)])
@pytest.mark.parametrize("gain", [True, False])
def test_residual_image_pull_push_is_the_unfused_fill_to_the_bit(shape, gain):
    # residual_image fuses pull_push's first and last levels with the residual and the correction; the result
    # must be the one of the residual image, pull_push and the composition done apart
    from dcm.tail import _GAIN_MAX, _PULL_LEVELS, _compose, _gain_residual

    rng = np.random.default_rng(3)
    base = rng.random(shape + (3,)).astype(np.float32)
    base[rng.random(shape) < 0.1] = 0.0  # black pixels: the relative residual is 0 there
    vals = (rng.random(shape + (3,)) * 2.0 - 0.2).astype(np.float32)
    mask = rng.random(shape) < 0.15
    mask.flat[0] = True
    if gain:
        eps = np.float32(1e-3 * max(float(base.mean()), 1e-12))
        res = _gain_residual(base, vals, mask, eps, np.float32(_GAIN_MAX))
    else:
        res = vals - base
    apart = _compose(base, pull_push(res, mask, levels=_PULL_LEVELS), vals, mask, gain)
    fused = residual_image(base, vals, mask, fill="pullpush", gain=gain)
    assert fused.dtype == np.float32
    assert fused.tobytes() == apart.tobytes()


def test_tile_range_of_a_step():
    luma = np.zeros((16, 16))
    luma[:, 12:] = 5.0
    tiles = tile_index(luma.shape, 8)
    np.testing.assert_array_equal(tile_range(luma, tiles, int(tiles.max()) + 1), [0.0, 5.0, 0.0, 5.0])


def _ramp_with_texture(shape=(64, 80)):
    """A smooth ramp with a textured square: DCM's image is right on the ramp and wrong in the square."""
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    img = np.repeat((0.5 + 0.004 * r + 0.003 * c)[..., None], 3, axis=2).astype(np.float32)
    sq = (r >= 16) & (r < 48) & (c >= 24) & (c < 56)
    img[sq] = np.random.default_rng(7).uniform(0.2, 2.0, (int(sq.sum()), 3)).astype(np.float32)
    return img, sq


def test_tail_begins_at_its_share_with_dcms_pixels_and_image_until_then():
    img, _ = _ramp_with_texture()
    n = img.size // 3
    at = int(round(0.10 * n))
    plain = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    tail = DCMSampler(tail=10).bind(PixelOracle(Reference(img)), seed=0)
    for k in (at // 3, at):
        plain.run_to(k)
        tail.run_to(k)
        np.testing.assert_array_equal(tail.oracle.mask, plain.oracle.mask)
        np.testing.assert_array_equal(tail.reconstruct(), plain.reconstruct())
    tail.run_to(at + 1)
    assert tail.stage_marks["start_tail"] == at and tail._tail is not None


def test_tail_samples_where_dcm_is_wrong():
    img, sq = _ramp_with_texture()
    n = img.size // 3
    s = DCMSampler(tail=10).bind(PixelOracle(Reference(img)), seed=0)
    s.run_to(int(0.10 * n))
    before = s.oracle.mask.copy()
    err_before = np.abs(s.reconstruct() - img).mean()
    s.run_to(int(0.30 * n))
    new = s.oracle.mask & ~before
    share = new[sq].sum() / new.sum()
    assert share > 1.5 * sq.mean()  # the square is 20% of the image
    assert np.abs(s.reconstruct() - img).mean() < err_before


@pytest.mark.parametrize("share", [1.0, 0.5, "auto"])
def test_tail_order_does_not_depend_on_the_steps(share):
    img, _ = _ramp_with_texture()
    n = img.size // 3
    one = DCMSampler(tail=6, tail_share=share).bind(PixelOracle(Reference(img)), seed=3)
    one.run_to(n // 2)
    many = DCMSampler(tail=6, tail_share=share).bind(PixelOracle(Reference(img)), seed=3)
    while many.oracle.n_evaluated < n // 2:
        many.step(min(37, n // 2 - many.oracle.n_evaluated))
    np.testing.assert_array_equal(one.oracle.mask, many.oracle.mask)
    np.testing.assert_array_equal(one.reconstruct(), many.reconstruct())


@pytest.mark.parametrize("share", [1.0, 0.5, "auto"])
def test_tail_ends_exact(share):
    img, _ = _ramp_with_texture((21, 35))
    s = DCMSampler(tail=8, tail_share=share).bind(PixelOracle(Reference(img)), seed=0)
    s.run_to(img.size // 3)
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), img)


def test_a_shared_tail_keeps_dcms_schedule_going():
    img, _ = _ramp_with_texture()
    n = img.size // 3
    frozen = DCMSampler(tail=6, tail_share=1).bind(PixelOracle(Reference(img)), seed=0)
    shared = DCMSampler(tail=6, tail_share=0.5).bind(PixelOracle(Reference(img)), seed=0)
    for s in (frozen, shared):
        s.run_to(int(0.3 * n))
    tail_px = shared._tail_mask.sum()
    assert 0.4 < tail_px / (int(0.3 * n) - shared.stage_marks["start_tail"]) < 0.6
    assert frozen._tail_mask.sum() == int(0.3 * n) - frozen.stage_marks["start_tail"]
    assert len(shared.stage_marks) > len(frozen.stage_marks)  # DCM's own iterations went on


@pytest.mark.parametrize("bad", [0, 1.5])
def test_tail_share_is_checked(bad):
    with pytest.raises(SamplerError, match="tail_share"):
        DCMSampler(tail_share=bad)


@pytest.mark.parametrize("bad", [-1, 101, "x"])
def test_tail_is_checked(bad):
    with pytest.raises(SamplerError, match="tail"):
        DCMSampler(tail=bad)


@pytest.mark.parametrize("bad", [-0.5, "x"])
def test_tail_explore_is_checked(bad):
    with pytest.raises(SamplerError, match="tail_explore"):
        DCMSampler(tail_explore=bad)


def test_explore_draws_in_flat_tiles_once_the_tail_has_seen_residuals():
    # residuals seen in one tile only: without explore the flat tiles weigh only the floor, so the
    # batch stays in the textured tile; with it they weigh the mean residual seen so far
    from dcm.tail import Tail
    H, W = 16, 32
    base = np.zeros((H, W, 3), np.float32)
    base[:8, :8] = 0.5
    mask = np.zeros((H, W), bool)
    mask[::8, ::8] = True
    tiles = tile_index((H, W), 8)
    flat = np.flatnonzero(~mask & (tiles == tiles[0, 0]))[:20]
    shares = {}
    for explore in (0.0, 1.0):
        t = Tail(base, mask, tile=8, err_pow=1.5, gap_pow=2.0, batch=30, explore=explore)
        t.record(flat, np.full((flat.size, 3), 0.9, np.float32))
        m = mask.copy()
        m.ravel()[flat] = True
        drawn = t.next_batch(m, np.random.default_rng(0))
        shares[explore] = np.mean(tiles.ravel()[drawn] != tiles[0, 0])
    assert shares[0.0] == 0.0
    assert shares[1.0] > 0.5


def test_explore_zero_is_the_plain_tail():
    img, _ = _ramp_with_texture()
    n = img.size // 3
    a = DCMSampler(tail=6).bind(PixelOracle(Reference(img)), seed=1)
    b = DCMSampler(tail=6, tail_explore=0).bind(PixelOracle(Reference(img)), seed=1)
    c = DCMSampler(tail=6, tail_explore=1).bind(PixelOracle(Reference(img)), seed=1)
    for s in (a, b, c):
        s.run_to(int(0.3 * n))
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    assert (a.oracle.mask != c.oracle.mask).any()


def test_pull_push_is_exact_at_known_pixels_and_on_a_constant():
    rng = np.random.default_rng(1)
    vals = rng.uniform(0, 3, (37, 53, 3)).astype(np.float32)
    mask = rng.random((37, 53)) < 0.1
    out = pull_push(vals, mask)
    np.testing.assert_array_equal(out[mask], vals[mask])
    const = np.full_like(vals, 0.25)
    np.testing.assert_allclose(pull_push(const, mask), const, rtol=1e-6)
    one = np.zeros((37, 53), bool)
    one[5, 7] = True
    np.testing.assert_allclose(pull_push(vals, one), np.broadcast_to(vals[5, 7], vals.shape), rtol=1e-6)


def test_pull_push_follows_a_ramp_between_its_samples():
    r, c = np.mgrid[0:64, 0:64]
    ramp = np.repeat((0.01 * r + 0.02 * c)[..., None], 3, axis=2).astype(np.float32)
    mask = np.random.default_rng(2).random((64, 64)) < 0.1
    err = np.abs(pull_push(ramp, mask) - ramp).mean()
    assert err < 0.05 * np.abs(ramp - ramp.mean()).mean()


def test_both_residual_fills_end_close():
    img, _ = _ramp_with_texture()
    n = img.size // 3
    out = {}
    for fill in ("linear", "pullpush"):
        s = DCMSampler(tail=6, tail_fill=fill).bind(PixelOracle(Reference(img)), seed=0)
        s.run_to(int(0.3 * n))
        out[fill] = np.abs(s.reconstruct() - img).mean()
    assert out["pullpush"] < 1.25 * out["linear"]


@pytest.mark.parametrize("judge", ["residual", "current", "change"])
def test_auto_share_stays_in_its_bounds_and_moves(judge):
    img, _ = _ramp_with_texture((96, 120))
    n = img.size // 3
    s = DCMSampler(tail=6, tail_share="auto", tail_judge=judge).bind(PixelOracle(Reference(img)), seed=0)
    shares = []
    while s.oracle.n_evaluated < int(0.4 * n):
        s.step(n // 200)
        if s._tail is not None:
            shares.append(s._share)
    assert all(0.2 <= x <= 0.9 for x in shares)
    assert len(set(shares)) > 2  # it follows the residuals, not a constant
    with pytest.raises(SamplerError, match="tail_share"):
        DCMSampler(tail_share="always")


def _corner_grid(H, W):
    """A black base, its 8-pixel corner grid evaluated, and the 8x8 tile of each pixel."""
    mask = np.zeros((H, W), bool)
    mask[::8, ::8] = True
    return np.zeros((H, W, 3), np.float32), mask, tile_index((H, W), 8)


def test_track_forgets_a_tile_once_the_image_is_right_there():
    # the base is wrong by 1 in tile 0; a batch whose prediction was already right there takes its weight away
    from dcm.tail import Tail
    base, mask, tiles = _corner_grid(16, 16)
    flat = np.flatnonzero(~mask & (tiles == tiles[0, 0]))[:10]
    vals = np.ones((flat.size, 3), np.float32)
    plain = Tail(base, mask, tile=8, err_pow=1.5, gap_pow=0.0, batch=5)
    track = Tail(base, mask, tile=8, err_pow=1.5, gap_pow=0.0, batch=5)
    for t in (plain, track):
        t.record(flat[:5], vals[:5])
    plain.record(flat[5:], vals[5:])
    track.record(flat[5:], vals[5:], pred=vals[5:])
    assert plain.err_sum[tiles[0, 0]] / plain.err_n[tiles[0, 0]] == pytest.approx(1.0, rel=1e-6)
    assert track.err_sum[tiles[0, 0]] == 0.0 and track.err_n[tiles[0, 0]] == 5
    assert plain.last_err == track.last_err  # the share rule still sees the residual against the base


def test_farthest_points_fill_the_widest_holes_first():
    # on a corner grid of spacing 8, the widest holes are the cells' centres: one per cell, none evaluated
    mask = np.zeros((17, 25), bool)
    mask[::8, ::8] = True
    far = farthest_points(mask, 6, passes=1)
    r, c = np.divmod(far, 25)
    assert sorted(zip(r // 8, c // 8)) == [(i, j) for i in range(2) for j in range(3)]
    assert np.all(r % 8 == 4) and np.all(c % 8 == 4)
    assert not mask.ravel()[far].any()
    assert farthest_points(mask, 0).size == 0


def test_tail_spread_takes_its_share_by_coverage():
    from dcm.tail import Tail
    base, mask, tiles = _corner_grid(32, 32)
    base[:4, :8] = 0.5  # the only tile with a range: the weighted draw goes there
    t = Tail(base, mask, tile=8, err_pow=1.5, gap_pow=2.0, batch=32, spread=0.5)
    q = t.next_batch(mask, np.random.default_rng(0))
    assert q.size == 32 and np.unique(q).size == 32
    outside = tiles.ravel()[q] != tiles[0, 0]
    assert outside[:16].sum() >= 14 and outside[16:].sum() == 0


def test_tone_weighs_residuals_in_log_1_plus_luminance_over_the_mean():
    # the same 50 % error in a dark half (0.5) and a bright one (50): in luminance the bright tile weighs
    # 100 times more; in log(1 + L / mean) the bright one is compressed, so the ratio is the logs' ratio
    from dcm.tail import Tail
    H, W = 16, 32
    base = np.zeros((H, W, 3), np.float32)
    base[:, :16] = 0.5
    base[:, 16:] = 50.0
    mask = np.zeros((H, W), bool)
    mask[::8, ::8] = True
    tiles = tile_index((H, W), 8)
    dark = np.flatnonzero(~mask & (tiles == tiles[0, 0]))[:4]
    bright = np.flatnonzero(~mask & (tiles == tiles[0, 16]))[:4]
    flat = np.concatenate([dark, bright])
    vals = 1.5 * base.reshape(-1, 3)[flat]
    mu = 25.25  # the base's mean luminance (LUMA sums to 1)
    want = {False: 0.01, True: (np.log1p(0.75 / mu) - np.log1p(0.5 / mu)) / (np.log1p(75 / mu) - np.log1p(50 / mu))}
    for tone in (False, True):
        t = Tail(base, mask, tile=8, err_pow=1.5, gap_pow=0.0, batch=8, tone=tone)
        t.record(flat, vals)
        est = t.err_sum / np.maximum(t.err_n, 1)
        assert est[tiles[0, 0]] / est[tiles[0, 16]] == pytest.approx(want[tone], rel=1e-4)
        # the share rule still compares luminance residuals
        assert t.last_err == pytest.approx(0.5 * (0.25 + 25.0), rel=1e-5)
    assert want[True] > 3 * want[False]


def test_tone_and_judge_off_are_the_plain_tail_and_on_move_it():
    img, _ = _ramp_with_texture((96, 120))
    img[:, :40] *= 0.01  # a dark third, where tone moves the draw
    n = img.size // 3
    masks = {}
    for spec in ({}, {"tail_tone": False, "tail_judge": "residual"}, {"tail_tone": True}, {"tail_judge": "change"},
                 {"tail_judge": "current"}):
        s = DCMSampler(tail=6, **spec).bind(PixelOracle(Reference(img)), seed=1)
        s.run_to(int(0.3 * n))
        masks[tuple(spec.items())] = s.oracle.mask.copy()
    plain = masks[()]
    np.testing.assert_array_equal(masks[(("tail_tone", False), ("tail_judge", "residual"))], plain)
    assert (masks[(("tail_tone", True),)] != plain).sum() > 0.01 * n
    assert (masks[(("tail_judge", "change"),)] != plain).sum() > 0.01 * n
    assert (masks[(("tail_judge", "current"),)] != plain).sum() > 0.01 * n
    with pytest.raises(SamplerError, match="tail_judge"):
        DCMSampler(tail_judge="both")


def test_fine_follows_the_residual_inside_a_tile():
    # one 8x8 tile whose residuals are all in its top-left 4x4 quarter: the plain tail spreads its draw over
    # the whole tile, the fine one keeps it in that quarter, whose mean is (4 * 1 + 2 * 0.5) / (4 + 2)
    from dcm.tail import Tail
    H, W = 16, 16
    base, mask, _ = _corner_grid(H, W)
    r, c = np.array([1, 1, 2, 2, 1, 2, 5, 6]), np.array([1, 2, 1, 2, 5, 6, 1, 6])
    flat = r * W + c
    vals = np.zeros((8, 3), np.float32)
    vals[:4] = 1.0  # the four in the top-left quarter are off by 1, the other four are right
    quarter = np.zeros((H, W), bool)
    quarter[:4, :4] = True
    share = {}
    for fine in (False, True):
        t = Tail(base, mask, tile=8, err_pow=4.0, gap_pow=0.0, batch=8, fine=fine)
        t.record(flat, vals)
        m = mask.copy()
        m.ravel()[flat] = True
        q = t.next_batch(m, np.random.default_rng(0))
        share[fine] = quarter.ravel()[q].mean()
        if fine:
            _, _, fsum, fn = t.fine[0]
            assert fsum.sum() == pytest.approx(4.0) and fn.sum() == 8
            assert (fsum[0] + 2 * 0.5) / (fn[0] + 2) == pytest.approx(5 / 6)
    assert share[True] > share[False] + 0.2
