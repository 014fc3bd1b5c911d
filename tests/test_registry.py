import dataclasses

import numpy as np
import pytest

from bench.run import registry
from oracle import PixelOracle, SamplerError


def test_names_include_the_paper_set_and_reconstructors():
    assert set(registry.PAPER_SAMPLERS) <= set(registry.sampler_names())
    assert {"fsr", "biharmonic", "linear", "nearest"} <= set(registry.reconstructor_names())
    assert "stratified+fsr" in registry.list_specs() and "dcm+fsr" in registry.list_specs()


def test_parse_parametrized_and_composed():
    s = registry.parse_spec("random+linear")
    assert (s.sampler, s.reconstructor, s.text) == ("random", "linear", "random+linear")
    s = registry.parse_spec(" dcm[tc=0.1, lazy=false, h=8] ")
    assert dict(s.params) == {"tc": 0.1, "lazy": False, "h": 8}
    assert s.text == "dcm[tc=0.1,lazy=False,h=8]"


@pytest.mark.parametrize(
    "spec, match",
    [
        ("nosuch", r"unknown sampler 'nosuch'; valid samplers: .*dcm.*random"),
        ("random+nosuch", r"unknown reconstructor or denoiser 'nosuch' in .*; valid denoisers: .*oidn.*; valid reconstructors: .*fsr"),
        ("random[foo=1]", r"unknown parameter\(s\) foo"),
        ("dcm[zz=1]", r"valid parameters: .*tc"),
        ("random[foo]", "expected key=value"),
        ("random+linear+nearest", "more than one"),
        ("", "non-empty"),
    ],
)
def test_bad_specs_list_valid_choices(spec, match):
    with pytest.raises(SamplerError, match=match):
        registry.parse_spec(spec)


def test_composed_sampler_reconstructs_from_inner_sample_set(scene_like):
    ref = scene_like((20, 24))
    o = PixelOracle(ref)
    s = registry.make_sampler("random+linear").bind(o, seed=3)
    s.step(60)
    before = (o.n_evaluated, o.n_requests)
    img = s.reconstruct()
    assert (o.n_evaluated, o.n_requests) == before
    rows, cols = np.nonzero(o.mask)
    np.testing.assert_array_equal(img[rows, cols], ref.radiance[rows, cols])


def _with_defaults(name, cls):
    """``name[k=default,...]`` with every declared parameter at its default, in the spec syntax."""
    from oracle.params import defaults

    def text(v):
        return "none" if v is None else str(v).lower() if isinstance(v, bool) else str(v)

    given = defaults(cls.params)
    return name + ("[" + ",".join(f"{k}={text(v)}" for k, v in given.items()) + "]" if given else ""), given


_SAMPLERS = registry.sampler_names()
_RECONS = registry.reconstructor_names()


@pytest.mark.parametrize("name", _SAMPLERS)
def test_every_sampler_round_trips_text_spec_text(name):
    bare = registry.parse_spec(name)
    assert str(bare) == name and bare.params == () and bare.reconstructor is None
    text, given = _with_defaults(name, registry._load(registry.SAMPLER_GROUP, name))
    spec = registry.parse_spec(text)
    assert dict(spec.params) == given
    assert registry.parse_spec(str(spec)) == spec and str(registry.parse_spec(str(spec))) == str(spec)


@pytest.mark.parametrize("recon", _RECONS)
def test_every_reconstructor_round_trips_text_spec_text(recon):
    assert str(registry.parse_spec(f"stratified+{recon}")) == f"stratified+{recon}"
    text, given = _with_defaults(recon, registry._load(registry.RECONSTRUCTOR_GROUP, recon))
    spec = registry.parse_spec(f"dcm[tc=0.1]+{text}")
    assert (spec.sampler, spec.params, spec.reconstructor, dict(spec.recon_params)) == (
        "dcm", (("tc", 0.1),), recon, given)
    assert registry.parse_spec(str(spec)) == spec and str(registry.parse_spec(str(spec))) == str(spec)
    assert [p[:2] for p in spec.parts()] == [(registry.SAMPLER_GROUP, "dcm"), (registry.RECONSTRUCTOR_GROUP, recon)]


def test_canonical_text_is_the_results_column():
    # These are the texts results.csv has always held: the rows must not change.
    for text, canonical in [("dcm", "dcm"), (" dcm [ tc = 0.10 ] ", "dcm[tc=0.1]"), ("dcm[]", "dcm"),
                            ("dcm[lazy=false,h=8]", "dcm[lazy=False,h=8]"), ("random + linear", "random+linear"),
                            ("dcm[fill=bilinear]+fsr", "dcm[fill=bilinear]+fsr"), ("dcm[tc=1e-1]", "dcm[tc=0.1]")]:
        assert str(registry.parse_spec(text)) == registry.parse_spec(text).text == canonical


