"""Reference rendering with Mitsuba 3: radiance in two halves, centre-ray ids, depth and normals.

The radiance is path traced at work resolution (box pixel filter,
scrambled low-discrepancy samples) as two independent halves (different
seeds, spp/2 each) whose mean is the reference; their difference measures
the reference's own Monte Carlo noise. Ids, depth and shading normal come
from one ray cast through each pixel centre, so ids are never blended across
object edges. The visible-line buffer is rasterized by :mod:`oracle.rendering.lines`
from the same scene description.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..core import Reference
from ..errors import SceneError
from ..io.cache import cached_reference
from ..stats import derive_seed
from .agreement import agreement, scene_lines
from .lines import LINES_VERSION, lines_from_buffers, rasterize
from .scenes import (
    SCENE_VERSION,
    SCENES,
    SceneDesc,
    build_scene,
    resolve_quality,
)
from .variant import renderer_version, variant
from .xml_scene import load_xml, xml_sensor

__all__ = ["spp_passes", "scene_integrator", "assemble_reference",
           "to_mitsuba", "make_sensor", "render_reference", "get_reference",
           "resolve_scene", "primary_hits", "reference_key", "line_buffer"]


def resolve_scene(scene, *, work_shape=None, quality="default", defines=None, sensor=None):
    """A :class:`SceneDesc` from a built-in name, a path to a Mitsuba XML file, or a SceneDesc.

    Without ``work_shape`` a built-in scene takes the ``quality`` preset's
    shape, and an XML scene about the preset's pixel count with its film's
    aspect kept. ``work_shape='film'`` takes an XML film's own size.
    ``defines`` and ``sensor`` apply to XML scenes only.
    """
    if isinstance(scene, SceneDesc):
        return scene
    s = str(scene)
    if s.lower().endswith(".xml"):
        preset = resolve_quality(quality)
        pixels = None if work_shape is not None else int(np.prod(preset["work_shape"]))
        return load_xml(s, work_shape=work_shape, pixels=pixels, sensor=sensor, defines=defines)
    if defines or sensor is not None:
        raise SceneError(f"defines and sensor apply to Mitsuba .xml scenes only, not to {s!r}")
    if work_shape == "film":
        raise SceneError(f"work_shape 'film' applies to Mitsuba .xml scenes only, not to {s!r}")
    if s in SCENES:
        return build_scene(s, work_shape=resolve_quality(quality)["work_shape"] if work_shape is None else work_shape)
    raise SceneError(f"unknown scene {s!r}: expected one of {', '.join(SCENES)} or a Mitsuba .xml file")


# Renders are split into passes of at most this many spp so the progress bar moves.
_PASS_SPP = 64


def _mesh(mi, obj):
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(obj.bsdf)
    if obj.emitter is not None:
        props["emitter"] = mi.load_dict(obj.emitter)
    m = mi.Mesh(obj.name, len(obj.vertices), len(obj.faces), props=props, has_vertex_normals=obj.smooth)
    p = mi.traverse(m)
    p["vertex_positions"] = np.ascontiguousarray(obj.vertices, np.float32).ravel()
    p["faces"] = np.ascontiguousarray(obj.faces, np.uint32).ravel()
    if obj.smooth:
        import trimesh  # deferred: trimesh (0.6 s), only tessellation needs it

        tm = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
        p["vertex_normals"] = np.ascontiguousarray(tm.vertex_normals, np.float32).ravel()
    p.update()
    return m


def to_mitsuba(desc):
    """Load ``desc`` as a Mitsuba scene with one shape per object.

    Returns
    -------
    scene : mitsuba.Scene
        Loaded with ``optimize=False`` so no meshes are merged.
    shape_to_id : (n_shapes + 1,) uint32 ndarray
        Maps Mitsuba's ``shape_index`` AOV (position in ``scene.shapes()``
        plus one, 0 = miss) to the object id (``desc.objects`` index plus one).
    """
    variant()
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    if desc.xml_path is not None:
        scene = getattr(desc, "mitsuba_scene", None)
        if scene is None:
            opts = desc.xml_options or {}
            scene = load_xml(desc.xml_path, work_shape=desc.work_shape, sensor=opts.get("sensor"),
                             defines=opts.get("defines")).mitsuba_scene
        n = len(scene.shapes())
        if n != len(desc.objects):
            raise SceneError(f"{desc.xml_path}: {n} shapes now, {len(desc.objects)} when described")
        return scene, np.arange(n + 1, dtype=np.uint32)
    d = {"type": "scene"}
    for obj in desc.objects:
        d[obj.name] = _mesh(mi, obj)
    for k, em in enumerate(desc.emitters):
        em = dict(em)
        if isinstance(em.get("to_world"), (list, tuple, np.ndarray)):
            em["to_world"] = mi.ScalarTransform4f(np.asarray(em["to_world"], np.float64))
        d[f"env_{k}"] = em
    scene = mi.load_dict(d, optimize=False)
    ids = {name: k + 1 for k, name in enumerate(desc.object_names)}
    table = np.zeros(len(scene.shapes()) + 1, np.uint32)
    for p, shape in enumerate(scene.shapes()):
        table[p + 1] = ids[shape.id()]
    return scene, table


def make_sensor(desc, work_shape, *, sampler="ldsampler", crop=None):
    """Perspective sensor of ``desc.camera`` with a box-filtered film.

    ``sampler`` is the Mitsuba sampler plugin: ``ldsampler`` (scrambled
    low-discrepancy points, the default) or ``independent``. ``crop``, a
    ``(row, col, rows, cols)`` window of the film, renders only those pixels.
    """
    variant()
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    if getattr(desc, "sensor_dict", None) is not None:
        return xml_sensor(desc, work_shape, sampler=sampler, crop=crop)
    h, w = work_shape
    cam = desc.camera
    film = {"type": "hdrfilm", "width": int(w), "height": int(h), "pixel_format": "rgb",
            "rfilter": {"type": "box"}}
    if crop is not None:
        r0, c0, ch, cw = (int(v) for v in crop)
        film.update(crop_offset_x=c0, crop_offset_y=r0, crop_width=cw, crop_height=ch)
    return mi.load_dict({
        "type": "perspective",
        "fov": float(np.degrees(cam.fov_y_rad(work_shape))),
        "fov_axis": "y",
        "near_clip": float(cam.near),
        "far_clip": float(cam.far),
        "to_world": mi.ScalarTransform4f(np.asarray(cam.to_world, np.float64)),
        # Randomized (scrambled) low-discrepancy points: about half the noise of independent
        # samples at equal spp here, and each seed is still an independent, unbiased replicate.
        "sampler": {"type": sampler},
        # Box filter: each work pixel integrates its own area only, so pixels are independent samples.
        "film": film,
    })


def scene_integrator(desc, mscene):
    """The integrator the reference is rendered with: the XML's own (Mitsuba's default ``path`` when it names
    none), else the description's with its ``max_depth``."""
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    if desc.xml_path is not None:
        return mscene.integrator() or mi.load_dict({"type": "path"})
    return mi.load_dict({"type": desc.integrator, "max_depth": int(desc.max_depth), "rr_depth": 5})


