"""Reference rendering with real Mitsuba at CI size: layers, halves, determinism, ids, cache, CLI."""

from pathlib import Path

import numpy as np
import pytest

from oracle.rendering import render as R
from oracle.rendering.scenes import SCENES, build_scene

CI = (96, 144)
CBOX = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitsuba-data" / "scenes" / "cbox" / "cbox.xml"


def test_variant_and_version():
    assert R.variant() in ("llvm_ad_rgb", "scalar_rgb")
    assert R.variant() == R.variant()  # chosen once
    assert R.renderer_version().startswith("mitsuba 3.")
    assert R.renderer_version().endswith(R.variant())


@pytest.fixture(scope="module")
def cornell():
    return R.render_reference("cornell", quality="ci", spp=4, seed=3, progress=False)


@pytest.mark.slow
def test_reference_layers(cornell):
    ref = cornell
    h, w = CI
    assert ref.radiance.shape == (h, w, 3) and ref.radiance.dtype == np.float32
    assert ref.halves.shape == (2, h, w, 3)
    np.testing.assert_allclose(ref.radiance, ref.halves.mean(0), rtol=1e-6, atol=1e-7)
    assert np.isfinite(ref.halves).all() and ref.radiance.min() >= 0
    assert not np.array_equal(ref.halves[0], ref.halves[1]), "the halves must be independent"
    assert ref.ids.dtype == np.uint32 and ref.lines.dtype == bool
    hit = ref.ids > 0
    assert hit.mean() > 0.5  # the box fills the middle of the view
    np.testing.assert_array_equal(np.unique(ref.ids), np.arange(9))  # background and all 8 objects, light included
    assert (ref.depth[hit] > 0).all() and (ref.depth[~hit] == 0).all()
    np.testing.assert_allclose(np.linalg.norm(ref.normal[hit], axis=1), 1.0, atol=1e-4)
    assert 0.005 < ref.lines.mean() < 0.2
    m = ref.meta
    assert m["scene"] == "cornell" and m["spp"] == 4 and m["seed"] == 3 and m["scale"] == 3
    assert m["renderer"] == R.renderer_version()
    assert m["quality"].startswith("ci")


@pytest.mark.slow
def test_deterministic_for_a_seed(cornell):
    again = R.render_reference("cornell", quality="ci", spp=4, seed=3, progress=False)
    np.testing.assert_array_equal(again.radiance, cornell.radiance)
    np.testing.assert_array_equal(again.ids, cornell.ids)
    np.testing.assert_array_equal(again.lines, cornell.lines)
    other = R.render_reference("cornell", quality="ci", spp=4, seed=4, progress=False)
    assert not np.array_equal(other.radiance, cornell.radiance)
    np.testing.assert_array_equal(other.ids, cornell.ids)


def _pixel_rays(cam, shape):
    h, w = shape
    rr, cc = np.mgrid[0:h, 0:w]
    t = np.tan(cam.fov_y_rad(shape) / 2)
    x = -((cc + 0.5) / w * 2 - 1) * t * w / h
    y = -((rr + 0.5) / h * 2 - 1) * t
    d = np.stack([x, y, np.ones_like(x)], -1) @ cam.to_world[:3, :3].T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENES)
def test_ids_are_the_objects_centre_rays_hit(name):
    desc = build_scene(name, work_shape=CI)
    scene, table = R.to_mitsuba(desc)
    assert len(scene.shapes()) == len(desc.objects), "meshes were merged"
    ids, depth, normal = R.primary_hits(scene, R.make_sensor(desc, CI), table, CI)
    scene2, table2 = R.to_mitsuba(desc)
    ids2, _, _ = R.primary_hits(scene2, R.make_sensor(desc, CI), table2, CI)
    np.testing.assert_array_equal(ids, ids2)  # stable across loads
    assert ids.max() <= len(desc.objects)
    # Each pixel's hit point lies on the object its id names (inside that mesh's bounding box).
    pts = desc.camera.to_world[:3, 3] + depth[..., None] * _pixel_rays(desc.camera, CI)
    span = np.ptp(np.concatenate([o.vertices for o in desc.objects]), axis=0).max()
    tol = 1e-3 * span
    seen = np.unique(ids[ids > 0])
    assert len(seen) >= 0.6 * len(desc.objects)
    for k in seen:
        v = desc.objects[k - 1].vertices
        p = pts[ids == k]
        inside = np.all((p >= v.min(0) - tol) & (p <= v.max(0) + tol), axis=1)
        assert inside.mean() > 0.999, f"{name}: id {k} ({desc.objects[k - 1].name}) names another object"


