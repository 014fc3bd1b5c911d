"""End-to-end DCM runs on synthetic references with known answers."""

import numpy as np
import pytest

from dcm import DCMSampler
from dcm.elements import EDGE, LAZY, element_image
from oracle import InvalidReference, OracleError, PixelOracle, Reference, SamplerError

LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)


def rgb(v, tint=(1.0, 0.9, 0.8)):
    return (np.asarray(v, np.float32)[..., None] * np.asarray(tint, np.float32)).astype(np.float32)


def run(img, budget=None, seed=0, ids=None, lines=None, **params):
    ref = Reference(img, ids=ids, lines=lines)
    s = DCMSampler(**params).bind(PixelOracle(ref), seed=seed)
    if budget is not None:
        s.run_to(budget)
    return s


def rel_l1(a, b):
    return float(np.abs(a - b).sum() / np.abs(b).sum())


@pytest.mark.parametrize("shape", [(37, 53), (2, 2), (3, 17), (9, 9), (16, 16), (41, 8)])
def test_full_run_equals_reference_any_size(shape):
    rng = np.random.default_rng(1)
    img = rng.uniform(0.0, 2.0, shape + (3,)).astype(np.float32)
    s = run(img)
    s.run_to(img.shape[0] * img.shape[1])
    assert s.finished and s.oracle.n_evaluated == img.shape[0] * img.shape[1]
    out = s.reconstruct()
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, img)


def test_constant_image_exact_at_every_checkpoint():
    img = rgb(np.full((37, 53), 0.6))
    s = run(img)
    for b in (4, 10, 30, 60, 120, 300, 1000):
        s.run_to(b)
        np.testing.assert_allclose(s.reconstruct(), img, rtol=0, atol=1e-6)


def test_linear_ramp_exact_at_every_checkpoint(ramp):
    img = ramp((45, 61))
    s = run(img)
    n = img.shape[0] * img.shape[1]
    for b in (4, 9, 20, 40, 64, 100, 200, 400, 800, 1500, n):
        s.run_to(b)
        np.testing.assert_allclose(s.reconstruct(), img, rtol=0, atol=2e-6, err_msg=f"at {b} px, stage {s.stage}")


def test_counts_monotone_exact_and_within_budget(ramp):
    img = ramp((33, 47)) + rgb(np.where(np.add.outer(np.arange(33), np.arange(47)) > 40, 0.5, 0.0))
    s = run(img)
    n = img.shape[0] * img.shape[1]
    last = 0
    for pct in (1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 50, 100):
        target = int(np.ceil(pct / 100 * n))
        spent = s.step(target - last)
        assert spent <= target - last
        assert s.oracle.n_evaluated == target or s.finished
        assert s.oracle.n_evaluated >= last
        last = s.oracle.n_evaluated
    assert s.finished


def test_budget_exceeded_never_raised_with_small_steps(ramp):
    img = ramp((25, 30)) * rgb(np.where(np.arange(30)[None, :] > 13, 1.0, 0.3) * np.ones((25, 1)))
    ref = Reference(img)
    o = PixelOracle(ref, budget=600)
    s = DCMSampler().bind(o, seed=0)
    while o.n_evaluated < 600:
        assert s.step(7) <= 7
    assert s.step(5) == 0  # the oracle's budget is spent


def test_same_seed_same_result_and_seed_changes_order():
    rng = np.random.default_rng(5)
    img = rgb(rng.uniform(0.1, 1.0, (40, 40)))
    a = run(img, 300, seed=3)
    b = run(img, 300, seed=3)
    np.testing.assert_array_equal(a.reconstruct(), b.reconstruct())
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    # the seed orders a partial subdivision level, and edge blocks of equal rank
    assert not np.array_equal(run(img, 20, seed=3).oracle.mask, run(img, 20, seed=4).oracle.mask)
    r3, r4 = run(img, 300, seed=3, order="random"), run(img, 300, seed=4, order="random")
    assert not np.array_equal(r3.oracle.mask, r4.oracle.mask)