def spp_passes(n, *, max_pass=_PASS_SPP):
    """Split ``n`` spp into passes of powers of four of at most ``max_pass``, plus a remainder below 4.

    Mitsuba's ``ldsampler`` rounds any other count up to a square power of
    two of at least 4, so any other split would trace more samples than asked;
    the remainder (``n % 4``) is rendered with independent samples instead.
    """
    top = 4
    while top * 4 <= max_pass:
        top *= 4
    out = [top] * (n // top)
    rest = n % top
    bit = top
    while bit > 4:
        bit //= 4
        while rest >= bit:
            out.append(bit)
            rest -= bit
    if rest:
        out.append(rest)
    return out


def primary_hits(scene, sensor, table, work_shape):
    """Object id, distance and shading normal of the primary hit of each pixel-centre ray.

    Rays are cast explicitly through pixel centres (row ``r``, column ``c`` at
    film position ``((c + 0.5) / W, (r + 0.5) / H)``): one sample, no filter,
    so ids are never blended. We do not use the ``shape_index`` AOV: it holds
    Dr.Jit registry indices, which equal ``scene.shapes()`` positions only by
    coincidence (they differ as soon as a scene registers other objects first).

    Returns
    -------
    ids : (H, W) uint32 ndarray
        Object id, 0 = background (miss).
    depth : (H, W) float32 ndarray
        Distance from the camera centre to the hit, 0 = background.
    normal : (H, W, 3) float32 ndarray
        World-space shading normal, 0 = background.
    """
    import drjit as dr  # deferred: drjit, only rendering needs it
    import mitsuba as mi

    h, w = work_shape
    shapes = list(scene.shapes())
    if variant().startswith("scalar"):
        return _primary_hits_scalar(mi, scene, sensor, table, shapes, work_shape)
    rr, cc = np.mgrid[0:h, 0:w]
    uv = mi.Point2f(((cc.ravel() + 0.5) / w).astype(np.float32), ((rr.ravel() + 0.5) / h).astype(np.float32))
    rays, _ = sensor.sample_ray(0.0, 0.0, uv, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(rays)
    # A hit through an instance names the instance (the object), not the shape inside its group.
    inst = dr.reinterpret_array(mi.UInt32, si.instance)
    reg = dr.select(inst != 0, inst, dr.reinterpret_array(mi.UInt32, si.shape))
    valid = si.is_valid()
    n = si.sh_frame.n
    dr.eval(reg, valid, si.p, n)
    reg_ids = [int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))[0]) for s in shapes]
    lut = np.zeros(max(reg_ids) + 1, np.uint32)
    lut[reg_ids] = table[1:len(shapes) + 1]
    valid = np.array(valid, bool)
    ids = np.where(valid, lut[np.minimum(np.array(reg, np.int64), len(lut) - 1)], 0).astype(np.uint32)
    # si.t starts at the near-clip plane, so measure from the camera centre instead.
    eye = np.asarray(sensor.world_transform().translation(), np.float64).ravel()[:3]
    dist = np.linalg.norm(np.array(si.p, np.float64).reshape(3, -1).T - eye, axis=1)
    depth = np.where(valid, dist, 0).astype(np.float32)
    normal = np.where(valid[:, None], np.array(n, np.float32).reshape(3, -1).T, 0).astype(np.float32)
    return ids.reshape(h, w), depth.reshape(h, w), normal.reshape(h, w, 3)


