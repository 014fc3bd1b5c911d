"""Render the built-in scenes and write, per scene, a PNG of the radiance beside its line buffer.

Usage::

    python -m studies.scene_gallery OUT_DIR [--quality ci|default|paper] [--scenes a,b] [--no-cache]

Writes ``OUT_DIR/scene_<name>.png`` (tone-mapped radiance left, visible lines
right, black on white) and prints the render time of each scene and the
reference's noise floor (and CPU seconds, a better measure than wall time on a
shared machine): the relative L1 difference between its two halves
after the 3x3 Gaussian filter-down to the output image, and half of it, the
expected relative L1 error of the reference itself (the mean of two halves
has 1/sqrt(2) the noise of one, and two halves differ by sqrt(2) times it).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from oracle.filter import filter_down
from oracle.rendering.render import get_reference, render_reference
from oracle.rendering.scenes import SCENES

from bench.measure.tonemap import srgb8


def _cpu_s():
    """CPU seconds used by this process (all threads): on a shared machine wall time says little."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def noise_floor(ref, *, scale=3):
    """Relative L1 between the two halves of ``ref`` after the output filter-down.

    Returns
    -------
    float
        ``||F(h0) - F(h1)||_1 / ||F(mean)||_1``.
    """
    h0 = filter_down(ref.halves[0], scale=scale)
    h1 = filter_down(ref.halves[1], scale=scale)
    m = filter_down(ref.radiance, scale=scale)
    return float(np.abs(h0.astype(np.float64) - h1).sum() / np.abs(m.astype(np.float64)).sum())


def gallery_image(ref):
    """(H, 2W + 4, 3) uint8: tone-mapped radiance, a white gap, black lines on white."""
    rgb = srgb8(ref.radiance)  # the report's tone map, exposed for this scene
    lines = np.where(ref.lines[..., None], 0, 255).astype(np.uint8).repeat(3, axis=2)
    gap = np.full((rgb.shape[0], 4, 3), 255, np.uint8)
    return np.concatenate([rgb, gap, lines], axis=1)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="scene_gallery", description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--quality", default="default", choices=("ci", "default", "paper"))
    ap.add_argument("--scenes", default=",".join(SCENES), help="comma-separated scene names")
    ap.add_argument("--no-cache", action="store_true", help="render even if a cached reference exists")
    args = ap.parse_args(argv)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for name in args.scenes.split(","):
        t0 = time.perf_counter()
        c0 = _cpu_s()
        if args.no_cache:
            ref = render_reference(name, quality=args.quality)
        else:
            ref, _ = get_reference(name, quality=args.quality)
        dt = time.perf_counter() - t0
        cpu = _cpu_s() - c0
        path = args.out_dir / f"scene_{name}.png"
        Image.fromarray(gallery_image(ref)).save(path, optimize=True)
        nf = noise_floor(ref, scale=int(ref.meta.get("scale", 3)))
        h, w = ref.shape
        print(f"{name:8s} {args.quality:8s} {w}x{h} spp={ref.meta.get('spp')} time={dt:6.1f}s cpu={cpu:6.1f}s "
              f"halves_relL1={nf:.5f} ref_relL1~{nf / 2:.5f} line_px={ref.lines.mean():.3f} "
              f"png={path.stat().st_size // 1024}KB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