def test_stage_marks_in_order_and_subdivision_cost(ramp):
    img = ramp((37, 53))
    s = run(img)
    s.run_to(img.shape[0] * img.shape[1])
    m = s.stage_marks
    # lattice 0, 8, ..., 32, 36 by 0, 8, ..., 48, 52: 6 x 8 corners
    assert m["end_subdivision"] == 6 * 8
    order = ["end_subdivision", "end_8x8_boundaries", "end_4x4_edge_blocks", "end_4x4_blocks",
             "end_2x2_blocks", "end_1x1_blocks"]
    assert [m[k] for k in order] == sorted(m[k] for k in order)
    assert s.stage == "done"


def test_checkpoint_inside_subdivision_is_valid_and_improves(ramp):
    rng = np.random.default_rng(2)
    H, W = 70, 90
    img = ramp((H, W)) + rgb(np.where((np.arange(H)[:, None] - 35) ** 2 + (np.arange(W)[None, :] - 45) ** 2 < 400, 0.8, 0))
    img = img + 0.001 * rng.standard_normal(img.shape).astype(np.float32)
    s = run(img)
    errs = []
    for b in (3, 4, 7, 12, 25, 50, 80, 100):
        s.run_to(b)
        assert s.stage == "subdivision"
        out = s.reconstruct()
        assert out.shape == img.shape and np.isfinite(out).all()
        m = s.oracle.mask
        np.testing.assert_array_equal(out[m], img[m])
        errs.append(rel_l1(out, img))
    assert errs[-1] < errs[1]


def scene(H=96, W=128, seed=0):
    from studies.dcm_speed import scene_like

    return scene_like((H, W), seed=seed)


def test_error_decreases_over_budget():
    ref = scene()
    s = DCMSampler().bind(PixelOracle(ref), seed=0)
    n = ref.radiance.shape[0] * ref.radiance.shape[1]
    errs = []
    for pct in (2, 4, 8, 16, 32, 64):
        s.run_to(int(pct / 100 * n))
        errs.append(rel_l1(s.reconstruct(), ref.radiance))
    for a, b in zip(errs, errs[1:]):
        assert b <= a * 1.1  # roughly monotone
    assert errs[-1] < 0.5 * errs[0]


def test_beats_random_nearest_and_bilinear_at_six_percent():
    from oracle.reconstruct import linear_fill, nearest_fill

    ref = scene(192, 288, seed=1)
    img = ref.radiance
    H, W = img.shape[:2]
    n = int(0.06 * H * W)
    s = DCMSampler().bind(PixelOracle(ref), seed=0)
    s.run_to(n)
    e_dcm = rel_l1(s.reconstruct(), img)
    flat = np.random.default_rng(0).permutation(H * W)[:n]
    r, c = np.divmod(flat, W)
    e_near = rel_l1(nearest_fill(r, c, img[r, c], (H, W)), img)
    e_lin = rel_l1(linear_fill(r, c, img[r, c], (H, W)), img)
    # bilinear from a regular grid with the same count
    step = int(np.floor(np.sqrt(H * W / n)))
    gr = np.unique(np.r_[np.arange(0, H, step), H - 1])
    gc = np.unique(np.r_[np.arange(0, W, step), W - 1])
    R, C = np.meshgrid(gr, gc, indexing="ij")
    e_grid = rel_l1(linear_fill(R.ravel(), C.ravel(), img[R.ravel(), C.ravel()], (H, W)), img)
    assert e_dcm < 0.75 * min(e_near, e_lin, e_grid), (e_dcm, e_near, e_lin, e_grid)


# -- the paper's cases ------------------------------------------------------------------------


def two_blocks(v):
    """A 17x17 image: 2x2 elementary blocks; features are drawn in the top-left block [0, 8]^2."""
    return rgb(v)


