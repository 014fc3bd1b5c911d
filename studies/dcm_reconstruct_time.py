"""Time of one ``reconstruct()`` on any scene or reference EXR at a few checkpoints (first call, best of 3).

The first call after the pixels moved is what a run pays at a checkpoint: a
sampler may cache work between calls (``dcm[tail=...]`` keeps DCM's image
until DCM's own schedule moves on), and the best of 3 leaves that out.

Usage::

    python -m studies.dcm_reconstruct_time SCENE [--sampler SPEC]... [--pct 6,20]
"""

from __future__ import annotations

import argparse
import os
import time

from bench.run.registry import make_sampler
from bench.run.sources import load_reference, scene_source
from oracle import PixelOracle


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.dcm_reconstruct_time",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--sampler", action="append")
    ap.add_argument("--pct", default="6,20")
    a = ap.parse_args(argv)
    ref = load_reference(scene_source(a.scene), progress=False)[0]
    print(f"load average at start: {os.getloadavg()[0]:.1f}; work image {ref.shape[0]}x{ref.shape[1]}")
    for spec in a.sampler or ["dcm", "dcm-paper"]:
        oracle = PixelOracle(ref)
        s = make_sampler(spec)
        s.bind(oracle, seed=0)
        for pct in (float(p) for p in a.pct.split(",")):
            s.run_to(int(pct / 100 * oracle.n_pixels))
            first = _timed(s.reconstruct)
            best = min([first] + [_timed(s.reconstruct) for _ in range(2)])
            print(f"{spec} at {pct:g}% (stage {getattr(s, 'stage', '')}): reconstruct {1000 * first:.1f} ms first, "
                  f"{1000 * best:.1f} ms best of 3")


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