def _primary_hits_scalar(mi, scene, sensor, table, shapes, work_shape):
    h, w = work_shape
    names = [s.id() for s in shapes]
    if len(set(names)) != len(names) or "" in names:
        raise ValueError("the scalar_rgb fallback needs unique, non-empty shape ids to identify objects")
    by_name = {nm: int(table[k + 1]) for k, nm in enumerate(names)}
    eye = np.asarray(sensor.world_transform().translation(), np.float64).ravel()[:3]
    ids = np.zeros((h, w), np.uint32)
    depth = np.zeros((h, w), np.float32)
    normal = np.zeros((h, w, 3), np.float32)
    for r in range(h):
        for c in range(w):
            ray, _ = sensor.sample_ray(0.0, 0.0, mi.Point2f((c + 0.5) / w, (r + 0.5) / h), mi.Point2f(0.5, 0.5))
            si = scene.ray_intersect(ray)
            if si.is_valid():
                hit = si.instance if si.instance is not None else si.shape
                ids[r, c] = by_name[hit.id()]
                depth[r, c] = np.linalg.norm(np.array(si.p, np.float64) - eye)
                normal[r, c] = si.sh_frame.n
    return ids, depth, normal


def render_reference(scene, *, quality="default", spp=None, seed=0, work_shape=None, progress=True, defines=None,
                     sensor=None, timings=None):
    """Render a reference: radiance (two halves), ids, lines, depth and normals.

    Parameters
    ----------
    scene : str, Path or SceneDesc
        Built-in scene name, path to a Mitsuba 3 ``.xml`` file, or a description.
    quality : {'ci', 'default', 'paper'}
        Preset giving the work shape and spp.
    spp : int, optional
        Total samples per pixel (even, >= 2); overrides the preset.
    seed : int
        Rendering is deterministic for a given seed.
    work_shape : (2,) tuple of int or 'film', optional
        Overrides the preset's work shape (multiples of 3); ``'film'`` takes
        an XML scene's film size. An XML scene otherwise gets about the
        preset's pixel count with its film's aspect.
    progress : bool
        Show a progress bar on stderr.
    defines : dict, optional
        Values of an XML scene's ``<default>`` parameters.
    sensor : int, optional
        Which sensor of an XML scene (default 0).
    timings : dict, optional
        Filled with ``render_s`` (path tracing and ray casting),
        ``tessellate_s`` and ``raster_s`` (pyrender ids and lines).

    Returns
    -------
    Reference
        ``radiance`` (H, W, 3) float32 is the mean of ``halves`` (2, H, W, 3).
        XML scenes add ``id_agreement``, ``lines_on_discontinuity`` and
        ``notes`` to ``meta``.
    """
    preset = resolve_quality(quality)
    total = int(preset["spp"] if spp is None else spp)
    if total < 2 or total % 2:
        raise SceneError(f"spp must be an even integer >= 2 (two independent halves), got {spp!r}")
    seed = int(seed)
    if seed < 0:
        raise SceneError(f"seed must be >= 0, got {seed}")
    desc = resolve_scene(scene, work_shape=work_shape, quality=quality, defines=defines, sensor=sensor)
    shape = tuple(desc.work_shape)
    variant()
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    mscene, table = to_mitsuba(desc)
    integ = scene_integrator(desc, mscene)
    sensor = make_sensor(desc, shape)
    sensor_rest = make_sensor(desc, shape, sampler="independent")
    half_spp = total // 2
    chunks = spp_passes(half_spp)
    halves = np.zeros((2,) + shape + (3,), np.float32)
    t_render = time.perf_counter()
    with tqdm(total=total + 1, unit="spp", desc=f"render {desc.name} {shape[1]}x{shape[0]}",
              file=sys.stderr, disable=not progress, leave=True) as bar:
        for half in range(2):
            acc = np.zeros(shape + (3,), np.float64)
            for k, n in enumerate(chunks):
                sens = sensor if n % 4 == 0 else sensor_rest
                img = mi.render(mscene, sensor=sens, integrator=integ, seed=derive_seed(seed, half, k), spp=n)
                acc += np.array(img, dtype=np.float64)[..., :3] * n
                bar.update(n)
            halves[half] = (acc / half_spp).astype(np.float32)
        ids, depth, normal = primary_hits(mscene, sensor, table, shape)
        bar.update(1)
    t_render = time.perf_counter() - t_render
    t_raster = time.perf_counter()
    lines, raster = scene_lines(desc, shape, ids, depth)
    t_raster = time.perf_counter() - t_raster
    if timings is not None:
        timings.update(render_s=t_render, raster_s=t_raster, tessellate_s=float(getattr(desc, "tessellate_s", 0.0)))
    return assemble_reference(desc, halves, ids=ids, depth=depth, normal=normal, lines=lines, raster=raster,
                              spp=total, seed=seed, scale=int(preset["scale"]),
                              quality=quality if work_shape is None and spp is None else f"{quality} (custom)")


