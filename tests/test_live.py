"""Live Mitsuba oracle on a tiny real scene: convergence to mi.render, added samples, ids, interruption and resume."""

import re
import subprocess
import sys
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

from bench.run import registry
from oracle import BudgetExceeded, OracleError
from oracle.rendering.live import LiveMitsubaOracle, primary_ids, trace_pixels

# Every test traces rays with Mitsuba: the whole file is the slow lane's.
pytestmark = pytest.mark.slow

H, W = 12, 16


def _set_variant():
    """The project's own choice: llvm_ad_rgb with libLLVM >= 19, else scalar_rgb (never skips)."""
    from oracle.rendering.variant import variant

    variant()


@pytest.fixture(scope="module")
def scene(box_scene):
    _set_variant()
    return mi.load_dict(box_scene(H, W), optimize=False)


def all_pixels():
    return np.divmod(np.arange(H * W), W)


def test_pixels_converge_to_the_full_frame_render(scene):
    spp = 256
    rows, cols = all_pixels()
    oracle = LiveMitsubaOracle(scene, spp=spp, seed=3)
    live, _ = oracle.evaluate(rows, cols)
    ref1 = np.asarray(mi.render(scene, spp=spp, seed=101), np.float32)[rows, cols]
    ref2 = np.asarray(mi.render(scene, spp=spp, seed=202), np.float32)[rows, cols]
    # live vs ref1 must look like two independent renders at the same spp (ref2 vs ref1).
    noise = np.mean((ref2 - ref1) ** 2)
    assert noise > 0
    assert np.mean((live - ref1) ** 2) < 2.0 * noise
    # No bias: mean difference within 4 standard errors of the per-value noise.
    assert abs(np.mean(live - ref1)) < 4 * np.sqrt(noise / live.size) + 1e-6
    # and the structure matches: a wrong pixel mapping would be far off.
    flipped = ref1.reshape(H, W, 3)[::-1].reshape(-1, 3)
    assert np.mean((live - flipped) ** 2) > 10 * noise
    assert oracle.n_samples == H * W * spp and oracle.n_evaluated == H * W
    np.testing.assert_allclose(trace_pixels(scene, rows[:5], cols[:5], 4096, seed=1), ref1[:5], rtol=0.2, atol=0.02)


def test_repeat_is_free_refine_adds_samples(scene):
    oracle = LiveMitsubaOracle(scene, spp=8, seed=1)
    rows, cols = np.array([3, 11, 11, 10]), np.array([1, 8, 8, 4])  # wall, sphere (twice), floor
    v1, _ = oracle.evaluate(rows, cols)
    assert (oracle.n_evaluated, oracle.n_samples, oracle.n_batches) == (3, 24, 1)
    v1b, _ = oracle.evaluate(rows, cols)
    np.testing.assert_array_equal(v1, v1b)
    assert (oracle.n_samples, oracle.n_batches) == (24, 1)
    np.testing.assert_array_equal(oracle.recall(rows, cols), v1)
    v2, _ = oracle.refine(rows, cols, 8)
    np.testing.assert_array_equal(oracle.samples_at(rows, cols), [16, 16, 16, 16])
    assert oracle.n_evaluated == 3 and oracle.n_samples == 48
    assert not np.array_equal(v1, v2)
    np.testing.assert_array_equal(oracle.recall(rows, cols), v2)
    # confidence c brings a pixel to c * spp samples; only the missing ones are traced.
    oracle.evaluate(rows[:1], cols[:1], confidence=3)
    np.testing.assert_array_equal(oracle.samples_at(rows, cols), [24, 16, 16, 16])
    oracle.evaluate(rows[:1], cols[:1], confidence=2)
    assert oracle.n_samples == 56
    assert oracle.time_s > 0


