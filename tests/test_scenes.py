"""Scene descriptions: names, presets, validation, geometry sanity, the camera convention, XML loading."""

from pathlib import Path

import numpy as np
import pytest

from oracle.rendering.scenes import (
    QUALITY,
    SCENES,
    Camera,
    build_scene,
    scene_info,
)
from oracle.rendering.xml_scene import load_xml

CBOX = Path(__file__).resolve().parents[2] / "shared" / "data" / "mitsuba-data" / "scenes" / "cbox" / "cbox.xml"


def test_names_and_info():
    assert SCENES == ("cornell", "office", "museum", "tori", "bath")
    info = scene_info()
    assert [n for n, _ in info] == list(SCENES)
    assert all(isinstance(d, str) and d and "\n" not in d for _, d in info)


def test_quality_presets():
    assert set(QUALITY) == {"ci", "default", "paper"}
    assert QUALITY["paper"]["work_shape"] == (1026, 1536)
    for q, p in QUALITY.items():
        h, w = p["work_shape"]
        assert h % 3 == 0 and w % 3 == 0, q
        assert p["scale"] == 3 and p["spp"] >= 2 and p["spp"] % 2 == 0
        assert abs(w / h - 1536 / 1026) < 0.01, q
    assert QUALITY["ci"]["work_shape"][0] * QUALITY["ci"]["work_shape"][1] <= 160 * 160


def test_unknown_scene_lists_valid_names():
    with pytest.raises(ValueError, match="cornell, office, museum, tori, bath"):
        build_scene("kitchen")


@pytest.mark.parametrize("shape", [(95, 144), (96, 0), "big", (96,)])
def test_bad_work_shape(shape):
    with pytest.raises(ValueError, match="work_shape"):
        build_scene("cornell", work_shape=shape)


@pytest.mark.parametrize("name", SCENES)
def test_scene_geometry_is_sane(name):
    d = build_scene(name, work_shape=(96, 144))
    assert d.name == name and d.work_shape == (96, 144)
    names = d.object_names
    assert len(names) == len(set(names)) >= 5
    lights = 0
    for o in d.objects:
        assert o.vertices.dtype == np.float32 and o.vertices.shape[1] == 3
        assert o.faces.shape[1] == 3 and o.faces.min() >= 0 and o.faces.max() < len(o.vertices)
        assert np.isfinite(o.vertices).all()
        assert isinstance(o.bsdf, dict) and "type" in o.bsdf
        lights += o.emitter is not None
    lights += len([e for e in d.emitters if e["type"] != "constant" or any(e["radiance"]["value"])])
    assert lights >= 1, "every scene needs a light"
    # The camera sits in front of the geometry it looks at.
    cam = d.camera
    fwd = cam.to_world[:3, 2]
    centres = np.concatenate([o.vertices for o in d.objects]).mean(0)
    assert (centres - cam.to_world[:3, 3]) @ fwd > 0


def test_scenes_are_deterministic():
    a, b = build_scene("office", work_shape=(96, 144)), build_scene("office", work_shape=(96, 144))
    assert a.geometry_digest() == b.geometry_digest()
    assert a.geometry_digest() != build_scene("museum", work_shape=(96, 144)).geometry_digest()


def test_material_variety():
    kinds = set()
    for name in SCENES:
        for o in build_scene(name, work_shape=(96, 144)).objects:
            b = o.bsdf
            kinds.add(b["bsdf"]["type"] if b["type"] == "twosided" else b["type"])
    assert {"diffuse", "roughplastic", "roughconductor", "conductor"} <= kinds


def test_camera_look_at_matches_mitsuba():
    import mitsuba as mi

    from oracle.rendering.variant import variant

    variant()
    origin, target, up = (1.0, 2.0, 3.0), (-0.5, 0.2, 0.1), (0.0, 1.0, 0.0)
    ours = Camera.look_at(origin, target, up).to_world
    theirs = np.array(mi.ScalarTransform4f().look_at(origin=origin, target=target, up=up).matrix)
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_fov_axis_conversion():
    cam = Camera(np.eye(4), 60.0, "x")
    fy = cam.fov_y_rad((100, 200))
    np.testing.assert_allclose(np.tan(fy / 2), np.tan(np.radians(30)) / 2, rtol=1e-12)
    assert Camera(np.eye(4), 60.0, "y").fov_y_rad((100, 200)) == pytest.approx(np.radians(60))


@pytest.mark.skipif(not CBOX.is_file(), reason="third-party data ../shared/data/mitsuba-data is absent")
def test_load_xml_cbox():
    d = load_xml(CBOX, work_shape=(96, 96))
    assert len(d.objects) == 8
    assert d.xml_path == CBOX.resolve()
    assert d.work_shape == (96, 96)
    for o in d.objects:
        assert len(o.faces) >= 2 and o.faces.max() < len(o.vertices)
    # The sensor at (278, 273, -800) looks down +z in the XML.
    np.testing.assert_allclose(d.camera.to_world[:3, 3], (278, 273, -800), atol=1e-3)
    np.testing.assert_allclose(d.camera.to_world[:3, 2], (0, 0, 1), atol=1e-5)
    # Default work shape: the XML film (256x256) rounded down to multiples of 3.
    assert load_xml(CBOX).work_shape == (255, 255)


def test_load_xml_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_xml(tmp_path / "none.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<scene version='3.0.0'><shape type='nonsense'/></scene>")
    with pytest.raises(ValueError, match="bad.xml"):
        load_xml(bad)
