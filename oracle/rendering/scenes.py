"""The five built-in procedural scenes, each described once for both Mitsuba and pyrender.

A :class:`SceneDesc` holds named triangle meshes with Mitsuba material and
emitter specs, the non-shape emitters (sun and sky), and a camera. The
Mitsuba conversion lives in :mod:`oracle.rendering.render` and the pyrender conversion
in :mod:`oracle.rendering.lines`; both read the same vertex and face arrays, so the path
tracer and the rasterizer see identical geometry.

World frame: metres, +Y up (Mitsuba's sky models assume +Y is the zenith).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import trimesh

from ..errors import SceneError

__all__ = [
    "SCENES",
    "QUALITY",
    "SCENE_VERSION",
    "Camera",
    "SceneObject",
    "SceneDesc",
    "scene_info",
    "build_scene",
    "resolve_quality",
]

# Bump whenever any built-in scene's geometry, materials, lights or camera change:
# it is part of the reference cache key.
SCENE_VERSION = 1

SCENES = ("cornell", "office", "museum", "tori", "bath")

# Work images keep the paper's 1026x1536 aspect; output = work / scale (Guo 98 sec. 5: 3x3 work px per output px).
QUALITY = {
    "ci": {"work_shape": (96, 144), "spp": 16, "scale": 3},
    "default": {"work_shape": (288, 432), "spp": 1024, "scale": 3},
    "paper": {"work_shape": (1026, 1536), "spp": 1024, "scale": 3},
}


def resolve_quality(quality):
    """Return a copy of the preset named ``quality`` or raise ValueError listing the presets."""
    if quality not in QUALITY:
        raise SceneError(f"quality must be one of {', '.join(QUALITY)}; got {quality!r}")
    return dict(QUALITY[quality])


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera in Mitsuba's convention.

    Parameters
    ----------
    to_world : (4, 4) ndarray
        Camera-to-world matrix; camera space looks down +Z with +Y up and +X
        to the image's left (Mitsuba's ``look_at``).
    fov_deg : float
        Full field of view along ``fov_axis``.
    fov_axis : {'x', 'y'}
    near, far : float
        Clip distances.
    projection : (4, 4) ndarray, optional
        OpenGL projection matrix (pyrender's camera space) that replaces the
        symmetric frustum of ``fov_deg``: a user's sensor fitted to its rays
        (off-centre crops, principal-point offsets, orthographic).
    orthographic : bool
        ``projection`` is orthographic.
    """

    to_world: np.ndarray
    fov_deg: float
    fov_axis: str = "y"
    near: float = 0.01
    far: float = 1000.0
    projection: np.ndarray | None = None
    orthographic: bool = False

    @classmethod
    def look_at(cls, origin, target, up=(0.0, 1.0, 0.0), *, fov_deg=45.0, near=0.01, far=1000.0):
        """Camera at ``origin`` looking at ``target`` (Mitsuba's ``look_at`` convention)."""
        origin = np.asarray(origin, float)
        d = np.asarray(target, float) - origin
        d /= np.linalg.norm(d)
        left = np.cross(np.asarray(up, float), d)
        left /= np.linalg.norm(left)
        new_up = np.cross(d, left)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, origin
        return cls(m, float(fov_deg), "y", float(near), float(far))

    def fov_y_rad(self, work_shape):
        """Vertical field of view in radians for an image of ``work_shape`` (rows, cols)."""
        h, w = work_shape
        half = np.radians(self.fov_deg) / 2
        if self.fov_axis == "x":
            return float(2 * np.arctan(np.tan(half) * h / w))
        return float(2 * half)


