"""``dcm-bench inspect FILE.exr``: describe a reference EXR and write PNG previews of its radiance, ids and lines."""

from __future__ import annotations

import os
from pathlib import Path

from oracle.io.exr import read_and_inspect
from .tonemap import auto_exposure, id_colours, lines_image, tonemap_srgb

HELP = "describe a reference EXR (channels, size, value range, NaN/Inf) and write PNG previews"


def register(subparsers):
    p = subparsers.add_parser(
        "inspect",
        help=HELP,
        description=(
            f"{HELP[0].upper()}{HELP[1:]}. Writes PREFIX_rgb.png (tone-mapped radiance: exposure "
            "to the log-average luminance, Reinhard, sRGB), PREFIX_ids.png (a random colour per "
            "object id) and PREFIX_lines.png (white lines) for the layers the file has."
        ),
    )
    p.add_argument("file", metavar="FILE.exr", help="an EXR file (a dcm-bench reference or any RGB EXR)")
    p.add_argument(
        "-o", "--output", metavar="PREFIX", default=None,
        help="prefix of the PNG files (default: the file's path without .exr, or the current "
             "directory when the file's directory is not writable)",
    )
    p.add_argument("--exposure", type=float, default=None,
                   help="radiance multiplier before tone mapping (default: automatic)")
    p.add_argument("--no-png", action="store_true", help="print the description only")
    p.set_defaults(func=run)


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
    from .cmd_render import agreement_lines

    out.extend(f"  {line}" for line in agreement_lines(ref.meta or {}))
    if info["metadata"]:
        out.append("  metadata    " + ", ".join(f"{k}={v}" for k, v in sorted(info["metadata"].items())))
    return out


def _write_png(path, image):
    from PIL import Image

    Image.fromarray(image).save(path)


def run(args):
    ref, info = read_and_inspect(args.file, allow_nonfinite=True)
    lines = describe(info, ref)
    written = []
    if not args.no_png:
        prefix = Path(args.output) if args.output else default_prefix(args.file)
        if args.output and (args.output.endswith(os.sep) or prefix.is_dir()):
            prefix = prefix / Path(args.file).stem
        if not prefix.parent.is_dir():
            raise ValueError(f"-o {args.output}: directory {prefix.parent} does not exist")
        exposure = args.exposure if args.exposure is not None else auto_exposure(ref.radiance)
        images = {"rgb": tonemap_srgb(ref.radiance, exposure=exposure)}
        if ref.ids is not None:
            images["ids"] = id_colours(ref.ids)
        if ref.lines is not None:
            images["lines"] = lines_image(ref.lines)
        for tag, image in images.items():
            target = prefix.with_name(f"{prefix.name}_{tag}.png")
            _write_png(target, image)
            written.append(target)
        lines.append(f"  exposure    {exposure:.6g}")
    for line in lines:
        print(line)
    for target in written:
        print(f"wrote {target}")
    return 0
