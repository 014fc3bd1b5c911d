"""Albedo and normal beside the colour (issue 23, item 2): renders, the stack file, the cache key, the oracles' aux."""

import json

import mitsuba as mi
import numpy as np
import pytest
from conftest import write_sphere_xml

from bench.run.stacks import get_stack, stack_key
from oracle import OracleError, PixelOracle
from oracle.errors import InvalidReference
from oracle.io.cache import cache_paths
from oracle.noisy import STACK_VERSION, NoisyStack, NoisyStackOracle, read_stack, write_stack
from oracle.rendering.live import AOVS, aux_integrator, scene_parts
from oracle.rendering.render import get_reference, reference_key
from oracle.rendering.stack import render_stack
from oracle.stats import derive_seed


def _stack(shape=(6, 7), K=4, aux=True, seed=0):
    """Passes whose albedo is k / 10 and normal (0, 0, k) in pass k: a mean over c passes is known."""
    rng = np.random.default_rng(seed)
    H, W = shape
    passes = rng.random((K, H, W, 3), dtype=np.float32)
    ref = passes.mean(axis=0)
    kk = np.arange(K, dtype=np.float32)[:, None, None, None]
    if not aux:
        return NoisyStack(passes, 2, ref, meta={"scene": "synthetic"})
    albedo = np.broadcast_to(kk / 10, passes.shape).copy()
    normal = np.concatenate([np.zeros((K, H, W, 2), np.float32), np.broadcast_to(kk, (K, H, W, 1))], -1)
    return NoisyStack(passes, 2, ref, meta={"scene": "synthetic"}, albedo=albedo, normal=normal)


# -- the stack and its file ---------------------------------------------------------------------------------------
def test_stack_file_keeps_albedo_and_normal_bit_for_bit(tmp_path):
    stack = _stack()
    write_stack(tmp_path / "s.exr", stack)
    back = read_stack(tmp_path / "s.exr")
    assert back.has_aux
    for name in ("passes", "albedo", "normal"):
        got = getattr(back, name)
        assert got.dtype == np.float32 and got.shape == (4, 6, 7, 3)
        np.testing.assert_array_equal(got, getattr(stack, name))


def test_colour_only_stack_reads_back_colour_only(tmp_path):
    write_stack(tmp_path / "s.exr", _stack(aux=False))
    back = read_stack(tmp_path / "s.exr")
    assert not back.has_aux and back.albedo is None and back.normal is None


def test_version_1_stack_file_still_reads_as_colour_only(tmp_path):
    import OpenEXR

    stack = _stack(aux=False)
    write_stack(tmp_path / "s.exr", stack)
    # What version 1 wrote: the same layers, no dcm.stack_aux attribute and the old format string.
    f = OpenEXR.File(str(tmp_path / "s.exr"), separate_channels=True)
    header = dict(f.parts[0].header)
    del header["dcm.stack_aux"]
    header["dcm.format"] = "dcm-bench noisy stack 1"
    channels = {n: c.pixels for n, c in f.parts[0].channels.items()}
    OpenEXR.File(header, channels).write(str(tmp_path / "v1.exr"))
    back = read_stack(tmp_path / "v1.exr")
    assert not back.has_aux
    np.testing.assert_array_equal(back.passes, stack.passes)


def test_aux_layers_declared_but_missing_is_one_clear_error(tmp_path):
    import OpenEXR

    write_stack(tmp_path / "s.exr", _stack())
    f = OpenEXR.File(str(tmp_path / "s.exr"), separate_channels=True)
    channels = {n: c.pixels for n, c in f.parts[0].channels.items() if n != "normal01.Z"}
    OpenEXR.File(dict(f.parts[0].header), channels).write(str(tmp_path / "cut.exr"))
    with pytest.raises(InvalidReference, match="normal01.Z is missing"):
        read_stack(tmp_path / "cut.exr")


