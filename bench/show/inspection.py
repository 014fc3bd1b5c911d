"""What ``dcm-bench inspect`` reports about an EXR: the printed description and the PNG previews."""

from __future__ import annotations

import json
import os
from pathlib import Path

from oracle.errors import ConfigError

from bench.measure.tonemap import auto_exposure, id_colours, lines_image, tonemap_srgb

__all__ = ["agreement_lines", "default_prefix", "describe", "preview_prefix", "write_previews"]


def default_prefix(path):
    """``path`` without its suffix, or the same name in the current directory if the file's is read-only."""
    path = Path(path)
    parent = path.parent
    # A directory with no write bit counts as read-only even for root, who may write anyway.
    if os.access(parent, os.W_OK) and parent.stat().st_mode & 0o222:
        return path.with_suffix("")
    return Path.cwd() / path.stem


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
    rgb = info["rgb_from"]
    out.append(f"  radiance    from {rgb['R']}, {rgb['G']}, {rgb['B']}")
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
    from PIL import Image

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
        The exposure used (automatic when ``exposure`` is None).
    """
    exposure = exposure if exposure is not None else auto_exposure(ref.radiance)
    images = {"rgb": tonemap_srgb(ref.radiance, exposure=exposure)}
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
