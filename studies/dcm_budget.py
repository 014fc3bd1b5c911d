"""Where DCM's budget goes and where the error is, by block luminance, at one checkpoint.

Usage::

    python -m studies.dcm_budget SCENE [--sampler SPEC] [--pct 6]

SCENE is a built-in name or a reference EXR. The elementary blocks are
split into quartiles of their reference luminance; for each, the share of
edge blocks, of the evaluated pixels and of the absolute error (work
image, summed over RGB) is printed, and the same for the smooth blocks and
for the edge blocks whose simplicity tests have not run yet (their
``edge`` column is their share of all blocks).
It reads the reference to score, so it is a diagnostic, not a sampler.
"""

from __future__ import annotations

import argparse

import numpy as np

from bench.run.registry import make_sampler
from bench.run.sources import load_reference, output_image, scale_of, scene_source
from dcm.contour import LUMA
from dcm.elements import SMOOTH
from oracle import PixelOracle


def budget_table(ref, spec="dcm", pct=6.0, seed=0):
    """Rows ``(label, edge share, budget share, L1 share)``, the output image's rel L1 and the sampler's counts."""
    oracle = PixelOracle(ref)
    s = make_sampler(spec)
    s.bind(oracle, seed=seed)
    s.run_to(int(round(pct / 100 * oracle.n_pixels)))
    img = s.reconstruct()
    scale = scale_of(ref)
    f, a = output_image(ref.radiance, scale=scale), output_image(img, scale=scale)
    rel = float(np.abs(f - a).sum() / np.abs(f).sum())
    y = ref.radiance @ LUMA
    err = np.abs(ref.radiance - img).sum(axis=-1)
    lv = s._levels[0]
    mask = oracle.mask
    stats = np.zeros((lv.n, 4))
    for i in range(lv.n):
        # half-open, so shared boundaries are counted once
        sl = (slice(lv.r0[i], max(lv.r1[i], lv.r0[i] + 1)), slice(lv.c0[i], max(lv.c1[i], lv.c0[i] + 1)))
        stats[i] = (y[sl].mean(), mask[sl].sum(), err[sl].sum(), lv.kind[i] != SMOOTH)
    used, tot = stats[:, 1].sum(), stats[:, 2].sum()
    q = np.digitize(stats[:, 0], np.quantile(stats[:, 0], [0.25, 0.5, 0.75]))
    rows = []
    for k, label in enumerate(("darkest quarter", "second", "third", "brightest quarter")):
        m = q == k
        rows.append((label, stats[m, 3].mean(), stats[m, 1].sum() / used, stats[m, 2].sum() / tot))
    m = stats[:, 3] == 0
    rows.append(("smooth blocks", m.mean(), stats[m, 1].sum() / used, stats[m, 2].sum() / tot))
    # edge blocks whose simplicity tests have not run yet: painted from their partial boundaries
    m = (stats[:, 3] == 1) & ~lv.tested & ~lv.complex
    rows.append(("untested edge", m.mean(), stats[m, 1].sum() / used, stats[m, 2].sum() / tot))
    return rows, rel, dict(s.counts)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.dcm_budget", description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--sampler", default="dcm")
    ap.add_argument("--pct", type=float, default=6.0)
    a = ap.parse_args(argv)
    ref = load_reference(scene_source(a.scene), progress=False)[0]
    rows, rel, counts = budget_table(ref, a.sampler, a.pct)
    print(f"{a.scene} {a.sampler} at {a.pct}%: rel L1 {rel:.4f}")
    print(f"{'8x8 blocks':<18} {'edge':>6} {'budget':>7} {'L1':>7}")
    for label, e, b, l1 in rows:
        print(f"{label:<18} {e:>6.2f} {b:>7.3f} {l1:>7.3f}")
    keys = ("edge_", "probed_", "probe_edge_", "peaks_", "dense_", "complex_", "express")
    print("counts:", ", ".join(f"{k}={v}" for k, v in counts.items() if k.startswith(keys)))


if __name__ == "__main__":
    main()
