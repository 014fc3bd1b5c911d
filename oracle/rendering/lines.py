"""Visible feature lines and object ids rasterized with pyrender from a scene description.

Each object is split into *smooth patches*: maximal sets of faces joined by
edges whose dihedral angle (between face normals) is at most ``crease_deg``.
Every patch is drawn as its own pyrender node in flat segmentation colours,
with the same camera as Mitsuba, at the work resolution. Lines are then read
off the rasterized buffers rather than drawn as GL lines, which makes them
solid by construction (no z-fighting against the faces they lie on) and
hides hidden lines automatically:

* a patch-label change between 4-neighbours is an object boundary, a
  silhouette against another object or the background, or a crease;
* inside one patch, a jump in inverse depth much larger than the local
  gradient on both sides is a self-occluding silhouette (e.g. a torus rim).

Of the two pixels on either side of such a discontinuity only the nearer one
is marked, and the corner pixels of 4-connected steps are dropped, so each
line is one pixel wide and 8-connected. Diagonals of flat
tessellated faces never show: both triangles belong to the same patch.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh

from . import _pyrender_compat

__all__ = ["LINES_VERSION", "smooth_patches", "rasterize", "raster_ids", "lines_from_buffers"]

# Bump when the line definition changes: it is part of the reference cache key.
LINES_VERSION = 1


def smooth_patches(vertices, faces, *, crease_deg=30.0):
    """Label faces by smooth patch: components joined across edges at most ``crease_deg`` apart.

    Parameters
    ----------
    vertices : (V, 3) ndarray
    faces : (F, 3) int ndarray
    crease_deg : float
        Dihedral-angle threshold, in degrees, between adjacent face normals.

    Returns
    -------
    labels : (F,) int ndarray
        Patch index of each face, 0..n_patches-1.
    """
    f = np.asarray(faces)
    tm = trimesh.Trimesh(np.asarray(vertices, float), f, process=False)
    # Duplicated vertices would hide adjacency and turn every triangle into its own patch.
    tm.merge_vertices(merge_tex=True, merge_norm=True)
    n = len(tm.faces)
    if n == 0:
        return np.zeros(0, np.int64)
    adj = tm.face_adjacency
    if len(adj):
        keep = tm.face_adjacency_angles <= np.radians(crease_deg) + 1e-9
        adj = adj[keep]
    g = scipy.sparse.coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])) if len(adj) else ([], ([], [])),
                                shape=(n, n))
    _, labels = scipy.sparse.csgraph.connected_components(g, directed=False)
    return labels.astype(np.int64)


def _pyrender_scene(pr, desc, work_shape, crease_deg):
    h, w = work_shape
    scene = pr.Scene(bg_color=np.zeros(4), ambient_light=np.zeros(3))
    seg = {}
    patch_obj = [0]
    g = 0
    mat = pr.MetallicRoughnessMaterial(doubleSided=True)
    for k, obj in enumerate(desc.objects):
        v = np.asarray(obj.vertices, np.float32)
        f = np.asarray(obj.faces, np.int64)
        if len(f) == 0:
            continue
        labels = smooth_patches(v, f, crease_deg=crease_deg)
        for lab in range(int(labels.max()) + 1):
            tri = f[labels == lab]
            g += 1
            if g >= 1 << 24:
                raise ValueError(f"scene {desc.name!r} has more than 2**24 smooth patches; cannot encode them")
            # pyrender's SEG pass always culls back faces; drawing both windings makes every
            # triangle visible from both sides, as Mitsuba's rays see it.
            both = np.concatenate([tri, tri[:, ::-1]])
            prim = pr.Primitive(positions=v[both].reshape(-1, 3), indices=np.arange(3 * len(both)).reshape(-1, 3),
                                mode=4, material=mat)
            node = scene.add(pr.Mesh([prim]))
            seg[node] = ((g >> 16) & 255, (g >> 8) & 255, g & 255)
            patch_obj.append(k + 1)
    cam = desc.camera
    # pyrender cameras look down -Z with +X right; Mitsuba's look down +Z with +X left.
    pose = np.asarray(cam.to_world, float) @ np.diag([-1.0, 1.0, -1.0, 1.0])
    if getattr(cam, "projection", None) is not None:
        camera = _matrix_camera(pr, cam)
    else:
        camera = pr.PerspectiveCamera(yfov=cam.fov_y_rad(work_shape), aspectRatio=w / h,
                                      znear=float(cam.near), zfar=float(cam.far))
    scene.add(camera, pose=pose)
    return scene, seg, np.asarray(patch_obj, np.uint32)


def _matrix_camera(pr, cam):
    """A pyrender camera with a given projection matrix (a user's sensor fitted to its rays)."""
    proj = np.asarray(cam.projection, float)
    near, far = _matrix_near_far(cam)

    class MatrixCamera(pr.Camera):
        def get_projection_matrix(self, width=None, height=None):
            return proj

    return MatrixCamera(znear=near, zfar=far)


def _matrix_near_far(cam):
    p = np.asarray(cam.projection, float)
    if cam.orthographic:
        # z_ndc = p22 z + p23 maps z = -near to -1 and z = -far to +1.
        return (p[2, 3] + 1) / p[2, 2], (p[2, 3] - 1) / p[2, 2]
    return float(cam.near), float(cam.far)


def rasterize(desc, work_shape=None, *, crease_deg=30.0):
    """Rasterize ``desc`` to patch labels, object ids and depth at pixel centres.

    Parameters
    ----------
    desc : SceneDesc
    work_shape : (2,) tuple of int, optional
        Default ``desc.work_shape``.
    crease_deg : float

    Returns
    -------
    patches : (H, W) int64 ndarray
        Global smooth-patch label, 0 = background.
    ids : (H, W) uint32 ndarray
        Object id (``desc.objects`` index + 1), 0 = background.
    depth : (H, W) float32 ndarray
        Eye-space depth along the view axis, ``inf`` for background; for an
        orthographic camera its reciprocal, so that on a plane the line rule
        sees a quantity affine in screen space either way.
    """
    h, w = (int(x) for x in (desc.work_shape if work_shape is None else work_shape))
    pr = _pyrender_compat.pyrender()
    scene, seg, patch_obj = _pyrender_scene(pr, desc, (h, w), crease_deg)
    r = _pyrender_compat.offscreen_renderer(w, h)
    try:
        flags = pr.RenderFlags.SEG | pr.RenderFlags.SKIP_CULL_FACES
        color, depth = r.render(scene, flags=flags, seg_node_map=seg)
    finally:
        r.delete()
    c = np.asarray(color, np.int64)
    patches = (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]
    if patches.max() >= len(patch_obj):
        raise RuntimeError("rasterized segmentation holds colours that are not patch labels")
    depth = np.asarray(depth, np.float64)
    cam = desc.camera
    if getattr(cam, "orthographic", False) and getattr(cam, "projection", None) is not None:
        # pyrender linearizes depth as if perspective; undo that, then give 1/z to the line rule
        # (which wants a quantity affine in screen space on planes: z itself, for orthographic views).
        n, f = _matrix_near_far(cam)
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = (f + n - 2 * n * f / depth) / (f - n)
            depth = 1.0 / (n + (ndc + 1) / 2 * (f - n))
    depth = np.where(patches > 0, depth, np.inf).astype(np.float32)
    return patches, patch_obj[patches], depth


def raster_ids(desc, work_shape=None):
    """Rasterized object ids, the same numbering as Mitsuba's ray-cast ids.

    Returns
    -------
    ids : (H, W) uint32 ndarray
        0 = background.
    """
    return rasterize(desc, work_shape)[1]


def _depth_jump(z_p, z_q, z_pp, z_qq, *, ratio, rel):
    """Whether the inverse-depth step p->q is a discontinuity, not the surface's own slope."""
    with np.errstate(divide="ignore", invalid="ignore"):
        w_p, w_q, w_pp, w_qq = (1.0 / z for z in (z_p, z_q, z_pp, z_qq))
        step = np.abs(w_p - w_q)
        # For a plane 1/z is affine in screen space, so neighbouring steps match a smooth surface's.
        local = np.fmax(np.nan_to_num(np.abs(w_p - w_pp), nan=0.0), np.nan_to_num(np.abs(w_q - w_qq), nan=0.0))
        big = np.abs(z_p - z_q) > rel * np.fmin(z_p, z_q)
        return big & (step > ratio * local)


def lines_from_buffers(patches, depth, *, ratio=4.0, rel=0.01):
    """Line buffer from rasterized patch labels and depth.

    Parameters
    ----------
    patches : (H, W) int ndarray
        Smooth-patch labels, 0 = background.
    depth : (H, W) float ndarray
        Eye-space depth, ``inf`` (or anything) for background.
    ratio : float
        A same-patch inverse-depth step counts as a silhouette when it exceeds
        ``ratio`` times the steps beside it ...
    rel : float
        ... and the depth changes by more than ``rel`` relative.

    Returns
    -------
    lines : (H, W) bool ndarray
    """
    lab = np.asarray(patches)
    z = np.where(lab > 0, np.asarray(depth, np.float64), np.inf)
    out = np.zeros(lab.shape, bool)
    for axis in (0, 1):
        lab_t = np.moveaxis(lab, axis, 0)
        z_t = np.moveaxis(z, axis, 0)
        o_t = np.moveaxis(out, axis, 0)
        zpad = np.concatenate([z_t[:1] * np.nan, z_t, z_t[-1:] * np.nan], axis=0)
        lp, lq = lab_t[:-1], lab_t[1:]
        zp, zq = z_t[:-1], z_t[1:]
        zpp, zqq = zpad[:-3], zpad[3:]
        same = (lp == lq) & (lp > 0)
        disc = (lp != lq) | (same & _depth_jump(zp, zq, zpp, zqq, ratio=ratio, rel=rel))
        # Mark the nearer pixel only: the line lies on the occluder, one pixel wide.
        o_t[:-1] |= disc & (zp <= zq)
        o_t[1:] |= disc & (zq < zp)
    return _drop_step_corners(out)


def _drop_step_corners(lines):
    """Remove the corner pixel of each 4-connected "L" step, leaving 8-connected 1-px lines.

    Marks from the row and the column pass meet in such steps on slanted
    lines. A pixel goes when exactly two orthogonal 4-neighbours are set, the
    diagonal between them is not, and nothing on its other side is set, so
    the two neighbours stay 8-adjacent and no other pixel depended on it.
    The four orientations run one after another so no step loses both pixels.
    """
    out = np.asarray(lines, bool).copy()
    for dr, dc in ((-1, -1), (-1, 1), (1, -1), (1, 1)):
        p = np.pad(out, 1)
        h, w = out.shape

        def at(r, c):
            return p[1 + r:1 + r + h, 1 + c:1 + c + w]

        vert, horiz = at(dr, 0), at(0, dc)
        corner = out & vert & horiz & ~at(dr, dc) & ~at(-dr, 0) & ~at(0, -dc) & ~at(-dr, -dc)
        out &= ~corner
    return out
