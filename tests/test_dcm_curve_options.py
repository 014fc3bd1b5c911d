"""DCM's options from the curve diagnosis (issue 24): ``texture`` (untested edge blocks without a direction
painted as Coons patches) and ``early_smooth`` (the smooth blocks' quad corners after a slice of the edge blocks)."""

import numpy as np

from dcm import DCMSampler
from dcm._kernels import weakly_oriented
from dcm.blocks import elementary_level
from oracle import PixelOracle, Reference


def _flags(img, ratio):
    """``weakly_oriented`` of the one 9x9 block of ``img``, its whole boundary evaluated."""
    lv = elementary_level(img.shape[:2], 8)
    mask = np.zeros(img.shape[:2], bool)
    mask[[0, -1], :] = True
    mask[:, [0, -1]] = True
    out = np.zeros(lv.n, np.bool_)
    weakly_oriented(lv.r0, lv.r1, lv.c0, lv.c1, np.arange(lv.n), img, mask, lv.prior, lv.poff, 8,
                    lv.max_perimeter, ratio, out)
    return out


def test_a_straight_edge_keeps_its_direction_and_texture_has_none():
    r, c = np.mgrid[0:9, 0:9]
    edge = np.repeat(np.where(r + 0.3 * c > 4.2, 1.0, 0.1)[..., None], 3, axis=2).astype(np.float32)
    texture = np.random.default_rng(3).uniform(0.2, 1.0, (9, 9, 3)).astype(np.float32)
    flat = np.full((9, 9, 3), 0.5, np.float32)
    assert not _flags(edge, 0.4)[0]
    assert _flags(texture, 0.4)[0]
    assert not _flags(flat, 0.4)[0]  # a constant boundary has no discrepancy at all: left alone
    assert _flags(edge, 0.0)[0]  # ratio 0 takes every block with a discrepancy


def test_texture_changes_the_image_not_the_pixels_and_ends_exact():
    img = np.random.default_rng(5).uniform(0.1, 2.0, (41, 57, 3)).astype(np.float32)
    n = img.shape[0] * img.shape[1]
    runs = {}
    for t in (0.0, 0.4):
        s = DCMSampler(texture=t).bind(PixelOracle(Reference(img)), seed=0)
        s.run_to(n // 8)
        runs[t] = (s.oracle.mask.copy(), s.reconstruct())
        s.run_to(n)
        np.testing.assert_array_equal(s.reconstruct(), img)
    np.testing.assert_array_equal(runs[0.0][0], runs[0.4][0])  # it paints, it evaluates nothing
    assert not np.array_equal(runs[0.0][1], runs[0.4][1])


def test_texture_off_by_default():
    assert DCMSampler.params["texture"].default == 0.0


def _two_regions(shape=(49, 65)):
    """A smooth ramp with a textured band: smooth blocks and edge blocks both."""
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    img = np.repeat((0.5 + 0.004 * r + 0.003 * c)[..., None], 3, axis=2).astype(np.float32)
    band = (c > 20) & (c < 40)
    img[band] = np.random.default_rng(7).uniform(0.2, 2.0, (int(band.sum()), 3)).astype(np.float32)
    return img


def test_early_smooth_evaluates_the_smooth_quad_corners_and_ends_exact():
    img = _two_regions()
    n = img.shape[0] * img.shape[1]
    s = DCMSampler(early_smooth=1).bind(PixelOracle(Reference(img)), seed=0)
    base = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    s.run_to(n)
    base.run_to(n)
    np.testing.assert_array_equal(s.reconstruct(), img)
    assert s.counts == base.counts  # the same blocks, tests and decisions: only the order of the pixels moves
    lv = DCMSampler(early_smooth=1).bind(PixelOracle(Reference(img)), seed=0)
    lv.run_to(n // 3)
    el = lv._levels[0]
    sm = np.nonzero(el.kind == 0)[0]
    assert sm.size and lv._smooth_early
    centres = ((el.r0[sm] + 4) * img.shape[1] + el.c0[sm] + 4)[(el.r0[sm] + 4 < el.r1[sm]) & (el.c0[sm] + 4 < el.c1[sm])]
    assert lv.oracle.mask.ravel()[centres].all()
    off = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    off.run_to(n // 3)
    assert not off.oracle.mask.ravel()[centres].any()  # without it they wait for the 4x4 classification


def test_early_smooth_off_by_default():
    assert DCMSampler.params["early_smooth"].default == 0
