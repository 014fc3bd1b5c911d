"""``dcm-bench render``: render (or fetch from the cache) a scene's reference EXR."""

from __future__ import annotations

import shutil
from pathlib import Path

from oracle.errors import ConfigError
from oracle.rendering.render import get_reference
from oracle.rendering.scenes import QUALITY
from oracle.rendering.tiles import DEFAULT_TILE, get_reference_tiled, parse_tile
from oracle.rendering.xml_scene import parse_defines, parse_size

from bench.run.cluster import connect, scheduler_from_env
from bench.show.inspection import agreement_lines


def register(subparsers):
    p = subparsers.add_parser(
        "render", help="render a scene's reference EXR (cached)",
        description="Render a reference (radiance in two halves, ids, lines, depth, normals) with Mitsuba 3 "
                    "and pyrender, or fetch it from the cache when it was rendered before.")
    p.add_argument("scene", metavar="SCENE", help="a built-in scene name (see 'dcm-bench scenes') or a Mitsuba 3 .xml file")
    p.add_argument("--quality", default="default", choices=tuple(QUALITY), help="resolution/spp preset (default: default)")
    p.add_argument("--spp", type=int, default=None, help="total samples per pixel, even (overrides the preset)")
    p.add_argument("--seed", type=int, default=0, help="rendering seed (default 0)")
    p.add_argument("--size", metavar="ROWSxCOLS|film", default=None,
                   help="work image size, multiples of 3 (overrides the preset's), or 'film' for an XML "
                        "scene's own film size; by default an XML scene keeps its film's aspect at about the "
                        "preset's pixel count")
    p.add_argument("--define", "-D", action="append", metavar="KEY=VALUE", default=None,
                   help="value of a <default> parameter of an XML scene, like Mitsuba's -D (repeatable)")
    p.add_argument("--sensor", type=int, default=None, metavar="N",
                   help="which <sensor> of an XML scene to render (0-based, default 0)")
    p.add_argument("-o", "--output", metavar="FILE", default=None, help="also copy the reference EXR to FILE")
    p.add_argument("--cache-dir", default=None, help="cache directory (default: $DCM_BENCH_CACHE or ~/.cache/dcm-bench)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="render in tiles on this Dask cluster (default $DASK_SCHEDULER_ADDRESS if set)")
    p.add_argument("--scheduler-file", metavar="FILE", help="the JSON file of 'dask scheduler --scheduler-file FILE'")
    p.add_argument("--tile", metavar="ROWSxCOLS", default=None,
                   help="work pixels of one tile on a cluster (default 192x256)")
    p.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    p.set_defaults(func=run_render)


def run_render(args):
    if args.spp is not None and (args.spp < 2 or args.spp % 2):
        raise ConfigError(f"--spp must be an even integer >= 2 (the reference is two halves), got {args.spp}")
    out = None
    if args.output:
        out = Path(args.output)
        if out.suffix.lower() != ".exr":
            raise ConfigError(f"-o/--output must name an .exr file, got {out}")
        if not out.parent.exists():
            raise ConfigError(f"-o/--output: directory {out.parent} does not exist")
    is_xml = str(args.scene).lower().endswith(".xml")
    if not is_xml and (args.define or args.sensor is not None or args.size == "film"):
        raise ConfigError("--define, --sensor and --size film apply to Mitsuba .xml scenes only")
    if args.sensor is not None and args.sensor < 0:
        raise ConfigError(f"--sensor must be >= 0, got {args.sensor}")
    size = parse_size(args.size)
    defines = parse_defines(args.define) if is_xml else None
    scheduler, scheduler_file = scheduler_from_env(args.scheduler, args.scheduler_file)
    if scheduler or scheduler_file:
        tile = parse_tile(args.tile or DEFAULT_TILE)
        with connect(scheduler, scheduler_file=scheduler_file) as client:
            ref, path = get_reference_tiled(args.scene, quality=args.quality, spp=args.spp, seed=args.seed,
                                            work_shape=size, tile=tile, client=client, cache_dir=args.cache_dir,
                                            progress=not args.no_progress, defines=defines, sensor=args.sensor)
    elif args.tile is not None:
        raise ConfigError("--tile applies to a cluster render: give --scheduler ADDRESS too")
    else:
        ref, path = get_reference(args.scene, quality=args.quality, spp=args.spp, seed=args.seed, work_shape=size,
                                  cache_dir=args.cache_dir, progress=not args.no_progress,
                                  defines=defines, sensor=args.sensor)
    h, w = ref.shape
    print(f"reference: {path}")
    tiles = f", tiles {ref.meta['tiles']}" if ref.meta.get("tiles") else ""
    print(f"  scene {ref.meta.get('scene')}, work {h}x{w}, {ref.meta.get('spp')} spp, seed {ref.meta.get('seed')}, "
          f"{ref.meta.get('renderer')}{tiles}")
    for line in agreement_lines(ref.meta):
        print(f"  {line}")
    if out is not None:
        shutil.copyfile(path, out)
        print(f"copied to: {out}")
    return 0