@pytest.mark.slow
@pytest.mark.skipif(not CBOX.is_file(), reason="third-party data ../shared/data/mitsuba-data is absent")
def test_render_user_xml():
    from oracle.rendering.lines import raster_ids

    ref = R.render_reference(str(CBOX), quality="ci", spp=2, work_shape=(48, 48), progress=False)
    assert ref.radiance.shape == (48, 48, 3) and ref.meta["scene"] == "cbox"
    assert ref.ids.max() <= 8 and len(np.unique(ref.ids)) >= 6
    assert np.mean(raster_ids(R.resolve_scene(str(CBOX), work_shape=(48, 48))) == ref.ids) >= 0.99
    assert ref.radiance.mean() > 0 and ref.lines.any()


def test_bad_arguments():
    with pytest.raises(ValueError, match="spp"):
        R.render_reference("cornell", quality="ci", spp=3, progress=False)
    with pytest.raises(ValueError, match="seed"):
        R.render_reference("cornell", quality="ci", spp=2, seed=-1, progress=False)
    with pytest.raises(ValueError, match="quality"):
        R.render_reference("cornell", quality="best", progress=False)
    with pytest.raises(ValueError, match="unknown scene"):
        R.render_reference("kitchen", quality="ci", progress=False)


@pytest.mark.slow
def test_progress_bar_on_stderr(capfd):
    R.render_reference("tori", quality="ci", spp=2, progress=True)
    err = capfd.readouterr().err
    assert "render tori" in err and "spp" in err


@pytest.mark.slow
def test_get_reference_caches(tmp_path):
    ref, path = R.get_reference("cornell", quality="ci", spp=2, seed=5, cache_dir=tmp_path, progress=False)
    assert path.is_file() and path.parent == tmp_path
    mtime = path.stat().st_mtime_ns
    ref2, path2 = R.get_reference("cornell", quality="ci", spp=2, seed=5, cache_dir=tmp_path, progress=False)
    assert path2 == path and path.stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(ref2.radiance, ref.radiance)
    np.testing.assert_array_equal(ref2.ids, ref.ids)
    np.testing.assert_array_equal(ref2.lines, ref.lines)
    np.testing.assert_array_equal(ref2.halves, ref.halves)
    k1 = R.reference_key("cornell", quality="ci", spp=2, seed=5)
    assert k1 != R.reference_key("cornell", quality="ci", spp=2, seed=6)
    assert k1 != R.reference_key("tori", quality="ci", spp=2, seed=5)
    assert k1["renderer"] == R.renderer_version()


@pytest.mark.slow
def test_cli_scenes_and_render(tmp_path, capsys):
    from bench.cli import main

    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in SCENES) and "1026x1536" in out
    dst = tmp_path / "c.exr"
    assert main(["render", "cornell", "--quality", "ci", "--spp", "2", "--cache-dir", str(tmp_path / "cache"),
                 "--no-progress", "-o", str(dst)]) == 0
    out = capsys.readouterr().out
    assert dst.is_file() and "reference:" in out
    assert main(["render", "kitchen"]) == 2
    assert "dcm-bench: error: unknown scene 'kitchen'" in capsys.readouterr().err
    assert main(["render", "cornell", "--spp", "3"]) == 2
    assert "--spp" in capsys.readouterr().err


@pytest.mark.slow
def test_scalar_fallback_gives_the_same_ids(tmp_path):
    import json
    import os
    import subprocess
    import sys

    code = (
        "import json, sys, numpy as np\n"
        "from oracle.rendering import render as R\n"
        "ref = R.render_reference('cornell', quality='ci', spp=2, work_shape=(24, 36), progress=False)\n"
        "np.save(sys.argv[1], ref.ids)\n"
        "print(json.dumps({'renderer': ref.meta['renderer'], 'mean': float(ref.radiance.mean())}))\n"
    )
    env = dict(os.environ, DCM_BENCH_MITSUBA_VARIANT="scalar_rgb")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "ids.npy")], env=env, cwd=Path(__file__).parents[1],
                         capture_output=True, text=True, timeout=300, check=True)
    info = json.loads(out.stdout.strip().splitlines()[-1])
    assert info["renderer"].endswith("scalar_rgb")
    ref = R.render_reference("cornell", quality="ci", spp=2, work_shape=(24, 36), progress=False)
    scalar_ids = np.load(tmp_path / "ids.npy")
    assert np.mean(scalar_ids == ref.ids) >= 0.99
    np.testing.assert_allclose(info["mean"], ref.radiance.mean(), rtol=0.2)