def test_specs_are_equal_hashable_and_picklable_by_their_canonical_text():
    import pickle

    a, b = registry.parse_spec("dcm[tc=0.1]+fsr"), registry.parse_spec(" dcm[tc=0.10] + fsr ")
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != registry.parse_spec("dcm[tc=0.2]+fsr") and a != registry.parse_spec("dcm[tc=0.1]")
    assert a != "dcm[tc=0.1]+fsr"  # a spec is not its text; str() gives the text
    # Parameter order is part of the text (and of the results rows), so it is kept.
    assert registry.parse_spec("dcm[tc=0.1,h=8]") != registry.parse_spec("dcm[h=8,tc=0.1]")
    c = pickle.loads(pickle.dumps(a))
    assert c == a and hash(c) == hash(a) and str(c) == "dcm[tc=0.1]+fsr" and c.recon_params == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.sampler = "random"
    assert registry.parse_spec(a) is a


def test_a_spec_built_in_python_is_validated_like_parsed_text():
    spec = registry.SamplerSpec("adaptive-spp", {"min_passes": 4})
    assert spec == registry.parse_spec("adaptive-spp[min_passes=4]") and spec.params == (("min_passes", 4),)
    with pytest.raises(SamplerError, match=r"unknown sampler 'nosuch'; valid samplers: .*dcm"):
        registry.SamplerSpec("nosuch")
    with pytest.raises(SamplerError, match="dcm: parameter tc must be"):
        registry.SamplerSpec("dcm", (("tc", "abc"),))
    with pytest.raises(SamplerError, match="without a reconstructor"):
        registry.SamplerSpec("random", recon_params={"x": 1})


@pytest.mark.parametrize("text, names", [
    ("nosuch", "valid samplers: "), ("random+nosuch", "valid reconstructors: "), ("a b", "valid samplers: "),
    ("", "valid samplers: "), ("random+linear+nearest", "valid reconstructors: "),
])
def test_bad_text_is_refused_in_one_line_naming_the_valid_names(text, names):
    with pytest.raises(SamplerError) as info:
        registry.parse_spec(text)
    message = str(info.value)
    assert "\n" not in message and names in message
    valid = _SAMPLERS if "samplers" in names else _RECONS
    assert message.endswith(", ".join(valid))


def test_parse_specs_keeps_order_and_drops_repeats():
    specs = registry.parse_specs(["dcm", "random+linear", " dcm ", "dcm[tc=0.1]"])
    assert [str(s) for s in specs] == ["dcm", "random+linear", "dcm[tc=0.1]"]
    assert registry.parse_specs("dcm") == (registry.parse_spec("dcm"),)
    with pytest.raises(ValueError, match="at least one sampler spec"):
        registry.parse_specs([])


def test_make_sampler_takes_the_spec_and_keeps_it():
    spec = registry.parse_spec("random+linear")
    s = registry.make_sampler(spec)
    assert s.spec is spec and s.name == "random+linear"
    assert registry.make_sampler("dcm[tc=0.1]").config["tc"] == 0.1


# -- SOURCE+denoiser ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, canonical, stages", [
    ("dcm+oidn", "dcm+oidn", ("dcm", None, "oidn")),
    (" adaptive-spp + oidn ", "adaptive-spp+oidn", ("adaptive-spp", None, "oidn")),
    ("dcm[confidence=auto]+oidn", "dcm[confidence=auto]+oidn", ("dcm", None, "oidn")),
    ("stratified+fsr+nlmeans", "stratified+fsr+nlmeans", ("stratified", "fsr", "nlmeans")),
    # The + inside brackets is a value, not a stage.
    ("uniform-spp+oidn[aux=albedo+normal]", "uniform-spp+oidn[aux=albedo+normal]", ("uniform-spp", None, "oidn")),
    ("random+linear+oidn[aux=albedo, quality=fast]", "random+linear+oidn[aux=albedo,quality=fast]",
     ("random", "linear", "oidn")),
])
def test_a_denoiser_composes_after_any_source(text, canonical, stages):
    spec = registry.parse_spec(text)
    assert str(spec) == canonical and (spec.sampler, spec.reconstructor, spec.denoiser) == stages
    assert registry.parse_spec(str(spec)) == spec
    assert spec.parts()[-1][0] == registry.DENOISER_GROUP
    sampler = registry.make_sampler(spec)
    assert isinstance(sampler, registry.DenoisedSampler) and sampler.spec is spec
    assert registry.base_sampler(sampler).name == stages[0] and sampler.denoiser.name == stages[2]
    assert sampler.name == "+".join(n for n in stages if n)


def test_denoise_params_are_kept_apart_and_checked():
    spec = registry.parse_spec("dcm[tc=0.1]+fsr+oidn[aux=albedo+normal]")
    assert spec.params == (("tc", 0.1),) and spec.recon_params == () and spec.denoise_params == (
        ("aux", "albedo+normal"),)
    assert registry.make_sampler(spec).denoiser.aux == ("albedo", "normal")
    # Options that clash only together are refused with the spec, as a plugin's own check says.
    with pytest.raises(SamplerError, match="cleanaux=true needs aux"):
        registry.parse_spec("dcm+oidn[cleanaux=true]")
    with pytest.raises(SamplerError, match="oidn: parameter aux must be one of"):
        registry.SamplerSpec("dcm", denoiser="oidn", denoise_params={"aux": "depth"})
    with pytest.raises(SamplerError, match="without a denoiser"):
        registry.SamplerSpec("dcm", denoise_params={"aux": "albedo"})