@dataclasses.dataclass
class SceneObject:
    """One object: a triangle mesh with its material.

    Parameters
    ----------
    name : str
        Unique within the scene; becomes the Mitsuba shape id.
    vertices : (V, 3) float32 ndarray
    faces : (F, 3) int64 ndarray
    bsdf : dict or None
        Mitsuba BSDF dict (None for objects loaded from XML, whose scene
        keeps its own materials).
    emitter : dict or None
        Mitsuba ``area`` emitter dict when the object is a luminaire.
    smooth : bool
        Shade with interpolated vertex normals (curved surfaces).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    bsdf: dict | None = None
    emitter: dict | None = None
    smooth: bool = False


@dataclasses.dataclass
class SceneDesc:
    """A scene defined once: objects, non-shape emitters, camera, work-image shape.

    Object ``k`` (0-based, in ``objects`` order) has object id ``k + 1``;
    id 0 is the background.
    """

    name: str
    description: str
    objects: list
    camera: Camera
    work_shape: tuple
    emitters: list = dataclasses.field(default_factory=list)
    max_depth: int = 8
    xml_path: Path | None = None
    integrator: str = "path"
    # XML scenes only (oracle.rendering.xml_scene): objects whose ids and lines come from the ray tracer,
    # what differs from a plain scene, and how the scene was loaded (part of the cache key).
    fallback: tuple = ()
    notes: list = dataclasses.field(default_factory=list)
    xml_options: dict | None = None

    @property
    def object_names(self):
        return [o.name for o in self.objects]

    def geometry_digest(self):
        """SHA-256 of every mesh, material and light (part of the cache key)."""
        h = hashlib.sha256()
        for o in self.objects:
            h.update(o.name.encode())
            h.update(np.ascontiguousarray(o.vertices, np.float32).tobytes())
            h.update(np.ascontiguousarray(o.faces, np.int64).tobytes())
            h.update(repr((o.bsdf, o.emitter, o.smooth)).encode())
        h.update(repr(self.emitters).encode())
        h.update(np.asarray(self.camera.to_world, np.float64).tobytes())
        h.update(repr((self.camera.fov_deg, self.camera.fov_axis, self.max_depth, self.integrator)).encode())
        if self.camera.projection is not None:
            h.update(np.asarray(self.camera.projection, np.float64).tobytes())
            h.update(repr((self.fallback, self.camera.orthographic)).encode())
        return h.hexdigest()


# -- materials ----------------------------------------------------------------------------------

def _rgb(v):
    return {"type": "rgb", "value": [float(x) for x in np.broadcast_to(v, 3)]}


def diffuse(rgb):
    return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb(rgb)}}


def plastic(rgb, alpha=0.1):
    return {"type": "twosided", "bsdf": {"type": "roughplastic", "diffuse_reflectance": _rgb(rgb), "alpha": float(alpha)}}


def metal(material="Al", alpha=0.05):
    return {"type": "twosided", "bsdf": {"type": "roughconductor", "material": material, "alpha": float(alpha)}}


def mirror():
    return {"type": "twosided", "bsdf": {"type": "conductor", "material": "Ag"}}


# Uniform radiance that gives a window facing the sun's azimuth the same irradiance as Mitsuba's
# sunsky sky (no sun disc, no ground), measured with sunsky itself for a sun about 32 degrees up:
# turbidity 3 (clear) and 8 (hazy). The sun irradiances below were measured the same way.
SKY_RADIANCE = (0.061, 0.078, 0.095)
HAZY_SKY_RADIANCE = (0.185, 0.173, 0.149)


def sun_light(sun_direction, irradiance):
    """A delta sun: ``directional`` emitter, reached only by next-event estimation.

    ``sun_direction`` points from the scene towards the sun. A delta sun
    never turns into fireflies the way a 0.5-degree sun disc hit by BSDF
    sampling does. ``irradiance`` is what Mitsuba's ``sunsky`` gives for that
    direction (measured: about (1.46, 1.19, 0.87) at 34 degrees elevation,
    turbidity 3).
    """
    d = np.asarray(sun_direction, float)
    d = d / np.linalg.norm(d)
    return {"type": "directional", "direction": [float(x) for x in -d], "irradiance": _rgb(irradiance)}


def sky_portal(x, z0, z1, y0, y1, radiance):
    """A window's sky, as a pass-through luminaire filling the opening in the plane ``x``.

    The quad emits ``radiance`` into the room (+x) and has a ``null`` BSDF, so
    the sun and camera rays pass through it (the ``volpath`` integrator traces
    shadow rays through null surfaces). Direct skylight is then sampled on the
    window itself instead of over the whole sky, most of which the walls hide:
    the same idea as RADIANCE's ``mkillum`` secondary sources for windows.
    """
    quad = _quad((x, y0, z0), (x, y1, z0), (x, y1, z1), (x, y0, z1))
    return quad, {"type": "null"}, area(radiance)


def area(radiance):
    return {"type": "area", "radiance": _rgb(radiance)}


# -- geometry helpers ---------------------------------------------------------------------------

def _obj(name, mesh, bsdf, *, emitter=None, smooth=False):
    return SceneObject(
        name,
        np.ascontiguousarray(mesh.vertices, np.float32),
        np.ascontiguousarray(mesh.faces, np.int64),
        bsdf,
        emitter,
        smooth,
    )


def _box(lo, hi):
    """Axis-aligned box between corners ``lo`` and ``hi``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _concat(meshes):
    return trimesh.util.concatenate(list(meshes))


