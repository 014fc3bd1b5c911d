"""Pure coverage after DCM's first pixels: DCM's schedule to a switch, then stratified's order, against a run's peers.

Run: ``python -m studies.coverage_after RUN_DIR --scene S [--scene S ...] [--switch 6]
[--checkpoints 10,15,20,30]``.

For each scene, ``dcm`` (seed 0) runs to ``switch`` percent of the pixels.
The unevaluated pixels of stratified's order (:func:`baselines.stratified.stratified_order`,
seed 0) are then added up to each checkpoint, and three images of the same pixels
are scored against the best of painter, adaptive, stratified and random in
``RUN_DIR``, with the noise-floor rule of :mod:`studies.geomean`:

- ``delaunay``: one Delaunay-linear fill over all of them, stratified's own
  reconstruction;
- ``tail``: DCM's image at the switch corrected by the interpolated residuals,
  as ``dcm[tail=...]`` does by default (pull-push, relative residuals);
- ``tail, linear``: the same with a Delaunay fill of additive residuals.

So it separates what DCM's pixels before the switch cost from where the
rest of the budget goes: the tail's own draw spends it where DCM's image is
most wrong, this spends it as evenly as stratified does. It reads the
reference, so it is a diagnostic and not a sampler.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from baselines.stratified import stratified_order
from bench.measure.metrics import compute_metrics
from bench.run.config import parse_checkpoints
from bench.run.registry import make_sampler
from bench.run.sources import load_reference, output_image, scale_of, scene_source
from dcm.tail import residual_image
from oracle import PixelOracle
from oracle.reconstruct import linear_fill
from studies.geomean import METRICS, OTHERS, floored_ratio, floors, means, target_lines

__all__ = ["coverage_after", "main"]

FILLS = ("delaunay", "tail", "tail, linear")


def coverage_after(ref, checkpoints, *, switch=6.0, scale=1, seed=0):
    """Errors of DCM's pixels to ``switch`` percent followed by stratified's order, per fill and checkpoint.

    Parameters
    ----------
    ref : oracle.Reference
        The scene's reference: DCM sees it through the oracle, the rest reads
        its work image directly.
    checkpoints : str or sequence of float
        Percentages of the work-image pixels, each above ``switch``.
    switch : float, keyword-only
        Percentage of the pixels that DCM's schedule chooses.
    scale : int, keyword-only
        Filter-down factor from work to output image before scoring.
    seed : int, keyword-only
        Seed of ``dcm`` and of the stratified order.

    Returns
    -------
    rows : list of dict
        One per checkpoint and fill: ``evaluated_pct``, ``fill``,
        ``n_evaluated``, ``n_dcm`` (DCM's pixels, all of them in the set) and
        the output image's ``rel_l1`` and ``flip``.
    """
    img = ref.radiance
    pts = parse_checkpoints(checkpoints)
    if not 0 < switch < min(pts):
        raise ValueError(f"switch must be above 0 and below every checkpoint, got {switch!r} for {pts}")
    H, W = img.shape[:2]
    oracle = PixelOracle(ref)
    dcm = make_sampler("dcm")
    dcm.bind(oracle, seed=seed)
    dcm.run_to(max(1, int(round(switch / 100 * H * W))))
    base, first = dcm.reconstruct(), oracle.mask.copy()
    order = stratified_order((H, W), np.random.default_rng(seed))[0]
    rest = order[~first.ravel()[order]]
    ref_out = output_image(img, scale=scale)
    out = []
    for p in pts:
        mask = first.copy()
        mask.ravel()[rest[: max(0, int(round(p / 100 * H * W)) - int(first.sum()))]] = True
        vals = np.where(mask[..., None], img, 0).astype(np.float32)
        r, c = np.nonzero(mask)
        images = {"delaunay": linear_fill(r, c, img[r, c], (H, W)),
                  "tail": residual_image(base, vals, mask, fill="pullpush", gain=True),
                  "tail, linear": residual_image(base, vals, mask, fill="linear", gain=False)}
        for fill, approx in images.items():
            m = compute_metrics(ref_out, output_image(approx, scale=scale), names=METRICS)
            out.append({"evaluated_pct": p, "fill": fill, "n_evaluated": int(mask.sum()), "n_dcm": int(first.sum()),
                        **{k: float(v) for k, v in m.items()}})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.coverage_after", description=__doc__.splitlines()[0])
    ap.add_argument("run", metavar="RUN_DIR", help="a run with painter, adaptive, stratified and random on the scenes")
    ap.add_argument("--scene", action="append", required=True, help="built-in name or .exr/.xml path (repeatable)")
    ap.add_argument("--quality", default="default")
    ap.add_argument("--switch", type=float, default=6.0, help="percentage of the pixels DCM chooses (default 6)")
    ap.add_argument("--checkpoints", default="10,15,20,30", help="comma-separated percentages (default 10,15,20,30)")
    a = ap.parse_args(argv)
    try:
        pts = parse_checkpoints(a.checkpoints)
        sources = [scene_source(s, quality=a.quality) for s in a.scene]
    except (ValueError, OSError) as e:
        ap.error(str(e))
    peers = {p: means([a.run], p) for p in pts}
    fl = floors([a.run])
    ratios = {f: {} for f in FILLS}
    for src in sources:
        missing = [(o, p) for p in pts for o in OTHERS if (src.label, o, "rel_l1") not in peers[p]]
        if missing:
            ap.error(f"{a.run} has no rows of {missing[0][0]} on {src.label} at {missing[0][1]:g}%")
        ref, _ = load_reference(src, progress=True)
        print(f"{src.label}: dcm to {a.switch:g}%, then stratified's order ...", file=sys.stderr, flush=True)
        try:
            rows = coverage_after(ref, pts, switch=a.switch, scale=scale_of(ref))
        except ValueError as e:
            ap.error(str(e))
        for row in rows:
            p = row["evaluated_pct"]
            ratios[row["fill"]][src.label, p] = {
                m: floored_ratio(row[m], min(peers[p][src.label, o, m] for o in OTHERS), fl.get((src.label, m), 0.0))
                for m in METRICS}
        for fill in FILLS:
            cells = "  ".join(f"{p:g}% {ratios[fill][src.label, p]['rel_l1']:.2f}/{ratios[fill][src.label, p]['flip']:.2f}"
                              for p in pts)
            print(f"{src.label:<16} {fill:<13} {cells}   (rel L1 / FLIP over the best peer)")
    print()
    for fill in FILLS:
        print("\n".join(target_lines(f"dcm to {a.switch:g}%, then stratified's order; fill: {fill}", ratios[fill])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