def assemble_reference(desc, halves, *, ids, depth, normal, lines, raster, spp, seed, scale, quality, extra=None):
    """The :class:`Reference` of a finished render: the mean of the halves, the layers and the metadata.

    Shared by the local render and the tiled one, so both give the same layout, metadata and, for an XML
    scene, agreement figures. ``raster`` is pyrender's id buffer (for the figures); ``extra`` more metadata.
    """
    bad = int(np.count_nonzero(~np.isfinite(halves)))
    if bad:
        raise SceneError(f"Mitsuba produced {bad} non-finite radiance values for scene {desc.name!r}")
    shape = tuple(desc.work_shape)
    radiance = (0.5 * (halves[0].astype(np.float64) + halves[1])).astype(np.float32)
    meta = {
        "scene": desc.name,
        "spp": spp,
        "seed": seed,
        "renderer": renderer_version(),
        "scale": scale,
        "quality": quality,
        "work_shape": f"{shape[0]}x{shape[1]}",
        "scene_version": SCENE_VERSION,
        "objects": json.dumps(desc.object_names),
        **(extra or {}),
    }
    if desc.xml_path is not None:
        fig = agreement(raster, ids, lines, depth, normal, fallback=desc.fallback)
        meta["id_agreement"] = f"{fig['id_agreement']:.6f}"
        if fig["lines_on_discontinuity"] is not None:
            meta["lines_on_discontinuity"] = f"{fig['lines_on_discontinuity']:.6f}"
            meta["lines_on_discontinuity_or_crease"] = f"{fig['lines_on_discontinuity_or_crease']:.6f}"
        meta["integrator"] = str(desc.integrator)
        if desc.notes:
            meta["notes"] = json.dumps(list(desc.notes))
        if desc.xml_options and desc.xml_options.get("defines"):
            meta["defines"] = json.dumps(desc.xml_options["defines"], sort_keys=True)
    return Reference(radiance, ids=ids, lines=lines, depth=depth, normal=normal, halves=halves, meta=meta)