def _rot_y(mesh, deg, about=(0.0, 0.0, 0.0)):
    m = mesh.copy()
    m.apply_transform(trimesh.transformations.rotation_matrix(np.radians(deg), (0, 1, 0), point=about))
    return m


def _quad(p0, p1, p2, p3):
    """Planar quad p0-p1-p2-p3 (two triangles sharing the p0-p2 diagonal)."""
    return trimesh.Trimesh(np.array([p0, p1, p2, p3], float), [[0, 1, 2], [0, 2, 3]], process=False)


def _panel_with_holes(u_cuts, v_cuts, holes, to_world):
    """Planar grid panel in its (u, v) plane with some cells left out as openings.

    ``u_cuts``/``v_cuts`` are sorted coordinates; cell (i, j) spans
    ``u_cuts[i:i+2] x v_cuts[j:j+2]`` and is omitted when in ``holes``.
    Vertices are shared so the panel is one smooth patch with no inner lines.
    """
    nu, nv = len(u_cuts), len(v_cuts)
    uu, vv = np.meshgrid(u_cuts, v_cuts, indexing="ij")
    pts = to_world(uu.ravel(), vv.ravel())
    faces = []
    for i in range(nu - 1):
        for j in range(nv - 1):
            if (i, j) in holes:
                continue
            a, b, c, d = i * nv + j, (i + 1) * nv + j, (i + 1) * nv + j + 1, i * nv + j + 1
            faces += [[a, b, c], [a, c, d]]
    return trimesh.Trimesh(pts, faces, process=False)