@pytest.mark.parametrize("text, match, valid", [
    ("random+nosuch", r"unknown reconstructor or denoiser 'nosuch'", "reconstructors"),
    ("random+oidn+fsr", r"has a reconstructor after its denoiser \(grammar: SAMPLER\[\+RECONSTRUCTOR\]\[\+DENOISER\]\)",
     "reconstructors"),
    ("random+oidn+nlmeans", r"more than one '\+denoiser'", "denoisers"),
    ("random+fsr+oidn+nlmeans", r"more than one '\+denoiser'", "denoisers"),
])
def test_a_bad_stage_order_or_name_is_refused_in_one_line_listing_the_valid_ones(text, match, valid):
    from bench.run.denoisers import denoiser_names

    with pytest.raises(SamplerError, match=match) as info:
        registry.parse_spec(text)
    message = str(info.value)
    assert "\n" not in message
    names = _RECONS if valid == "reconstructors" else denoiser_names()
    assert f"valid {valid}: {', '.join(names)}" in message
    if "nosuch" in text:
        assert f"valid denoisers: {', '.join(denoiser_names())}" in message


def test_the_spec_texts_of_existing_samplers_do_not_change():
    # Every sampler, every sampler+reconstructor: the results.csv text is what it was before denoisers.
    for text in registry.list_specs():
        spec = registry.parse_spec(text)
        assert str(spec) == text and spec.denoiser is None and spec.denoise_params == ()
        assert not isinstance(registry.make_sampler(spec), registry.DenoisedSampler)


def _aux_stack(shape=(20, 24), K=3, seed=0):
    from oracle.noisy import NoisyStack

    rng = np.random.default_rng(seed)
    rad = rng.uniform(0.2, 1.0, shape + (3,)).astype(np.float32)
    passes = (rad[None] * rng.uniform(0.5, 1.5, (K,) + shape + (3,))).astype(np.float32)
    albedo = rng.uniform(0, 1, (K,) + shape + (3,)).astype(np.float32)
    normal = rng.standard_normal((K,) + shape + (3,)).astype(np.float32)
    return NoisyStack(passes, 2, rad, albedo=albedo, normal=normal)


def test_aux_of_a_partial_image_is_the_linear_fill_of_the_evaluated_pixels():
    from oracle.noisy import NoisyStackOracle
    from oracle.reconstruct import linear_fill

    o = NoisyStackOracle(_aux_stack())
    s = registry.make_sampler("stratified[confidence=2]+oidn[aux=albedo+normal]").bind(o, seed=1)
    s.step(90)
    rows, cols = np.nonzero(o.mask)
    albedo, normal = o.aux(rows, cols)
    given = s._aux_images()
    np.testing.assert_array_equal(given["albedo"], linear_fill(rows, cols, albedo, o.shape))
    np.testing.assert_array_equal(given["normal"], linear_fill(rows, cols, normal, o.shape))
    # The evaluated pixels keep the albedo of the two passes they paid for.
    np.testing.assert_allclose(given["albedo"][rows, cols], o._albedo[:2, rows, cols].mean(axis=0), rtol=1e-6)
    img = s.reconstruct()
    assert img.dtype == np.float32 and np.isfinite(img).all() and s.denoise_s > 0


def test_a_stack_without_aux_refuses_an_aux_denoiser_at_bind():
    from oracle.noisy import NoisyStack, NoisyStackOracle

    st = _aux_stack()
    bare = NoisyStack(st.passes, 2, st.reference)
    o = NoisyStackOracle(bare)
    with pytest.raises(SamplerError, match="uses albedo and normal images.*NoisyStackOracle has none"):
        registry.make_sampler("uniform-spp+oidn[aux=albedo+normal]").bind(o, seed=0)
    assert o.n_samples == 0
    registry.make_sampler("uniform-spp+oidn").bind(NoisyStackOracle(bare), seed=0)  # colour only is fine


@pytest.mark.parametrize("spec", ["uniform-spp+linear", "adaptive-spp[min_passes=3,threshold=0]+linear",
                                  "uniform-spp+linear+nlmeans"])
def test_a_composed_renderer_sampler_spends_passes_after_one_pass_everywhere(spec):
    # The composition used to call itself finished once every pixel had one pass (the base class's rule),
    # so a stepping driver (equal-cost) stopped uniform-spp+linear at 1 of K passes.
    from oracle.noisy import NoisyStackOracle

    bare = spec.split("+")[0]
    spent = {}
    for s_text in (spec, bare):
        o = NoisyStackOracle(_aux_stack())
        s = registry.make_sampler(s_text).bind(o, seed=0)
        for _ in range(100):
            if s.finished:
                break
            s.step(o.n_pixels // 4)
        spent[s_text] = (o.n_samples, s.finished)
    assert spent[spec] == spent[bare] and spent[bare][0] > 2 * o.n_pixels * o.spp_per_pass