def test_albedo_without_normal_or_of_the_wrong_shape_is_refused():
    s = _stack()
    with pytest.raises(InvalidReference, match="both or neither"):
        NoisyStack(s.passes, 2, s.reference, albedo=s.albedo)
    with pytest.raises(InvalidReference, match="albedo must have the passes' shape"):
        NoisyStack(s.passes, 2, s.reference, albedo=s.albedo[:2], normal=s.normal)
    bad = s.normal.copy()
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(InvalidReference, match="normal has 1 non-finite"):
        NoisyStack(s.passes, 2, s.reference, albedo=s.albedo, normal=bad)


def test_aux_of_c_is_the_mean_of_the_first_c_passes():
    s = _stack()
    for c in (1, 2, 4):
        albedo, normal = s.aux_of(c)
        np.testing.assert_allclose(albedo, (c - 1) / 20, rtol=1e-6)  # mean of 0, 0.1, ..., (c - 1) / 10
        np.testing.assert_allclose(normal[..., 2], (c - 1) / 2, rtol=1e-6)
    with pytest.raises(InvalidReference, match="no albedo and normal"):
        _stack(aux=False).aux_of(1)


# -- the oracles --------------------------------------------------------------------------------------------------
def test_noisy_oracle_gives_the_aux_of_the_passes_each_pixel_paid_for():
    s = _stack()
    o = NoisyStackOracle(s)
    assert o.has_aux
    o.evaluate([0, 1, 2], [0, 0, 0], confidence=np.array([1, 3, 4]))
    o.evaluate([1], [0], confidence=1)  # re-reading lower is free and does not unpay passes
    albedo, normal = o.aux([0, 1, 2], [0, 0, 0])
    assert albedo.dtype == np.float32 and albedo.shape == (3, 3)
    np.testing.assert_allclose(albedo[:, 0], [0.0, 0.1, 0.15], rtol=1e-6)
    np.testing.assert_allclose(normal[:, 2], [0.0, 1.0, 1.5], rtol=1e-6)
    spent = o.n_samples
    with o.frozen():  # free, and allowed while reconstructing
        o.aux([0], [0])
    assert o.n_samples == spent
    with pytest.raises(OracleError, match="never evaluated"):
        o.aux([5], [6])


def test_albedo_above_1_is_kept_in_the_stack_and_clipped_for_denoisers():
    s = _stack(K=2)
    s.albedo[:, 0, 0] = 3.0  # Mitsuba's albedo of a glossy conductor: its lobe's peak
    s.albedo[:, 0, 1] = -0.5
    back = NoisyStack(s.passes, 2, s.reference, albedo=s.albedo, normal=s.normal)
    assert back.albedo.max() == 3.0
    albedo, _ = back.aux_of(2)
    assert albedo[0, 0].tolist() == [1.0, 1.0, 1.0] and albedo[0, 1].tolist() == [0.0, 0.0, 0.0]
    o = NoisyStackOracle(back)
    o.evaluate([0, 0], [0, 1], confidence=2)
    np.testing.assert_array_equal(o.aux([0, 0], [0, 1])[0], [[1, 1, 1], [0, 0, 0]])


def test_oracles_without_aux_say_so_in_one_line():
    o = NoisyStackOracle(_stack(aux=False))
    o.evaluate([0], [0])
    assert not o.has_aux
    with pytest.raises(OracleError, match="no albedo and normal"):
        o.aux([0], [0])
    ref = PixelOracle(_stack().as_reference())
    ref.evaluate([0], [0])
    assert not ref.has_aux
    with pytest.raises(OracleError, match="from a renderer's passes") as info:
        ref.aux([0], [0])
    assert "\n" not in str(info.value)


# -- the cache key ------------------------------------------------------------------------------------------------
def _old_stack_key(scene, **kw):
    """The key before version 2 (no stack_version): what an older toolkit cached under."""
    key = reference_key(scene, quality="ci", spp=16, seed=0)
    key.update(kind="noisy stack", **kw)
    return key


