"""One conformance suite run over every registered sampler and every sampler+reconstructor combination.

These properties hold for any sampler that follows ``oracle.Sampler``:
limits respected and counts monotone, ``reconstruct()`` evaluates nothing
and returns a finite float32 (H, W, 3) image, the same seed gives the same
mask and image, and 100% gives the reference exactly, on odd sizes too.

A sampler that ``needs_renderer`` (``uniform-spp``) spends samples of
independent passes: it runs the same properties on a noisy stack, where 100%
is the mean of every pass, and must refuse a converged oracle in one line.
"""

import numpy as np
import pytest

from bench.run import registry
from oracle import PixelOracle
from oracle.errors import SamplerError
from oracle.noisy import NoisyStack, NoisyStackOracle

# Slow reconstructors are exercised on a smaller image; their cost grows fast with size.
_SLOW = ("fsr", "biharmonic")
# settings that change DCM's schedule or painting and are off by default go through the suite as well
ALL_SPECS = registry.list_specs() + ["dcm[centres=true]", "dcm[fill=bilinear]", "dcm[descend=1]", "dcm[descend=4]",
                                        "dcm[tail=6]", "dcm[tail=8,tail_share=0.5]",
                                        "dcm[tail=6,tail_share=auto,tail_fill=pullpush]",
                                        "dcm[tail=6,tail_explore=1]", "dcm[tail=6,tail_track=true]",
                                        "dcm[tail=6,tail_spread=0.25]", "dcm[tail=6,tail_tone=true]",
                                        "dcm[tail=6,tail_judge=change]", "dcm[tail=6,tail_fine=true]",
                                        "dcm[tail=6,tail_judge=current]", "dcm[express=1]",
                                        "dcm[express_even=32]", "dcm[rank=0.5]",
                                        "dcm[order_tone=0.5]"]


def _needs_renderer(spec):
    sampler = registry.make_sampler(spec)
    return bool(getattr(getattr(sampler, "inner", sampler), "needs_renderer", False))


# Samplers of independent passes run on a noisy stack below; every other one on the converged reference.
RENDERER_SPECS = [s for s in ALL_SPECS if _needs_renderer(s)]
ALL_SPECS = [s for s in ALL_SPECS if s not in RENDERER_SPECS]
PIXEL_SAMPLERS = [n for n in registry.sampler_names() if not _needs_renderer(n)]
RENDERER_SAMPLERS = [n for n in registry.sampler_names() if _needs_renderer(n)]


def _shape_for(spec):
    return (13, 19) if any(spec.endswith("+" + r) for r in _SLOW) else (37, 53)


def _bound(spec, ref, *, seed=0):
    oracle = PixelOracle(ref)
    return registry.make_sampler(spec).bind(oracle, seed=seed), oracle, ref


def _checkpoints(n):
    return sorted({max(1, int(round(n * f))) for f in (0.01, 0.03, 0.06, 0.1, 0.2, 0.5)})


@pytest.mark.parametrize("spec", ALL_SPECS)
def test_steps_respect_limit_and_counts_are_monotone(spec, scene_like):
    s, o, _ = _bound(spec, scene_like(_shape_for(spec)))
    last = 0
    for limit in (1, 7, 0, 50, 3, 200, 1000):
        spent = s.step(limit)
        assert 0 <= spent <= limit
        assert o.n_evaluated == last + spent
        last = o.n_evaluated
    assert o.mask.sum() == o.n_evaluated


@pytest.mark.parametrize("spec", ALL_SPECS)
def test_reconstruct_evaluates_nothing_and_is_finite_float32(spec, scene_like):
    s, o, ref = _bound(spec, scene_like(_shape_for(spec)))
    H, W = ref.shape
    img0 = s.reconstruct()  # before any evaluation: still an image
    assert img0.shape == (H, W, 3) and img0.dtype == np.float32
    for n in _checkpoints(o.n_pixels):
        s.run_to(n)
        counts = (o.n_evaluated, o.n_requests, o.n_calls)
        img = s.reconstruct()
        assert (o.n_evaluated, o.n_requests, o.n_calls) == counts
        assert img.shape == (H, W, 3) and img.dtype == np.float32
        assert np.isfinite(img).all()


@pytest.mark.parametrize("spec", ALL_SPECS)
def test_same_seed_same_result(spec, scene_like):
    results = []
    for _ in range(2):
        s, o, _ = _bound(spec, scene_like(_shape_for(spec)), seed=11)
        s.run_to(int(0.08 * o.n_pixels))
        results.append((o.mask.copy(), s.reconstruct()))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("spec", ALL_SPECS)
