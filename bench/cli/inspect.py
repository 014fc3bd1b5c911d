"""``dcm-bench inspect FILE.exr``: describe a reference EXR and write PNG previews of its radiance, ids and lines."""

from __future__ import annotations

import math

from oracle.errors import ConfigError
from oracle.io.exr import read_and_inspect

from bench.show.inspection import describe, preview_prefix, write_previews

HELP = "describe a reference EXR (channels, size, value range, NaN/Inf) and write PNG previews"


def register(subparsers):
    p = subparsers.add_parser(
        "inspect",
        help=HELP,
        description=(
            f"{HELP[0].upper()}{HELP[1:]}. Writes PREFIX_rgb.png (the report's tone map: exposure "
            "mapping the 99th-percentile luminance to white, clipped, sRGB), PREFIX_ids.png (a random "
            "colour per object id) and PREFIX_lines.png (white lines) for the layers the file has, by default into "
            "the current directory."
        ),
    )
    p.add_argument("file", metavar="FILE.exr", help="an EXR file (a dcm-bench reference or any RGB EXR)")
    p.add_argument(
        "-o", "--output", metavar="PREFIX", default=None,
        help="prefix of the PNG files, or a directory to put them in (default: the file's name "
             "without .exr, in the current directory)",
    )
    p.add_argument("--exposure", type=float, default=None,
                   help="radiance multiplier before tone mapping (default: 1 / the 99th-percentile luminance)")
    p.add_argument("--no-png", action="store_true", help="print the description only")
    p.set_defaults(func=run)


def run(args):
    if args.exposure is not None and not (math.isfinite(args.exposure) and args.exposure > 0):
        raise ConfigError(f"--exposure: expected a positive finite number, got {args.exposure:g}")
    ref, info = read_and_inspect(args.file, allow_nonfinite=True)
    lines = describe(info, ref)
    written = []
    if not args.no_png:
        written, exposure = write_previews(ref, preview_prefix(args.file, args.output), exposure=args.exposure)
        lines.append(f"  exposure    {exposure:.6g}")
    for line in lines:
        print(line)
    for target in written:
        print(f"wrote {target}")
    return 0
