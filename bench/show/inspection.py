"""What ``dcm-bench inspect`` reports about an EXR: the printed description and the PNG previews.

The radiance preview uses the one tone map of :mod:`bench.measure.tonemap`
(the report's and the metrics'); ids get a random colour each and lines are
drawn white on black.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from PIL import Image

from oracle.errors import ConfigError

from bench.measure.tonemap import exposure_scale, srgb8

__all__ = ["agreement_lines", "default_prefix", "describe", "id_colours", "lines_image", "preview_prefix",
           "write_previews"]


def id_colours(ids):
    """A random, stable colour per object id (the same id gets the same colour in every image).

    Parameters
    ----------
    ids : (M, N) integer ndarray

    Returns
    -------
    image : (M, N, 3) uint8 ndarray
        Channels in [48, 255], so no id is drawn black.
    """
    ids = np.asarray(ids)
    if ids.ndim != 2 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"ids must be an (M, N) integer array, got {ids.dtype} of shape {ids.shape}")
    # A 32-bit integer hash (lowbias32); stable across runs, unlike a seeded palette lookup.
    x = ids.astype(np.uint64) & np.uint64(0xFFFFFFFF)
    mask = np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x7FEB352D)) & mask
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x846CA68B)) & mask
    x ^= x >> np.uint64(16)
    rgb = np.stack([(x >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=-1)
    return (48 + rgb.astype(np.uint16) * 207 // 255).astype(np.uint8)


def lines_image(lines):
    """White lines on black.

    Parameters
    ----------
    lines : (M, N) bool ndarray

    Returns
    -------
    image : (M, N, 3) uint8 ndarray
    """
    lines = np.asarray(lines)
    if lines.ndim != 2:
        raise ValueError(f"lines must be an (M, N) array, got shape {lines.shape}")
    return np.repeat((lines.astype(bool) * np.uint8(255))[..., None], 3, axis=2)


def default_prefix(path):
    """``<stem>`` of ``path`` in the current directory: the input's own folder may be data the user does not own."""
    return Path.cwd() / Path(path).stem


def _fmt(v):
    if v is None:
        return "-"
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return f"{v:.6g}"


def describe(info, ref):
    """The printed description, as a list of lines."""
    rows, cols = info["size"]
    out = [
        info["path"],
        f"  size        {rows} rows x {cols} cols ({info['storage'].replace('image', '')}, "
        f"{info['compression']} compression, part {info['part']} of {info['n_parts']})",
    ]
    if tuple(info["data_window"]) != tuple(info["display_window"]):
        out.append(f"  windows     data {tuple(info['data_window'])}, display {tuple(info['display_window'])}")
    if info["views"]:
        out.append(f"  views       {', '.join(info['views'])} (radiance from the default view)")
    src = info["rgb_from"]
    if all(c in src for c in "RGB"):
        out.append(f"  radiance    from {src['R']}, {src['G']}, {src['B']}")
    else:  # luminance/chroma: the reader names Y, RY and BY, and converts them to RGB
        out.append(f"  radiance    from {', '.join(src.values())} (luminance/chroma, converted to RGB)")
    width = max(len(c["name"]) for c in info["channels"])
    out.append(f"  channels    {len(info['channels'])}")
    out.append(f"    {'name':<{width}}  type   {'min':>12} {'max':>12} {'NaN':>8} {'Inf':>8}")
    for c in info["channels"]:
        sampling = "" if tuple(c["sampling"]) == (1, 1) else f"  (subsampled {c['sampling'][0]}x{c['sampling'][1]})"
        out.append(
            f"    {c['name']:<{width}}  {c['type']:<5}  {_fmt(c.get('min')):>12} {_fmt(c.get('max')):>12} "
            f"{c.get('nan', '-'):>8} {c.get('inf', '-'):>8}{sampling}"
        )
    nf = info["radiance_nonfinite"]
    line = f"  non-finite  {nf['nan']} NaN, {nf['inf']} Inf radiance values in {nf['pixels']} pixels"
    if nf["pixels"]:
        line += " (samplers refuse this file)"
    out.append(line)
    layers = {"ids": ref.ids, "lines": ref.lines, "depth": ref.depth, "normal": ref.normal, "halves": ref.halves}
    out.append("  layers      " + ", ".join(f"{k}: {'yes' if v is not None else 'no'}" for k, v in layers.items()))
    out.extend(f"  {line}" for line in agreement_lines(ref.meta or {}))
    if info["metadata"]:
        out.append("  metadata    " + ", ".join(f"{k}={v}" for k, v in sorted(info["metadata"].items())))
    return out


def _write_png(path, image):
    Image.fromarray(image).save(path)


def preview_prefix(file, output=None):
    """The PNG prefix for ``file``: ``output`` (a prefix, or a directory to put ``<stem>_*.png`` in) or the default."""
    prefix = Path(output) if output else default_prefix(file)
    if output and (str(output).endswith(os.sep) or prefix.is_dir()):
        prefix = prefix / Path(file).stem
    if not prefix.parent.is_dir():
        raise ConfigError(f"-o {output}: directory {prefix.parent} does not exist")
    return prefix


def write_previews(ref, prefix, *, exposure=None):
    """Write ``PREFIX_rgb.png`` and, where the layers exist, ``PREFIX_ids.png`` and ``PREFIX_lines.png``.

    Returns
    -------
    paths : list of Path
    exposure : float
        The exposure used (:func:`~bench.measure.tonemap.exposure_scale` of the radiance when ``exposure`` is None).
    """
    exposure = exposure if exposure is not None else exposure_scale(ref.radiance)
    images = {"rgb": srgb8(ref.radiance, exposure=exposure)}
    if ref.ids is not None:
        images["ids"] = id_colours(ref.ids)
    if ref.lines is not None:
        images["lines"] = lines_image(ref.lines)
    written = []
    for tag, image in images.items():
        target = prefix.with_name(f"{prefix.name}_{tag}.png")
        _write_png(target, image)
        written.append(target)
    return written, exposure


def agreement_lines(meta):
    """The agreement figures and notes of an XML scene's reference, as printable lines (none for built-ins)."""
    out = []
    if "id_agreement" in meta:
        out.append(f"ids         pyrender equals the ray tracer on {100 * float(meta['id_agreement']):.2f}% of pixels")
    if "lines_on_discontinuity" in meta:
        out.append(f"lines       {100 * float(meta['lines_on_discontinuity']):.2f}% of line pixels on a ray-traced "
                   f"id/depth discontinuity ({100 * float(meta['lines_on_discontinuity_or_crease']):.2f}% "
                   "counting creases)")
    notes = meta.get("notes", [])
    if isinstance(notes, str):
        try:
            notes = json.loads(notes)
        except ValueError:
            notes = [notes]
    for note in notes if isinstance(notes, list) else [notes]:
        out.append(f"note        {note}")
    return out