def test_stack_key_carries_the_stack_version_so_old_stacks_are_not_looked_up(tmp_path):
    new = stack_key("cornell", quality="ci", passes=2, spp_per_pass=1, reference_spp=16)
    old = _old_stack_key("cornell", passes=2, spp_per_pass=1)
    assert new["stack_version"] == STACK_VERSION == 2
    assert {k: v for k, v in new.items() if k != "stack_version"} == old
    assert cache_paths(new, cache_dir=tmp_path)[0] != cache_paths(old, cache_dir=tmp_path)[0]


@pytest.mark.slow
def test_an_old_key_stack_is_rendered_again_not_served(tmp_path, monkeypatch):
    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "cache"))
    stacks = tmp_path / "stacks"
    old = _old_stack_key("cornell", passes=2, spp_per_pass=1)
    planted, planted_json = cache_paths(old, cache_dir=stacks)
    fake = _stack((96, 144), K=2, aux=False)
    fake.meta["planted"] = True
    write_stack(planted, fake)
    planted_json.write_text(json.dumps(old))
    stack, path = get_stack("cornell", quality="ci", passes=2, spp_per_pass=1, cache_dir=stacks, progress=False)
    assert path != planted and "planted" not in stack.meta
    assert stack.has_aux
    again, path2 = get_stack("cornell", quality="ci", passes=2, spp_per_pass=1, cache_dir=stacks, progress=False)
    assert path2 == path  # the new entry is served from then on
    np.testing.assert_array_equal(again.albedo, stack.albedo)


# -- real renders -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cornell(tmp_path_factory):
    cache = tmp_path_factory.mktemp("refs")
    stack = render_stack("cornell", quality="ci", passes=2, spp_per_pass=4, reference_spp=16, cache_dir=cache,
                         progress=False)
    ref, _ = get_reference("cornell", quality="ci", spp=16, cache_dir=cache, progress=False)  # cached above
    return stack, ref


@pytest.fixture(scope="module")
def cornell_stack(cornell):
    return cornell[0]


@pytest.mark.slow
def test_stack_of_a_diffuse_scene_has_albedo_in_0_1_and_unit_normals(cornell):
    s, ref = cornell
    assert s.has_aux and s.meta["aux"] == "albedo,normal" and len(s.meta["aux_time_s"]) == 2
    assert s.albedo.shape == s.normal.shape == s.passes.shape and s.albedo.dtype == s.normal.dtype == np.float32
    assert s.albedo.min() >= 0.0 and s.albedo.max() <= 1.0
    # The Cornell box is diffuse: the walls' reflectances (0.73 white, 0.63 red, 0.45 green) are all there.
    assert np.isclose(s.albedo, 0.73, atol=1e-6).any() and np.isclose(s.albedo[..., 0], 0.63, atol=1e-6).any()
    # Where every sample of a pixel hits one flat face (its 3x3 neighbourhood has one id and one centre-ray
    # normal, from the reference's ray casts), the mean normal is unit; across a box's edge it is not.
    from scipy.ndimage import maximum_filter, minimum_filter

    def flat(a):
        return maximum_filter(a, 3) == minimum_filter(a, 3)

    one_id = flat(s.ids.astype(np.int64))
    one_face = one_id & np.all([flat(ref.normal[..., j]) for j in range(3)], axis=0)
    inside, outside = one_face & (s.ids > 0), one_id & (s.ids == 0)
    assert inside.sum() > 5000 and outside.sum() > 1000  # the box's faces, and the view past its open side
    norm = np.linalg.norm(s.normal[:, inside], axis=-1)
    np.testing.assert_allclose(norm, 1.0, atol=1e-5)
    assert (np.linalg.norm(s.normal, axis=-1) <= 1.0 + 1e-5).all()
    assert (s.normal[:, outside] == 0).all() and (s.albedo[:, outside] == 0).all()  # misses: none


