"""How much each sampler's error follows the last bits of the reference: the reference against a 1-ulp jitter of it.

Usage::

    python -m studies.last_bits SCENE [--pct 20] [--sampler SPEC]... [--rel EPS] [--seeds N]

SCENE is a built-in name, an XML scene or a reference EXR (from the cache,
as ``dcm-bench run`` would load it). Half of the pixels' channels, chosen
with a seeded generator, are moved up by one unit in the last place; every
sampler runs to ``--pct`` on both references with seed 0, and the output
image's rel L1 is printed for both. A reference rendered anew on another
machine can differ from the cached one by about this much; a sampler whose
error moves here has single-run numbers that move with it. ``--rel EPS``
scales the chosen values by ``1 + EPS`` instead (a larger change, still far
below a render's noise). ``--seeds N`` also prints each sampler's range over
seeds ``0 .. N-1`` on the reference, to compare the jitter's effect with a
change of seed.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bench.run.single import run_one
from bench.run.sources import load_reference, output_image, scale_of, scene_source

DEFAULT_SAMPLERS = ("dcm", "painter", "adaptive", "stratified", "random")


def jittered(ref, *, seed=1, rel=0.0):
    """``ref`` with half of its radiance values, chosen by ``seed``, one ulp larger (``rel`` > 0: times
    ``1 + rel``; halves kept)."""
    rad = np.asarray(ref.radiance, np.float32)
    up = np.random.default_rng(seed).random(rad.shape) < 0.5
    moved = rad * np.float32(1.0 + rel) if rel > 0 else np.nextafter(rad, np.float32(np.inf))
    return dataclasses.replace(ref, radiance=np.where(up, moved, rad).astype(np.float32))


def rel_l1_at(ref, spec, pct, *, scored_against, seed=0):
    """rel L1 of ``spec`` on ``ref`` at ``pct``, scored by the runner against ``scored_against``."""
    (row,) = run_one(ref, spec, seed, [pct], scene="last_bits", reference_out=scored_against)
    if row["status"] != "ok":
        raise RuntimeError(f"{spec}: {row['error']}")
    return float(row["rel_l1"])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.last_bits", description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--pct", type=float, default=20.0)
    ap.add_argument("--sampler", action="append")
    ap.add_argument("--rel", type=float, default=0.0, help="jitter by this relative amount instead of one ulp")
    ap.add_argument("--seeds", type=int, default=1, help="also the range over seeds 0..N-1 on the reference")
    a = ap.parse_args(argv)
    if not (a.rel >= 0.0 and np.isfinite(a.rel)):
        ap.error(f"--rel must be a finite number >= 0, got {a.rel}")
    if a.seeds < 1:
        ap.error(f"--seeds must be a positive integer, got {a.seeds}")
    ref = load_reference(scene_source(a.scene), progress=False)[0]
    other = jittered(ref, rel=a.rel)
    truth = output_image(ref.radiance, scale=scale_of(ref))
    what = f"x (1 + {a.rel:g})" if a.rel > 0 else "1-ulp"
    print(f"{a.scene} at {a.pct:g}%: rel L1 on the reference -> on its {what} jitter (both scored against the "
          f"reference)" + (f"; range over seeds 0-{a.seeds - 1} on the reference" if a.seeds > 1 else ""))
    for spec in a.sampler or DEFAULT_SAMPLERS:
        x, y = (rel_l1_at(r, spec, a.pct, scored_against=truth) for r in (ref, other))
        line = f"  {spec:<24} {x:.4f} -> {y:.4f} ({y / x - 1:+.1%})"
        if a.seeds > 1:
            v = [x] + [rel_l1_at(ref, spec, a.pct, scored_against=truth, seed=k) for k in range(1, a.seeds)]
            line += f"   seeds: {min(v):.4f} - {max(v):.4f}"
        print(line)


if __name__ == "__main__":
    main()
