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
