"""``dcm-bench timing``: a full Mitsuba render against DCM on the live oracle, up to a stage mark."""

from __future__ import annotations

from pathlib import Path

from bench.cli import invoked_command
from bench.cost.timing import TimingSettings, format_summary, time_scene, write_timing
from bench.cost.timing_peers import check_peer
from bench.run.config import nonnegative_int, positive_int
from bench.run.registry import parse_spec
from bench.run.sources import rerenderable_scene

DEFAULT_TIMING_OUTPUT = Path("runs") / "timing"


def register(subparsers):
    t = subparsers.add_parser(
        "timing",
        help="wall time of a full Mitsuba render against DCM up to the end of its 4x4 blocks (live oracle)",
        description=(
            "For each scene, in one process: time a full Mitsuba render at the reference spp, then DCM on the "
            "live Mitsuba oracle rendering only the pixels it asks for at that spp, stopped at its end of 4x4 "
            "blocks; report the time ratio and DCM's relative L1 error against the full render (filtered output "
            "image); then the wall time uniform spp and adaptive-spp need to reach DCM's error. Writes DIR/timing.json "
            "and DIR/timing.csv."
        ),
    )
    t.add_argument("--scene", action="append", metavar="NAME|FILE.xml",
                   help="built-in scene or Mitsuba scene file (repeatable; default office and museum)")
    t.add_argument("--quality", default="default", metavar="ci|default|paper",
                   help="quality preset: work shape and reference spp (default 'default')")
    t.add_argument("--spp", metavar="N", help="samples per pixel of both renders (default the preset's)")
    t.add_argument("--seed", default="0", metavar="N", help="seed of the renders and of DCM (default 0)")
    t.add_argument("--stage", default="end_4x4_blocks", metavar="MARK",
                   help="DCM stage mark where the clock stops (default end_4x4_blocks)")
    t.add_argument("--sampler", default="dcm", metavar="SPEC", help="DCM spec, e.g. dcm[tc=0.1] (default dcm)")
    t.add_argument("--peer", default=None, metavar="SPEC",
                   help="adaptive-spp spec timed up to DCM's error beside uniform spp (default "
                        "adaptive-spp[min_passes=4] in passes of 16 spp)")
    t.add_argument("--no-peers", action="store_true", help="skip the uniform and adaptive-spp time-to-error runs")
    t.add_argument("--denoise", action="append", metavar="NAME[...]",
                   help="also time both peers with this denoiser after them, e.g. oidn or oidn[aux=albedo+normal], "
                        "denoise time included (repeatable; writes DIR/timing_denoised.csv)")
    t.add_argument("-o", "--output", metavar="DIR", help=f"output folder (default {DEFAULT_TIMING_OUTPUT})")
    t.set_defaults(func=timing_command)


def timing_command(args):
    spp = None if args.spp is None else positive_int(args.spp, "--spp")
    seed = nonnegative_int(args.seed, "--seed")
    # The specs are parsed here, once, and the settings check the quality and spp before anything renders.
    settings = TimingSettings(quality=args.quality, spp=spp, seed=seed, stage=args.stage,
                              sampler=parse_spec(args.sampler), peers=not args.no_peers, peer=check_peer(args.peer),
                              denoise=tuple(args.denoise or ()), progress=True)
    scenes = [rerenderable_scene(s, quality=args.quality) for s in (args.scene or ["office", "museum"])]
    out = Path(args.output) if args.output else DEFAULT_TIMING_OUTPUT
    results = []
    for scene in scenes:
        results.append(time_scene(scene, settings))
        # Written after every scene, so an interrupted run keeps what it measured.
        paths = write_timing(results, out, command=invoked_command())
    for line in format_summary(results, peers=not args.no_peers):
        print(line)
    for p in paths:
        print(p)
    return 0
