"""A user's Mitsuba 3 XML scene as a :class:`~oracle.rendering.scenes.SceneDesc`, with the scene's own framing.

The file goes through Mitsuba's own parser (``mitsuba.parser``): ``<path>``,
``<include>`` and ``<default>`` (overridden like Mitsuba's ``-D`` by
``defines``) behave exactly as in Mitsuba, and error messages keep Mitsuba's
file and line. The parsed tree is then instantiated once, with
``optimize=False`` semantics (no merging), and every top-level shape becomes
one object, in ``scene.shapes()`` order:

* meshes (``obj``, ``ply``, ``serialized``, ``cube``, ...) give their world-space
  vertices;
* ``sphere``, ``rectangle``, ``disk`` and ``cylinder`` are tessellated from
  Mitsuba's own ``to_world`` (:mod:`oracle.rendering.tessellate`), adapted to
  their projected size at the work resolution;
* an ``instance`` is its ``shapegroup``'s shapes under the instance's
  ``to_world``;
* anything else (``sdfgrid``, curves, unknown plugins) cannot be rasterized
  faithfully: it is kept as a *ray-traced* object, whose ids come from the
  ray tracer and whose lines from ray-traced id and depth discontinuities.

Framing: the work image keeps the film's aspect (its crop window when it has
one). The camera used by pyrender is fitted to rays of the very sensor the
path tracer uses, so perspective, thin-lens (through the lens centre),
orthographic sensors, principal-point offsets and crop windows line up
pixel for pixel.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path

import numpy as np

from ..errors import SceneError
from . import tessellate as tess
from .scenes import Camera, SceneDesc, SceneObject
from .variant import variant

__all__ = ["load_xml", "work_shape_for", "parse_size", "parse_defines", "xml_sensor", "FALLBACK_NOTE"]

FALLBACK_NOTE = "ids from the ray tracer and lines from ray-traced id/depth discontinuities"

# Mitsuba shape types (mi.ShapeType) that are tessellated here.
_ANALYTIC_TYPES = {"Rectangle": "rectangle", "Disk": "disk", "Cylinder": "cylinder", "Sphere": "sphere"}
_WRAPPING = ("moment", "aov")


def parse_defines(items):
    """``["key=value", ...]`` (Mitsuba's ``-D``) as an ordered dict of strings.

    Raises
    ------
    SceneError
        An item without ``=`` or with an empty key.
    """
    out = {}
    for item in items or ():
        if isinstance(item, (tuple, list)) and len(item) == 2:
            key, value = item
        else:
            key, sep, value = str(item).partition("=")
            if not sep:
                raise SceneError(f"--define expects key=value, got {item!r}")
        key = str(key).strip()
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise SceneError(f"--define: {key!r} is not a parameter name (letters, digits, underscores)")
        out[key] = str(value)
    return dict(sorted(out.items()))


def parse_size(text):
    """``"ROWSxCOLS"`` as a (rows, cols) tuple of multiples of 3, or ``"film"`` for the film's own size."""
    if text is None:
        return None
    if isinstance(text, (tuple, list)):
        rows, cols = (int(v) for v in text)
    else:
        s = str(text).strip().lower()
        if s == "film":
            return "film"
        m = re.fullmatch(r"(\d+)\s*x\s*(\d+)", s)
        if not m:
            raise SceneError(f"--size expects ROWSxCOLS (e.g. 96x144) or 'film', got {text!r}")
        rows, cols = int(m.group(1)), int(m.group(2))
    if rows < 3 or cols < 3 or rows % 3 or cols % 3:
        raise SceneError(f"--size: rows and cols must be positive multiples of 3 (output = work / 3), "
                         f"got {rows}x{cols}")
    return (rows, cols)


def work_shape_for(rows, cols, *, pixels=None, size=None):
    """The work shape for a film (or crop window) of ``rows`` x ``cols``.

    Parameters
    ----------
    rows, cols : int
        The film's rendered size (its crop window when it has one).
    pixels : int, optional
        About this many work pixels, the film's aspect kept, sides multiples
        of 3 (a quality preset's count).
    size : (2,) tuple or 'film', optional
        An explicit (rows, cols), or the film's own size rounded to multiples
        of 3. Takes precedence over ``pixels``.

    Returns
    -------
    (rows, cols) : tuple of int
    """
    def mult3(x):
        return max(3, 3 * int(round(x / 3.0)))

    if size == "film":
        return (mult3(rows), mult3(cols))
    if size is not None:
        return parse_size(size)
    if pixels is None:
        raise ValueError("work_shape_for needs pixels or size")
    aspect = cols / rows
    r = mult3(np.sqrt(pixels / aspect))
    return (r, mult3(r * aspect))


# -- parsing ------------------------------------------------------------------------------------------------------


def _clean(msg):
    """Mitsuba's message on one line, without its C++ source location prefix."""
    text = re.sub(r"^\s*\[[\w.]+:\d+\]\s*", "", str(msg)).strip()
    return re.sub(r"\s*\n\s*", " ", text)


def _search_paths(mi, path):
    """The folders Mitsuba looked in: the file resolver's, then the scene's own ``<path>`` elements."""
    fr = mi.file_resolver()
    out = [str(fr[i]) for i in range(len(fr))]
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        text = ""
    for value in re.findall(r"<path\s+value\s*=\s*[\"']([^\"']*)[\"']", text):
        p = (Path(path).resolve().parent / value).resolve()
        if str(p) not in out:
            out.append(str(p))
    return out


def _scene_error(path, exc, mi, variant):
    msg = _clean(exc)
    low = msg.lower()
    unused = re.findall(r"\$(\w+)=", msg)
    if "unused parameters" in low and unused:
        return SceneError(f"{path}: --define names parameter(s) the scene does not declare or use: "
                          f"{', '.join(unused)}")
    if "not found" in low or "no such file" in low:
        return SceneError(f"{path}: a file it names is missing: {msg} (search paths tried: "
                          f"{', '.join(_search_paths(mi, path))})")
    if "variant" in low or "spectral mode" in low or "rgb mode" in low or "polarized" in low:
        return SceneError(f"{path}: cannot run in Mitsuba variant {variant} (the variant this toolkit uses): {msg}")
    return SceneError(f"{path}: Mitsuba cannot load it: {msg}")


class _FileResolver:
    """Prepend the scene's folder to Mitsuba's file resolver, as ``mi.load_file`` does, then restore it."""

    def __init__(self, mi, folder):
        self.mi, self.folder = mi, str(folder)

    def __enter__(self):
        fr = self.mi.file_resolver()
        self.saved = [fr[i] for i in range(len(fr))]
        fr.prepend(self.folder)
        return self

    def __exit__(self, *exc):
        fr = self.mi.file_resolver()
        fr.clear()
        for p in self.saved:
            fr.append(p)
        return False


def _parse(mi, path, defines, variant):
    import mitsuba.parser as P  # deferred: mitsuba, only rendering needs it

    cfg = P.ParserConfig(variant)
    cfg.merge_equivalent = False
    cfg.merge_meshes = False
    try:
        state = P.parse_file(cfg, str(path), **defines)
        P.transform_all(cfg, state)
    except (RuntimeError, TypeError, ValueError) as exc:  # Mitsuba: its message, file, line, column
        raise _scene_error(path, exc, mi, variant) from None
    return P, cfg, state


def _children(state, node):
    """Indices of the nodes ``node`` references, in order."""
    out = []
    for _, value in node.props.items():
        if type(value).__name__ == "ResolvedReference":
            out.append(int(value.index()))
    return out


def _type_name(node):
    """``'Shape'``, ``'Sensor'``, ... of a parsed node."""
    return str(node.type).rsplit(".", 1)[-1]


def _node_dict(state, idx, *, refs=True):
    """A ``mi.load_dict`` dict of a parsed node (references dropped when ``refs`` is False)."""
    node = state.nodes[idx]
    d = {"type": node.props.plugin_name()}
    names = {"Film": "film", "Sampler": "sampler", "ReconstructionFilter": "rfilter"}
    for name, value in node.props.items():
        kind = type(value).__name__
        if kind == "ResolvedReference":
            if refs:
                child = state.nodes[int(value.index())]
                d[names.get(_type_name(child), name)] = _node_dict(state, int(value.index()))
            continue
        if kind == "Reference":
            continue
        d[name] = value
    return d


# -- camera -------------------------------------------------------------------------------------------------------


def _fit_camera(mi, sensor, work_shape, near, far):
    """The pyrender camera of ``sensor``: an OpenGL projection fitted to its pixel-centre rays.

    Returns the camera-to-world matrix, the 4x4 projection, whether it is
    orthographic, the vertical field of view (degrees, informational) and a
    ``pixels_per_unit(centre, radius)`` function for tessellation.
    """
    h, w = work_shape
    rr, cc = np.meshgrid(np.linspace(0, h - 1, 5), np.linspace(0, w - 1, 5), indexing="ij")
    uf = ((cc.ravel() + 0.5) / w)
    vf = ((rr.ravel() + 0.5) / h)
    if mi.variant().startswith("scalar"):
        rays = [sensor.sample_ray(0.0, 0.0, mi.Point2f(float(a), float(b)), mi.Point2f(0.5, 0.5))[0]
                for a, b in zip(uf, vf)]
        o = np.array([np.array(r.o, np.float64).ravel() for r in rays])
        d = np.array([np.array(r.d, np.float64).ravel() for r in rays])
    else:
        rays, _ = sensor.sample_ray(0.0, 0.0, mi.Point2f(uf.astype(np.float32), vf.astype(np.float32)),
                                    mi.Point2f(0.5, 0.5))
        o = np.array(rays.o, np.float64).reshape(3, -1).T
        d = np.array(rays.d, np.float64).reshape(3, -1).T
    to_world = np.array(sensor.world_transform().matrix, np.float64).reshape(4, 4)
    inv = np.linalg.inv(to_world)
    oc = o @ inv[:3, :3].T + inv[:3, 3]
    dc = d @ inv[:3, :3].T
    A_u = np.column_stack([uf, np.ones_like(uf)])
    A_v = np.column_stack([vf, np.ones_like(vf)])
    n, f = float(near), float(far)
    P = np.zeros((4, 4))
    ortho = bool(np.ptp(dc / np.linalg.norm(dc, axis=1, keepdims=True), axis=0).max() < 1e-6)
    if ortho:
        (a, b), (c, e) = np.linalg.lstsq(A_u, oc[:, 0], rcond=None)[0], np.linalg.lstsq(A_v, oc[:, 1], rcond=None)[0]
        # pyrender's camera space is Mitsuba's with x and z negated.
        P[0] = [-2 / a, 0, 0, -2 * b / a - 1]
        P[1] = [0, -2 / c, 0, 1 + 2 * e / c]
        n = float(np.min(oc[:, 2]))
        f = n + f
        P[2] = [0, 0, -2 / (f - n), -(f + n) / (f - n)]
        P[3] = [0, 0, 0, 1]
        span = np.linalg.norm(o[-1] - o[0]) / np.hypot(w - 1, h - 1) if len(o) > 1 else 1.0
        fov_deg = 0.0

        def pixels_per_unit(centre, radius):
            return 1.0 / span
    else:
        u, v = dc[:, 0] / dc[:, 2], dc[:, 1] / dc[:, 2]
        (a, b), (c, e) = np.linalg.lstsq(A_u, u, rcond=None)[0], np.linalg.lstsq(A_v, v, rcond=None)[0]
        P[0] = [-2 / a, 0, 2 * b / a + 1, 0]
        P[1] = [0, -2 / c, -(1 + 2 * e / c), 0]
        P[2] = [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)]
        P[3] = [0, 0, -1, 0]
        eye = to_world[:3, 3]
        view = to_world[:3, 2] / np.linalg.norm(to_world[:3, 2])
        focal = w / abs(a)  # work pixels per unit of x/z
        fov_deg = float(2 * np.degrees(np.arctan(abs(c) / 2)))

        def pixels_per_unit(centre, radius):
            z = float(np.dot(np.asarray(centre) - eye, view))
            if z + radius < 0:  # wholly behind the camera: never seen
                return 0.0
            return focal / max(z - radius, n, 1e-6)
    return to_world, P, ortho, fov_deg, pixels_per_unit


