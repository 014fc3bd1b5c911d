"""Where adaptive-spp puts its passes: mean passes per brightness band of the converged reference, on a noisy stack.

Run: ``python -m studies.adaptive_passes [--scene office --scene bath] [--passes 32] [--budget 16]
[--sampler adaptive-spp]``.

The sampler runs on the scene's cached noisy stack (K passes of 4 spp,
rendered once if absent) up to ``budget`` passes over every pixel; for each
band of ``R + G + B`` of the converged reference the script prints the share
of the pixels, their share of the radiance (what rel L1 on linear radiance
weighs) and the mean passes the sampler gave them. Cycles' error estimate
divides by ``sqrt(R + G + B)`` below 1 and by ``R + G + B`` above, so the bands
show whom that normalisation serves.
"""

from __future__ import annotations

import argparse

import numpy as np

from oracle.noisy import NoisyStackOracle

from bench.run.stacks import get_stack
from bench.run import registry

__all__ = ["passes_by_band", "main"]

BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 1.0), (1.0, 3.0), (3.0, np.inf))


def passes_by_band(stack, spec="adaptive-spp", *, budget, seed=0):
    """Run ``spec`` on a stack up to ``budget`` passes over every pixel and sum up its passes by brightness.

    Parameters
    ----------
    stack : NoisyStack
    spec : str
        An adaptive-spp spec.
    budget : float
        Passes over every pixel.

    Returns
    -------
    bands : list of dict
        ``low``, ``high``, ``pixels_pct``, ``radiance_pct``, ``mean_passes`` for each non-empty band.
    spent : float
        Passes over every pixel actually spent.
    """
    H, W = stack.shape
    unit = stack.spp_per_pass
    oracle = NoisyStackOracle(stack, sample_budget=int(budget * unit * H * W))
    sampler = registry.make_sampler(spec).bind(oracle, seed=seed)
    if not hasattr(sampler, "passes"):
        raise ValueError(f"{spec}: expected an adaptive-spp spec")
    while not sampler.finished:
        before = oracle.n_samples
        sampler.step(max(1, oracle.samples_remaining // unit))
        if oracle.n_samples == before:
            break
    passes = sampler.passes
    total = stack.reference.sum(axis=-1)
    out = []
    for lo, hi in BANDS:
        m = (total >= lo) & (total < hi)
        if m.any():
            out.append({"low": lo, "high": hi, "pixels_pct": 100.0 * m.mean(),
                        "radiance_pct": 100.0 * total[m].sum() / total.sum(), "mean_passes": float(passes[m].mean())})
    return out, oracle.n_samples / (unit * H * W)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", help="built-in scene (repeatable; default office and bath)")
    ap.add_argument("--passes", type=int, default=32, help="K, passes of 4 spp in the stack (default 32)")
    ap.add_argument("--budget", type=float, default=16, help="budget in passes over every pixel (default 16)")
    ap.add_argument("--sampler", default="adaptive-spp", help="adaptive-spp spec (default adaptive-spp)")
    args = ap.parse_args(argv)
    for scene in args.scene or ["office", "bath"]:
        stack, _ = get_stack(scene, passes=args.passes, spp_per_pass=4)
        bands, spent = passes_by_band(stack, args.sampler, budget=args.budget)
        print(f"{scene}: {args.sampler} at {args.budget:g} of K={args.passes} passes (spent {spent:.2f})")
        for b in bands:
            print(f"  R+G+B in [{b['low']:g}, {b['high']:g}): {b['pixels_pct']:5.1f}% of the pixels, "
                  f"{b['radiance_pct']:5.1f}% of the radiance, {b['mean_passes']:5.1f} passes on average")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
