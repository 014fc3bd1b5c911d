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
        ("random+nosuch", r"unknown reconstructor 'nosuch'; valid reconstructors: .*fsr"),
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