def xml_sensor(desc, work_shape, *, sampler="ldsampler", crop=None):
    """The scene's own sensor with its film at ``work_shape`` (framing kept) and the given sampler plugin.

    ``crop``, a ``(row, col, rows, cols)`` window of the work image, renders only those pixels (a tile).
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    h, w = (int(x) for x in work_shape)
    W, H, cw, ch, ox, oy = desc.film_geometry
    sx, sy = w / cw, h / ch
    oxs, oys = int(round(ox * sx)), int(round(oy * sy))
    d = dict(desc.sensor_dict)
    film = dict(d.get("film", {"type": "hdrfilm"}))
    for k in ("width", "height", "crop_offset_x", "crop_offset_y", "crop_width", "crop_height",
              "pixel_format", "component_format", "sample_border"):
        film.pop(k, None)
    film.update(width=max(int(round(W * sx)), oxs + w), height=max(int(round(H * sy)), oys + h), pixel_format="rgb")
    if crop is not None:
        r0, c0, th, tw = (int(v) for v in crop)
        film.update(crop_offset_x=oxs + c0, crop_offset_y=oys + r0, crop_width=tw, crop_height=th)
    elif (cw, ch, ox, oy) != (W, H, 0, 0):
        film.update(crop_offset_x=oxs, crop_offset_y=oys, crop_width=w, crop_height=h)
    d["film"] = film
    d["sampler"] = {"type": sampler}
    try:
        return mi.load_dict(d)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise SceneError(f"{desc.xml_path}: cannot build its sensor at {h}x{w}: {_clean(exc)}") from None


# -- shapes -------------------------------------------------------------------------------------------------------


def _shape_geometry(mi, shape, to_world_extra, pixels_per_unit):
    """World vertices and faces of a Mitsuba shape, or None when it cannot be rasterized faithfully."""
    params = mi.traverse(shape)
    kind = _ANALYTIC_TYPES.get(_shape_type_name(mi, shape))
    if kind is None and "vertex_positions" in params and "faces" in params:
        v = np.array(params["vertex_positions"], np.float64).reshape(-1, 3)
        f = np.array(params["faces"], np.int64).reshape(-1, 3)
        if to_world_extra is not None:
            v = v @ to_world_extra[:3, :3].T + to_world_extra[:3, 3]
        return v.astype(np.float32), f
    if kind is not None and "to_world" in params:
        m = np.array(params["to_world"].matrix, np.float64).reshape(4, 4)
        if to_world_extra is not None:
            m = to_world_extra @ m
        v, f = tess.tessellate(kind, m, pixels_per_unit=pixels_per_unit)
        return v, f
    return None


def _shape_type_name(mi, shape):
    try:
        t = int(shape.shape_type())
    except (AttributeError, TypeError):
        return ""
    for name, value in mi.ShapeType.__members__.items():
        if int(value) == t:
            return name
    return ""


def load_xml(path, *, work_shape=None, pixels=None, sensor=None, defines=None):
    """Describe a user's Mitsuba 3 XML scene for rendering and rasterization.

    Parameters
    ----------
    path : str or Path
    work_shape : (2,) tuple of int or 'film', optional
        Work-image (rows, cols), multiples of 3, or ``'film'`` for the film's
        own size (rounded to multiples of 3).
    pixels : int, optional
        Without ``work_shape``: about this many work pixels with the film's
        aspect. Without either: the film's own size.
    sensor : int, optional
        Which ``<sensor>`` of the file (0-based, default 0).
    defines : dict or sequence of 'key=value', optional
        Values for the file's ``<default>`` parameters.

    Returns
    -------
    SceneDesc
        ``xml_path`` set; object ``k`` is ``scene.shapes()[k]``; ``fallback``
        lists the ray-traced objects; ``notes`` what differs from a plain
        pinhole, box-filtered, all-mesh scene.

    Raises
    ------
    SceneError
        Missing file, parse error, no sensor, a bad sensor index, a scene
        the variant cannot run.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file {path} does not exist")
    var = variant()
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    defines = parse_defines(defines.items() if isinstance(defines, dict) else defines)
    index = 0 if sensor is None else int(sensor)
    with _FileResolver(mi, path.resolve().parent):
        P, cfg, state = _parse(mi, path, defines, var)
        root = state.nodes[0]
        top = _children(state, root)
        sensors = [i for i in top if _type_name(state.nodes[i]) == "Sensor"]
        if not sensors:
            raise SceneError(f"{path}: the scene has no <sensor> (camera); add one to render it")
        if not 0 <= index < len(sensors):
            raise SceneError(f"{path}: --sensor {index} is out of range; the scene has {len(sensors)} sensor(s), "
                             f"numbered 0..{len(sensors) - 1}")
        shape_nodes = [i for i in top if _type_name(state.nodes[i]) == "Shape"
                       and state.nodes[i].props.plugin_name() != "shapegroup"]
        # Unique ids let scene.shapes() be matched to the parsed nodes (Mitsuba may reorder them).
        taken = {state.nodes[i].props.id() for i in shape_nodes}
        for k, i in enumerate(shape_nodes):
            props = state.nodes[i].props
            if not props.id():
                name, j = f"{props.plugin_name()}_{k}", 0
                while name in taken:
                    j += 1
                    name = f"{props.plugin_name()}_{k}_{j}"
                props.set_id(name)
                taken.add(name)
        # Instantiation replaces references by objects in the tree: read what is needed before.
        sensor_dict = _node_dict(state, sensors[index])
        groups = {}
        for i in shape_nodes:
            node = state.nodes[i]
            if node.props.plugin_name() == "instance":
                groups[node.props.id()] = _group_children(state, node)
        wrapper = _wrapping_integrator(state, top)
        files = [str(f) for f in state.files]
        try:
            scene = P.instantiate(cfg, state)
        except (RuntimeError, TypeError, ValueError) as exc:
            raise _scene_error(path, exc, mi, var) from None
        msensor = scene.sensors()[index]
        film = msensor.film()
        W, H = (int(x) for x in film.size())
        cw, ch = (int(x) for x in film.crop_size())
        ox, oy = (int(x) for x in film.crop_offset())
        film_geometry = (W, H, cw, ch, ox, oy)
        if work_shape is None and pixels is None:
            work_shape = "film"
        shape = work_shape_for(ch, cw, pixels=pixels, size=work_shape)

        sp = mi.traverse(msensor)
        near = float(np.array(sp["near_clip"]).ravel()[0]) if "near_clip" in sp else 0.01
        far = float(np.array(sp["far_clip"]).ravel()[0]) if "far_clip" in sp else 1e4
        desc = SceneDesc(path.stem, f"Mitsuba XML scene {path.name}", [], Camera(np.eye(4), 45.0), shape,
                         xml_path=path.resolve())
        desc.sensor_dict = sensor_dict
        desc.film_geometry = film_geometry
        work_sensor = xml_sensor(desc, shape)
        to_world, proj, ortho, fov_deg, ppu = _fit_camera(mi, work_sensor, shape, near, far)
        desc.camera = Camera(to_world, fov_deg if fov_deg > 0 else 45.0, "y", near, far,
                             projection=proj, orthographic=ortho)

        t0 = time.perf_counter()
        objs, fallback, fallback_kinds = [], [], []
        for k, s in enumerate(scene.shapes()):
            sid = s.id() or f"shape_{k}"
            children = groups.get(s.id())
            if children is not None:
                geom = _instance_geometry(mi, children, s, ppu)
                what = "instance of " + ", ".join(sorted({c["type"] for c in children}) or ["nothing"])
            else:
                geom = _shape_geometry(mi, s, None, ppu)
                what = _plugin_of(mi, s)
            if geom is None:
                fallback.append(k)
                fallback_kinds.append(f"{sid} ({what})")
                objs.append(SceneObject(sid, np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)))
                continue
            v, f = geom
            objs.append(SceneObject(sid, v, f, None, None, False))
        desc.tessellate_s = time.perf_counter() - t0

    desc.objects = objs
    desc.fallback = tuple(fallback)
    integ = scene.integrator()
    desc.integrator = integ.class_name() if integ is not None else "xml"
    notes = []
    if fallback:
        notes.append(f"{len(fallback)} shape(s) pyrender cannot rasterize: {', '.join(fallback_kinds)}; "
                     f"their {FALLBACK_NOTE}")
    stype = sensor_dict.get("type", "")
    if stype == "thinlens":
        notes.append("thin-lens sensor: ids, depth and lines are sharp (rays through the lens centre); "
                     "the radiance has depth of field and is not")
    rf = sensor_dict.get("film", {}).get("rfilter", {}).get("type", "gaussian")
    if rf != "box":
        notes.append(f"the film's {rf} reconstruction filter is kept for the radiance (neighbouring work pixels "
                     "share samples); ids, depth and lines are pixel-centre rays")
    if wrapper:
        notes.append(f"the {wrapper} integrator wraps another: the radiance is the film's RGB; "
                     "its extra channels are not kept")
    if (cw, ch) != (W, H):
        notes.append(f"crop window {cw}x{ch} at ({ox}, {oy}) of a {W}x{H} film")
    desc.notes = notes
    desc.xml_options = {
        "defines": defines,
        "sensor": index,
        "files": {f: hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in files if Path(f).is_file()},
    }
    desc.mitsuba_scene = scene
    return desc