def reference_key(scene, *, quality="default", spp=None, seed=0, work_shape=None, defines=None, sensor=None):
    """The cache key of a reference: everything that affects its pixels."""
    preset = resolve_quality(quality)
    desc = resolve_scene(scene, work_shape=work_shape, quality=quality, defines=defines, sensor=sensor)
    key = {
        "scene": desc.name,
        "work_shape": list(desc.work_shape),
        "spp": int(preset["spp"] if spp is None else spp),
        "seed": int(seed),
        "quality": quality,
        "renderer": renderer_version(),
        "scene_version": SCENE_VERSION,
        "geometry": desc.geometry_digest(),
        "lines_version": LINES_VERSION,
    }
    if desc.xml_path is not None:
        key["xml_sha256"] = hashlib.sha256(Path(desc.xml_path).read_bytes()).hexdigest()
        opts = desc.xml_options or {}
        # Included files (by content, so a moved folder keeps its cache), the defines and the sensor.
        key["xml_files"] = list(opts.get("files", {}).values())
        key["defines"] = opts.get("defines", {})
        key["sensor"] = int(opts.get("sensor", 0))
    return key


def get_reference(scene, *, quality="default", spp=None, seed=0, work_shape=None, cache_dir=None, progress=True,
                  defines=None, sensor=None):
    """The reference for these settings from the cache, rendering it only if absent.

    Returns
    -------
    reference : Reference
    path : Path
        The cached EXR file.
    """
    # Resolved once: loading an XML scene parses it, tessellates its shapes and hashes its files.
    desc = resolve_scene(scene, work_shape=work_shape, quality=quality, defines=defines, sensor=sensor)
    key = reference_key(desc, quality=quality, spp=spp, seed=seed, work_shape=work_shape)

    def produce():
        return render_reference(desc, quality=quality, spp=spp, seed=seed, work_shape=work_shape,
                                progress=progress, defines=defines, sensor=sensor)

    return cached_reference(key, produce, cache_dir=cache_dir)


def line_buffer(desc, work_shape=None, *, crease_deg=30.0):
    """Visible feature lines of ``desc``: object boundaries, silhouettes, creases, polygon boundaries.

    Parameters
    ----------
    desc : SceneDesc
    work_shape : (2,) tuple of int, optional
        Default ``desc.work_shape``.
    crease_deg : float
        Edges whose faces' normals differ by more than this are creases.

    Returns
    -------
    lines : (H, W) bool ndarray
    """
    if not 0.0 <= float(crease_deg) <= 180.0:
        raise ValueError(f"crease_deg must be in [0, 180] degrees, got {crease_deg!r}")
    if getattr(desc, "fallback", ()):
        # Some objects are ray-traced for lines: cast the pixel-centre rays the reference uses.
        shape = tuple(desc.work_shape if work_shape is None else work_shape)
        scene, table = to_mitsuba(desc)
        ids, depth, _ = primary_hits(scene, make_sensor(desc, shape), table, shape)
        return scene_lines(desc, shape, ids, depth, crease_deg=crease_deg)[0]
    patches, _, depth = rasterize(desc, work_shape, crease_deg=crease_deg)
    return lines_from_buffers(patches, depth)