def test_same_seed_same_values_other_seed_other_values(scene):
    rows, cols = np.array([1, 6, 11]), np.array([2, 9, 15])
    runs = []
    for seed in (5, 5, 6):
        o = LiveMitsubaOracle(scene, spp=4, seed=seed)
        a, _ = o.evaluate(rows, cols)
        b, _ = o.refine(rows[:2], cols[:2], 4)
        runs.append(np.concatenate([a, b]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_ids_are_primary_hit_shape_index_plus_one(scene):
    names = [s.id() for s in scene.shapes()]
    rows, cols = all_pixels()
    oracle = LiveMitsubaOracle(scene, spp=1, seed=0)
    _, ids = oracle.evaluate(rows, cols)
    assert oracle.has_ids and ids.dtype == np.uint32
    ids = ids.reshape(H, W)
    np.testing.assert_array_equal(ids, primary_ids(scene, rows, cols).reshape(H, W))
    assert ids[0, 0] == names.index("left") + 1  # the wall fills the left columns
    assert ids[0, W - 1] == 0  # nothing behind the top right: background
    assert ids[H - 1, W // 2 - 1] == names.index("sphere") + 1
    assert ids[H - 1, 4] == names.index("floor") + 1
    no_ids = LiveMitsubaOracle(scene, spp=1, ids=False)
    assert not no_ids.has_ids and no_ids.evaluate([0], [0])[1] is None


def test_interrupted_request_keeps_committed_batches_and_resumes(scene, tmp_path):
    rows, cols = all_pixels()
    full = LiveMitsubaOracle(scene, spp=4, seed=9, batch_samples=40)  # 10 pixels per batch
    expect, expect_ids = full.evaluate(rows, cols)
    assert full.n_batches == -(-H * W // 10)

    class Stop(Exception):
        pass

    def stop_after_two(oracle, info):
        if info["batch"] == 1:
            raise Stop

    part = LiveMitsubaOracle(scene, spp=4, seed=9, batch_samples=40, on_batch=stop_after_two)
    with pytest.raises(Stop):
        part.evaluate(rows, cols)
    assert part.n_evaluated == 20 and part.n_samples == 80 and part.n_batches == 2
    flat_done = np.flatnonzero(part.mask.ravel())
    np.testing.assert_array_equal(flat_done, np.arange(20))  # batches follow flat pixel order
    np.testing.assert_array_equal(part.recall(rows[:20], cols[:20]), expect[:20])
    part.save_state(tmp_path / "state.npz")

    resumed = LiveMitsubaOracle(scene, spp=4, seed=9, batch_samples=40)
    resumed.load_state(tmp_path / "state.npz")
    assert resumed.n_evaluated == 20 and resumed.n_batches == 2
    got, got_ids = resumed.evaluate(rows, cols)
    np.testing.assert_array_equal(got, expect)
    np.testing.assert_array_equal(got_ids, expect_ids)
    assert resumed.n_evaluated == H * W and resumed.n_samples == full.n_samples

    other = LiveMitsubaOracle(scene, spp=4, seed=10)
    with pytest.raises(OracleError, match="seed=9"):
        other.load_state(tmp_path / "state.npz")
    with pytest.raises(FileNotFoundError):
        other.load_state(tmp_path / "absent.npz")


@pytest.fixture
def ctrl_c_raises():
    """Python's own Ctrl-C handler, even where the runner was started with SIGINT ignored (a background job)."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_ctrl_c_keeps_committed_batches_and_never_half_commits(scene, ctrl_c_raises):
    import os
    import signal

    from oracle.rendering.live import _sigint_deferred

    def ctrl_c_after_first(oracle, info):
        if info["batch"] == 0:
            os.kill(os.getpid(), signal.SIGINT)

    oracle = LiveMitsubaOracle(scene, spp=2, seed=0, batch_samples=20, on_batch=ctrl_c_after_first)
    rows, cols = all_pixels()
    with pytest.raises(KeyboardInterrupt):
        oracle.evaluate(rows, cols)
    assert oracle.n_batches == 1 and oracle.n_evaluated == 10 and oracle.n_samples == 20
    # A Ctrl-C inside a commit is held until the commit is complete.
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with _sigint_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            reached.append(True)
    assert reached == [True]


def test_budgets_refuse_before_tracing(scene):
    oracle = LiveMitsubaOracle(scene, spp=4, budget=5, sample_budget=30)
    with pytest.raises(BudgetExceeded):
        oracle.evaluate(np.arange(6), np.zeros(6, int))
    with pytest.raises(BudgetExceeded, match="sample budget"):
        oracle.evaluate(np.arange(4), np.zeros(4, int), confidence=2)
    assert (oracle.n_evaluated, oracle.n_samples, oracle.n_batches) == (0, 0, 0)
    with oracle.limit(2), pytest.raises(BudgetExceeded):
        oracle.evaluate([0, 1, 2], [0, 0, 0])
    with oracle.frozen(), pytest.raises(OracleError, match="reconstruct"):
        oracle.evaluate([0], [0])
    with pytest.raises(OracleError, match="out of range"):
        oracle.evaluate([H], [0])


def test_evaluate_adaptive_stops_dark_pixels_early(scene):
    oracle = LiveMitsubaOracle(scene, spp=4, seed=2)
    rows, cols = all_pixels()
    rgb, ids, conf = oracle.evaluate_adaptive(rows, cols, c_min=1, c_max=8, rel_ci=0.05, eps=1e-4)
    assert set(np.unique(conf)) <= {1, 2, 4, 8}
    np.testing.assert_array_equal(oracle.samples_at(rows, cols), conf * 4)
    black = (rgb == 0).all(axis=1)  # every sample missed: zero variance, stops at once
    assert black.any() and (conf[black] == 1).all()
    assert (conf[~black] > 1).any()
    assert oracle.n_samples == int(conf.sum()) * 4
    np.testing.assert_array_equal(oracle.recall(rows, cols), rgb)


@pytest.mark.parametrize("name", registry.sampler_names())
def test_sampler_bound_to_live_oracle(scene, name):
    oracle = LiveMitsubaOracle(scene, spp=2, seed=0)
    s = registry.make_sampler(name).bind(oracle, seed=4)
    assert s.shape == (H, W) and s.has_ids and s.lines is None
    s.run_to(oracle.n_pixels // 4)
    counts = (oracle.n_evaluated, oracle.n_requests, oracle.n_samples, oracle.n_batches)
    img = s.reconstruct()
    assert counts == (oracle.n_evaluated, oracle.n_requests, oracle.n_samples, oracle.n_batches)
    assert img.dtype == np.float32 and img.shape == (H, W, 3) and np.isfinite(img).all()
    r, c = np.nonzero(oracle.mask)
    np.testing.assert_array_equal(img[r, c], oracle.recall(r, c))
    assert oracle.n_evaluated == oracle.mask.sum() <= oracle.n_pixels // 4
    assert oracle.remaining == oracle.n_pixels - oracle.n_evaluated
    assert oracle.count_new(np.arange(H), np.zeros(H, int)) == int((~oracle.mask[:, 0]).sum())
    s.run_to(oracle.n_pixels)
    rows, cols = all_pixels()
    np.testing.assert_array_equal(s.reconstruct()[rows, cols], oracle.recall(rows, cols))


_SCALAR_SCRIPT = r"""
import sys, numpy as np, mitsuba as mi
mi.set_variant("scalar_rgb")
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
from conftest import make_box_scene
from oracle.rendering.live import LiveMitsubaOracle
scene = mi.load_dict(make_box_scene(3, 4), optimize=False)
o = LiveMitsubaOracle(scene, spp=4, seed=1, aux=True)
rows, cols = np.divmod(np.arange(12), 4)
rgb, ids = o.evaluate(rows, cols)
assert np.isfinite(rgb).all() and rgb.max() > 0, rgb
assert o.n_samples == 48 and o.variant == "scalar_rgb"
names = [s.id() for s in scene.shapes()]
assert ids.reshape(3, 4)[0, 0] == names.index("left") + 1, ids
albedo, normal = o.aux(rows, cols)  # the AOVs of the same samples, in the scalar loop too
assert albedo.shape == normal.shape == (12, 3) and 0 <= albedo.min() and albedo.max() <= 0.7 + 1e-6, albedo
assert albedo.max() > 0 and (np.linalg.norm(normal, axis=1) <= 1 + 1e-5).all(), normal
print("ok", float(rgb.mean()))
"""


def test_scalar_variant_fallback_works():
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", _SCALAR_SCRIPT, str(root), str(root / "tests")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert re.search(r"ok [-+.0-9e]+$", r.stdout.rstrip())  # Mitsuba may log (coloured) warnings first


def test_builtin_scene_matches_the_reference_renderer(scene):
    from oracle.rendering import render

    shape, spp = (48, 72), 32
    oracle = LiveMitsubaOracle.for_scene("cornell", work_shape=shape, spp=spp, seed=1)
    assert oracle.shape == shape and oracle.lines is not None and oracle.lines.shape == shape
    rows, cols = np.divmod(np.arange(shape[0] * shape[1]), shape[1])
    live, ids = oracle.evaluate(rows, cols)
    ref = render.render_reference("cornell", work_shape=shape, spp=spp, seed=3, progress=False)
    np.testing.assert_array_equal(ids.reshape(shape), ref.ids)
    np.testing.assert_array_equal(oracle.lines, ref.lines)
    # Unbiased against the reference renderer: E|live - ref|^2 = var(live) + var(ref). The reference uses
    # scrambled low-discrepancy samples and the live oracle independent ones, so each variance is measured
    # on its own: var(live) from a second seed, var(ref) = E|half0 - half1|^2 / 4 (ref is the halves' mean).
    live2, _ = LiveMitsubaOracle.for_scene("cornell", work_shape=shape, spp=spp, seed=2).evaluate(rows, cols)
    var_live = np.mean((live - live2) ** 2) / 2
    var_ref = np.mean((ref.halves[0] - ref.halves[1]) ** 2) / 4
    d = np.mean((live.reshape(shape + (3,)) - ref.radiance) ** 2)
    expected = var_live + var_ref
    assert 0.7 * expected < d < 1.4 * expected


def test_noise_is_the_standard_error_of_the_running_mean(scene):
    rows, cols = all_pixels()
    lum = np.array([0.2126, 0.7152, 0.0722])
    oracles = [LiveMitsubaOracle(scene, spp=16, seed=seed) for seed in range(4)]
    ys = np.array([o.evaluate(rows, cols)[0] @ lum for o in oracles])
    sig = np.array([o.noise(rows, cols) for o in oracles])
    assert sig.shape == (4, H * W) and np.all(np.isfinite(sig)) and np.all(sig >= 0)
    lit = sig.mean(axis=0) > 0
    assert lit.sum() > H * W // 4  # the background is black
    # the spread of independent means is what noise() predicts (the median is robust to fireflies)
    ratio = np.median(ys.std(axis=0, ddof=1)[lit] / sig.mean(axis=0)[lit])
    assert 0.6 < ratio < 1.5
    # more samples, smaller error
    a = oracles[0]
    a.refine(rows, cols, 48)
    assert np.mean(a.noise(rows, cols)[lit] ** 2) < 0.5 * np.mean(sig[0, lit] ** 2)


def test_frozen_kernels_give_the_values_of_plain_tracing(scene):
    rows, cols = all_pixels()
    frozen = LiveMitsubaOracle(scene, spp=4, seed=3)
    plain = LiveMitsubaOracle(scene, spp=4, seed=3)
    if frozen._tracer.scalar:
        # the scalar fallback (no libLLVM) traces sample by sample: nothing is frozen
        assert frozen._tracer._frozen is None
        np.testing.assert_array_equal(frozen.evaluate(rows, cols)[0], plain.evaluate(rows, cols)[0])
        return
    plain._tracer._frozen = None
    for a, b in ((0, 7), (7, 40), (40, 41), (41, H * W)):  # requests of different sizes replay one recording
        np.testing.assert_array_equal(frozen.evaluate(rows[a:b], cols[a:b])[0], plain.evaluate(rows[a:b], cols[a:b])[0])
    assert frozen._tracer._frozen is not None  # no fallback happened


# -- albedo and normal beside the colour (issue 23, item 2) -----------------------------------------------------
def test_aux_leaves_the_colour_bit_identical_and_gives_the_scenes_albedo(scene):
    rows, cols = all_pixels()
    with_aux = LiveMitsubaOracle(scene, spp=4, seed=5, aux=True)
    without = LiveMitsubaOracle(scene, spp=4, seed=5)  # off by default: timings without a denoiser stay as they were
    assert with_aux.has_aux and not without.has_aux and without.aux_reason == "not asked for (aux=True)"
    for c in (1, 3):
        a, _ = with_aux.evaluate(rows, cols, confidence=c)
        b, _ = without.evaluate(rows, cols, confidence=c)
        np.testing.assert_array_equal(a, b)
    albedo, normal = with_aux.aux(rows, cols)
    assert albedo.shape == normal.shape == (H * W, 3) and albedo.dtype == normal.dtype == np.float32
    # Every reflectance of the box scene is diffuse: 0.7 grey floor, (0.7, 0.1, 0.1) red wall, 0.5 sphere.
    assert 0.0 <= albedo.min() and albedo.max() <= 0.7 + 1e-6
    assert np.isclose(albedo, [0.7, 0.1, 0.1], atol=1e-6).all(axis=1).any()
    assert np.isclose(albedo, 0.5, atol=1e-6).all(axis=1).any()
    assert (np.linalg.norm(normal, axis=1) <= 1 + 1e-5).all()
    with pytest.raises(OracleError, match=r"records no albedo or normal: not asked for \(aux=True\)"):
        without.aux(rows, cols)
    with pytest.raises(OracleError, match="never evaluated"):
        LiveMitsubaOracle(scene, spp=1, aux=True).aux([0], [0])


def test_aux_is_saved_and_restored_with_the_state(scene, tmp_path):
    rows, cols = all_pixels()
    part = LiveMitsubaOracle(scene, spp=2, seed=9, aux=True)
    part.evaluate(rows[:50], cols[:50])
    part.save_state(tmp_path / "state.npz")
    back = LiveMitsubaOracle(scene, spp=2, seed=9, aux=True)
    back.load_state(tmp_path / "state.npz")
    for a, b in zip(back.aux(rows[:50], cols[:50]), part.aux(rows[:50], cols[:50])):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(OracleError, match="aux=True but this oracle has aux=False"):
        LiveMitsubaOracle(scene, spp=2, seed=9, aux=False).load_state(tmp_path / "state.npz")
