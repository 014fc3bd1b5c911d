"""The office-like synthetic image (polygons, smooth shading, thin lines, a highlight) and the baselines' ordering on it.

Run as a script to print the measurements quoted in the baselines report::

    python tests/test_baselines_scene.py [rows cols [spec,spec,... [fraction,fraction,...]]]

Times are process CPU seconds (the machine is shared, wall time is not).
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from oracle.core import PixelOracle, Reference


def rel_l1(a, b):
    return float(np.abs(a - b).sum() / np.abs(b).sum())


def run_spec(spec, ref, frac, *, seed=0):
    from bench.run.registry import make_sampler

    oracle = PixelOracle(ref)
    s = make_sampler(spec).bind(oracle, seed=seed)
    t0 = time.process_time()
    s.run_to(int(round(frac * oracle.n_pixels)))
    t1 = time.process_time()
    img = s.reconstruct()
    t2 = time.process_time()
    return rel_l1(img, ref.radiance), oracle.n_evaluated, t1 - t0, t2 - t1


@pytest.fixture(scope="module")
def scene(office_like):
    return Reference(office_like((96, 144), seed=3))


def test_scene_is_hdr_and_has_detail(scene):
    rad = scene.radiance
    assert rad.dtype == np.float32 and np.isfinite(rad).all()
    assert rad.max() > 5 and rad.min() >= 0
    # Enough edges that sampling matters: many strong horizontal differences.
    assert np.mean(np.abs(np.diff(rad[..., 1], axis=1)) > 0.1) > 0.01


@pytest.mark.parametrize("spec, floor", [("painter", "random"), ("adaptive", "random"), ("stratified", "random+linear")])
def test_baselines_beat_random_at_six_percent(scene, spec, floor):
    # Stratified is judged against random samples under the same (linear) reconstruction:
    # its claim is better placement. Means over three seeds: one seed is noisy at this size.
    n = int(round(0.06 * scene.radiance.shape[0] * scene.radiance.shape[1]))
    errs = [run_spec(spec, scene, 0.06, seed=s) for s in range(3)]
    assert all(e[1] == n for e in errs)
    err_floor = np.mean([run_spec(floor, scene, 0.06, seed=s)[0] for s in range(3)])
    assert np.mean([e[0] for e in errs]) < 0.95 * err_floor


if __name__ == "__main__":
    # run as a script, outside pytest: tests/ is on sys.path
    from conftest import make_office_like

    H, W = (int(sys.argv[1]), int(sys.argv[2])) if len(sys.argv) > 2 else (400, 600)
    fracs = [float(f) for f in sys.argv[4].split(",")] if len(sys.argv) > 4 else [0.016, 0.06, 0.10]
    specs = sys.argv[3].split(",") if len(sys.argv) > 3 else [
        "random", "stratified", "adaptive", "painter", "painter[recon=leaf]", "painter+linear",
    ]
    ref = Reference(make_office_like((H, W), seed=3))
    for spec in specs:
        for frac in fracs:
            err, n, ts, tr = run_spec(spec, ref, frac)
            print(f"{spec:24s} {100 * frac:5.1f}%  n={n:7d}  relL1={err:.4f}  cpu: step={ts:6.3f}s  reconstruct={tr:6.3f}s")