def _cylinder(radius, y0, y1, x, z, sections=24):
    m = trimesh.creation.cylinder(radius=radius, height=y1 - y0, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
    m.apply_translation((x, (y0 + y1) / 2, z))
    return m


def _room(W, H, D):
    """Floor, ceiling, back (z=0) and side walls of a room spanning x in [0, W], z in [0, D]."""
    return {
        "floor": _quad((0, 0, 0), (W, 0, 0), (W, 0, D), (0, 0, D)),
        "ceiling": _quad((0, H, 0), (0, H, D), (W, H, D), (W, H, 0)),
        "back_wall": _quad((0, 0, 0), (0, H, 0), (W, H, 0), (W, 0, 0)),
    }


# -- the scenes ---------------------------------------------------------------------------------

def _cornell(work_shape):
    white, red, green = diffuse(0.73), diffuse((0.63, 0.065, 0.05)), diffuse((0.14, 0.45, 0.09))
    objs = [
        _obj("floor", _quad((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)), white),
        _obj("ceiling", _quad((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)), white),
        _obj("back_wall", _quad((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)), white),
        _obj("left_wall", _quad((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)), red),
        _obj("right_wall", _quad((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)), green),
        _obj("short_box", _rot_y(_box((0.53, 0, 0.55), (0.83, 0.3, 0.85)), -17, (0.68, 0, 0.70)), white),
        _obj("tall_box", _rot_y(_box((0.17, 0, 0.2), (0.47, 0.6, 0.5)), 17, (0.32, 0, 0.35)), white),
        _obj("light", _quad((0.38, 0.998, 0.38), (0.62, 0.998, 0.38), (0.62, 0.998, 0.62), (0.38, 0.998, 0.62)),
             diffuse(0.78), emitter=area((17.0, 12.0, 4.0))),
    ]
    cam = Camera.look_at((0.5, 0.5, 2.4), (0.5, 0.5, 0.0), fov_deg=40.0)
    return SceneDesc("cornell", "the classic Cornell box: one area light, colour bleeding, soft shadows",
                     objs, cam, work_shape, max_depth=8)


def _window_wall(x, W_depth, H, win, mullions_u=(), mullions_v=()):
    """Wall in the plane ``x = const`` spanning z in [0, W_depth], y in [0, H], with one window.

    ``win`` is (z0, z1, y0, y1); the opening is split by mullion coordinates.
    """
    z0, z1, y0, y1 = win
    us = [0.0, z0, z1, W_depth]
    vs = [0.0, y0, y1, H]
    return _panel_with_holes(us, vs, {(1, 1)}, lambda u, v: np.stack([np.full_like(u, x), v, u], 1))


def _office(work_shape):
    W, H, D = 4.0, 2.7, 5.0
    room = _room(W, H, D)
    win = (1.0, 3.6, 0.9, 2.5)  # z0, z1, y0, y1 on the left wall x = 0
    wall_white, ceil_white = diffuse(0.7), diffuse(0.8)
    # Sunlit surfaces are kept rough: a sharp lobe lit by the sun becomes a caustic (fireflies).
    wood, dark = plastic((0.45, 0.28, 0.15), 0.35), plastic((0.05, 0.05, 0.06), 0.25)
    objs = [
        _obj("floor", room["floor"], diffuse((0.35, 0.33, 0.3))),  # carpet
        _obj("ceiling", room["ceiling"], ceil_white),
        _obj("back_wall", room["back_wall"], wall_white),
        _obj("window_wall", _window_wall(0.0, D, H, win), wall_white),
        _obj("right_wall", _quad((W, 0, 0), (W, H, 0), (W, H, D), (W, 0, D)), diffuse((0.75, 0.72, 0.62))),
        _obj("front_wall", _quad((0, 0, D), (W, 0, D), (W, H, D), (0, H, D)), wall_white),
        # Light shelf at transom height: reflects sun onto the ceiling (Guo 98 fig. 2).
        # Painted white (diffuse), as real shelves are: a glossy one would make the ceiling light a caustic.
        _obj("light_shelf", _box((-0.6, 2.05, 0.9), (0.7, 2.09, 3.7)), diffuse(0.85)),
        _obj("mullion", _concat([_box((-0.03, 0.9, 2.28), (0.03, 2.5, 2.32)),
                                 _box((-0.03, 2.05, 1.0), (0.03, 2.09, 3.6))]), plastic(0.9, 0.3)),
        _obj("desk_top", _box((1.1, 0.72, 1.4), (2.7, 0.76, 2.4)), wood),
        _obj("desk_legs", _concat([_box((x, 0, z), (x + 0.05, 0.72, z + 0.05))
                                   for x in (1.15, 2.6) for z in (1.45, 2.3)]), metal("Al", 0.4)),
        _obj("monitor", _box((1.75, 0.95, 2.05), (2.35, 1.32, 2.09)), dark),
        _obj("screen", _quad((1.78, 0.98, 2.049), (2.32, 0.98, 2.049), (2.32, 1.29, 2.049), (1.78, 1.29, 2.049)),
             plastic((0.02, 0.03, 0.05), 0.02), emitter=area((0.25, 0.35, 0.5))),
        _obj("monitor_stand", _concat([_box((2.02, 0.76, 2.1), (2.08, 0.97, 2.14)),
                                       _box((1.9, 0.76, 2.0), (2.2, 0.775, 2.22))]), dark),
        _obj("keyboard", _concat([_box((1.7, 0.76, 1.6), (2.2, 0.775, 1.78))] +
                                 [_box((1.71 + 0.041 * i, 0.775, 1.61 + 0.042 * j),
                                       (1.745 + 0.041 * i, 0.787, 1.645 + 0.042 * j))
                                  for i in range(12) for j in range(4)]), plastic(0.8, 0.3)),
        _obj("cup", _cylinder(0.04, 0.76, 0.87, 2.45, 1.7, sections=32), plastic((0.7, 0.1, 0.1), 0.05),
             smooth=False),
        _obj("chair_seat", _box((1.65, 0.45, 0.75), (2.15, 0.5, 1.2)), plastic((0.1, 0.2, 0.45), 0.4)),
        _obj("chair_back", _rot_y(_box((1.65, 0.55, 0.7), (2.15, 1.0, 0.74)), 0, (1.9, 0, 0.72)),
             plastic((0.1, 0.2, 0.45), 0.4)),
        _obj("chair_frame", _concat([_box((1.88, 0.05, 0.94), (1.92, 0.45, 0.98)),
                                     _box((1.88, 0.5, 0.7), (1.92, 0.55, 0.98))] +
                                    [_rot_y(_box((1.9, 0.02, 0.95), (2.2, 0.05, 0.98)), a, (1.9, 0, 0.965))
                                     for a in range(0, 360, 72)]), metal("Cr", 0.4)),
        _obj("bookshelf", _concat([_box((3.6, 0, 3.0), (3.98, 2.0, 3.04)), _box((3.6, 0, 4.26), (3.98, 2.0, 4.3))] +
                                  [_box((3.6, y, 3.0), (3.98, y + 0.03, 4.3)) for y in (0.0, 0.5, 1.0, 1.5, 1.97)]),
             wood),
    ]
    rng = np.random.default_rng(7)
    books = []
    for y in (0.03, 0.53, 1.03, 1.53):
        z = 3.06
        while z < 4.15:
            t = rng.uniform(0.025, 0.06)
            h = rng.uniform(0.25, 0.42)
            books.append(_box((3.65, y, z), (3.95, y + h, z + t)))
            z += t + 0.004
    objs.append(_obj("books", _concat(books), plastic((0.5, 0.2, 0.15), 0.3)))
    # The desk group stands near the window, in the sun patch.
    desk_group = {"desk_top", "desk_legs", "monitor", "screen", "monitor_stand", "keyboard", "cup",
                  "chair_seat", "chair_back", "chair_frame"}
    for o in objs:
        if o.name in desk_group:
            o.vertices = o.vertices + np.float32([-0.5, 0.0, 0.0])
    # A hazy afternoon (sunsky turbidity 8): the bright sky lights the room directly through the window.
    glass, glass_bsdf, sky = sky_portal(-0.05, win[0], win[1], win[2], win[3], HAZY_SKY_RADIANCE)
    objs.append(_obj("window", glass, glass_bsdf, emitter=sky))
    sun = [sun_light((-0.75, 0.5, 0.3), (1.04, 0.80, 0.55))]
    cam = Camera.look_at((3.5, 1.6, 4.4), (1.0, 1.2, 1.8), fov_deg=60.0)
    return SceneDesc("office", "office lit by hazy sunlight through a window with a light shelf; desk, monitor, "
                     "keyboard, cup, chair, books; indirect light on the ceiling",
                     objs, cam, work_shape, emitters=sun, max_depth=5, integrator="volpath")


def _museum(work_shape):
    W, H, D = 6.0, 3.6, 7.0
    room = _room(W, H, D)
    win = (1.5, 5.5, 1.0, 3.2)  # on the left wall x = 0
    plaster, stone = diffuse(0.75), diffuse((0.55, 0.52, 0.47))
    objs = [
        _obj("floor", room["floor"], plastic((0.42, 0.36, 0.3), 0.15)),
        _obj("ceiling", room["ceiling"], diffuse(0.8)),
        _obj("back_wall", room["back_wall"], diffuse((0.62, 0.2, 0.16))),
        _obj("window_wall", _window_wall(0.0, D, H, win), plaster),
        _obj("right_wall", _quad((W, 0, 0), (W, H, 0), (W, H, D), (W, 0, D)), plaster),
        _obj("front_wall", _quad((0, 0, D), (W, 0, D), (W, H, D), (0, H, D)), plaster),
    ]
    # Mullions split the window into panes; their shadows are fine polygonal detail (Guo 98 fig. 10).
    bars = [_box((-0.05, 1.0, z - 0.025), (0.05, 3.2, z + 0.025)) for z in np.linspace(1.5, 5.5, 7)]
    bars += [_box((-0.05, y - 0.025, 1.5), (0.05, y + 0.025, 5.5)) for y in np.linspace(1.0, 3.2, 5)]
    objs.append(_obj("mullions", _concat(bars), plastic(0.85, 0.3)))
    # A lattice screen standing in the room.
    lat = [_box((1.8 + 0.12 * i - 0.012, 0.0, 3.6), (1.8 + 0.12 * i + 0.012, 2.2, 3.63)) for i in range(11)]
    lat += [_box((1.8 - 0.012, y - 0.012, 3.6), (3.0 + 0.012, y + 0.012, 3.63)) for y in np.linspace(0.2, 2.2, 11)]
    objs.append(_obj("lattice_screen", _concat(lat), plastic((0.35, 0.22, 0.12), 0.3)))
    # Frames and canvases on the back wall.
    for k, (x0, x1, y0, y1, col) in enumerate([(0.8, 2.2, 1.2, 2.4, (0.2, 0.35, 0.6)),
                                               (2.7, 3.5, 1.0, 2.6, (0.7, 0.6, 0.2)),
                                               (4.0, 5.4, 1.4, 2.3, (0.2, 0.5, 0.3))]):
        t, d = 0.07, 0.05
        frame = _concat([_box((x0 - t, y0 - t, 0), (x1 + t, y0, d)), _box((x0 - t, y1, 0), (x1 + t, y1 + t, d)),
                         _box((x0 - t, y0, 0), (x0, y1, d)), _box((x1, y0, 0), (x1 + t, y1, d))])
        objs.append(_obj(f"frame_{k}", frame, metal("Au", 0.25)))
        objs.append(_obj(f"canvas_{k}", _quad((x0, y0, 0.01), (x1, y0, 0.01), (x1, y1, 0.01), (x0, y1, 0.01)),
                         diffuse(col)))
    # Pedestals with sculptures.
    ped_specs = [(1.2, 5.0, "sphere"), (3.0, 5.4, "torus"), (4.7, 4.6, "box"), (4.2, 2.2, "cone")]
    for k, (x, z, kind) in enumerate(ped_specs):
        objs.append(_obj(f"pedestal_{k}", _rot_y(_box((x - 0.25, 0, z - 0.25), (x + 0.25, 1.0, z + 0.25)), 20 * k,
                                                 (x, 0, z)), stone))
        if kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=4, radius=0.22)
            m.apply_translation((x, 1.22, z))
            objs.append(_obj(f"sculpture_{k}", m, metal("Cu", 0.1), smooth=True))
        elif kind == "torus":
            m = trimesh.creation.torus(0.2, 0.07, 48, 24)
            m.apply_translation((x, 1.27, z))
            objs.append(_obj(f"sculpture_{k}", m, plastic((0.1, 0.1, 0.12), 0.05), smooth=True))
        elif kind == "box":
            m = _rot_y(_box((x - 0.15, 1.0, z - 0.15), (x + 0.15, 1.3, z + 0.15)), 45, (x, 0, z))
            objs.append(_obj(f"sculpture_{k}", m, plastic((0.05, 0.3, 0.35), 0.1)))
        else:
            m = trimesh.creation.cone(radius=0.18, height=0.5, sections=32)
            m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
            m.apply_translation((x, 1.0, z))
            objs.append(_obj(f"sculpture_{k}", m, plastic((0.8, 0.75, 0.7), 0.2)))
    glass, glass_bsdf, sky = sky_portal(-0.08, win[0], win[1], win[2], win[3], 1.8 * np.asarray(SKY_RADIANCE))
    objs.append(_obj("window", glass, glass_bsdf, emitter=sky))
    sky = [sun_light((-0.6, 0.5, -0.35), (0.69, 0.55, 0.39))]
    cam = Camera.look_at((5.4, 1.7, 6.6), (2.4, 1.2, 2.0), fov_deg=60.0)
    return SceneDesc("museum", "museum gallery lit by skylight through a mullioned window; lattice screen, "
                     "frames and pedestals cast fine shadows", objs, cam, work_shape, emitters=sky, max_depth=5,
                     integrator="volpath")


