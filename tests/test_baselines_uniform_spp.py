"""``uniform-spp``: the same passes at every pixel, known answers on a noisy stack, refusal of converged images."""

import numpy as np
import pytest
from test_noisy import synthetic_stack
from test_runner import tiny_reference, write_exr

from baselines.stratified import stratified_order
from bench import cli
from bench.cost.equal_cost import run_equal_cost
from bench.run import registry
from oracle import PixelOracle
from oracle.errors import SamplerError
from oracle.noisy import NoisyStackOracle

K, N_SPP = 8, 4


@pytest.fixture(scope="module")
def stack():
    return synthetic_stack((17, 23), K=K, n=N_SPP)[0]


def _bound(stack, spec="uniform-spp", seed=0, **kw):
    oracle = NoisyStackOracle(stack, **kw)
    return registry.make_sampler(spec).bind(oracle, seed=seed), oracle


def test_at_100_percent_it_is_exactly_the_mean_of_every_pass(stack):
    s, o = _bound(stack)
    assert s.run_to_share(100) == K * o.n_pixels
    assert s.finished
    assert o.n_samples == K * N_SPP * o.n_pixels
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(K))
    # the same mean computed independently, in float64 over the passes
    np.testing.assert_allclose(s.reconstruct(), stack.passes.astype(np.float64).mean(axis=0), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("k", [1, 2, 5, 8])
def test_at_whole_passes_every_pixel_has_k_passes(stack, k):
    s, o = _bound(stack)
    s.run_to_share(100.0 * k / K)
    assert (s.passes == k).all()
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(k))
    assert s.finished == (k == K)


def test_the_remainder_goes_one_pass_more_to_the_first_pixels_of_the_stratified_order(stack):
    s, o = _bound(stack, seed=3)
    N = o.n_pixels
    pct = 100.0 * (2 * N + 100) / (K * N)  # two passes everywhere and 100 pixel-passes more
    assert s.run_to_share(pct) == 2 * N + 100
    order, _ = stratified_order(stack.shape, np.random.default_rng(3))
    ahead = np.zeros(N, bool)
    ahead[order[:100]] = True
    ahead = ahead.reshape(stack.shape)
    np.testing.assert_array_equal(s.passes, np.where(ahead, 3, 2))
    img = s.reconstruct()
    np.testing.assert_array_equal(img[ahead], stack.mean_of(3)[ahead])
    np.testing.assert_array_equal(img[~ahead], stack.mean_of(2)[~ahead])
    assert o.n_samples == (2 * N + 100) * N_SPP
    assert s.share == pytest.approx(pct)


def test_below_one_pass_the_visited_pixels_are_pass_0_and_the_rest_filled(stack):
    s, o = _bound(stack)
    s.run_to_share(100.0 * 50 / (K * o.n_pixels))
    assert o.n_evaluated == 50 and o.n_samples == 50 * N_SPP
    img = s.reconstruct()
    first = stack.passes[0]
    np.testing.assert_array_equal(img[o.mask], first[o.mask])
    assert np.isfinite(img).all() and (img[~o.mask] != 0).any()


def test_a_sample_budget_stops_it_and_equal_cost_gives_the_all_pixel_images(stack, tmp_path):
    s, o = _bound(stack, sample_budget=3 * N_SPP * 17 * 23 + 7)
    s.run_to_share(100)
    assert o.n_samples == 3 * N_SPP * 17 * 23 + 4  # one more pixel-pass fits, the 7 samples do not make two
    rows = run_equal_cost(stack, tmp_path / "run", scene="synthetic", samplers=["uniform-spp"], budgets=[1, 2.5, 8])
    by = {(r["sampler"], r["checkpoint_pct"]): r for r in rows}
    for c in (1, 8):
        mine, ref = by[("uniform-spp", 100.0 * c / K)], by[(f"allpixel[c={c}]", 100.0 * c / K)]
        assert mine["n_samples"] == ref["n_samples"] == c * N_SPP * 17 * 23
        for metric in ("rel_l1", "rel_l2", "flip", "rel_l1_work"):
            assert mine[metric] == ref[metric], metric
    # 2.5 passes is 3910 samples: 977 pixel-passes fit (the driver's budget, met to the pass)
    assert by[("uniform-spp", 100.0 * 2.5 / K)]["n_samples"] == 977 * N_SPP


def test_passes_parameter_caps_a_full_render(stack):
    s, o = _bound(stack, spec="uniform-spp[passes=4]")
    s.run_to_share(100)
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(4))
    with pytest.raises(SamplerError, match="passes=9 is beyond the oracle's 8 passes"):
        _bound(stack, spec="uniform-spp[passes=9]")


def test_a_converged_image_is_refused_in_one_line(stack):
    with pytest.raises(SamplerError, match="uniform-spp needs a renderer") as info:
        registry.make_sampler("uniform-spp").bind(PixelOracle(stack.as_reference()))
    assert "\n" not in str(info.value)
    # adaptive-spp is not refused there: it evaluates every pixel once (its behaviour is unchanged)
    a = registry.make_sampler("adaptive-spp").bind(PixelOracle(stack.as_reference()))
    assert "converged oracle: one pass per pixel, nothing to adapt" in a.notes


@pytest.mark.parametrize("spec", ["uniform-spp", "uniform-spp+linear", "uniform-spp+oidn", "adaptive-spp+nlmeans",
                                  "adaptive-spp+oidn[aux=albedo+normal]"])
def test_run_refuses_it_on_an_exr_before_any_work_with_exit_2(tmp_path, capsys, spec):
    exr = write_exr(tmp_path / "photo.exr", tiny_reference())
    out = tmp_path / "o"
    assert cli.main(["run", "--scene", str(exr), "--sampler", "random", "--sampler", spec, "--checkpoints", "5",
                     "-o", str(out), "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "spends a renderer's independent passes" in err[0] and "photo" in err[0], err
    assert not out.exists()


def test_run_keeps_plain_adaptive_spp_on_an_exr(tmp_path):
    # Without a denoiser adaptive-spp stays the pixel sampler it was in run: every pixel once, on the reference.
    exr = write_exr(tmp_path / "photo.exr", tiny_reference())
    assert cli.main(["run", "--scene", str(exr), "--sampler", "adaptive-spp", "--checkpoints", "5,100",
                     "-o", str(tmp_path / "o"), "--no-report"]) == 0


@pytest.mark.slow
def test_on_the_live_oracle_every_pixel_gets_k_times_spp_samples_with_their_aux():
    from oracle.rendering.live import LiveMitsubaOracle

    o = LiveMitsubaOracle.for_scene("cornell", quality="ci", work_shape=(12, 18), spp=2, with_lines=False, aux=True)
    s = registry.make_sampler("uniform-spp[passes=3]").bind(o, seed=0)
    s.run_to_share(100.0 * 2 / 3)
    H, W = o.shape
    rows, cols = np.divmod(np.arange(H * W), W)
    assert (o.samples_at(rows, cols) == 4).all()
    albedo, normal = o.aux(rows, cols)
    assert albedo.shape == normal.shape == (H * W, 3) and albedo.dtype == np.float32
    assert 0 <= albedo.min() and albedo.max() <= 1
    s.run_to_share(100)
    assert s.finished and (o.samples_at(rows, cols) == 6).all()
