"""Triangle meshes of Mitsuba's analytic shapes, fine enough for a given projected size.

Mitsuba folds each analytic shape's own parameters (``center``, ``radius``,
``p0``/``p1``) into its ``to_world`` transform, which ``mi.traverse`` exposes.
So every shape here is a *unit* primitive in object space, mapped by that
matrix:

* ``sphere``: the unit sphere at the origin;
* ``rectangle``: the square [-1, 1]^2 in the plane z = 0;
* ``disk``: the unit disk in the plane z = 0;
* ``cylinder``: the open tube of radius 1 from z = 0 to z = 1 (no caps).

Curved outlines are polygons whose vertices are pushed out by half their
deepest inward error, so the mesh straddles the true outline (an inscribed
polygon would shrink every silhouette the same way and flip the pixels whose
centres lie in the gap). The number of segments is chosen so that the whole
error band stays within ``tol_px`` work pixels at the shape's projected
radius; a sphere's triangles sag about twice as deep as its circles' chords,
which the count accounts for.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ANALYTIC", "segments_for", "unit_primitive", "tessellate"]

ANALYTIC = ("sphere", "rectangle", "disk", "cylinder")

# Bounds on the segments of a full circle: below 8 a small sphere is visibly a polygon to the
# crease detector; above 1024 (512 around a sphere, whose faces grow as the square) a shape that
# fills the view, or holds the camera, costs more to raster than it gains.
_MIN_SEGMENTS, _MAX_SEGMENTS, _MAX_SPHERE_SEGMENTS = 8, 1024, 512


def segments_for(radius_px, *, tol_px=0.25):
    """Segments of an inscribed polygon whose sagitta is at most ``tol_px`` for a circle of ``radius_px``.

    Parameters
    ----------
    radius_px : float
        Projected radius in work pixels.
    tol_px : float
        Largest allowed gap between the polygon and the circle, in pixels.

    Returns
    -------
    n : int
        Between 8 and 1024.
    """
    r = float(radius_px)
    tol = float(tol_px)
    if not np.isfinite(r) or r <= tol:
        return _MIN_SEGMENTS if np.isfinite(r) else _MAX_SEGMENTS
    # sagitta = r (1 - cos(pi / n)) <= tol
    n = int(np.ceil(np.pi / np.arccos(1.0 - tol / r)))
    return int(np.clip(n, _MIN_SEGMENTS, _MAX_SEGMENTS))


def unit_primitive(kind, n):
    """Vertices and faces of a unit primitive with ``n`` segments around its circles.

    Parameters
    ----------
    kind : {'sphere', 'rectangle', 'disk', 'cylinder'}
    n : int
        Segments around a full circle (ignored for ``rectangle``).

    Returns
    -------
    vertices : (V, 3) float64 ndarray
    faces : (F, 3) int64 ndarray
    """
    n = max(3, int(n))
    if kind == "rectangle":
        v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
        return v, np.array([[0, 1, 2], [0, 2, 3]], np.int64)
    phi = 2 * np.pi * np.arange(n) / n
    ring = np.stack([np.cos(phi), np.sin(phi)], 1)
    if kind == "disk":
        v = np.concatenate([[[0.0, 0.0, 0.0]], np.column_stack([ring, np.zeros(n)])])
        k = np.arange(n)
        return v, np.stack([np.zeros(n, np.int64), 1 + k, 1 + (k + 1) % n], 1)
    if kind == "cylinder":
        v = np.concatenate([np.column_stack([ring, np.zeros(n)]), np.column_stack([ring, np.ones(n)])])
        k = np.arange(n)
        k1 = (k + 1) % n
        f = np.concatenate([np.stack([k, k1, n + k1], 1), np.stack([k, n + k1, n + k], 1)])
        return v, f.astype(np.int64)
    if kind == "sphere":
        m = max(2, n // 2)  # rings from pole to pole
        theta = np.pi * np.arange(1, m) / m
        st, ct = np.sin(theta), np.cos(theta)
        body = np.concatenate([np.column_stack([s * ring, np.full(n, c)]) for s, c in zip(st, ct)])
        v = np.concatenate([[[0.0, 0.0, 1.0]], body, [[0.0, 0.0, -1.0]]])
        south = len(v) - 1
        k = np.arange(n)
        k1 = (k + 1) % n
        faces = [np.stack([np.zeros(n, np.int64), 1 + k, 1 + k1], 1)]
        for i in range(m - 2):
            a, b = 1 + i * n, 1 + (i + 1) * n
            faces += [np.stack([a + k, b + k, b + k1], 1), np.stack([a + k, b + k1, a + k1], 1)]
        last = 1 + (m - 2) * n
        faces.append(np.stack([last + k, np.full(n, south), last + k1], 1))
        return v, np.concatenate(faces).astype(np.int64)
    raise ValueError(f"kind must be one of {', '.join(ANALYTIC)}, got {kind!r}")


def _bound(kind, to_world):
    """World-space centre and radius of a sphere enclosing the unit primitive under ``to_world``."""
    m = np.asarray(to_world, np.float64)
    centre_obj = np.array([0.0, 0.0, 0.5, 1.0]) if kind == "cylinder" else np.array([0.0, 0.0, 0.0, 1.0])
    r_obj = np.sqrt(2.0) if kind in ("rectangle", "cylinder") else 1.0
    scale = np.linalg.norm(m[:3, :3], 2)  # largest singular value
    return (m @ centre_obj)[:3], float(r_obj * scale)


def tessellate(kind, to_world, *, pixels_per_unit, tol_px=0.25):
    """World-space mesh of an analytic shape, adapted to its projected size.

    Parameters
    ----------
    kind : {'sphere', 'rectangle', 'disk', 'cylinder'}
    to_world : (4, 4) ndarray
        The shape's ``to_world`` as Mitsuba reports it (parameters folded in).
    pixels_per_unit : callable
        ``pixels_per_unit(centre, radius)`` gives the work pixels per world
        unit at the nearest point of a sphere (the camera's projection).
    tol_px : float
        Largest gap between the true silhouette and the mesh's, in pixels.

    Returns
    -------
    vertices : (V, 3) float32 ndarray
    faces : (F, 3) int64 ndarray
    """
    m = np.asarray(to_world, np.float64)
    n = 4
    if kind != "rectangle":
        centre, radius = _bound(kind, m)
        # The circles' radius in world units: the largest scale of the x-y plane of the primitive.
        r_circle = float(np.linalg.norm(m[:3, :2], 2))
        n = segments_for(r_circle * float(pixels_per_unit(centre, radius)),
                         tol_px=tol_px / 2 if kind == "sphere" else tol_px)
        if kind == "sphere":
            n = min(n, _MAX_SPHERE_SEGMENTS)
    v, f = unit_primitive(kind, n)
    if kind == "sphere":
        # Face centres sag by about sin^2(pi / n) of the radius; vertices go out by half of it.
        v = v * (1.0 + 0.5 * np.sin(np.pi / n) ** 2)
    elif kind in ("disk", "cylinder"):
        v = v.copy()
        v[:, :2] *= 1.0 + 0.5 * (1.0 - np.cos(np.pi / n))
    w = v @ m[:3, :3].T + m[:3, 3]
    return w.astype(np.float32), f
