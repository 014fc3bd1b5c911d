"""DCM on content without lines or noise estimates: the dark-block floor, centre probes, and ``dcm-paper``."""

import numpy as np

from bench.run import registry
from dcm import DCMSampler
from dcm.elements import SMOOTH
from oracle import PixelOracle, Reference


def rgb(v):
    return np.repeat(np.asarray(v, np.float32)[..., None], 3, axis=2)


def to_mark(img, mark, **params):
    s = DCMSampler(**params).bind(PixelOracle(Reference(img)), seed=0)
    while mark not in s.stage_marks:
        s.step(1)
    return s


def dark_noisy_image():
    # bright smooth left third, dark noisy rest: relative corner contrast ~0.3 in the dark,
    # absolute ranges ~0.002 against an image mean ~0.35
    H, W = 49, 65
    v = np.full((H, W), 0.002) * (1 + 0.5 * np.random.default_rng(1).uniform(-1, 1, (H, W)))
    v[:, :24] = 1.0
    return rgb(v)


def dark_blocks(lv):
    return lv.c0 >= 32


def test_dark_noisy_blocks_stay_smooth():
    img = dark_noisy_image()
    s = to_mark(img, "end_8x8_boundaries")
    paper = to_mark(img, "end_8x8_boundaries", abs_tc=0.0)
    dark = dark_blocks(s._levels[0])
    assert (s._levels[0].kind[dark] == SMOOTH).all()
    # the paper's test alone makes most of them edge blocks, and spends the budget there
    assert (paper._levels[0].kind[dark] != SMOOTH).mean() > 0.5
    assert paper.stage_marks["end_8x8_boundaries"] > 2 * s.stage_marks["end_8x8_boundaries"]


def spot_image():
    # dark left part, bright right part, a 3x3 lamp at the centre of the 8x8 block rows 8-16, columns 40-48
    H, W = 41, 57
    v = np.full((H, W), 0.05)
    v[:, 40:] = 1.0
    v[11:14, 43:46] = 40.0
    return rgb(v)


def test_small_bright_spot_inside_a_block_is_found():
    img = spot_image()
    s = to_mark(img, "end_8x8_boundaries")  # no line buffer: probes on
    off = to_mark(img, "end_8x8_boundaries", probe=False)
    lv = s._levels[0]
    blk = np.nonzero((lv.r0 == 8) & (lv.c0 == 40))[0][0]
    assert lv.kind[blk] != SMOOTH and off._levels[0].kind[blk] == SMOOTH
    assert s.counts["probe_edge_8"] >= 1
    spot = (slice(11, 14), slice(43, 46))
    err_on = np.abs(s.reconstruct() - img)[spot].sum()
    err_off = np.abs(off.reconstruct() - img)[spot].sum()
    assert err_off > 100 and err_on < 0.5 * err_off