def test_x_crossing_fails_zero_order():
    rr, cc = np.mgrid[0:17, 0:17]
    v = np.where((rr - 4.3) * (cc - 3.8) > 0, 1.0, 0.2)  # two bright quadrants, two dark
    s = run(two_blocks(v), 17 * 17 // 3, first_order=False)
    lv = s._levels[0]
    assert s.counts["zero_order_fail_8"] >= 1
    assert lv.complex[0]


def test_corner_fails_first_order_not_zero_order():
    rr, cc = np.mgrid[0:17, 0:17]
    v = np.where((rr <= 4) & (cc <= 4), 1.0, 0.2)  # a square corner of a bright region at (4, 4)
    v = np.where((rr <= 8) & (cc <= 8), v, 0.2)
    s = run(two_blocks(v), 120)
    lv = s._levels[0]
    assert lv.tested[0] and lv.complex[0]
    assert s.counts["zero_order_fail_8"] == 0
    assert s.counts["first_order_fail_8"] >= 1
    # the tangent evaluations count: pixels on the inner layer were evaluated
    inner = s.oracle.mask[1, 1:8].any() or s.oracle.mask[1:8, 1].any() or s.oracle.mask[7, 1:8].any() or s.oracle.mask[1:8, 7].any()
    assert inner and s.counts["first_order_evals_8"] > 0


def test_first_order_failures_get_their_cross_while_others_are_still_tested():
    # 25 blocks with a square corner (fails only the first-order test) on a 9x9 grid of blocks
    n = 9
    rr, cc = np.mgrid[0 : 8 * n + 1, 0 : 8 * n + 1]
    bi, bj = rr // 8, cc // 8
    v = np.where((bi % 2 == 0) & (bj % 2 == 0) & (rr % 8 <= 4) & (cc % 8 <= 4) & (rr < 8 * n) & (cc < 8 * n),
                 1.0, 0.2)
    s = run(rgb(v))
    corners = [(8 * i, 8 * j) for i in range(0, n, 2) for j in range(0, n, 2)]

    def inner_started(r0, c0):
        m = s.oracle.mask
        return m[r0 + 1, c0 + 1 : c0 + 8].any() or m[r0 + 1 : r0 + 8, c0 + 1].any()

    seen = False
    while "end_8x8_boundaries" not in s.stage_marks:
        s.step(4)
        crossed = [s.oracle.mask[r0 + 4, c0 + 4] for r0, c0 in corners]
        if any(crossed):
            seen = not all(inner_started(r0, c0) for r0, c0 in corners)
            break
    assert seen
    # the crossed blocks failed the first-order test of an early slice
    lv = s._levels[0]
    crossed = [np.nonzero((lv.r0 == r0) & (lv.c0 == c0))[0][0] for r0, c0 in corners if s.oracle.mask[r0 + 4, c0 + 4]]
    assert lv.complex[crossed].all() and s.counts["first_order_fail_8"] >= len(crossed)


def antialiased(inside, H, W, lo=0.2, hi=1.0, ss=8):
    """Pixel-area coverage of the region ``inside(r, c)``, like a box-filtered render."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    rr = np.arange(H)[:, None, None, None] + o[None, None, :, None]
    cc = np.arange(W)[None, :, None, None] + o[None, None, None, :]
    cov = inside(rr, cc).mean(axis=(2, 3))
    return lo + (hi - lo) * cov


@pytest.mark.parametrize("deg", [0, 10, 22.5, 30, 45, 60, 63.4, 80, 100, 135, 160])
def test_straight_antialiased_edges_pass_all_tests(deg):
    a = np.deg2rad(deg)
    dr, dc = -np.sin(a), np.cos(a)  # edge direction through (4.2, 3.9)
    v = antialiased(lambda r, c: dr * (c - 3.9) - dc * (r - 4.2) > 0, 17, 17)
    s = run(two_blocks(v), 17 * 17 // 2)
    lv = s._levels[0]
    assert lv.kind[0] == EDGE and lv.tested[0] and not lv.complex[0]


def three_regions():
    rr, cc = np.mgrid[0:17, 0:17]
    ids = np.where(cc < 4, 1, np.where(rr < 4, 2, 3)).astype(np.uint32)
    v = np.choose(ids - 1, [0.2, 0.2, 1.0])  # ids 1 and 2 look alike: only ids tell them apart
    return two_blocks(v), ids


def test_three_regions_fail_object_test():
    img, ids = three_regions()
    s = run(img, 150, ids=ids, first_order=False)
    assert s.counts["object_fail_8"] >= 1 and s._levels[0].complex[0]
    s = run(img, 150, ids=ids, first_order=False, use_ids=False)
    assert s.counts.get("object_fail_8", 0) == 0 and not s._levels[0].complex[0]
    assert "use_ids=False: object test off" in s.notes


def test_one_pixel_noise_on_the_boundary_keeps_a_block_simple():
    a = np.deg2rad(80)
    dr, dc = -np.sin(a), np.cos(a)
    v = antialiased(lambda r, c: dr * (c - 3.9) - dc * (r - 4.2) > 0, 17, 17)
    # Monte Carlo outliers one pixel wide; the Bartlett filter keeps them
    # across tb, the median filter removes them. (A firefly far above the
    # edge contrast would also set tb itself: the paper's test has no answer
    # to that, the reference's spp must keep them out.)
    v[2, 8] = 1.2  # bright, on the right side (evaluated at spacing 2)
    v[7, 0] = 0.0  # dark, on the left side (evaluated at spacing 1, seen by the recheck)
    s = run(two_blocks(v), 17 * 17 // 2)
    lv = s._levels[0]
    assert lv.kind[0] == EDGE and lv.tested[0] and not lv.complex[0]
    assert s.counts["zero_order_fail_8"] == 0


def thin_line_image():
    H, W = 33, 33
    v = np.full((H, W), 0.3)
    v[:, 12] = 1.2  # a one-pixel vertical line between the corner columns 8 and 16
    lines = np.zeros((H, W), bool)
    lines[:, 12] = True
    return rgb(v), lines


def test_thin_line_found_with_line_buffer_only():
    img, lines = thin_line_image()
    a = run(img, lines=lines)
    b = run(img)
    for s in (a, b):
        while "end_8x8_boundaries" not in s.stage_marks:
            s.step(1)
    ea = np.abs(a.reconstruct() - img)[:, 12].mean()
    eb = np.abs(b.reconstruct() - img)[:, 12].mean()
    assert a.counts["edge_8"] == 4 and b.counts["edge_8"] == 0
    assert not a._levels[0].complex.any()  # a one-pixel span on the boundary is not a second edge
    assert ea < 1e-6  # boundary pixels on the line + LDD along it reproduce it
    assert eb > 0.8  # without the buffer the line is invisible to 8x8 corners
    assert "no line buffer: visible-line classification off" in b.notes
    # later iterations recover it without the buffer: 4x4 corners fall on column 12
    b.run_to(b.stage_marks["end_8x8_boundaries"] + 400)
    while "end_4x4_blocks" not in b.stage_marks:
        b.step(1)
    assert np.abs(b.reconstruct() - img)[:, 12].mean() < 1e-6


def lazy_image(blob):
    rr, cc = np.mgrid[0:17, 0:17]
    v = np.where(cc + 0.3 * rr < 3.2, 1.0, 0.4)  # a straight edge near the left side of block 0
    if blob:
        v = np.where((np.abs(rr - 4) + np.abs(cc - 4)) <= 1, 2.0, v)  # hidden at the block centre
    return two_blocks(v)


def lazy_run(img, **kw):
    s = run(img, **kw)
    while "end_4x4_edge_blocks" not in s.stage_marks:
        s.step(1)
    return s


def test_lazy_confirms_a_simple_block():
    s = lazy_run(lazy_image(False))
    lv8, lv4 = s._levels[0], s._levels[1]
    assert lv8.kind[0] == EDGE and not lv8.complex[0]
    q = np.nonzero(lv4.parent == 0)[0]
    assert (lv4.kind[q] == LAZY).all()
    assert s.counts["deviating_4"] == 0
    # lazy quads evaluate only the new corner (the block centre), no boundaries
    assert s.oracle.mask[4, 4] and not s.oracle.mask[4, 2] and not s.oracle.mask[2, 4]


def test_lazy_catches_hidden_feature_by_deviating_corner():
    img = lazy_image(True)
    s = lazy_run(img)
    lv8, lv4 = s._levels[0], s._levels[1]
    assert lv8.kind[0] == EDGE and not lv8.complex[0]  # the blob is invisible on the boundary
    q = np.nonzero(lv4.parent == 0)[0]
    assert s.counts["deviating_4"] == 4
    assert (lv4.kind[q] == EDGE).all()  # normal boundary evaluation around the deviating pixel
    m = s.oracle.mask
    assert m[4, 3] and m[4, 5] and m[3, 4] and m[5, 4]  # the inner cross through the blob
    out = s.reconstruct()
    np.testing.assert_allclose(out[4, 3:6], img[4, 3:6])


def test_lazy_off_evaluates_quad_boundaries():
    s = lazy_run(lazy_image(False), lazy=False)
    lv4 = s._levels[1]
    q = np.nonzero(lv4.parent == 0)[0]
    assert (lv4.kind[q] == EDGE).all()
    assert s.oracle.mask[4, 2] and s.oracle.mask[2, 4]


# -- bad input ---------------------------------------------------------------------------------


def test_rgb_only_reference_runs_with_notes(ramp):
    s = run(ramp((20, 20)), 400)
    assert "no id channel: object test off" in s.notes
    assert "no line buffer: visible-line classification off" in s.notes
    assert not s.use_ids and not s.use_lines


def test_forcing_missing_data_is_an_error(ramp):
    with pytest.raises(SamplerError, match="use_ids=True"):
        run(ramp((20, 20)), use_ids=True)
    with pytest.raises(SamplerError, match="use_lines=True"):
        run(ramp((20, 20)), use_lines=True)


def test_line_buffer_of_wrong_shape(ramp):
    ref = Reference(ramp((20, 20)))
    ref.lines = np.zeros((10, 20), bool)  # set after construction, past Reference's own check
    with pytest.raises(SamplerError, match="line buffer must have shape"):
        DCMSampler().bind(PixelOracle(ref))


def test_non_finite_radiance_fails_clearly(ramp):
    img = ramp((20, 20))
    img[3, 4, 1] = np.nan
    with pytest.raises(InvalidReference, match="non-finite"):
        run(img)


@pytest.mark.parametrize("bad", [{"block": 6}, {"h": 0}, {"tc": -1.0}, {"use_lines": "yes"}, {"confidence": 0},
                                 {"lazy": 1.5}])
def test_bad_parameters(bad, ramp):
    with pytest.raises(SamplerError):
        run(ramp((20, 20)), **bad)


def test_unknown_parameter():
    with pytest.raises(SamplerError, match="unknown parameter"):
        DCMSampler(spacing=3)


def test_one_pixel_wide_image_degenerates_to_ordered_evaluation():
    img = np.linspace(0, 1, 27, dtype=np.float32).reshape(1, 9, 3)
    s = run(img)
    assert any("no 2x2 blocks" in n for n in s.notes)
    s.step(4)
    approx = s.reconstruct()
    np.testing.assert_array_equal(approx[0, :4], img[0, :4])
    np.testing.assert_array_equal(approx[0, 4:], np.repeat(img[0, 3:4], 5, axis=0))
    s.step(100)
    np.testing.assert_array_equal(s.reconstruct(), img)


def test_confidence_routed_to_the_oracle(ramp):
    s = run(ramp((20, 20)), confidence=4)
    with pytest.raises(OracleError, match="confidence=4"):
        s.step(10)


@pytest.mark.parametrize("params", [{"block": 4}, {"block": 16}, {"h": 4}, {"zero_order": False, "first_order": False},
                                    {"use_lines": False}])
def test_ablations_still_converge(params):
    ref = scene(40, 56, seed=2)
    s = DCMSampler(**params).bind(PixelOracle(ref), seed=0)
    s.run_to(40 * 56)
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


def test_complex_block_quads_full_in_its_own_round():
    rr, cc = np.mgrid[0:17, 0:17]
    v = np.where((rr - 4.3) * (cc - 3.8) > 0, 1.0, 0.2)
    s = run(two_blocks(v), first_order=False)
    m = s.oracle.mask
    while not (m[4, 0:9:2].all() and m[0:9:2, 4].all()):
        s.step(1)
    assert s._levels[0].complex[0]
    # (a)-(c), then the inner cross at the boundary's spacing before anything finer
    assert m[0, 0:9:2].all() and not m[4, 1:8:2].any() and not m[1:8:2, 4].any()
    while "end_8x8_boundaries" not in s.stage_marks:
        s.step(1)
    # quads='full': the quads' whole boundaries within the 8x8 round, their interiors left
    assert m[4, 0:9].all() and m[0:9, 4].all() and m[0, 0:9].all() and m[0:9, 0].all() and m[8, 0:9].all()
    assert not m[1:4, 1:4].any() and not m[5:8, 5:8].any()


def test_complex_block_skips_its_last_round_and_quads_get_the_inner_cross():
    rr, cc = np.mgrid[0:17, 0:17]
    v = np.where((rr - 4.3) * (cc - 3.8) > 0, 1.0, 0.2)
    s = run(two_blocks(v), first_order=False, quads="cross")
    while "end_8x8_boundaries" not in s.stage_marks:
        s.step(1)
    m = s.oracle.mask.copy()
    assert s._levels[0].complex[0]
    # Fig. 9 (a)-(c): the boundary at spacing 2, the odd positions left for the quads
    assert m[0, 0:9:2].all() and not m[0, 1:9:2].any()
    # (e)-(h) begin in the same round: the inner cross at the boundary's spacing, centre included
    assert m[4, 0:9:2].all() and m[0:9:2, 4].all()
    assert not m[4, 1:8:2].any() and not m[1:8:2, 4].any()
    while "end_4x4_edge_blocks" not in s.stage_marks:
        s.step(1)
    m = s.oracle.mask
    # (e)-(h): the quads' real boundary evaluation covers the inner cross and the rest of the boundary
    assert m[4, 0:9].all() and m[0:9, 4].all() and m[0, 0:9].all() and m[0:9, 0].all()


def test_complex_block_painted_as_its_quads_once_the_cross_is_evaluated():
    # |r - 4| + |c - 4| is a plane on each quad of the block [0, 8]^2 and bends along
    # the inner cross: no single oriented element of the block's boundary fits it,
    # the quads' elements built on boundary + cross do.
    rr, cc = np.mgrid[0:17, 0:17]
    v = 0.1 + 0.1 * (np.abs(rr - 4) + np.abs(cc - 4)) + 0.02 * rr
    v = np.where((rr <= 8) & (cc <= 8), v, 1.0)
    # three objects on the boundary: the object test makes the block complex
    ids = (1 + (rr > 4) + (cc > 4)).astype(np.uint32)
    s = run(two_blocks(v), ids=ids, first_order=False)
    while not (s.oracle.mask[4, 0:9:2].all() and s.oracle.mask[0:9:2, 4].all()):
        s.step(1)
    # still inside the 8x8 round: no quad level exists yet, the split is the 8x8 block's own
    assert s.stage == "8x8_boundaries" and len(s._levels) == 1
    assert s._levels[0].complex[0]
    out = s.reconstruct()
    ref = two_blocks(v)
    m = s.oracle.mask
    whole = element_image(np.where(m[..., None], ref, 0), m, 0, 8, 0, 8)
    err_quads = np.abs(out[:9, :9] - ref[:9, :9]).max()
    err_whole = np.abs(whole[:9, :9] - ref[:9, :9]).max()
    assert err_whole > 0.1
    assert err_quads < 1e-5


def test_evaluated_pixels_never_overwritten_mid_run():
    ref = scene(64, 80, seed=3)
    s = DCMSampler().bind(PixelOracle(ref), seed=0)
    stages = set()
    for b in range(40, 64 * 80, 11):  # checkpoints land inside every phase
        s.run_to(b)
        stages.add(s.stage)
        out = s.reconstruct()
        assert np.isfinite(out).all()
        m = s.oracle.mask
        np.testing.assert_array_equal(out[m], ref.radiance[m])
    assert {"subdivision", "8x8_boundaries", "4x4_lazy", "4x4_edge_blocks", "4x4_classification"} <= stages


def test_confidence_with_a_noisy_stack_oracle(ramp):
    from oracle.noisy import NoisyStack, NoisyStackOracle

    rng = np.random.default_rng(0)
    clean = ramp((20, 28)) + rgb(np.where(np.arange(28)[None, :] * np.ones((20, 1)) > 13, 0.6, 0.0))
    passes = (clean[None] * (1 + 0.05 * rng.standard_normal((4,) + clean.shape))).astype(np.float32)
    stack = NoisyStack(passes=passes, spp_per_pass=4, reference=clean)
    o = NoisyStackOracle(stack)
    s = DCMSampler(confidence=3).bind(o, seed=0)
    s.run_to(20 * 28)
    assert s.finished
    assert o.n_samples == 20 * 28 * 3 * 4  # every pixel read once, at 3 passes
    np.testing.assert_allclose(s.reconstruct(), stack.mean_of(3), rtol=1e-6, atol=1e-7)


def test_creating_quads_never_makes_the_image_worse():
    # the 4x4 iteration improves on the end of the 8x8 boundaries at every
    # checkpoint, within 3 % (a new corner that deviates is spread along the
    # quads' boundaries before they are evaluated, which can cost a little)
    ref = scene(96, 128, seed=1)
    s = DCMSampler().bind(PixelOracle(ref), seed=0)
    while "end_8x8_boundaries" not in s.stage_marks:
        s.step(1)
    e0 = rel_l1(s.reconstruct(), ref.radiance)
    errs = []
    while "end_4x4_blocks" not in s.stage_marks:
        s.step(40)
        errs.append(rel_l1(s.reconstruct(), ref.radiance))
    assert max(errs) <= e0 * 1.03
    assert errs[-1] < 0.5 * e0


def _lamp(H=96, W=128):
    """A dim ramp with one small, very bright square: the light that holds most of the L1 error early."""
    r, c = np.mgrid[0:H, 0:W]
    img = rgb(0.2 + 0.3 * ((c // 5 + r // 7) % 2))  # a dim checker: edge blocks everywhere
    img[37:43, 53:59] = 200.0
    return img


def test_express_finishes_the_lamps_blocks_first():
    # the square spans the 8x8 blocks of rows 32-47 and cols 48-63 (4 blocks); with express they get their
    # whole boundary before the checker's many edge blocks get their spacing-4 pass, so 400 pixels past the
    # corners their boundaries are complete and the error is far lower; without, they wait for that pass
    img = _lamp()
    n = img.shape[0] * img.shape[1]
    plain = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    fast = DCMSampler(express=1).bind(PixelOracle(Reference(img)), seed=0)
    while "end_subdivision" not in plain.stage_marks:
        plain.step(64)
    k = plain.stage_marks["end_subdivision"] + 400
    plain.run_to(k)
    fast.run_to(k)
    ring = np.zeros(img.shape[:2], bool)
    for r0 in (32, 40):
        for c0 in (48, 56):
            ring[r0:r0 + 9, c0] = ring[r0:r0 + 9, c0 + 8] = True
            ring[r0, c0:c0 + 9] = ring[r0 + 8, c0:c0 + 9] = True
    assert fast.oracle.mask[ring].all() and not plain.oracle.mask[ring].all()
    assert rel_l1(fast.reconstruct(), img) < 0.5 * rel_l1(plain.reconstruct(), img)
    fast.run_to(n)
    np.testing.assert_array_equal(fast.reconstruct(), img)


def _express_count(img, **kw):
    s = DCMSampler(**kw).bind(PixelOracle(Reference(img)), seed=0)
    while "end_subdivision" not in s.stage_marks:
        s.step(64)
    s.step(64)
    return s.counts.get("express", 0)


def test_express_even_leaves_a_scene_of_equal_edge_blocks_alone():
    # six equal squares on black: 24 edge blocks, each about 1/24 of the summed range, so every one holds
    # 1 % and express alone sends all of them through Fig. 9, skipping the ranking pass; none holds 4 times
    # an even share. The lamp's 4 blocks stand out of the checker's hundreds by far more than 4 times.
    img = np.zeros((64, 96, 3), np.float32)
    for r0 in (12, 36):
        for c0 in (12, 44, 76):
            img[r0:r0 + 8, c0:c0 + 8] = 1.0
    assert _express_count(img, express=1) == 24
    assert _express_count(img, express=1, express_even=4) == 0
    assert _express_count(img, express_even=4) == 0
    lamp = _lamp()
    assert _express_count(lamp, express=1) == _express_count(lamp, express=1, express_even=4) == 4
    assert _express_count(lamp, express_even=32) == 4


def _side_midpoints(s, blocks):
    lv, W = s._levels[0], s.shape[1]
    r0, r1, c0, c1 = (getattr(lv, a)[blocks].astype(np.int64) for a in ("r0", "r1", "c0", "c1"))
    return np.stack([(r0 + 4) * W + c0, (r0 + 4) * W + c1, r0 * W + c0 + 4, r1 * W + c0 + 4], axis=1)


def test_rank_gives_the_ranking_pass_to_the_strongest_blocks_only():
    # the ranking pass is the elementary edge blocks' side midpoints (spacing 4); the lamp's 4 blocks (rows
    # 32-47, cols 48-63) have by far the strongest corners. After as many pixels as the whole pass takes,
    # rank=1 has nearly all of them; rank=0.05 has the lamp's and its slice's, the rest waiting for theirs
    img = _lamp()
    seen = {}
    for rank in (1.0, 0.05):
        s = DCMSampler(rank=rank).bind(PixelOracle(Reference(img)), seed=0)
        while "end_subdivision" not in s.stage_marks:
            s.step(16)
        edge = np.nonzero(s._levels[0].kind == EDGE)[0]
        mids = np.unique(_side_midpoints(s, edge))
        s.run_to(s.oracle.n_evaluated + int((~s.oracle.mask.ravel()[mids]).sum()))
        lamp = np.isin(edge, [4 * 16 + 6, 4 * 16 + 7, 5 * 16 + 6, 5 * 16 + 7])  # 16 blocks a row
        assert lamp.sum() == 4
        seen[rank] = (s.oracle.mask.ravel()[mids].mean(), s.oracle.mask.ravel()[_side_midpoints(s, edge[lamp])].all())
    assert seen[1.0][0] > 0.9 and seen[0.05][0] < 0.5
    assert seen[0.05][1]


def test_order_tone_ranks_a_dim_texture_before_a_bright_faint_one():
    # left: a dim checker, 0.01 / 0.05 (range 0.04, 0.8 of its maximum); right: a bright one, 1.0 / 1.3 (range
    # 0.3, 0.23 of it); both all edge blocks. By absolute range the bright blocks go first; relative to their
    # maximum (plus a floor of 0.1 times the mean) the dim ones do, so past the ranking pass they get the pixels
    r, c = np.mgrid[0:64, 0:128]
    chk = ((r // 7 + c // 5) % 2).astype(np.float32)
    img = rgb(np.where(c < 64, 0.01 + 0.04 * chk, 1.0 + 0.3 * chk))
    share = {}
    for tone in (0.0, 0.1):
        s = DCMSampler(order_tone=tone).bind(PixelOracle(Reference(img)), seed=0)
        while "end_subdivision" not in s.stage_marks:
            s.step(16)
        s.run_to(s.oracle.n_evaluated + 1200)
        m = s.oracle.mask
        share[tone] = m[:, :64].mean() - m[:, 64:].mean()
    assert share[0.0] < -0.1 and share[0.1] > 0.1


@pytest.mark.parametrize("name, bad", [("express_even", -1), ("express_even", "yes"), ("rank", 0), ("rank", 1.5),
                                       ("order_tone", -1)])
def test_the_schedule_settings_are_checked(name, bad):
    with pytest.raises(SamplerError, match=name):
        DCMSampler(**{name: bad})


@pytest.mark.parametrize("bad", [-1, 101, "yes"])
def test_express_is_checked(bad):
    with pytest.raises(SamplerError, match="express"):
        DCMSampler(express=bad)
