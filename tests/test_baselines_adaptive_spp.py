"""adaptive-spp: the half-buffer error, the mask growth, where passes go, and equal-cost wins on synthetic stacks."""

import numpy as np
import pytest

from baselines.adaptive_spp import AdaptiveSppSampler, grow_mask
from oracle.passes import pixel_error
from bench.run import registry
from bench.measure.metrics import relmse
from oracle import PixelOracle, SamplerError
from oracle.noisy import NoisyStack, NoisyStackOracle


def noisy_stack(shape=(24, 32), K=16, sigma_left=0.3, sigma_right=0.01, split=0.5, seed=0):
    """A smooth image whose passes carry Gaussian noise of known sigma: high left of ``split * W``, low right of it."""
    H, W = shape
    rng = np.random.default_rng(seed)
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    ref = np.stack([0.4 + 0.2 * c / W, 0.3 + 0.2 * r / H, np.full((H, W), 0.35, np.float32)], axis=-1)
    sigma = np.where(c < int(split * W), sigma_left, sigma_right).astype(np.float32)[..., None]
    passes = ref[None] + sigma[None] * rng.standard_normal((K, H, W, 3)).astype(np.float32)
    return NoisyStack(passes, 4, ref.astype(np.float32), meta={"scene": "two-noise"}), sigma[..., 0]