def test_probes_stay_off_with_a_line_buffer():
    img = spot_image()
    lines = np.zeros(img.shape[:2], bool)
    lines[:, 40] = True
    s = DCMSampler().bind(PixelOracle(Reference(img, lines=lines)), seed=0)
    s.run_to(img.shape[0] * img.shape[1] // 10)
    assert "probed_8" not in s.counts
    s = DCMSampler(probe=True).bind(PixelOracle(Reference(img, lines=lines)), seed=0)
    s.run_to(img.shape[0] * img.shape[1] // 10)
    assert s.counts["probed_8"] > 0


def test_dcm_paper_is_dcm_with_every_departure_off():
    paper = registry.make_sampler("dcm-paper")
    assert paper.name == "dcm-paper"
    cfg = paper.config
    assert (cfg["noise_k"], cfg["order"], cfg["chunks"], cfg["quads"], cfg["abs_tc"], cfg["probe"], cfg["tail"]) == (
        0.0, "random", 1, "cross", 0.0, False, 0.0)
    img = spot_image()
    n = img.shape[0] * img.shape[1] // 8
    a = paper.bind(PixelOracle(Reference(img)), seed=3)
    b = DCMSampler(noise_k=0, order="random", chunks=1, quads="cross", abs_tc=0, probe=False, tail=0).bind(
        PixelOracle(Reference(img)), seed=3)
    a.run_to(n)
    b.run_to(n)
    np.testing.assert_array_equal(a.oracle.mask, b.oracle.mask)
    np.testing.assert_array_equal(a.reconstruct(), b.reconstruct())
    c = DCMSampler().bind(PixelOracle(Reference(img)), seed=3)
    c.run_to(n)
    assert (c.oracle.mask != a.oracle.mask).any()


def lamp_on_a_corner():
    # a 3x3 lamp centred on the corner (16, 16) shared by four 8x8 blocks, on a flat dim wall
    v = np.full((41, 49), 0.2)
    v[15:18, 15:18] = 100.0
    return rgb(v)


def test_blocks_around_a_lamp_are_evaluated_in_full():
    img = lamp_on_a_corner()
    s = to_mark(img, "end_8x8_boundaries")
    off = to_mark(img, "end_8x8_boundaries", dense=0)
    assert s.counts["dense_8"] == 4 and "dense_8" not in off.counts
    assert s.oracle.mask[8:25, 8:25].all()
    assert not off.oracle.mask[8:25, 8:25].all()
    np.testing.assert_array_equal(s.reconstruct()[8:25, 8:25], img[8:25, 8:25])
    # a dim edge of the same image is not dense: only the lamp's blocks are
    img2 = img.copy()
    img2[:, 40:] = 0.6
    s2 = to_mark(img2, "end_8x8_boundaries")
    assert s2.counts["dense_8"] == 4


def star_field(stars=((43, 45), (125, 66), (202, 179), (70, 205))):
    # a dark, grainy sky (every 8x8 block an edge block by relative contrast) with stars of a
    # 1.2-pixel Gaussian halo inside blocks, on no corner and no boundary midpoint
    H = W = 256
    v = 0.002 * np.random.default_rng(4).uniform(0.5, 1.5, (H, W))
    rr, cc = np.mgrid[:H, :W]
    for r, c in stars:
        v += 1000.0 * np.exp(-((rr - r) ** 2 + (cc - c) ** 2) / (2 * 1.2**2))
    return rgb(v), stars


def test_isolated_stars_inside_blocks_are_found_before_the_level_ends():
    img, stars = star_field()
    n = img.shape[0] * img.shape[1] * 8 // 100
    on = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    off = DCMSampler(peaks=0).bind(PixelOracle(Reference(img)), seed=0)
    for s in (on, off):
        s.run_to(n)
        assert s.stage == "8x8_boundaries"  # both still in the first level's boundaries
    assert all(on.oracle.mask[r, c] for r, c in stars)
    assert not any(off.oracle.mask[r, c] for r, c in stars)
    assert 4 <= on.counts["peaks_8"] <= 4 * len(stars) and "peaks_8" not in off.counts

    def rel_l1(s):
        return np.abs(s.reconstruct() - img).sum() / np.abs(img).sum()

    assert rel_l1(on) < 0.01 and rel_l1(off) > 0.2


def test_the_edge_of_a_large_light_is_not_an_isolated_peak():
    img, _ = star_field(stars=())
    img[100:124, 60:100] = 1000.0  # a 24x40 emitter, off the 8-pixel grid: its edge blocks have bright corners next to them
    s = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    while "end_8x8_boundaries" not in s.stage_marks:
        s.step(4096)
    assert "peaks_8" not in s.counts


def test_isolated_peaks_take_at_most_a_quarter_of_the_pixels_evaluated_before_them():
    rng = np.random.default_rng(7)
    stars = [(8 * int(r) + 3, 8 * int(c) + 5) for r, c in zip(rng.integers(1, 31, 60), rng.integers(1, 31, 60))]
    img, _ = star_field(stars=stars)
    s = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    s.run_to(img.shape[0] * img.shape[1] // 10)
    before = s.stage_marks["end_subdivision"] + 2 * 32 * 33  # corners, then every block's boundary midpoints
    assert 1 <= s.counts["peaks_8"] <= DCMSampler._PEAKS_SHARE * before / 64 + 1
    many = DCMSampler()
    many._PEAKS_SHARE = 1.0
    many.bind(PixelOracle(Reference(img)), seed=0).run_to(img.shape[0] * img.shape[1] // 10)
    assert many.counts["peaks_8"] > 2 * s.counts["peaks_8"]


def hats_on_a_ramp(H=57, W=57, a=0.6):
    # a column ramp (every 8x8 block an edge block by contrast) plus, in every block, a tensor-product hat
    # peaking at its centre: bilinear in each of the block's quads, invisible to its corners and midpoints
    r, c = np.mgrid[:H, :W]
    dr = np.abs(r % 8 - 4) / 4.0
    dc = np.abs(c % 8 - 4) / 4.0
    return rgb(1.0 + 0.1 * c + a * (1 - dr) * (1 - dc))


def run_until_centres(img, **params):
    s = DCMSampler(**params).bind(PixelOracle(Reference(img)), seed=0)
    centres = None
    while True:
        s.step(8)
        if s._levels:
            lv = s._levels[0]
            centres = ((lv.r0 + lv.r1) // 2, (lv.c0 + lv.c1) // 2)
            if s._mask[centres].all():
                return s, centres


def test_edge_block_centres_make_every_untested_block_its_quads():
    img = hats_on_a_ramp()
    s, _ = run_until_centres(img, centres=True)
    lv = s._levels[0]
    assert (lv.kind != SMOOTH).all()
    out = s.reconstruct()
    untested = np.zeros(img.shape[:2], bool)
    for b in np.nonzero(~lv.tested & ~lv.complex)[0]:
        untested[lv.r0[b]:lv.r1[b] + 1, lv.c0[b]:lv.c1[b] + 1] = True
    assert untested.mean() > 0.5
    # the quads' elements follow each hat (exact along the axes; a quadratic error of 0.1 a along a diagonal LDD)
    np.testing.assert_allclose(out[untested], img[untested], atol=0.15 * 0.6)
    # at the same count without centres the elements through the boundary miss the hats
    off = DCMSampler().bind(PixelOracle(Reference(img)), seed=0)
    off.run_to(s.oracle.n_evaluated)
    err_on = np.abs(out - img).mean()
    err_off = np.abs(off.reconstruct() - img).mean()
    assert err_off > 0.05 and err_on < 0.25 * err_off


def test_centres_are_off_by_default_and_in_dcm_paper():
    assert DCMSampler().config["centres"] is False
    assert registry.make_sampler("dcm-paper").config["centres"] is False
    assert registry.make_sampler("dcm-paper").config["fill"] == "bilinear"


def test_budget_diagnostic_splits_the_budget_and_the_error_over_the_blocks():
    from studies.dcm_budget import budget_table

    rows, rel, counts = budget_table(Reference(hats_on_a_ramp()), "dcm", 20.0)
    by = {label: (edge, budget, l1) for label, edge, budget, l1 in rows}
    quarters = [by[k] for k in ("darkest quarter", "second", "third", "brightest quarter")]
    assert abs(sum(b for _, b, _ in quarters) - 1) < 1e-9 and abs(sum(e for _, _, e in quarters) - 1) < 1e-9
    # every block is an edge block here; at 20% some have had their tests and some not
    assert by["smooth blocks"][0] == 0 and 0 < by["untested edge"][0] < 1
    assert rel > 0 and counts["edge_8"] > 0


def test_last_bits_jitter_moves_half_of_the_values_by_one_ulp():
    from studies.last_bits import jittered

    img = hats_on_a_ramp()
    j = jittered(Reference(img)).radiance
    moved = j != img
    assert 0.45 < moved.mean() < 0.55
    np.testing.assert_array_equal(j[moved], np.nextafter(img[moved], np.float32(np.inf)))
    assert j.dtype == np.float32
    k = jittered(Reference(img), rel=1e-4).radiance
    assert k.dtype == np.float32 and ((k != img) == moved).all()  # the same values, by the same seed
    np.testing.assert_allclose(k[moved], img[moved] * np.float32(1 + 1e-4), rtol=1e-7)


def fine_texture(H=65, W=97):
    # bright random texture on the right (its blocks fail the zero-order test), a dark ramp on the left
    r, c = np.mgrid[:H, :W]
    v = np.where(c >= 40, 1.0 + 0.8 * np.random.default_rng(5).random((H, W)), 0.2 + 0.002 * c)
    return rgb(v)


def stages_until(img, mark, **params):
    s = DCMSampler(**params).bind(PixelOracle(Reference(img)), seed=0)
    seen = []
    while mark not in s.stage_marks and not s.finished:
        s.step(16)
        if not seen or seen[-1][0] != s.stage:
            untested = (s._levels[0].kind != SMOOTH) & ~s._levels[0].tested if s._levels else np.zeros(1, bool)
            seen.append((s.stage, int(untested.sum())))
    return s, seen


def test_descend_takes_a_slice_quads_through_the_next_round_before_the_next_slice():
    img = fine_texture()
    s, seen = stages_until(img, "end_8x8_boundaries", descend=4)
    early = [n for stage, n in seen if stage == "4x4_early"]
    # the 4x4 round of the first slice runs while elementary edge blocks of later slices are untested
    assert early and early[0] > 0
    off, seen_off = stages_until(img, "end_8x8_boundaries")
    assert all(stage != "4x4_early" for stage, _ in seen_off)
    # the same blocks end up tested, and the run goes on to the end like the default's
    np.testing.assert_array_equal(s._levels[0].tested, off._levels[0].tested)
    s.run_to(img.shape[0] * img.shape[1])
    np.testing.assert_array_equal(s.reconstruct(), img)
