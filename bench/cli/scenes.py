"""``dcm-bench scenes``: list the built-in scenes and the quality presets."""

from __future__ import annotations

from oracle.rendering.scenes import QUALITY, scene_info


def register(subparsers):
    p = subparsers.add_parser("scenes", help="list the built-in scenes and quality presets",
                              description="List the built-in scenes and the quality presets.")
    p.set_defaults(func=run_scenes)


def run_scenes(args):
    print("scenes:")
    for name, desc in scene_info():
        print(f"  {name:9s} {desc}")
    print("quality presets (work image rows x cols, output = work / scale):")
    for q, p in QUALITY.items():
        h, w = p["work_shape"]
        s = p["scale"]
        print(f"  {q:9s} work {h}x{w}, output {h // s}x{w // s}, {p['spp']} spp")
    print("a Mitsuba .xml scene keeps its film's aspect at about the preset's pixel count "
          "(render --size ROWSxCOLS or --size film to choose)")
    return 0
