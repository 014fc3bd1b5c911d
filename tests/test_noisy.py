"""Noisy stack: averaging passes, sample counting, the CI stopping rule, the stack file, and a real Mitsuba stack."""

import numpy as np
import pytest

from bench.run import registry
from oracle import BudgetExceeded, InvalidReference, OracleError
from oracle.noisy import (
    _average,
    NoisyStack,
    NoisyStackOracle,
    ci_passes,
    read_stack,
    write_stack,
)
from oracle.rendering.stack import render_stack

SIGMA = 0.2


def synthetic_stack(shape=(48, 64), K=16, n=4, sigma=SIGMA, seed=0):
    """Known truth (smooth ramp plus a bright block) with i.i.d. Gaussian noise of std ``sigma`` per pass."""
    H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    truth = np.stack([0.5 + 0.5 * c / W, 0.4 + 0.3 * r / H, np.full((H, W), 0.6, np.float32)], axis=-1)
    truth[H // 4 : H // 2, W // 4 : W // 2] = [3.0, 2.5, 2.0]
    rng = np.random.default_rng(seed)
    passes = truth[None] + sigma * rng.standard_normal((K, H, W, 3)).astype(np.float32)
    ids = np.ones((H, W), np.uint32)
    ids[H // 4 : H // 2, W // 4 : W // 2] = 2
    lines = np.zeros((H, W), bool)
    lines[H // 4, W // 4 : W // 2] = True
    stack = NoisyStack(passes, n, truth, ids=ids, lines=lines, meta={"scene": "synthetic", "reference_spp": 1024})
    return stack, truth


def all_pixels(shape):
    return np.divmod(np.arange(shape[0] * shape[1]), shape[1])


def test_averaging_c_passes_divides_variance_by_c():
    stack, truth = synthetic_stack()
    rows, cols = all_pixels(stack.shape)
    for c in (1, 2, 4, 8, 16):
        oracle = NoisyStackOracle(stack, confidence=c)
        rgb, _ = oracle.evaluate(rows, cols)
        var = np.var(rgb - truth[rows, cols])
        # 9216 values per estimate: the variance is known to about 3 %.
        np.testing.assert_allclose(var, SIGMA**2 / c, rtol=0.08)
        np.testing.assert_array_equal(rgb, stack.mean_of(c)[rows, cols])
        assert oracle.n_samples == c * stack.spp_per_pass * rows.size


def test_confidence_beyond_K_is_an_error():
    stack, _ = synthetic_stack(K=4)
    oracle = NoisyStackOracle(stack)
    with pytest.raises(OracleError, match="K=4"):
        oracle.evaluate([0], [0], confidence=5)
    with pytest.raises(OracleError, match="between 1 and"):
        oracle.evaluate([0], [0], confidence=0)
    with pytest.raises(OracleError, match="K=4"):
        oracle.evaluate([0, 1], [0, 0], confidence=np.array([2, 9]))
    with pytest.raises(OracleError, match="K=4"):
        NoisyStackOracle(stack, confidence=7)
    with pytest.raises(OracleError, match="K=4"):
        stack.mean_of(5)
    assert oracle.n_evaluated == 0 and oracle.n_samples == 0


def test_samples_are_counted_and_raising_confidence_pays_only_the_extra_passes():
    stack, _ = synthetic_stack(K=8, n=4)
    oracle = NoisyStackOracle(stack)
    rows, cols = np.arange(10), np.arange(10) + 3
    v1, ids = oracle.evaluate(rows, cols)
    assert (oracle.n_evaluated, oracle.n_samples) == (10, 10 * 4)
    np.testing.assert_array_equal(ids, stack.ids[rows, cols])
    v3, _ = oracle.evaluate(rows, cols, confidence=3)
    assert (oracle.n_evaluated, oracle.n_samples) == (10, 10 * 3 * 4)
    np.testing.assert_array_equal(oracle.samples_at(rows, cols), np.full(10, 12))
    # Lower or equal confidence re-reads are free and deterministic (same first passes).
    v1b, _ = oracle.evaluate(rows, cols, confidence=1)
    v3b, _ = oracle.evaluate(rows, cols, confidence=3)
    np.testing.assert_array_equal(v1, v1b)
    np.testing.assert_array_equal(v3, v3b)
    assert oracle.n_samples == 10 * 3 * 4
    # Per-pixel confidences; a pixel repeated in one request pays its highest level once.
    oracle.evaluate([40, 40, 41], [1, 1, 1], confidence=np.array([2, 5, 1]))
    assert oracle.n_evaluated == 12
    assert oracle.n_samples == 10 * 12 + (5 + 1) * 4
    np.testing.assert_array_equal(oracle.recall([40], [1]), stack.mean_of(5)[[40], [1]])


def test_sample_and_pixel_budgets_refuse_without_side_effects():
    stack, _ = synthetic_stack(K=8, n=4)
    oracle = NoisyStackOracle(stack, sample_budget=100)
    oracle.evaluate(np.arange(5), np.zeros(5, int), confidence=4)  # 80 samples
    assert oracle.samples_remaining == 20
    with pytest.raises(BudgetExceeded, match="sample budget"):
        oracle.evaluate(np.arange(5), np.zeros(5, int), confidence=6)  # 5 * 2 * 4 = 40 more
    assert (oracle.n_evaluated, oracle.n_samples) == (5, 80)
    oracle.evaluate(np.arange(5), np.zeros(5, int), confidence=5)  # exactly 20 more
    assert oracle.samples_remaining == 0
    with oracle.limit(3), pytest.raises(BudgetExceeded):
        oracle.evaluate(np.arange(4), np.ones(4, int))
    assert oracle.n_evaluated == 5


def test_ci_stopping_rule():
    K = 16
    rng = np.random.default_rng(3)
    quiet = 1.0 + 1e-4 * rng.standard_normal((K, 50))
    # Alternating passes: never a narrow interval, whichever prefix is tested.
    loud = 1.0 + (-1.0) ** np.arange(K)[:, None] + 0.1 * rng.standard_normal((K, 50))
    c = ci_passes(np.concatenate([quiet, loud], axis=1), c_min=2, c_max=K, rel_ci=0.05, eps=1e-4)
    assert (c[:50] == 2).all()
    assert (c[50:] == K).all()
    # A zero-variance pixel stops at once; levels double from c_min and are capped at c_max.
    mid = 1.0 + 0.05 * rng.standard_normal((12, 400))
    c = ci_passes(mid, c_min=3, c_max=12, rel_ci=0.05)
    assert set(np.unique(c)) <= {3, 6, 12}
    assert len(np.unique(c)) > 1
    assert ci_passes(np.ones((4, 3)), c_min=2)[0] == 2
    with pytest.raises(OracleError):
        ci_passes(quiet, c_min=1)


def test_evaluate_adaptive_spends_passes_where_the_noise_is():
    H, W, K, n = 8, 10, 8, 2
    rng = np.random.default_rng(1)
    truth = np.full((H, W, 3), 1.0, np.float32)
    sigma = np.where(np.arange(W) < W // 2, 1e-5, 0.5).astype(np.float32)[None, :, None]
    passes = truth[None] + sigma[None] * rng.standard_normal((K, H, W, 3)).astype(np.float32)
    stack = NoisyStack(passes, n, truth)
    oracle = NoisyStackOracle(stack)
    rows, cols = all_pixels((H, W))
    rgb, ids, conf = oracle.evaluate_adaptive(rows, cols, c_min=2, c_max=K, rel_ci=0.02)
    assert ids is None
    assert (conf[cols < W // 2] == 2).all()
    assert (conf[cols >= W // 2] == K).all()
    assert oracle.n_samples == int(conf.sum()) * n
    for cv in np.unique(conf):
        sel = conf == cv
        np.testing.assert_array_equal(rgb[sel], stack.mean_of(int(cv))[rows[sel], cols[sel]])
    # Deterministic: asking again costs nothing and returns the same.
    rgb2, _, conf2 = oracle.evaluate_adaptive(rows, cols, c_min=2, c_max=K, rel_ci=0.02)
    np.testing.assert_array_equal(rgb, rgb2)
    np.testing.assert_array_equal(conf, conf2)
    assert oracle.n_samples == int(conf.sum()) * n


@pytest.mark.parametrize("name", registry.sampler_names())
def test_sampler_bound_to_stack_oracle_sees_only_pass_values(name):
    stack, truth = synthetic_stack(shape=(21, 17), K=4)
    oracle = NoisyStackOracle(stack, confidence=2)
    s = registry.make_sampler(name).bind(oracle, seed=0)
    assert s.shape == (21, 17) and s.has_ids and s.lines is not None
    s.run_to(oracle.n_pixels // 5)
    counts = (oracle.n_evaluated, oracle.n_requests, oracle.n_samples)
    img = s.reconstruct()
    assert counts == (oracle.n_evaluated, oracle.n_requests, oracle.n_samples)
    assert img.dtype == np.float32 and np.isfinite(img).all()
    s.run_to(oracle.n_pixels)
    img = s.reconstruct()
    if s.needs_renderer:
        # A spp sampler counts its own passes (not the oracle's default confidence): each pixel is the mean of
        # the passes it paid for, however many the sampler gave it.
        rows, cols = all_pixels((21, 17))
        k = (oracle.samples_at(rows, cols) // oracle.spp_per_pass).reshape(21, 17)
        assert (k >= 1).all()
        want = np.stack([stack.mean_of(int(c)) for c in range(1, stack.n_passes + 1)])[k - 1, *np.indices(k.shape)]
        np.testing.assert_array_equal(img, want)
    else:
        np.testing.assert_array_equal(img, stack.mean_of(2))
    assert not np.array_equal(s.reconstruct(), truth)
    np.testing.assert_array_equal(oracle.mask, np.ones((21, 17), bool))


def test_stack_file_round_trip_is_exact(tmp_path):
    stack, _ = synthetic_stack(shape=(7, 9), K=11, n=3)
    path = tmp_path / "s.exr"
    write_stack(path, stack)
    back = read_stack(path)
    np.testing.assert_array_equal(back.passes, stack.passes)
    np.testing.assert_array_equal(back.reference, stack.reference)
    np.testing.assert_array_equal(back.ids, stack.ids)
    np.testing.assert_array_equal(back.lines, stack.lines)
    assert back.spp_per_pass == 3 and back.n_passes == 11
    assert back.meta["scene"] == "synthetic" and back.meta["reference_spp"] == 1024
    assert [p.name for p in tmp_path.iterdir()] == ["s.exr"]  # no temporary left behind


def _write_parts(path, parts):
    import OpenEXR

    H, W = parts[0][1][next(iter(parts[0][1]))].shape
    dw = (np.array([0, 0], np.int32), np.array([W - 1, H - 1], np.int32))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "displayWindow": dw}
    objs = []
    for i, (name, chans) in enumerate(parts):
        h = dict(header)
        if i == 0:
            h.update({"dcm.stack_passes": 2, "dcm.stack_spp": 1})
        objs.append(OpenEXR.Part(h, dict(chans), name=name))
    with OpenEXR.File(objs) as f:
        f.write(str(path))


def _rgb(prefix, shape, value=0.5):
    return {f"{prefix}.{c}": np.full(shape, value, np.float32) for c in "RGB"}


def test_stack_with_passes_of_different_size_is_rejected(tmp_path):
    path = tmp_path / "bad.exr"
    _write_parts(path, [("main", {**_rgb("ref", (4, 5)), **_rgb("pass00", (4, 5))}), ("pass01", _rgb("pass01", (6, 5)))])
    with pytest.raises(InvalidReference, match=r"bad\.exr.*pass01\.R is 6x5 but the reference is 4x5"):
        read_stack(path)


def test_stack_with_passes_of_different_channels_is_rejected(tmp_path):
    path = tmp_path / "bad.exr"
    p1 = _rgb("pass01", (4, 5))
    del p1["pass01.B"]
    _write_parts(path, [("main", {**_rgb("ref", (4, 5)), **_rgb("pass00", (4, 5)), **p1})])
    with pytest.raises(InvalidReference, match=r"bad\.exr: pass01 has channels \['G', 'R'\]"):
        read_stack(path)
    p1 = {**_rgb("pass01", (4, 5)), "pass01.B": np.full((4, 5), 0.5, np.float16)}
    _write_parts(path, [("main", {**_rgb("ref", (4, 5)), **_rgb("pass00", (4, 5)), **p1})])
    with pytest.raises(InvalidReference, match="pass01.B is float16"):
        read_stack(path)
    _write_parts(path, [("main", {**_rgb("ref", (4, 5)), **_rgb("pass00", (4, 5))})])
    with pytest.raises(InvalidReference, match=r"declares 2 passes but the file holds passes \[0\]"):
        read_stack(path)


def test_stack_with_nonfinite_values_is_rejected(tmp_path):
    stack, _ = synthetic_stack(shape=(5, 6), K=3)
    path = tmp_path / "nan.exr"
    write_stack(path, stack)
    import OpenEXR

    f = OpenEXR.File(str(path), separate_channels=True)
    chans = {k: v.pixels.copy() for k, v in f.channels().items()}
    chans["pass02.G"][1, 2] = np.nan
    hdr = {k: f.header()[k] for k in ("dcm.stack_passes", "dcm.stack_spp")}
    with OpenEXR.File({"type": OpenEXR.scanlineimage, **hdr}, chans) as g:
        g.write(str(path))
    with pytest.raises(InvalidReference, match=r"nan\.exr: pass02 has 1 non-finite"):
        read_stack(path)
    with pytest.raises(InvalidReference, match="non-finite"):
        NoisyStack(np.full((2, 3, 3, 3), np.inf, np.float32), 1, np.zeros((3, 3, 3), np.float32))


def test_reading_a_plain_exr_or_missing_file(tmp_path):
    import OpenEXR

    path = tmp_path / "plain.exr"
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, _rgb("x", (3, 3))) as f:
        f.write(str(path))
    with pytest.raises(InvalidReference, match="not a noisy stack"):
        read_stack(path)
    with pytest.raises(FileNotFoundError):
        read_stack(tmp_path / "absent.exr")


def _tiny_scene_dict():
    import mitsuba as mi

    T = mi.ScalarTransform4f
    diffuse = lambda rgb: {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb}}  # noqa: E731
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": {
            "type": "perspective",
            "fov": 45,
            "to_world": T().look_at(origin=[0, 0, 3.2], target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": 16, "height": 16, "pixel_format": "rgb"},
        },
        "floor": {"type": "rectangle", "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90), "bsdf": diffuse([0.7, 0.7, 0.7])},
        "ball": {"type": "sphere", "center": [0.2, -0.5, 0], "radius": 0.5, "bsdf": diffuse([0.2, 0.6, 0.2])},
        "light": {
            "type": "rectangle",
            "to_world": T().translate([0, 1.2, 0]).rotate([1, 0, 0], 90).scale(0.5),
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [8, 8, 8]}},
        },
    }


@pytest.fixture(scope="module")
def llvm():
    """Selects the project's Mitsuba variant: llvm_ad_rgb with libLLVM >= 19, else scalar_rgb."""
    import mitsuba as mi

    from oracle.rendering.variant import variant

    variant()
    return mi


@pytest.mark.slow
def test_render_stack_from_a_mitsuba_dict(llvm, tmp_path):
    stack = render_stack(_tiny_scene_dict(), work_shape=(6, 8), passes=4, spp_per_pass=4, reference_spp=512,
                         seed=5, progress=False)
    assert stack.passes.shape == (4, 6, 8, 3) and stack.reference.shape == (6, 8, 3)
    assert stack.spp_per_pass == 4 and stack.meta["reference_spp"] == 512
    assert stack.meta["rfilter"] == "BoxFilter"
    # Independent seeds: no two passes are the same image.
    assert all(not np.array_equal(stack.passes[0], stack.passes[k]) for k in range(1, 4))
    # The mean of the passes estimates the same image as the converged reference.
    np.testing.assert_allclose(stack.mean_of(4).mean(), stack.reference.mean(), rtol=0.15)
    assert stack.ids.dtype == np.uint32 and {1, 2} <= set(np.unique(stack.ids))
    write_stack(tmp_path / "tiny.exr", stack)
    back = read_stack(tmp_path / "tiny.exr")
    np.testing.assert_array_equal(back.passes, stack.passes)
    # Same seed, same stack.
    again = render_stack(_tiny_scene_dict(), work_shape=(6, 8), passes=2, spp_per_pass=4, reference_spp=4,
                         seed=5, progress=False)
    np.testing.assert_array_equal(again.passes, stack.passes[:2])


@pytest.mark.slow
def test_render_stack_of_a_builtin_scene_uses_the_cached_reference(llvm, tmp_path):
    from oracle.rendering import render

    shape = (24, 36)
    stack = render_stack("cornell", work_shape=shape, passes=3, spp_per_pass=2, reference_spp=16, seed=4,
                         cache_dir=tmp_path, progress=False)
    ref, _ = render.get_reference("cornell", work_shape=shape, spp=16, seed=4, cache_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(stack.reference, ref.radiance)
    np.testing.assert_array_equal(stack.ids, ref.ids)
    np.testing.assert_array_equal(stack.lines, ref.lines)
    assert stack.passes.shape == (3,) + shape + (3,) and stack.meta["scene"] == "cornell"
    np.testing.assert_allclose(stack.mean_of(3).mean(), ref.radiance.mean(), rtol=0.2)


@pytest.mark.slow
def test_render_stack_by_name_needs_no_variant_set_first(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys; from oracle.rendering.stack import render_stack; "
        "s = render_stack('cornell', work_shape=(6, 9), passes=1, spp_per_pass=1, reference_spp=2, "
        "cache_dir=sys.argv[1], progress=False); print(s.passes.shape)"
    )
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=root, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.rstrip().endswith("(1, 6, 9, 3)")  # Mitsuba may log (coloured) warnings first


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_running_sums_give_the_bits_of_the_mean_of_the_first_c_passes(seed):
    # Random requests: raises by one pass and by many, repeats, re-reads below what a pixel paid, duplicates.
    stack, _ = synthetic_stack((12, 16), K=9)
    rng = np.random.default_rng(seed)
    oracle = NoisyStackOracle(stack)
    H, W = stack.shape
    for _ in range(40):
        n = int(rng.integers(1, 60))
        rows, cols = rng.integers(0, H, n), rng.integers(0, W, n)
        conf = rng.integers(1, stack.n_passes + 1, n)
        rgb, _ = oracle.evaluate(rows, cols, confidence=conf)
        # Each entry is the mean of passes 0..c-1 at its own c, summed in float64 in pass order.
        want = np.stack([_average(stack.passes[:c, r, q][:, None], int(c))[0] for r, q, c in zip(rows, cols, conf)])
        np.testing.assert_array_equal(rgb, want)
