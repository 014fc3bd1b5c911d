"""Render Mitsuba XML scenes and report, per scene, the agreement figures and what rasterization costs.

Usage::

    python -m studies.xml_scenes [FILE.xml | DIR ...] [--quality ci|default|paper] [--spp N]

With no paths, every scene under ``../shared/data/mitsuba-data`` (fragments
skipped). Each scene is rendered once, uncached, exactly as ``dcm-bench
render`` renders it, and one line is printed per scene:

* the work shape (the film's aspect at the preset's pixel count);
* ``ids``: the share of pixels where pyrender's ids equal the ray-traced ids;
* ``lines``: the share of line pixels on a ray-traced id/depth
  discontinuity, and with creases counted;
* ``tess``, ``raster`` and ``render`` seconds (tessellation and shape
  extraction; pyrender ids and the line buffer; path tracing plus the
  pixel-centre rays), and ``share = (tess + raster) / render``, all measured in
  the same run, plus ``cpu`` seconds of the whole scene (wall time says little
  on a shared machine).

A summary line gives the lowest id agreement and the largest share.
"""

from __future__ import annotations

import argparse
import resource
import sys
from pathlib import Path

from oracle.rendering.render import render_reference

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mitsuba-data"


def _cpu_s():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def scene_files(paths):
    """The .xml scenes named or found under ``paths`` (``fragments`` folders are parts of scenes, not scenes)."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.rglob("*.xml") if "fragments" not in f.parts)
        elif p.suffix.lower() == ".xml" and p.is_file():
            out.append(p)
        else:
            raise SystemExit(f"xml_scenes: {p} is neither a folder nor an .xml file")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="*", help="scene files or folders (default: the shared Mitsuba data)")
    ap.add_argument("--quality", default="default", choices=("ci", "default", "paper"))
    ap.add_argument("--spp", type=int, default=None, help="override the preset's spp (even)")
    args = ap.parse_args(argv)
    paths = args.paths or [DEFAULT_DATA]
    files = scene_files(paths)
    if not files:
        raise SystemExit(f"xml_scenes: no .xml scenes under {', '.join(map(str, paths))}")
    print(f"{'scene':46s} {'work':>9s} {'ids %':>7s} {'lines %':>8s} {'+crease':>8s} {'tess s':>7s} "
          f"{'raster s':>8s} {'render s':>9s} {'share %':>8s} {'cpu s':>7s}")
    worst_ids, worst_share = 1.0, 0.0
    for f in files:
        tm = {}
        c0 = _cpu_s()
        ref = render_reference(str(f), quality=args.quality, spp=args.spp, timings=tm, progress=False)
        cpu = _cpu_s() - c0
        ids = float(ref.meta["id_agreement"])
        lines = float(ref.meta.get("lines_on_discontinuity", "nan"))
        lines_c = float(ref.meta.get("lines_on_discontinuity_or_crease", "nan"))
        share = (tm["tessellate_s"] + tm["raster_s"]) / tm["render_s"]
        worst_ids, worst_share = min(worst_ids, ids), max(worst_share, share)
        h, w = ref.shape
        name = str(f.relative_to(DEFAULT_DATA)) if f.is_relative_to(DEFAULT_DATA) else str(f)
        print(f"{name[-46:]:46s} {f'{h}x{w}':>9s} {100 * ids:7.2f} {100 * lines:8.2f} {100 * lines_c:8.2f} "
              f"{tm['tessellate_s']:7.3f} {tm['raster_s']:8.3f} {tm['render_s']:9.2f} {100 * share:8.2f} "
              f"{cpu:7.1f}", flush=True)
        del ref
    print(f"summary: {len(files)} scenes at {args.quality} quality; lowest id agreement {100 * worst_ids:.2f}%, "
          f"largest (tessellation + rasterization) / render {100 * worst_share:.2f}%")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
