"""Visible lines and rasterized ids: synthetic buffers, a synthetic cube, and agreement with Mitsuba."""

import numpy as np
import pytest
import scipy.ndimage as ndi
import trimesh

from oracle.rendering import lines as L
from oracle.rendering import render as R
from oracle.rendering.scenes import (
    SCENES,
    Camera,
    SceneDesc,
    SceneObject,
    build_scene,
    diffuse,
)

CI = (96, 144)


# -- pure functions on synthetic buffers ---------------------------------------------------------

def test_label_boundary_marks_nearer_side_one_pixel_wide():
    lab = np.ones((20, 30), int)
    lab[:, 15:] = 2
    z = np.full((20, 30), 5.0)
    z[:, 15:] = 3.0  # the right region is nearer
    out = L.lines_from_buffers(lab, z)
    expected = np.zeros_like(out)
    expected[:, 15] = True
    np.testing.assert_array_equal(out, expected)


def test_background_boundary_marks_object():
    lab = np.zeros((20, 20), int)
    lab[5:15, 5:15] = 1
    out = L.lines_from_buffers(lab, np.where(lab > 0, 2.0, 0.0))
    ring = np.zeros_like(out)
    ring[5:15, 5:15] = True
    ring[6:14, 6:14] = False
    # The four corners are redundant for 8-connectivity and are dropped.
    for r, c in ((5, 5), (5, 14), (14, 5), (14, 14)):
        ring[r, c] = False
    np.testing.assert_array_equal(out, ring)
    lab, n = ndi.label(out, structure=np.ones((3, 3)))
    assert n == 1


def test_slanted_boundary_is_an_8_connected_staircase():
    rr, cc = np.mgrid[0:40, 0:40]
    lab = np.where(cc < 0.4 * rr + 5, 1, 2)
    out = L.lines_from_buffers(lab, np.where(lab == 1, 1.0, 2.0))
    assert out.any(axis=1).all(), "every row crosses the boundary"
    nb = ndi.convolve(out.astype(int), np.ones((3, 3), int), mode="constant") - 1
    assert nb[out].max() <= 2, "a 1-px line has at most two neighbours per pixel"
    assert ndi.label(out, structure=np.ones((3, 3)))[1] == 1


def test_tilted_plane_has_no_lines_even_at_grazing_angles():
    # A plane has 1/z affine in screen space; make it steep (depth x60 across the image).
    rr, cc = np.mgrid[0:40, 0:50]
    w = 1.0 - rr / 40.0 * 0.983 + 0.002 * cc
    out = L.lines_from_buffers(np.ones((40, 50), int), 1.0 / w)
    assert not out.any()


def test_depth_step_inside_one_patch_is_a_silhouette():
    rr, cc = np.mgrid[0:30, 0:40]
    z = 2.0 + 0.01 * cc
    z[:, 20:] += 1.5  # the far part of the same smooth patch, seen past its own rim
    out = L.lines_from_buffers(np.ones((30, 40), int), z)
    expected = np.zeros_like(out)
    expected[:, 19] = True
    np.testing.assert_array_equal(out, expected)


def test_smooth_patches_box_torus_and_unmerged_vertices():
    box = trimesh.creation.box((1, 1, 1))
    assert L.smooth_patches(box.vertices, box.faces).max() + 1 == 6
    torus = trimesh.creation.torus(1.0, 0.3, 32, 16)
    assert L.smooth_patches(torus.vertices, torus.faces).max() + 1 == 1
    # Unshared vertices (one triple per face) must not split flat faces into triangles.
    v = box.vertices[box.faces].reshape(-1, 3)
    f = np.arange(len(v)).reshape(-1, 3)
    assert L.smooth_patches(v, f).max() + 1 == 6
    # With a threshold above 90 degrees the whole box is one smooth patch.
    assert L.smooth_patches(box.vertices, box.faces, crease_deg=95).max() + 1 == 1


# -- a synthetic cube rendered by pyrender -------------------------------------------------------

def _cube_desc(shape=(120, 180)):
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    hidden = trimesh.creation.box((0.3, 0.3, 0.3))
    hidden.apply_translation((-0.2, -0.1, -0.25))  # entirely inside/behind the big cube
    cam = Camera.look_at((2.3, 1.7, 2.9), (0.0, 0.0, 0.0), fov_deg=32.0, near=0.1, far=50.0)
    objs = [SceneObject("cube", np.float32(cube.vertices), cube.faces, diffuse(0.5)),
            SceneObject("hidden", np.float32(hidden.vertices), hidden.faces, diffuse(0.5))]
    return SceneDesc("cube", "test cube", objs, cam, shape), cube


def _project(cam, pts, shape):
    """Pixel (row, col) coordinates of world points, Mitsuba's camera convention."""
    h, w = shape
    inv = np.linalg.inv(cam.to_world)
    pc = (inv[:3, :3] @ np.asarray(pts, float).T).T + inv[:3, 3]
    t = np.tan(cam.fov_y_rad(shape) / 2)
    col = ((-pc[:, 0] / pc[:, 2]) / (t * w / h) + 1) / 2 * w - 0.5
    row = ((-pc[:, 1] / pc[:, 2]) / t + 1) / 2 * h - 0.5
    return np.stack([row, col], 1)