def run(stack, spec, budget_samples, seed=0):
    oracle = NoisyStackOracle(stack, sample_budget=budget_samples)
    s = registry.make_sampler(spec).bind(oracle, seed=seed)
    H, W = stack.shape
    while not s.finished:
        k = oracle.samples_remaining // stack.spp_per_pass
        if k <= 0 or (s.step(k) == 0 and oracle.samples_remaining // stack.spp_per_pass == k):
            break
    return s, oracle


# -- the pieces, with known answers -----------------------------------------------------------------------
def test_pixel_error_cycles_formula():
    full = np.array([[0.25, 0.25, 0.0], [2.0, 1.0, 1.0]])
    half = np.array([[0.35, 0.25, 0.0], [2.4, 1.0, 1.0]])
    e = pixel_error(full, half)
    # R+G+B = 0.5 < 1: divided by sqrt(0.5); 4 > 1: divided by 4.
    np.testing.assert_allclose(e, [0.1 / (1e-4 + np.sqrt(0.5)), 0.4 / (1e-4 + 4.0)], rtol=1e-5)
    np.testing.assert_allclose(pixel_error(full, half, kind="relative"), [0.1 / (1e-4 + 0.5), 0.4 / (1e-4 + 4.0)],
                               rtol=1e-5)
    assert pixel_error(full, full).max() == 0
    with pytest.raises(SamplerError, match="error must be one of"):
        pixel_error(full, half, kind="l2")


def test_grow_mask_dilates_and_tiles():
    m = np.zeros((7, 9), bool)
    m[3, 4] = True
    d = grow_mask(m, dilation=1)
    assert d.sum() == 9 and d[2:5, 3:6].all()
    assert grow_mask(m, dilation=0).sum() == 1
    t = grow_mask(m, dilation=0, tile=4)
    # (3, 4) lies in the tile rows 0-3, cols 4-7.
    assert t[0:4, 4:8].all() and t.sum() == 16
    # Tiles at the border are clipped to the image.
    m2 = np.zeros((7, 9), bool)
    m2[6, 8] = True
    assert grow_mask(m2, dilation=0, tile=4).sum() == 3 * 1


# -- where the passes go -----------------------------------------------------------------------------------
def test_passes_go_where_the_variance_is():
    stack, sigma = noisy_stack()
    H, W = stack.shape
    s, oracle = run(stack, "adaptive-spp[threshold=0.05]", budget_samples=4 * stack.spp_per_pass * H * W)
    passes = s.passes
    left, right = passes[:, : W // 2], passes[:, W // 2 + 1:]  # the column next to the edge is dilated in
    assert left.mean() > 5.0 and right.mean() < 2.5
    # Extra passes beyond the first two: nearly all of them on the noisy half.
    extra = passes - 2
    assert extra[:, : W // 2 + 1].sum() > 0.95 * extra.sum()
    assert oracle.n_samples <= 4 * stack.spp_per_pass * H * W
    assert "end_min_passes" in s.stage_marks


def test_low_noise_everywhere_stops_at_min_passes_and_finishes():
    stack, _ = noisy_stack(sigma_left=0.001, sigma_right=0.001)
    H, W = stack.shape
    s, oracle = run(stack, "adaptive-spp", budget_samples=16 * stack.spp_per_pass * H * W)
    assert s.finished
    assert (s.passes == 2).all()
    assert oracle.n_samples == 2 * stack.spp_per_pass * H * W


def test_high_noise_everywhere_is_uniform():
    # Nothing converges: every pixel gets the same passes, so the image is the renderer's uniform one.
    stack, _ = noisy_stack(sigma_left=0.5, sigma_right=0.5)
    H, W = stack.shape
    s, oracle = run(stack, "adaptive-spp[threshold=0.001]", budget_samples=6 * stack.spp_per_pass * H * W)
    assert (s.passes == 6).all()
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(6))


@pytest.mark.parametrize("budget_passes", [4, 8])
def test_beats_uniform_spp_in_relmse_at_equal_samples(budget_passes):
    stack, _ = noisy_stack(K=16)
    H, W = stack.shape
    budget = budget_passes * stack.spp_per_pass * H * W
    s, oracle = run(stack, "adaptive-spp[threshold=0.02]", budget_samples=budget)
    assert oracle.n_samples <= budget
    uniform = relmse(stack.reference, stack.mean_of(budget_passes))
    adaptive = relmse(stack.reference, s.reconstruct())
    # Half the image has 30x the noise of the other: moving the quiet half's passes there must pay.
    assert adaptive < 0.8 * uniform


def test_spend_lowers_the_threshold_until_the_budget_is_spent():
    # Low noise everywhere: the renderers' rule stops at 2 passes (the test above); spend=true goes on to the budget.
    stack, _ = noisy_stack(sigma_left=0.001, sigma_right=0.001)
    H, W = stack.shape
    budget = 6 * stack.spp_per_pass * H * W
    s, oracle = run(stack, "adaptive-spp[spend=true]", budget_samples=budget)
    assert oracle.n_samples == budget and not s.finished
    assert s.n_lowered >= 1 and s.threshold < 0.05 and any("threshold lowered" in n for n in s.notes)
    # Equal noise everywhere: the passes end nearly even (the estimates themselves are noisy, so not exactly).
    assert s.passes.mean() == 6 and np.mean(np.abs(s.passes - 6) <= 1) > 0.8


def test_spend_keeps_the_passes_where_the_variance_is():
    stack, _ = noisy_stack()
    H, W = stack.shape
    budget = 12 * stack.spp_per_pass * H * W  # the noisy half stops at 16 passes, the plain sampler near 9.4
    plain, o_plain = run(stack, "adaptive-spp[threshold=0.05]", budget_samples=budget)
    spent, o_spent = run(stack, "adaptive-spp[threshold=0.05,spend=true]", budget_samples=budget)
    assert o_plain.n_samples < budget and o_spent.n_samples == budget
    # Until the plain sampler stops, both take the same passes; the rest still goes mostly to the noisy half.
    assert (spent.passes >= plain.passes).all()
    left, right = spent.passes[:, : W // 2], spent.passes[:, W // 2 + 1:]
    assert left.mean() > 2 * right.mean()
    assert relmse(stack.reference, spent.reconstruct()) < relmse(stack.reference, plain.reconstruct())


def test_spend_finishes_when_every_pixel_is_at_max_passes():
    stack, _ = noisy_stack(K=6, sigma_left=0.001, sigma_right=0.001)
    H, W = stack.shape
    s, oracle = run(stack, "adaptive-spp[spend=true]", budget_samples=16 * stack.spp_per_pass * H * W)
    assert s.finished and (s.passes == 6).all()
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(6))


def test_spend_stops_on_exact_pixels():
    # Noise-free passes: every estimate is 0, there is nothing to resume, so it finishes at 2 passes.
    stack, _ = noisy_stack(sigma_left=0.0, sigma_right=0.0)
    H, W = stack.shape
    s, oracle = run(stack, "adaptive-spp[spend=true]", budget_samples=8 * stack.spp_per_pass * H * W)
    assert s.finished and (s.passes == 2).all() and s.n_lowered == 0


def test_partial_pass_goes_to_highest_error_first():
    stack, sigma = noisy_stack()
    H, W = stack.shape
    # 2 passes everywhere plus a tenth of a pass: too little for one more pass over the running pixels.
    budget = int((2.1) * stack.spp_per_pass * H * W)
    s, oracle = run(stack, "adaptive-spp[threshold=0.0]", budget_samples=budget)
    assert oracle.n_samples <= budget
    got = s.passes > 2
    assert got.sum() == int(0.1 * H * W) or abs(got.sum() - 0.1 * H * W) <= 1
    # The extra passes went to the noisy half, where the error estimate is high.
    assert got[:, : W // 2].sum() >= 0.9 * got.sum()


def test_tiles_keep_blocks_running():
    stack, _ = noisy_stack(shape=(16, 32))
    # A budget that is never reached, so no pass is cut short at the end.
    s, oracle = run(stack, "adaptive-spp[dilation=0,tile=8,threshold=0.05]", budget_samples=16 * 4 * 16 * 32)
    assert s.finished and oracle.n_samples < 16 * 4 * 16 * 32
    p = s.passes
    # A tile runs while any of its pixels does, so every 8x8 tile has one pass count.
    blocks = p.reshape(2, 8, 4, 8)
    np.testing.assert_array_equal(blocks.max(axis=(1, 3)), blocks.min(axis=(1, 3)))
    assert p[:, :16].min() > p[:, 16:].max()


def test_grow_raises_the_pass_size():
    # The quiet three quarters run at first and stop later: then the PR's rule makes the passes 3-4x larger.
    stack, _ = noisy_stack(K=16, sigma_right=0.03, split=0.25)
    H, W = stack.shape
    a, _ = run(stack, "adaptive-spp[threshold=0.05]", budget_samples=8 * 4 * H * W)
    b, _ = run(stack, "adaptive-spp[threshold=0.05,grow=true]", budget_samples=8 * 4 * H * W)
    assert b.n_adaptive_passes < a.n_adaptive_passes


def test_same_seed_same_result_on_the_stack():
    stack, _ = noisy_stack()
    out = [run(stack, "adaptive-spp", budget_samples=5 * 4 * 24 * 32, seed=3)[0] for _ in range(2)]
    np.testing.assert_array_equal(out[0].passes, out[1].passes)
    np.testing.assert_array_equal(out[0].reconstruct(), out[1].reconstruct())


# -- validation ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("params, match", [
    ("min_passes=1", "parameter min_passes must be an integer >= 2"),
    ("threshold=-1", "parameter threshold must be a finite number >= 0"),
    ("pass_size=0", "parameter pass_size must be an integer >= 1"),
    ("error=l2", "parameter error must be one of 'cycles', 'relative'"),
    ("tile=-2", "parameter tile must be an integer >= 0"),
    ("max_passes=0", "parameter max_passes must be none or an integer >= 1"),
])
def test_bad_settings_fail_in_the_spec_with_the_parameter_named(params, match):
    with pytest.raises(SamplerError, match=match):
        registry.parse_spec(f"adaptive-spp[{params}]")


@pytest.mark.parametrize("params, match", [
    ("max_passes=99", "beyond the oracle's 16 passes"),
    ("min_passes=4,max_passes=3", "below min_passes"),
])
def test_settings_that_depend_on_the_oracle_fail_at_bind(params, match):
    stack, _ = noisy_stack()
    with pytest.raises(SamplerError, match=match):
        registry.make_sampler(f"adaptive-spp[{params}]").bind(NoisyStackOracle(stack))


def test_converged_oracle_evaluates_every_pixel_once(scene_like):
    ref = scene_like((9, 11))
    s = AdaptiveSppSampler().bind(PixelOracle(ref))
    s.run_to(ref.shape[0] * ref.shape[1])
    assert s.finished
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


# -- on the live Mitsuba oracle ----------------------------------------------------------------------------
@pytest.mark.slow
def test_runs_on_the_live_oracle_and_stops_the_black_background_first(box_scene):
    import mitsuba as mi

    from oracle.rendering.live import LiveMitsubaOracle
    from oracle.rendering.variant import variant

    variant()
    scene = mi.load_dict(box_scene(), optimize=False)
    oracle = LiveMitsubaOracle(scene, spp=4, seed=1, ids=False)
    s = registry.make_sampler("adaptive-spp[max_passes=8,dilation=0,threshold=0.05]").bind(oracle, seed=0)
    while not s.finished:
        before = oracle.n_samples
        s.step(oracle.n_pixels)
        if oracle.n_samples == before:
            break
    passes = s.passes
    # Cost is counted in the live oracle's samples: 4 per pass, every pass accounted for.
    assert oracle.n_samples == 4 * passes.sum()
    assert passes.min() >= 2 and passes.max() <= 8
    H, W = passes.shape
    rows, cols = np.divmod(np.arange(H * W), W)
    img = s.reconstruct().reshape(-1, 3)
    black = (img.sum(axis=1) == 0).reshape(H, W)
    # Rays that miss return exactly zero: no variance, error 0, so they stop at the first check.
    assert black.any() and (passes[black] == 2).all()
    assert passes[~black].mean() > 2.5
