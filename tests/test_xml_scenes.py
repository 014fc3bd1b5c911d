"""User Mitsuba XML scenes: tessellation, instances, framing, ray-traced fallback, agreement figures, errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from oracle.errors import SceneError
from oracle.rendering import render as R
from oracle.rendering import tessellate as T
from oracle.rendering.agreement import agreement, discontinuities
from oracle.rendering.lines import raster_ids
from oracle.rendering.xml_scene import (
    load_xml,
    parse_defines,
    parse_size,
    work_shape_for,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitsuba-data"
SHARED = sorted(p for p in DATA.rglob("*.xml") if "fragments" not in p.parts) if DATA.is_dir() else []
NO_DATA = "third-party data ../shared/data/mitsuba-data is absent"


def _sensor(film="", kind="perspective", extra="", origin="0, 0, -6", target="0, 0, 0"):
    return (f'<sensor type="{kind}">{extra}<transform name="to_world"><lookat origin="{origin}" target="{target}" '
            f'up="0, 1, 0"/></transform><film type="hdrfilm"><rfilter type="box"/>{film}</film></sensor>')


def _scene(tmp_path, body, *, name="s.xml", film='<integer name="width" value="60"/>'
           '<integer name="height" value="60"/>', **kw):
    p = tmp_path / name
    p.write_text(f"<scene version='3.0.0'>{_sensor(film, **kw)}{body}</scene>")
    return p


def _hits(desc):
    scene, table = R.to_mitsuba(desc)
    return R.primary_hits(scene, R.make_sensor(desc, desc.work_shape), table, desc.work_shape)


# -- tessellation -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("r", [2.0, 10.0, 100.0, 1000.0])
def test_segments_keep_the_sagitta_within_tolerance(r):
    n = T.segments_for(r, tol_px=0.25)
    assert r * (1 - np.cos(np.pi / n)) <= 0.25 + 1e-12
    if 8 < n < 2048:  # the smallest such count
        assert r * (1 - np.cos(np.pi / (n - 1))) > 0.25


def test_unit_primitives_are_closed_and_unit_sized():
    import trimesh

    v, f = T.unit_primitive("sphere", 32)
    tm = trimesh.Trimesh(v, f)
    assert tm.is_watertight and np.allclose(np.linalg.norm(v, axis=1), 1)
    assert tm.volume == pytest.approx(4 / 3 * np.pi, rel=0.02)
    v, f = T.unit_primitive("disk", 64)
    assert trimesh.Trimesh(v, f).area == pytest.approx(np.pi, rel=0.01)
    v, f = T.unit_primitive("cylinder", 64)
    assert np.ptp(v[:, 2]) == 1 and trimesh.Trimesh(v, f).area == pytest.approx(2 * np.pi, rel=0.01)
    v, f = T.unit_primitive("rectangle", 4)
    assert trimesh.Trimesh(v, f).area == 4
    with pytest.raises(ValueError, match="kind"):
        T.unit_primitive("torus", 8)


def test_tessellation_adapts_to_projected_size():
    m = np.eye(4)
    near, _ = T.tessellate("sphere", m, pixels_per_unit=lambda c, r: 5.0)
    far, _ = T.tessellate("sphere", m, pixels_per_unit=lambda c, r: 500.0)
    assert len(far) > 4 * len(near)
    # A sphere around the camera (enormous projected size) stays a bounded mesh.
    _, huge = T.tessellate("sphere", m, pixels_per_unit=lambda c, r: 1e9)
    assert len(huge) <= 512 * 256 * 2


@pytest.mark.slow
def test_sphere_silhouette_matches_the_ray_tracer(tmp_path):
    # A sphere of radius 1 at distance 6, 40 degree fov: projected radius is known analytically.
    p = _scene(tmp_path, '<shape type="sphere"><float name="radius" value="1"/></shape>',
               extra='<float name="fov" value="40"/>', film='<integer name="width" value="90"/>'
               '<integer name="height" value="90"/>')
    desc = load_xml(p)
    ids, _, _ = _hits(desc)
    ras = raster_ids(desc)
    assert np.mean(ras == ids) >= 0.999
    f_px = 45 / np.tan(np.radians(20))
    r_px = f_px * np.tan(np.arcsin(1 / 6))  # silhouette cone's half-angle
    assert np.count_nonzero(ras) == pytest.approx(np.pi * r_px ** 2, rel=0.02)
    # Every pixel pyrender gets wrong has its centre within half a pixel of the true silhouette.
    rr, cc = np.nonzero(ras != ids)
    assert len(rr) > 0
    dist = np.hypot(rr + 0.5 - 45, cc + 0.5 - 45)
    assert np.all(np.abs(dist - r_px) <= 0.5), np.abs(dist - r_px).max()


def test_analytic_parameters_come_from_mitsubas_to_world(tmp_path):
    p = _scene(tmp_path, '<shape type="sphere"><float name="radius" value="0.5"/><point name="center" x="1" y="0" '
               'z="0"/></shape><shape type="rectangle"><transform name="to_world"><scale x="2" y="0.25"/>'
               '<translate y="-1"/></transform></shape>')
    desc = load_xml(p)
    sph, rect = desc.objects
    np.testing.assert_allclose(sph.vertices.mean(0), (1, 0, 0), atol=1e-3)
    assert np.ptp(sph.vertices[:, 0]) == pytest.approx(1.0, rel=0.01)
    np.testing.assert_allclose(np.sort(np.unique(rect.vertices[:, 0])), (-2, 2), atol=1e-6)
    np.testing.assert_allclose(np.sort(np.unique(rect.vertices[:, 1])), (-1.25, -0.75), atol=1e-6)


@pytest.mark.slow
def test_instances_compose_the_group_transform(tmp_path):
    body = ('<shape type="shapegroup" id="g"><shape type="rectangle"><transform name="to_world">'
            '<scale value="0.5"/></transform></shape></shape>'
            '<shape type="instance"><ref id="g"/><transform name="to_world"><translate x="1.5"/></transform></shape>'
            '<shape type="instance"><ref id="g"/><transform name="to_world"><rotate z="1" angle="90"/>'
            '<translate x="-1.5"/></transform></shape>')
    desc = load_xml(_scene(tmp_path, body))
    assert len(desc.objects) == 2 and desc.fallback == ()
    a, b = (o.vertices for o in desc.objects)
    np.testing.assert_allclose(np.sort(np.unique(a[:, 0].round(6))), (1.0, 2.0), atol=1e-6)
    np.testing.assert_allclose(np.sort(np.unique(b[:, 0].round(6))), (-2.0, -1.0), atol=1e-6)
    ids, _, _ = _hits(desc)
    assert set(np.unique(ids)) == {0, 1, 2}  # each instance is its own object
    assert np.mean(raster_ids(desc) == ids) >= 0.995
    # The live oracle names the same objects.
    from oracle.rendering.live import LiveMitsubaOracle

    oracle = LiveMitsubaOracle.for_scene(desc, spp=1, with_lines=False)
    rows, cols = np.divmod(np.arange(ids.size), ids.shape[1])
    np.testing.assert_array_equal(oracle.evaluate(rows, cols)[1].reshape(ids.shape), ids)


_SCALAR = """
import os, sys
os.environ["DCM_BENCH_MITSUBA_VARIANT"] = "scalar_rgb"
sys.path.insert(0, sys.argv[1])
import numpy as np
from oracle.rendering import render as R
ref = R.render_reference(sys.argv[2], quality="ci", spp=2, work_shape=(30, 30), progress=False)
assert ref.meta["renderer"].endswith("scalar_rgb")
assert set(np.unique(ref.ids)) == {0, 1, 2}, np.unique(ref.ids)
print("ok", ref.meta["id_agreement"])
"""


@pytest.mark.slow
def test_instances_in_the_scalar_variant(tmp_path):
    import subprocess
    import sys

    body = ('<shape type="shapegroup" id="g"><shape type="sphere"><float name="radius" value="0.5"/></shape>'
            '</shape><shape type="instance"><ref id="g"/><transform name="to_world"><translate x="1"/></transform>'
            '</shape><shape type="instance"><ref id="g"/><transform name="to_world"><translate x="-1"/>'
            '</transform></shape>')
    p = _scene(tmp_path, body)
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", _SCALAR, str(root), str(p)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    last = r.stdout.rstrip().rsplit("ok ", 1)[-1]
    assert float(last) >= 0.99


# -- framing ------------------------------------------------------------------------------------------------------


def test_work_shape_keeps_aspect_and_preset_count():
    assert work_shape_for(64, 512, pixels=96 * 144) == (42, 336)
    rows, cols = work_shape_for(720, 960, pixels=288 * 432)
    assert rows % 3 == 0 and cols % 3 == 0
    assert abs(cols / rows - 4 / 3) <= 3 / rows and abs(rows * cols / (288 * 432) - 1) < 0.03
    assert work_shape_for(256, 256, size="film") == (255, 255)
    assert work_shape_for(256, 256, pixels=1, size=(30, 60)) == (30, 60)
    assert parse_size("30x60") == (30, 60) and parse_size("film") == "film"
    with pytest.raises(SceneError, match="multiples of 3"):
        parse_size("31x60")
    with pytest.raises(SceneError, match="ROWSxCOLS"):
        parse_size("big")


def test_default_framing_is_the_film_aspect(tmp_path):
    p = _scene(tmp_path, '<shape type="sphere"/>', film='<integer name="width" value="683"/>'
               '<integer name="height" value="512"/>')
    desc = R.resolve_scene(str(p), quality="ci")
    rows, cols = desc.work_shape
    assert abs(cols / rows - 683 / 512) <= 3 / rows


@pytest.mark.slow
def test_crop_window_is_the_same_view_as_its_part_of_the_film(tmp_path):
    body = '<shape type="sphere"><float name="radius" value="1.5"/></shape><shape type="rectangle"/>'
    full = load_xml(_scene(tmp_path, body, name="full.xml", film='<integer name="width" value="60"/>'
                           '<integer name="height" value="30"/>'))
    crop = load_xml(_scene(tmp_path, body, name="crop.xml", film='<integer name="width" value="60"/>'
                           '<integer name="height" value="30"/><integer name="crop_offset_x" value="30"/>'
                           '<integer name="crop_width" value="30"/><integer name="crop_height" value="30"/>'))
    assert crop.work_shape == (30, 30)
    ids_full, _, _ = _hits(full)
    ids_crop, _, _ = _hits(crop)
    np.testing.assert_array_equal(ids_crop, ids_full[:, 30:])
    assert np.mean(raster_ids(crop) == ids_crop) >= 0.99
    assert any("crop window" in n for n in crop.notes)


@pytest.mark.slow
def test_orthographic_sensor(tmp_path):
    # Orthographic view of half-width 2 (to_world scale): a rectangle of half-width 1 covers the middle half.
    body = '<shape type="rectangle"/>'
    p = tmp_path / "o.xml"
    p.write_text("<scene version='3.0.0'><sensor type='orthographic'><transform name='to_world'>"
                 "<scale x='2' y='2'/><lookat origin='0, 0, -5' target='0, 0, 0' up='0, 1, 0'/></transform>"
                 "<film type='hdrfilm'><integer name='width' value='60'/><integer name='height' value='60'/>"
                 f"<rfilter type='box'/></film></sensor>{body}</scene>")
    desc = load_xml(p)
    assert desc.camera.orthographic
    ids, _, _ = _hits(desc)
    assert np.count_nonzero(ids) == 30 * 30
    assert np.mean(raster_ids(desc) == ids) >= 0.99


@pytest.mark.slow
def test_thin_lens_is_noted_and_its_ids_are_sharp(tmp_path):
    extra = '<float name="aperture_radius" value="0.2"/><float name="focus_distance" value="6"/>'
    desc = load_xml(_scene(tmp_path, '<shape type="sphere"/>', kind="thinlens", extra=extra))
    assert any("thin-lens" in n for n in desc.notes)
    ids, _, _ = _hits(desc)
    assert np.mean(raster_ids(desc) == ids) >= 0.995


def test_sensor_index_picks_the_sensor(tmp_path):
    p = tmp_path / "two.xml"
    p.write_text(f"<scene version='3.0.0'>{_sensor(origin='0, 0, -6')}{_sensor(origin='0, 0, 6')}"
                 "<shape type='sphere'/></scene>")
    np.testing.assert_allclose(load_xml(p).camera.to_world[:3, 3], (0, 0, -6), atol=1e-5)
    np.testing.assert_allclose(load_xml(p, sensor=1).camera.to_world[:3, 3], (0, 0, 6), atol=1e-5)
    with pytest.raises(SceneError, match="out of range"):
        load_xml(p, sensor=2)


def test_defines_change_the_scene_and_the_cache_key(tmp_path):
    p = tmp_path / "d.xml"
    p.write_text("<scene version='3.0.0'><default name='r' value='1'/>" + _sensor(
        '<integer name="width" value="30"/><integer name="height" value="30"/>') +
        "<shape type='sphere'><float name='radius' value='$r'/></shape></scene>")
    small, big = load_xml(p), load_xml(p, defines={"r": "2"})
    assert np.ptp(big.objects[0].vertices[:, 0]) == pytest.approx(2 * np.ptp(small.objects[0].vertices[:, 0]),
                                                                 rel=0.02)
    k1 = R.reference_key(str(p), quality="ci")
    k2 = R.reference_key(str(p), quality="ci", defines={"r": "2"})
    assert k1 != k2 and k2["defines"] == {"r": "2"}
    # An included file is part of the key by content.
    (tmp_path / "part.xml").write_text("<scene version='3.0.0'><shape type='sphere'/></scene>")
    q = tmp_path / "inc.xml"
    q.write_text(p.read_text().replace("</scene>", "<include filename='part.xml'/></scene>"))
    k3 = R.reference_key(str(q), quality="ci")
    (tmp_path / "part.xml").write_text("<scene version='3.0.0'><shape type='sphere'/> </scene>")
    assert R.reference_key(str(q), quality="ci")["xml_files"] != k3["xml_files"]
    assert parse_defines(["b=2", "a=x=y"]) == {"a": "x=y", "b": "2"}
    with pytest.raises(SceneError, match="key=value"):
        parse_defines(["nokey"])


@pytest.mark.slow
@pytest.mark.parametrize("wrapper", ["", "moment", "aov"])
def test_wrapping_integrators_give_the_film_rgb(tmp_path, wrapper):
    inner = "<integrator type='path'/>"
    integ = {"": inner, "moment": f"<integrator type='moment'>{inner}</integrator>",
             "aov": f"<integrator type='aov'><string name='aovs' value='dd.y:depth'/>{inner}</integrator>"}[wrapper]
    body = integ + ("<emitter type='constant'><rgb name='radiance' value='0.25, 0.5, 0.75'/></emitter>"
                    "<shape type='sphere'><float name='radius' value='0.5'/></shape>")
    ref = R.render_reference(str(_scene(tmp_path, body, name=f"w{wrapper}.xml")), quality="ci", spp=2,
                             work_shape=(30, 30), progress=False)
    from scipy.ndimage import binary_erosion

    background = binary_erosion(ref.ids == 0, iterations=1)  # pixels the sphere covers in part are not
    assert background.sum() > 500
    np.testing.assert_allclose(ref.radiance[background], np.broadcast_to([0.25, 0.5, 0.75], (background.sum(), 3)),
                               rtol=1e-5)
    assert ("integrator wraps another" in ref.meta.get("notes", "")) == bool(wrapper)


@pytest.mark.slow
def test_spectral_values_load_in_the_rgb_variant(tmp_path):
    # A spectrum of 0.5 over 400-700 nm is converted to RGB near 0.5 (Mitsuba's conversion tints it a
    # little: the CIE curves extend beyond the range given).
    body = ("<emitter type='constant'><spectrum name='radiance' value='400:0.5, 700:0.5'/></emitter>"
            "<shape type='sphere'><float name='radius' value='0.5'/></shape>")
    ref = R.render_reference(str(_scene(tmp_path, body)), quality="ci", spp=2, work_shape=(30, 30), progress=False)
    bg = ref.radiance[0, 0]
    assert np.all((bg > 0.35) & (bg < 0.7)) and 0.45 < bg.mean() < 0.55
    np.testing.assert_allclose(ref.radiance[0], np.broadcast_to(bg, (30, 3)), rtol=1e-5)


# -- fallback and agreement ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_unrasterizable_shape_takes_ids_and_lines_from_the_ray_tracer(tmp_path):
    (tmp_path / "curve.txt").write_text("-1.5 -1 0 0.3\n-0.5 1 0 0.3\n0.5 -1 0 0.3\n1.5 1 0 0.3\n")
    body = ('<shape type="rectangle"><transform name="to_world"><scale value="3"/><translate z="1"/>'
            '</transform></shape><shape type="linearcurve"><string name="filename" value="curve.txt"/></shape>')
    ref = R.render_reference(str(_scene(tmp_path, body)), quality="ci", spp=2, work_shape=(60, 60), progress=False)
    desc = load_xml(tmp_path / "s.xml", work_shape=(60, 60))
    assert desc.fallback == (1,)
    assert "linearcurve" in ref.meta["notes"] and "ray tracer" in ref.meta["notes"]
    on_curve = ref.ids == 2
    assert on_curve.sum() > 50
    disc, _ = discontinuities(ref.ids, ref.depth)
    # The curve's outline is drawn although pyrender never saw the curve.
    assert ref.lines[on_curve].any() and np.all(disc[ref.lines])
    assert float(ref.meta["id_agreement"]) >= 0.99


def test_agreement_figures_known_answer():
    rt = np.zeros((6, 6), np.uint32)
    rt[:, 3:] = 1
    ras = rt.copy()
    ras[0, 0] = 1  # one wrong pixel of 36
    lines = np.zeros((6, 6), bool)
    lines[:, 3] = True  # on the id edge
    lines[5, 0] = True  # nowhere near an edge
    depth = np.where(rt > 0, 1.0, 0.0)
    fig = agreement(ras, rt, lines, depth)
    assert fig["id_agreement"] == pytest.approx(35 / 36)
    assert fig["lines_on_discontinuity"] == pytest.approx(6 / 7) and fig["line_pixels"] == 7
    fig = agreement(ras, rt, lines, depth, fallback=(0,))  # object 1 ray-traced: only background compared
    assert fig["id_agreement"] == pytest.approx(17 / 18)


# -- bad input ----------------------------------------------------------------------------------------------------


def _write(tmp_path, body, name="bad.xml", sensor=True):
    p = tmp_path / name
    s = _sensor('<integer name="width" value="30"/><integer name="height" value="30"/>') if sensor else ""
    p.write_text(f"<scene version='3.0.0'>{s}{body}</scene>")
    return p


def test_missing_mesh_names_the_file_and_search_paths(tmp_path):
    p = _write(tmp_path, "<shape type='obj'><string name='filename' value='meshes/nothere.obj'/></shape>")
    with pytest.raises(SceneError, match="nothere.obj") as e:
        load_xml(p)
    assert "search paths tried" in str(e.value) and str(tmp_path) in str(e.value) and "\n" not in str(e.value)


def test_missing_texture_names_the_file(tmp_path):
    p = _write(tmp_path, "<shape type='sphere'><bsdf type='diffuse'><texture type='bitmap' name='reflectance'>"
                         "<string name='filename' value='nope.png'/></texture></bsdf></shape>")
    with pytest.raises(SceneError, match="nope.png.*search paths tried"):
        load_xml(p)


def test_no_sensor_parse_error_and_variant_messages(tmp_path):
    with pytest.raises(SceneError, match="no <sensor>"):
        load_xml(_write(tmp_path, "<shape type='sphere'/>", sensor=False))
    with pytest.raises(SceneError, match=r"bad\.xml.*line 1"):
        load_xml(_write(tmp_path, "<shape type='sphere'>"))
    with pytest.raises(SceneError, match="variant"):
        load_xml(_write(tmp_path, "<integrator type='stokes'><integrator type='path'/></integrator>"))
    with pytest.raises(SceneError, match="does not declare or use: nope"):
        load_xml(_write(tmp_path, "<shape type='sphere'/>"), defines={"nope": "1"})


@pytest.mark.slow
def test_render_and_inspect_print_the_figures_and_notes(tmp_path, capsys):
    from bench.cli import main

    (tmp_path / "curve.txt").write_text("-1.5 -1 0 0.3\n-0.5 1 0 0.3\n0.5 -1 0 0.3\n1.5 1 0 0.3\n")
    p = _scene(tmp_path, '<shape type="linearcurve"><string name="filename" value="curve.txt"/></shape>'
                         '<shape type="sphere"><float name="radius" value="0.3"/></shape>')
    exr = tmp_path / "ref.exr"
    assert main(["render", str(p), "--quality", "ci", "--spp", "2", "--size", "30x30", "--no-progress",
                 "--cache-dir", str(tmp_path / "c"), "-o", str(exr)]) == 0
    printed = capsys.readouterr().out
    assert "work 30x30" in printed and "pyrender equals the ray tracer on" in printed
    assert main(["inspect", str(exr), "--no-png"]) == 0
    printed = capsys.readouterr().out
    assert "pyrender equals the ray tracer on" in printed and "% of line pixels on a ray-traced" in printed
    assert "linearcurve_0 (linearcurve)" in printed and "from the ray tracer" in printed


def test_cli_bad_scene_is_one_line_and_exit_2(tmp_path, capsys):
    from bench.cli import main

    p = _write(tmp_path, "<shape type='sphere'/>", sensor=False)
    assert main(["render", str(p), "--quality", "ci", "--no-progress", "--cache-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(p) in err and "no <sensor>" in err


# -- the shared Mitsuba scenes ------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.skipif(not SHARED, reason=NO_DATA)
@pytest.mark.parametrize("path", SHARED, ids=[p.name for p in SHARED])
def test_shared_scene_renders_with_its_aspect_and_agreeing_ids(path):
    desc = load_xml(path, pixels=60 * 60)
    cw, ch = desc.film_geometry[2:4]
    rows, cols = desc.work_shape
    assert abs(cols / rows - cw / ch) <= 3 / rows
    ref = R.render_reference(str(path), quality="ci", spp=2, work_shape=desc.work_shape, progress=False)
    assert ref.radiance.shape == (rows, cols, 3) and np.isfinite(ref.radiance).all()
    assert ref.radiance.mean() > 0 and ref.lines.any() and ref.ids.max() >= 1
    assert float(ref.meta["id_agreement"]) >= 0.99, ref.meta
    assert float(ref.meta["lines_on_discontinuity_or_crease"]) >= 0.9, ref.meta


@pytest.mark.slow
@pytest.mark.skipif(not SHARED, reason=NO_DATA)
def test_shared_scene_runs_through_the_benchmark(tmp_path, monkeypatch):
    from bench.cli import main

    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "cache"))
    path = DATA / "tests" / "scenes" / "various_emitters" / "test_various_emitters_ptracer.xml"
    out = tmp_path / "run"
    code = main(["run", "--scene", str(path), "--quality", "ci", "--sampler", "stratified+fsr", "--checkpoints",
                 "5", "--no-report", "-o", str(out)])
    assert code == 0
    import csv

    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and rows[0]["status"] == "ok"
    assert (int(rows[0]["work_height"]), int(rows[0]["work_width"])) == (42, 336)  # the film's 8:1


@pytest.mark.slow
def test_a_tiled_render_of_an_xml_scene_keeps_its_framing_and_ids(tmp_path):
    # Tiles are crop windows of the scene's own sensor, also when the scene has a crop window of its own.
    from oracle.rendering.tiles import get_reference_tiled

    body = ('<shape type="sphere"><float name="radius" value="1.5"/></shape><shape type="rectangle"/>'
            '<emitter type="constant"/>')
    path = _scene(tmp_path, body, film='<integer name="width" value="60"/><integer name="height" value="30"/>'
                  '<integer name="crop_offset_x" value="12"/><integer name="crop_width" value="36"/>'
                  '<integer name="crop_height" value="30"/>')
    local, _ = R.get_reference(str(path), quality="ci", spp=4, work_shape=(30, 36), cache_dir=tmp_path / "a",
                               progress=False)
    tiled, _ = get_reference_tiled(str(path), quality="ci", spp=4, work_shape=(30, 36), tile=(15, 12),
                                   cache_dir=tmp_path / "b", progress=False)
    assert tiled.shape == local.shape == (30, 36)
    np.testing.assert_array_equal(tiled.ids, local.ids)
    np.testing.assert_array_equal(tiled.lines, local.lines)
    # Same view: the per-tile radiance agrees with the whole-film render within their Monte Carlo noise.
    diff = np.abs(tiled.radiance - local.radiance).mean()
    noise = np.abs(local.halves[0] - local.halves[1]).mean()
    assert tiled.radiance.mean() > 0.1 and diff < 1.5 * noise


@pytest.mark.slow
def test_a_tiled_render_takes_defines_and_the_sensor(tmp_path):
    # Two sensors that look at the sphere from either side of a split scene, and a define for its radius.
    from oracle.rendering.tiles import get_reference_tiled

    film = '<integer name="width" value="36"/><integer name="height" value="24"/>'
    path = tmp_path / "two.xml"
    path.write_text("<scene version='3.0.0'><default name='r' value='0.5'/>"
                    + _sensor(film) + _sensor(film, origin="0, 0, -4")
                    + '<shape type="sphere"><float name="radius" value="$r"/></shape><emitter type="constant"/>'
                    + "</scene>")
    kw = dict(quality="ci", spp=2, work_shape=(24, 36), progress=False)
    local, _ = R.get_reference(str(path), defines={"r": "1.5"}, sensor=1, cache_dir=tmp_path / "a", **kw)
    tiled, _ = get_reference_tiled(str(path), defines={"r": "1.5"}, sensor=1, tile=(12, 18), cache_dir=tmp_path / "b",
                                   **kw)
    no_define, _ = get_reference_tiled(str(path), sensor=1, tile=(12, 18), cache_dir=tmp_path / "b", **kw)
    far, _ = get_reference_tiled(str(path), defines={"r": "1.5"}, tile=(12, 18), cache_dir=tmp_path / "b", **kw)
    np.testing.assert_array_equal(tiled.ids, local.ids)
    np.testing.assert_array_equal(tiled.lines, local.lines)
    assert json.loads(tiled.meta["defines"]) == {"r": "1.5"}
    cover = {k: (ref.ids > 0).mean() for k, ref in (("tiled", tiled), ("no_define", no_define), ("far", far))}
    # the define reached every tile's scene (a larger sphere), and so did the sensor (a nearer camera)
    assert cover["tiled"] > 2 * cover["no_define"] and cover["tiled"] > 1.5 * cover["far"]


@pytest.mark.slow
def test_run_takes_size_define_and_sensor_for_its_xml_scenes(tmp_path, capsys):
    from bench.cli import main
    from bench.store.results import read_results

    path = tmp_path / "d.xml"
    path.write_text("<scene version='3.0.0'><default name='r' value='1.0'/>"
                    + _sensor('<integer name="width" value="60"/><integer name="height" value="30"/>')
                    + '<shape type="sphere"><float name="radius" value="$r"/></shape><emitter type="constant"/>'
                    + "</scene>")
    out = tmp_path / "run"
    rc = main(["run", "--scene", str(path), "--sampler", "random", "--checkpoints", "50", "--quality", "ci",
               "--size", "24x36", "--define", "r=2.0", "--sensor", "0", "--no-report", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows = read_results(out)
    assert {(r["work_height"], r["work_width"]) for r in rows} == {(24, 36)}
    man = json.loads((out / "manifest.json").read_text())
    assert man["scene_sources"]["d"]["options"] == {"work_shape": [24, 36], "defines": {"r": "2.0"}, "sensor": 0}
    # The define reached the render: a larger sphere covers more of the image than the file's own.
    refs = {}
    for define in ("r=1.0", "r=2.0"):
        ref, _ = R.get_reference(str(path), quality="ci", spp=2, work_shape=(24, 36), defines=dict([define.split("=")]),
                                 cache_dir=tmp_path / "c", progress=False)
        refs[define] = (ref.ids > 0).mean()
    assert refs["r=2.0"] > refs["r=1.0"]
    # Without an XML scene the options are an error, in one line.
    rc = main(["run", "--scene", "cornell", "--size", "24x36", "--no-report", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "apply to Mitsuba .xml scenes" in err[0]