def _tori(work_shape):
    objs = [_obj("floor", _quad((-3, 0, -3), (3, 0, -3), (3, 0, 3), (-3, 0, 3)), diffuse(0.5))]
    rng = np.random.default_rng(3)
    mats = [metal("Au", 0.08), metal("Cu", 0.12), metal("Al", 0.05), plastic((0.6, 0.05, 0.05), 0.05),
            plastic((0.05, 0.2, 0.6), 0.05), mirror()]
    # Tightly packed, interlocking tori (the paper's Rayshade experiment, sec. 6).
    k = 0
    for i in range(4):
        for j in range(3):
            x, z = -1.05 + 0.7 * i, -0.7 + 0.7 * j
            m = trimesh.creation.torus(0.3, 0.09, 64, 24)
            if (i + j) % 2:
                m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
                y = 0.39
            else:
                y = 0.09 + 0.3 * 0.0
            m.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), (0, 1, 0)))
            m.apply_translation((x, y, z))
            objs.append(_obj(f"torus_{k}", m, mats[k % len(mats)], smooth=True))
            k += 1
    light = _quad((-0.8, 2.5, -0.6), (-0.8, 2.5, 0.6), (0.8, 2.5, 0.6), (0.8, 2.5, -0.6))
    objs.append(_obj("light", light, diffuse(0.5), emitter=area(6.0)))
    env = {"type": "constant", "radiance": _rgb((0.12, 0.14, 0.18))}
    cam = Camera.look_at((0.3, 1.9, 2.6), (0.0, 0.25, 0.0), fov_deg=40.0)
    return SceneDesc("tori", "tightly packed interlocking glossy and mirror tori under an area light",
                     objs, cam, work_shape, emitters=[env], max_depth=8)