def _seg_dist(p, a, b):
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _cube_edges(cube, cam_pos):
    """Visible edges, hidden edges and face diagonals of the cube, as vertex-index pairs."""
    angles = cube.face_adjacency_angles
    pairs = cube.face_adjacency
    edges = cube.face_adjacency_edges
    front = ((cam_pos - cube.triangles_center) * cube.face_normals).sum(1) > 0
    vis, hid, diag = [], [], []
    for (f0, f1), e, a in zip(pairs, edges, angles):
        if a < 1e-6:
            diag.append((e, front[f0]))
        elif front[f0] or front[f1]:
            vis.append(e)
        else:
            hid.append(e)
    return vis, hid, diag


@pytest.fixture(scope="module")
def cube_lines():
    desc, cube = _cube_desc()
    return desc, cube, R.line_buffer(desc), L.raster_ids(desc)


def test_cube_lines_on_visible_edges_only(cube_lines):
    desc, cube, lines, ids = cube_lines
    shape = desc.work_shape
    cam_pos = desc.camera.to_world[:3, 3]
    vis, hid, diag = _cube_edges(cube, cam_pos)
    assert len(vis) == 9 and len(hid) == 3 and len(diag) == 6
    assert not np.any(ids == 2), "the hidden cube must not be rasterized in front"
    line_px = np.argwhere(lines).astype(float)
    v2 = _project(desc.camera, cube.vertices, shape)
    t = np.linspace(0.15, 0.85, 15)
    vis_segs = [(v2[a], v2[b]) for a, b in vis]

    def near_line(p, r):
        return (np.linalg.norm(line_px - p, axis=1) <= r).any()

    for a, b in vis:
        for p in v2[a] + t[:, None] * (v2[b] - v2[a]):
            assert near_line(p, 1.5), f"visible edge {a}-{b} has no line pixel near {p}"
    for (a, b), *_ in [(e,) for e in hid] + [(e,) for e, _ in diag]:
        for p in v2[a] + t[:, None] * (v2[b] - v2[a]):
            if min(_seg_dist(p[None], s0, s1)[0] for s0, s1 in vis_segs) < 3.0:
                continue  # close to a visible edge in the image; says nothing
            assert not near_line(p, 1.5), f"hidden edge or face diagonal {a}-{b} drawn near {p}"
    # Every line pixel lies on a visible edge (nothing else is drawn).
    d = np.min([_seg_dist(line_px, s0, s1) for s0, s1 in vis_segs], axis=0)
    assert d.max() < 1.5


def test_cube_lines_are_one_pixel_wide_and_connected(cube_lines):
    desc, cube, lines, _ = cube_lines
    lab, n = ndi.label(lines, structure=np.ones((3, 3)))
    assert n == 1, f"cube outline and creases should be one connected figure, got {n} pieces"
    # 2x2 blocks of line pixels (a line thicker than one pixel) only where edges meet at a vertex.
    blocks = np.argwhere(lines[:-1, :-1] & lines[1:, :-1] & lines[:-1, 1:] & lines[1:, 1:]) + 0.5
    v2 = _project(desc.camera, cube.vertices, desc.work_shape)
    for b in blocks:
        assert np.linalg.norm(v2 - b, axis=1).min() < 3.0, f"2x2 block of line pixels at {b}, away from vertices"
    # Away from the vertices, where edges meet, a line pixel has at most two line neighbours.
    nb = ndi.convolve(lines.astype(int), np.ones((3, 3), int), mode="constant") - 1
    px = np.argwhere(lines)
    far = np.min(np.linalg.norm(px[:, None, :] - v2[None], axis=2), axis=1) > 5.0
    assert far.sum() > 0.7 * len(px)
    assert nb[lines][far].max() <= 2


def test_crease_threshold_controls_creases(cube_lines):
    desc, _, lines, _ = cube_lines
    outline_only = R.line_buffer(desc, crease_deg=120.0)
    assert outline_only.sum() < lines.sum() * 0.8
    assert not (outline_only & ~ndi.binary_dilation(lines, np.ones((3, 3), bool))).any()
    with pytest.raises(ValueError, match="crease_deg"):
        R.line_buffer(desc, crease_deg=-1)


def test_pyrender_compat_is_explicit():
    from oracle.rendering import _pyrender_compat as compat

    pr = compat.pyrender()
    assert compat.platform() in ("osmesa", "egl") or compat.platform()
    assert np.infty == np.inf
    assert pr.__version__ == "0.1.45"


# -- agreement with Mitsuba's ray-cast ids on every built-in scene -------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("name", SCENES)
def test_raster_ids_match_mitsuba_centre_rays(name):
    from oracle.rendering.render import make_sensor, primary_hits, to_mitsuba

    desc = build_scene(name, work_shape=CI)
    scene, table = to_mitsuba(desc)
    rt_ids, _, _ = primary_hits(scene, make_sensor(desc, CI), table, CI)
    ras = L.raster_ids(desc)
    agree = np.mean(ras == rt_ids)
    assert agree >= 0.99, f"{name}: rasterized and ray-cast ids agree on {agree:.4f} of pixels"
    # Lines exist, and object boundaries in the ray-cast image are mostly on or next to a line.
    lines = R.line_buffer(desc)
    edge = (rt_ids[:, 1:] != rt_ids[:, :-1])
    near = ndi.binary_dilation(lines, np.ones((3, 3), bool))
    assert np.mean(near[:, 1:][edge]) > 0.95
