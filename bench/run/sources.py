"""Where a scene's reference comes from, how it is loaded, and the output scale it is scored at.

A scene argument (a built-in name, a ``.xml`` or ``.exr`` path, or an
in-memory :class:`~oracle.core.Reference`) becomes a :class:`SceneSource`
without loading anything; :func:`load_reference` renders or reads it; the
metrics score :func:`output_image`, the work image filtered down by
:func:`scale_of`. The runner, the cluster, the cost studies and the CLI all
take scenes from here, so none of them reaches into :mod:`bench.run.runner`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from oracle.core import Reference
from oracle.errors import ConfigError, SceneError
from oracle.filter import filter_down
from oracle.io.exr import read_reference
from oracle.rendering.render import get_reference
from oracle.rendering.scenes import SCENES
from oracle.rendering.tiles import get_reference_tiled
from oracle.rendering.xml_scene import parse_defines, parse_size

from bench.measure.metrics import noise_floor

__all__ = [
    "SceneSource",
    "scene_source",
    "rerenderable_scene",
    "with_xml_options",
    "load_reference",
    "output_image",
    "reference_floor",
    "scale_of",
]

DEFAULT_SCALE = 3


@dataclasses.dataclass(frozen=True)
class SceneSource:
    """Where a scene's reference comes from.

    ``kind`` is ``"builtin"`` (a name of ``oracle.rendering.scenes.SCENES``), ``"xml"``
    (a Mitsuba scene file), ``"exr"`` (a reference EXR) or ``"object"`` (a
    :class:`~oracle.core.Reference` given in-process). ``entry`` is what
    named it (a suite's ``scenes`` entry: a name, file, directory or glob).
    ``options`` are an XML scene's render options as ``(name, value)`` pairs:
    ``work_shape`` (rows, cols) or ``"film"``, ``defines`` (pairs), ``sensor``.
    """

    label: str
    kind: str
    value: object
    quality: str = "default"
    entry: str = ""
    options: tuple = ()

    def render_options(self):
        """``options`` as keywords of :func:`oracle.rendering.render.get_reference`."""
        opts = dict(self.options)
        if "defines" in opts:
            opts["defines"] = dict(opts["defines"])
        return opts


def with_xml_options(sources, *, size=None, defines=None, sensor=None):
    """``sources`` with ``run``'s ``--size``, ``--define`` and ``--sensor`` applied to their XML scenes.

    Raises
    ------
    ConfigError
        An option given but no XML scene to apply it to.
    """
    opts = []
    if size is not None:
        opts.append(("work_shape", parse_size(size)))
    if defines:
        opts.append(("defines", tuple(parse_defines(defines).items())))
    if sensor is not None:
        if int(sensor) < 0:
            raise ConfigError(f"--sensor must be >= 0, got {sensor}")
        opts.append(("sensor", int(sensor)))
    if not opts:
        return list(sources)
    if not any(s.kind == "xml" for s in sources):
        raise ConfigError("--size, --define and --sensor apply to Mitsuba .xml scenes, and the run has none")
    return [dataclasses.replace(s, options=tuple(opts)) if s.kind == "xml" else s for s in sources]


def rerenderable_scene(scene, *, quality="default"):
    """A built-in name or ``.xml`` path that can be rendered again (commands that render their own passes).

    Raises
    ------
    SceneError
        For a reference EXR, which holds pixels but no scene to re-render.
    """
    src = scene_source(scene, quality=quality)
    if src.kind == "exr":
        raise SceneError(f"scene {scene!r}: a reference EXR cannot be re-rendered; give a built-in name or a .xml file")
    return src.value


def scene_source(scene, *, quality="default"):
    """Validate a scene argument without loading it.

    Parameters
    ----------
    scene : str, Path, (str, Reference) tuple or SceneSource
        A built-in name, a ``.xml`` or ``.exr`` path, or a label and an
        in-memory reference.
    quality : str, optional
        Quality preset used when the scene is rendered.

    Returns
    -------
    SceneSource
    """
    if isinstance(scene, SceneSource):
        return scene
    if isinstance(scene, tuple) and len(scene) == 2 and isinstance(scene[1], Reference):
        return SceneSource(str(scene[0]), "object", scene[1], str(scene[1].meta.get("quality", "")))
    if isinstance(scene, Reference):
        return SceneSource(str(scene.meta.get("scene", "reference")), "object", scene,
                           str(scene.meta.get("quality", "")))
    if not isinstance(scene, (str, Path)) or not str(scene).strip():
        raise SceneError(f"scene must be a built-in name or a .xml/.exr path, got {scene!r}")
    text = str(scene).strip()
    low = text.lower()
    if low.endswith((".xml", ".exr")):
        path = Path(text).expanduser()
        if not path.is_file():
            raise SceneError(f"scene file {text!r} does not exist")
        kind = "xml" if low.endswith(".xml") else "exr"
        return SceneSource(path.stem, kind, str(path.resolve()), quality if kind == "xml" else "file")
    if text not in SCENES:
        raise SceneError(f"unknown scene {text!r}; valid scenes: {', '.join(SCENES)} (or a .xml or .exr file)")
    return SceneSource(text, "builtin", text, quality)


def load_reference(source, *, progress=True, client=None):
    """Load (rendering and caching if needed) the reference of a scene.

    Parameters
    ----------
    source : SceneSource
    progress : bool, optional
        Show the renderer's progress bar.
    client : distributed.Client, optional
        Render a missing reference in tiles on this cluster
        (:func:`oracle.rendering.tiles.get_reference_tiled`).

    Returns
    -------
    reference : Reference
        With finite radiance.
    path : Path or None
        The file it was read from (the cache entry for rendered scenes).

    Raises
    ------
    InvalidReference, OSError
        Non-finite radiance or an unreadable file, naming the scene.
    """
    if source.kind == "object":
        ref, path = source.value, None
    elif source.kind == "exr":
        ref, path = read_reference(source.value), Path(source.value)
    elif client is not None:
        ref, path = get_reference_tiled(source.value, quality=source.quality, client=client, progress=progress,
                                        **source.render_options())
    else:
        ref, path = get_reference(source.value, quality=source.quality, progress=progress, **source.render_options())
    ref.require_finite(what=f"scene {source.label!r}")
    return ref, path


def output_image(image, *, scale):
    """The output image scored by the metrics: the work image filtered down by ``scale`` (1 keeps it)."""
    if scale == 1:
        return np.ascontiguousarray(image, dtype=np.float32)
    return filter_down(image, scale=scale)


def reference_floor(ref, *, scale, ref_out=None, names=None):
    """The noise floor of a reference on its output image, from its two halves (None without halves).

    Parameters
    ----------
    ref : Reference
    scale : int
        Filter-down factor, as for :func:`output_image`.
    ref_out : (M, N, 3) float32 ndarray, optional
        ``output_image(ref.radiance, scale=scale)`` when the caller has it already.
    names : sequence of str, optional
        Metrics, as in :func:`bench.measure.metrics.noise_floor`.

    Returns
    -------
    floor : dict of str to float or None
    """
    if ref.halves is None:
        return None
    if ref_out is None:
        ref_out = output_image(ref.radiance, scale=scale)
    halves = np.stack([output_image(ref.halves[k], scale=scale) for k in range(2)])
    return noise_floor(ref_out, halves, names=names)


def scale_of(ref):
    """The filter-down factor a reference is scored at: its ``meta["scale"]`` (default 3), 1 when it is too small."""
    try:
        scale = int(ref.meta.get("scale", DEFAULT_SCALE))
    except (TypeError, ValueError):
        scale = DEFAULT_SCALE
    h, w = ref.shape
    # A user EXR too small to filter down is scored on its work image.
    return scale if scale >= 1 and h >= scale and w >= scale else 1