def _bath(work_shape):
    W, H, D = 2.4, 2.4, 2.8
    room = _room(W, H, D)
    tile, white = plastic((0.75, 0.8, 0.82), 0.25), plastic(0.9, 0.2)
    chrome = metal("Cr", 0.25)  # brushed: a polished one turns every lamp into caustics
    objs = [
        _obj("floor", room["floor"], plastic((0.3, 0.3, 0.33), 0.1)),
        _obj("ceiling", room["ceiling"], diffuse(0.8)),
        _obj("back_wall", room["back_wall"], tile),
        _obj("left_wall", _quad((0, 0, 0), (0, 0, D), (0, H, D), (0, H, 0)), tile),
        _obj("right_wall", _quad((W, 0, 0), (W, H, 0), (W, H, D), (W, 0, D)), diffuse((0.8, 0.75, 0.65))),
        _obj("front_wall", _quad((0, 0, D), (W, 0, D), (W, H, D), (0, H, D)), diffuse(0.7)),
        # Bathtub along the left wall: rim boxes around a recessed basin.
        _obj("bathtub", _concat([_box((0.0, 0.0, 0.0), (0.75, 0.12, 1.7)),
                                 _box((0.0, 0.12, 0.0), (0.08, 0.55, 1.7)), _box((0.67, 0.12, 0.0), (0.75, 0.55, 1.7)),
                                 _box((0.08, 0.12, 0.0), (0.67, 0.55, 0.08)), _box((0.08, 0.12, 1.62), (0.67, 0.55, 1.7))]),
             white),
        _obj("tub_faucet", _cylinder(0.02, 0.55, 0.72, 0.37, 0.04, sections=16), chrome),
        _obj("vanity", _box((1.4, 0.0, 0.0), (2.2, 0.8, 0.5)), plastic((0.4, 0.3, 0.22), 0.2)),
        _obj("sink", _box((1.5, 0.8, 0.05), (2.1, 0.86, 0.45)), white),
        _obj("sink_faucet", _cylinder(0.015, 0.86, 1.0, 1.8, 0.08, sections=16), chrome),
        _obj("mirror", _quad((1.45, 1.1, 0.005), (2.15, 1.1, 0.005), (2.15, 1.9, 0.005), (1.45, 1.9, 0.005)), mirror()),
        _obj("mirror_frame", _concat([_box((1.42, 1.07, 0), (2.18, 1.1, 0.02)), _box((1.42, 1.9, 0), (2.18, 1.93, 0.02)),
                                      _box((1.42, 1.1, 0), (1.45, 1.9, 0.02)), _box((2.15, 1.1, 0), (2.18, 1.9, 0.02))]),
             chrome),
        # Luminaires: a wide strip above the mirror and a ceiling panel give soft penumbrae.
        _obj("lamp_housing", _concat([_box((1.48, 1.98, 0.1), (2.12, 2.04, 0.3)), _box((1.78, 2.0, 0.0), (1.82, 2.03, 0.1))]),
             chrome),
        # Emits downward only (area lights are one-sided), held out from the wall and the mirror below it.
        _obj("lamp_mirror", _quad((1.5, 1.979, 0.12), (2.1, 1.979, 0.12), (2.1, 1.979, 0.28), (1.5, 1.979, 0.28)),
             diffuse(0.8), emitter=area(6.0)),
        _obj("lamp_ceiling", _quad((0.8, 2.39, 1.2), (1.6, 2.39, 1.2), (1.6, 2.39, 2.0), (0.8, 2.39, 2.0)),
             diffuse(0.8), emitter=area((3.6, 3.3, 2.7))),
        _obj("towel_rail", _concat([_box((2.33, 1.2, 1.2), (2.37, 1.23, 1.9)),
                                    _box((2.37, 1.19, 1.22), (2.4, 1.24, 1.26)),
                                    _box((2.37, 1.19, 1.84), (2.4, 1.24, 1.88))]), chrome),
        _obj("towel", _box((2.3, 0.75, 1.3), (2.34, 1.23, 1.8)), diffuse((0.2, 0.45, 0.5))),
        _obj("toilet", _concat([_box((1.55, 0.0, 1.7), (2.0, 0.42, 2.25)), _box((1.5, 0.42, 2.1), (2.05, 0.85, 2.4))]),
             white),
    ]
    cam = Camera.look_at((1.2, 1.45, 2.75), (1.2, 0.9, 0.0), fov_deg=66.0)
    return SceneDesc("bath", "small bathroom lit by two luminaires with soft penumbrae; tub, vanity, mirror",
                     objs, cam, work_shape, emitters=[], max_depth=8)