@pytest.mark.slow
def test_glossy_metal_albedo_is_recorded_as_mitsuba_gives_it_and_clipped_for_denoisers(tmp_path):
    s = render_stack("tori", quality="ci", passes=1, spp_per_pass=4, reference_spp=16, cache_dir=tmp_path,
                     progress=False)
    assert s.albedo.max() > 1.5  # rough aluminium: eval_diffuse_reflectance is the lobe's peak
    o = NoisyStackOracle(s)
    H, W = s.shape
    rows, cols = np.divmod(np.arange(H * W), W)
    o.evaluate(rows, cols)
    albedo, _ = o.aux(rows, cols)
    assert albedo.min() >= 0.0 and albedo.max() == 1.0


@pytest.mark.slow
def test_colour_passes_are_bit_identical_with_and_without_aovs(cornell_stack):
    # Without AOVs a pass is mi.render of the scene's own integrator at the pass's seed; with aov wrapping that
    # integrator, Mitsuba gives the same colour and the albedo and normal the stack holds (the same samples).
    mscene, sensor, integrator, _, _ = scene_parts("cornell", quality="ci")
    wrapped = mi.load_dict({"type": "aov", "aovs": AOVS, "integrator": integrator})
    for k in range(cornell_stack.n_passes):
        plain = np.asarray(mi.render(mscene, sensor=sensor, integrator=integrator, spp=4, seed=derive_seed(0, k)))
        both = np.asarray(mi.render(mscene, sensor=sensor, integrator=wrapped, spp=4, seed=derive_seed(0, k)))
        np.testing.assert_array_equal(cornell_stack.passes[k], plain[..., :3])
        np.testing.assert_array_equal(cornell_stack.passes[k], both[..., :3])
        np.testing.assert_array_equal(cornell_stack.albedo[k], both[..., -6:-3])
        np.testing.assert_array_equal(cornell_stack.normal[k], both[..., -3:])


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["<integrator type='path'/>",
                                        "<integrator type='aov'><string name='aovs' value='dd.y:depth'/>"
                                        "<integrator type='path'/></integrator>"], ids=["path", "aov-of-path"])
def test_xml_scene_passes_carry_albedo_and_normal(tmp_path, integrator):
    path = write_sphere_xml(tmp_path, integrator, "s.xml")
    s = render_stack(str(path), quality="ci", work_shape=(30, 30), passes=2, spp_per_pass=4, reference_spp=4,
                     cache_dir=tmp_path / "refs", progress=False)
    assert s.has_aux
    centre = s.albedo[:, 12:18, 12:18]
    np.testing.assert_allclose(centre, np.broadcast_to([0.2, 0.4, 0.6], centre.shape), atol=1e-6)
    from scipy.ndimage import binary_erosion

    background = binary_erosion(s.ids == 0, iterations=1)  # pixels the sphere covers in part have some
    assert background.sum() > 200 and (s.albedo[:, background] == 0).all()  # misses have no albedo


@pytest.mark.slow
def test_xml_scene_whose_integrator_gives_no_aovs_is_colour_only_with_one_note(tmp_path, capfd):
    path = write_sphere_xml(tmp_path, "<integrator type='ptracer'/>", "pt.xml")
    mscene, _, integ, _, _ = scene_parts(str(path), quality="ci", work_shape=(30, 30))
    aov, why = aux_integrator(integ)
    assert aov is None and "cannot wrap" in why
    capfd.readouterr()
    s = render_stack(str(path), quality="ci", work_shape=(30, 30), passes=2, spp_per_pass=4, reference_spp=4,
                     cache_dir=tmp_path / "refs", progress=False)
    err = capfd.readouterr().err
    notes = [line for line in err.splitlines() if "denoisers get no albedo or normal" in line]
    assert len(notes) == 1 and "pt" in notes[0]
    assert not s.has_aux and s.meta["aux"].startswith("none: ")
    assert s.passes.shape == (2, 30, 30, 3) and np.isfinite(s.passes).all()
    write_stack(tmp_path / "pt.exr", s)
    o = NoisyStackOracle(read_stack(tmp_path / "pt.exr"))
    o.evaluate([0], [0])
    with pytest.raises(OracleError, match="cannot wrap"):
        o.aux([0], [0])