def _group_children(state, node):
    """Load-dicts (materials dropped) of the shapes in an instance's shapegroup, read from the parsed tree."""
    out = []
    for g in _children(state, node):
        if state.nodes[g].props.plugin_name() != "shapegroup":
            continue
        for c in _children(state, state.nodes[g]):
            if _type_name(state.nodes[c]) == "Shape":
                out.append(_node_dict(state, c, refs=False))
    return out


def _instance_geometry(mi, children, shape, ppu):
    """An instance's shapegroup children under its ``to_world``, merged; None if any child is not rasterizable."""
    m = np.array(mi.traverse(shape)["to_world"].matrix, np.float64).reshape(4, 4)
    vs, fs, n = [], [], 0
    for d in children:
        try:
            obj = mi.load_dict(d)
        except (RuntimeError, TypeError, ValueError):  # loads only inside its group: ray-trace it
            return None
        geom = _shape_geometry(mi, obj, m, ppu)
        if geom is None:
            return None
        v, f = geom
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    if not vs:
        return None
    return np.concatenate(vs).astype(np.float32), np.concatenate(fs)


def _plugin_of(mi, shape):
    name = _shape_type_name(mi, shape)
    return name.lower() if name else type(shape).__name__


def _wrapping_integrator(state, top):
    for i in top:
        node = state.nodes[i]
        if _type_name(node) == "Integrator" and node.props.plugin_name() in _WRAPPING:
            return node.props.plugin_name()
    return ""