_BUILDERS = {"cornell": _cornell, "office": _office, "museum": _museum, "tori": _tori, "bath": _bath}


def scene_info():
    """List of ``(name, one-line description)`` of the built-in scenes."""
    return [(n, _BUILDERS[n](QUALITY["ci"]["work_shape"]).description) for n in SCENES]


def _check_work_shape(work_shape):
    try:
        h, w = (int(x) for x in work_shape)
    except (TypeError, ValueError):
        raise SceneError(f"work_shape must be (rows, cols), got {work_shape!r}") from None
    if h < 3 or w < 3 or h % 3 or w % 3:
        raise SceneError(f"work_shape must be positive multiples of 3 (output = work / 3), got {(h, w)}")
    return (h, w)


def build_scene(name, *, work_shape=None):
    """Build the built-in scene ``name``.

    Parameters
    ----------
    name : str
        One of :data:`SCENES`.
    work_shape : (2,) tuple of int, optional
        Work-image (rows, cols), multiples of 3; default: the ``default`` preset.

    Returns
    -------
    SceneDesc
    """
    if name not in _BUILDERS:
        raise SceneError(f"unknown scene {name!r}; valid scenes: {', '.join(SCENES)}")
    shape = _check_work_shape(QUALITY["default"]["work_shape"] if work_shape is None else work_shape)
    return _BUILDERS[name](shape)
