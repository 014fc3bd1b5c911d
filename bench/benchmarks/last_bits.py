"""How much each sampler's error follows the last bits of the reference: the reference against a 1-ulp jitter of it.

Usage::

    python -m bench.benchmarks.last_bits SCENE [--pct 20] [--sampler SPEC]...

SCENE is a built-in name, an XML scene or a reference EXR (from the cache,
as ``dcm-bench run`` would load it). Half of the pixels' channels, chosen
with a seeded generator, are moved up by one unit in the last place; every
sampler runs to ``--pct`` on both references with seed 0, and the output
image's rel L1 is printed for both. A reference rendered anew on another
machine can differ from the cached one by about this much; a sampler whose
error moves here has single-run numbers that move with it.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bench.metrics import rel_l1
from bench.registry import make_sampler
from bench.runner import load_reference, output_image, scale_of, scene_source
from oracle import PixelOracle

DEFAULT_SAMPLERS = ("dcm", "painter", "adaptive", "stratified", "random")


def jittered(ref, *, seed=1):
    """``ref`` with half of its radiance values, chosen by ``seed``, one ulp larger (halves kept)."""
    rad = np.asarray(ref.radiance, np.float32)
    up = np.random.default_rng(seed).random(rad.shape) < 0.5
    return dataclasses.replace(ref, radiance=np.where(up, np.nextafter(rad, np.float32(np.inf)), rad))


def rel_l1_at(ref, spec, pct, *, scored_against):
    oracle = PixelOracle(ref)
    s = make_sampler(spec)
    s.bind(oracle, seed=0)
    s.run_to(int(round(pct / 100 * oracle.n_pixels)))
    scale = scale_of(ref)
    return rel_l1(scored_against, output_image(s.reconstruct(), scale=scale))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.benchmarks.last_bits", description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--pct", type=float, default=20.0)
    ap.add_argument("--sampler", action="append")
    a = ap.parse_args(argv)
    ref = load_reference(scene_source(a.scene), progress=False)[0]
    other = jittered(ref)
    truth = output_image(ref.radiance, scale=scale_of(ref))
    print(f"{a.scene} at {a.pct:g}%: rel L1 on the reference -> on its 1-ulp jitter (both scored against the reference)")
    for spec in a.sampler or DEFAULT_SAMPLERS:
        x, y = (rel_l1_at(r, spec, a.pct, scored_against=truth) for r in (ref, other))
        print(f"  {spec:<24} {x:.4f} -> {y:.4f} ({y / x - 1:+.1%})")


if __name__ == "__main__":
    main()