def test_full_budget_gives_reference_exactly(spec, scene_like):
    s, o, ref = _bound(spec, scene_like(_shape_for(spec)))
    s.run_to(o.n_pixels)
    assert s.finished
    assert o.n_evaluated == o.n_pixels
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


@pytest.mark.parametrize("spec", PIXEL_SAMPLERS)
@pytest.mark.parametrize("shape", [(1, 1), (2, 9), (9, 2), (17, 31), (64, 40)])
def test_odd_sizes(spec, shape, scene_like):
    s, o, ref = _bound(spec, scene_like(shape))
    s.run_to(max(1, o.n_pixels // 10))
    assert np.isfinite(s.reconstruct()).all()
    s.run_to(o.n_pixels)
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


@pytest.mark.parametrize("spec", PIXEL_SAMPLERS)
def test_runs_without_ids_or_lines(spec, scene_like):
    s, o, ref = _bound(spec, scene_like((29, 41), with_ids=False, with_lines=False))
    s.run_to(o.n_pixels // 8)
    assert np.isfinite(s.reconstruct()).all()
    s.run_to(o.n_pixels)
    np.testing.assert_array_equal(s.reconstruct(), ref.radiance)


@pytest.mark.parametrize("spec", PIXEL_SAMPLERS)
def test_error_at_60pct_not_worse_than_at_5pct(spec, scene_like):
    # Not a quality ranking: only that more pixels never make the image much worse overall.
    s, o, ref = _bound(spec, scene_like((48, 64)))
    errs = []
    for f in (0.05, 0.25, 0.6):
        s.run_to(int(f * o.n_pixels))
        errs.append(np.abs(s.reconstruct() - ref.radiance).sum() / np.abs(ref.radiance).sum())
    assert errs[2] <= errs[0] + 1e-6


# -- samplers of a renderer's passes, on a noisy stack ------------------------------------------------------
K_STACK = 4


def _stack(ref, K=K_STACK, seed=0):
    """K noisy passes (Gaussian, 10% of the mean) around ``ref``'s radiance, with albedo and normal."""
    rng = np.random.default_rng(seed)
    rad = ref.radiance
    passes = rad[None] + 0.1 * float(rad.mean()) * rng.standard_normal((K,) + rad.shape).astype(np.float32)
    aux = np.broadcast_to(np.float32(0.5), passes.shape)
    return NoisyStack(passes, 2, rad, ids=ref.ids, lines=ref.lines, albedo=aux, normal=aux)


def _bound_stack(spec, ref, *, seed=0):
    stack = _stack(ref)
    oracle = NoisyStackOracle(stack)
    return registry.make_sampler(spec).bind(oracle, seed=seed), oracle, stack


def _run_out(s, o, cap=10**9):
    """Step until the sampler finishes or spends nothing."""
    while not s.finished:
        before = o.n_samples
        s.step(cap)
        if o.n_samples == before:
            break


@pytest.mark.parametrize("spec", RENDERER_SPECS)
def test_renderer_sampler_refuses_a_converged_oracle_in_one_line(spec, scene_like):
    with pytest.raises(SamplerError, match="needs a renderer") as info:
        registry.make_sampler(spec).bind(PixelOracle(scene_like((9, 11))), seed=0)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("spec", RENDERER_SPECS)
def test_renderer_sampler_steps_respect_limit_and_counts_are_monotone(spec, scene_like):
    s, o, _ = _bound_stack(spec, scene_like((37, 53)))
    last_px, last_samples = 0, 0
    for limit in (1, 7, 0, 50, 3, 200, 1000, 5000):
        spent = s.step(limit)
        assert 0 <= spent <= limit
        assert o.n_evaluated == last_px + spent
        assert o.n_samples >= last_samples
        last_px, last_samples = o.n_evaluated, o.n_samples
    assert o.mask.sum() == o.n_evaluated


@pytest.mark.parametrize("spec", RENDERER_SPECS)
def test_renderer_sampler_reconstructs_without_evaluating(spec, scene_like):
    s, o, stack = _bound_stack(spec, scene_like((37, 53)))
    H, W = stack.shape
    img0 = s.reconstruct()
    assert img0.shape == (H, W, 3) and img0.dtype == np.float32
    for limit in (20, 300, H * W, 2 * H * W):
        s.step(limit)
        counts = (o.n_evaluated, o.n_requests, o.n_calls, o.n_samples)
        img = s.reconstruct()
        assert (o.n_evaluated, o.n_requests, o.n_calls, o.n_samples) == counts
        assert img.shape == (H, W, 3) and img.dtype == np.float32 and np.isfinite(img).all()


@pytest.mark.parametrize("spec", RENDERER_SPECS)
def test_renderer_sampler_same_seed_same_result(spec, scene_like):
    results = []
    for _ in range(2):
        s, o, _ = _bound_stack(spec, scene_like((37, 53)), seed=11)
        s.step(int(1.3 * o.n_pixels))
        results.append((o.mask.copy(), o.n_samples, s.reconstruct()))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert results[0][1] == results[1][1]
    np.testing.assert_array_equal(results[0][2], results[1][2])


@pytest.mark.parametrize("spec", RENDERER_SPECS)
@pytest.mark.parametrize("shape", [(1, 1), (2, 9), (9, 2), (17, 31)])
def test_renderer_sampler_full_budget_is_the_mean_of_every_pass(spec, shape, scene_like):
    s, o, stack = _bound_stack(spec, scene_like(shape))
    _run_out(s, o)
    assert s.finished
    assert o.n_samples == K_STACK * stack.spp_per_pass * o.n_pixels
    np.testing.assert_array_equal(s.reconstruct(), stack.mean_of(K_STACK))


def _declared(group_names, loader):
    out = []
    for name in group_names():
        for key, p in loader(name).params.items():
            out.append((name, key, p))
    return out


_PARAMS = (_declared(registry.sampler_names, lambda n: registry._load(registry.SAMPLER_GROUP, n))
           + _declared(registry.reconstructor_names, lambda n: registry._load(registry.RECONSTRUCTOR_GROUP, n))
           + _declared(registry.denoiser_names, registry.denoiser_class))


@pytest.mark.parametrize("name, key, declared", _PARAMS, ids=[f"{n}.{k}" for n, k, _ in _PARAMS])
def test_every_parameter_declares_a_check_and_a_bad_value_is_refused_by_the_spec(name, key, declared):
    from oracle.errors import SamplerError
    from oracle.params import Param

    assert isinstance(declared, Param) and declared.check is not None, f"{name}.{key} declares no check"
    assert declared.check.accepts(declared.default), f"{name}.{key}: the default fails its own check"
    is_stage = name in registry.reconstructor_names() or name in registry.denoiser_names()
    spec = (lambda v: f"random+{name}[{key}={v}]") if is_stage else (lambda v: f"{name}[{key}={v}]")
    bad = ["notavalue"]
    if declared.check.refused is not None:
        bad.append(declared.check.refused)
    for value in bad:
        with pytest.raises(SamplerError, match=rf"{name}: parameter {key} must be .+, got"):
            registry.parse_spec(spec(value))
    # the default, given explicitly, is accepted
    default = str(declared.default).lower() if isinstance(declared.default, bool) else declared.default
    registry.parse_spec(spec("none" if default is None else default))


# -- SOURCE+denoiser: the same pixels and counts as the source, its image denoised ---------------------------
# A denoiser changes the image, not the pixels: the composition must spend exactly what its source spends, step by
# step, evaluate nothing while reconstructing, and be deterministic. 100% is no longer the reference exactly; it is
# exactly the denoiser's output on the source's 100% image (the reference, or the mean of every pass), which is
# close to it: rel L1 of the denoised 37x53 reference 0.0090 for oidn and 0.0026 for nlmeans (measured), so 0.02.
from bench.run.denoisers import denoiser_names, make_denoiser  # noqa: E402
from oracle.reconstruct import linear_fill  # noqa: E402

DENOISED_TOL = 0.02
DENOISED_SPECS = [f"{s}+{d}" for s in PIXEL_SAMPLERS for d in denoiser_names()] + ["stratified+fsr+nlmeans"]
AUX_SPECS = [f"{s}+{d}" for s in RENDERER_SAMPLERS for d in denoiser_names()] + [
    "uniform-spp+oidn[aux=albedo+normal]", "dcm[confidence=2]+oidn[aux=albedo]",
    "adaptive-spp+oidn[aux=albedo+normal]"]


def _source_of(spec):
    """The spec without its denoiser: the image source the denoiser runs after."""
    s = registry.parse_spec(spec)
    return str(registry.SamplerSpec(s.sampler, s.params, s.reconstructor, s.recon_params))


def _aux_stack(ref, K=K_STACK, seed=0):
    """As :func:`_stack`, with albedo and normal that differ from pass to pass and from pixel to pixel."""
    rng = np.random.default_rng(seed + 1)
    stack = _stack(ref, K, seed)
    shape = stack.passes.shape
    albedo = np.clip(0.5 + 0.2 * rng.standard_normal(shape), 0, 1).astype(np.float32)
    normal = rng.standard_normal(shape).astype(np.float32)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return NoisyStack(stack.passes, 2, ref.radiance, ids=ref.ids, lines=ref.lines, albedo=albedo, normal=normal)


def _pair(spec, make_oracle, seed=0):
    """The composition and its bare source, each bound to its own oracle of the same data."""
    out = []
    for s in (spec, _source_of(spec)):
        o = make_oracle()
        out.append((registry.make_sampler(s).bind(o, seed=seed), o))
    return out


def _counts(o):
    return (o.n_evaluated, o.n_requests, o.n_calls, o.n_samples)


def _check_against_source(spec, make_oracle, limits):
    (s, o), (b, ob) = _pair(spec, make_oracle)
    assert s.reconstruct().dtype == np.float32
    for limit in limits:
        assert s.step(limit) == b.step(limit)
        np.testing.assert_array_equal(o.mask, ob.mask)
        assert _counts(o) == _counts(ob) and s.finished == b.finished
        counts = _counts(o)
        img = s.reconstruct()
        assert _counts(o) == counts  # reconstructing (and denoising) evaluates nothing
        assert img.shape == b.reconstruct().shape and img.dtype == np.float32 and np.isfinite(img).all()
        assert s.denoise_s is not None and s.denoise_s >= 0
    return s, o, b


def test_the_denoised_source_is_the_source_as_the_spec_writes_it():
    assert _source_of("stratified+fsr+nlmeans") == "stratified+fsr"
    assert _source_of("uniform-spp+oidn[aux=albedo+normal]") == "uniform-spp"
    assert _source_of("dcm+oidn") == "dcm"


@pytest.mark.parametrize("spec", DENOISED_SPECS)
def test_denoised_spends_what_its_source_spends_and_reconstructs_without_evaluating(spec, scene_like):
    ref = scene_like(_shape_for(spec.replace("+nlmeans", "")))
    _check_against_source(spec, lambda: PixelOracle(ref), (1, 7, 0, 50, 200, 1000))


@pytest.mark.parametrize("spec", DENOISED_SPECS)
def test_denoised_same_seed_same_result(spec, scene_like):
    ref = scene_like(_shape_for(spec.replace("+nlmeans", "")))
    images = []
    for _ in range(2):
        s, o, _ = _bound(spec, ref, seed=11)
        s.run_to(int(0.08 * o.n_pixels))
        images.append(s.reconstruct())
    np.testing.assert_array_equal(images[0], images[1])


@pytest.mark.parametrize("spec", DENOISED_SPECS)
def test_denoised_full_budget_is_the_denoised_reference(spec, scene_like):
    ref = scene_like(_shape_for(spec.replace("+nlmeans", "")))
    s, o, _ = _bound(spec, ref)
    s.run_to(o.n_pixels)
    assert s.finished and o.n_evaluated == o.n_pixels
    img = s.reconstruct()
    den = registry.parse_spec(spec)
    np.testing.assert_array_equal(img, make_denoiser(den.denoiser, **dict(den.denoise_params)).denoise(ref.radiance))
    if ref.shape == (37, 53):
        assert np.abs(img - ref.radiance).sum() / np.abs(ref.radiance).sum() < DENOISED_TOL


@pytest.mark.parametrize("spec", AUX_SPECS)
def test_denoised_renderer_sources_on_a_stack(spec, scene_like):
    ref = scene_like((37, 53))
    stack = _aux_stack(ref)
    H, W = stack.shape
    s, o, b = _check_against_source(spec, lambda: NoisyStackOracle(stack), (20, 300, H * W, 2 * H * W))
    # Spent to the end, the composition is the denoiser on the source's image and on the albedo and normal of
    # exactly the passes each pixel paid for (linear fill where a pixel has none), never the reference.
    _run_out(s, o)
    _run_out(b, b.oracle)
    assert _counts(o) == _counts(b.oracle)
    den = registry.parse_spec(spec)
    rows, cols = np.nonzero(o.mask)
    albedo, normal = o.aux(rows, cols)
    given = {}
    for key, values in (("albedo", albedo), ("normal", normal)):
        if key in s.denoiser.aux:
            given[key] = (values.reshape(H, W, 3) if rows.size == H * W
                          else linear_fill(rows, cols, values, (H, W)))
    assert sorted(given) == sorted(s.denoiser.aux)
    want = make_denoiser(den.denoiser, **dict(den.denoise_params)).denoise(b.reconstruct(), **given)
    np.testing.assert_array_equal(s.reconstruct(), want)


@pytest.mark.parametrize("spec", ["dcm+oidn[aux=albedo]", "adaptive-spp+oidn[aux=albedo+normal]",
                                  "stratified+fsr+oidn[aux=albedo+normal]"])
def test_denoiser_aux_on_a_converged_oracle_is_refused_before_any_evaluation(spec, scene_like):
    o = PixelOracle(scene_like((9, 11)))
    with pytest.raises(SamplerError, match="uses albedo") as info:
        registry.make_sampler(spec).bind(o, seed=0)
    assert "\n" not in str(info.value) and "aux=none" in str(info.value) and o.n_calls == 0
