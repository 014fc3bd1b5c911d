"""How low the error can go at a pixel budget: a clairvoyant greedy sampler beside DCM, on one reference.

Run: ``python -m studies.clairvoyant [--scene office --scene museum] [--quality default]
[--checkpoints 4,6,8] [--rounds 200] [--grid 8] [--spread 0,0.5] [--sampler dcm --sampler painter ...]
[--json F]``, and ``python -m studies.clairvoyant --summary F [F ...]`` for a suite's tables of issue 24's
target from such files (:func:`probe_suite`).

The clairvoyant sampler reads the reference, which no sampler may do, so it
is a diagnostic and never registered. It starts from the corner grid of
DCM's regular subdivision (every 8th row and column and the last ones) and
then, in ``rounds`` equal batches, evaluates the unevaluated pixels where the
current Delaunay-linear reconstruction is furthest from the reference. It is
not a proof of a lower bound (a better interpolant on the same pixels could
do better), but no sampler that only sees what it evaluated can choose its
pixels better than by the true error, so when DCM's figures sit above the
paper's and so do the clairvoyant's, the scene at that size is harder than
the paper's, not DCM worse than Guo's.

``spread`` gives a share of each batch to the unevaluated pixels furthest
from an evaluated one instead (farthest-point coverage, the placement of a
lattice or of stratified sampling). Its greedy half follows L1, its spread
half the gaps FLIP sees, so a sweep of ``spread`` from 0 to 1 traces what a
placement that knows the answer can buy in one metric for the other
(docs/results/curve-diagnosis.md, "How far the target is, with the answer known").
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from oracle.errors import ConfigError
from oracle.io.files import atomic_write_text
from oracle.reconstruct import linear_fill

from bench.measure.metrics import compute_metrics
from bench.run.config import parse_checkpoints
from bench.run.registry import make_sampler
from bench.run.single import run_one
from bench.run.sources import load_reference, output_image, reference_floor, scale_of, scene_source
from dcm.tail import farthest_points
from studies.geomean import METRICS, OTHERS, floored_ratio, target_lines

__all__ = ["clairvoyant_series", "probe_suite", "main"]

_METRICS = ("rel_l1", "rel_l2", "flip")


def _corner_grid(shape, step):
    H, W = shape
    mask = np.zeros(shape, bool)
    rows = np.unique(np.r_[np.arange(0, H, step), H - 1])
    cols = np.unique(np.r_[np.arange(0, W, step), W - 1])
    mask[np.ix_(rows, cols)] = True
    return mask


def clairvoyant_series(image, checkpoints, *, rounds=200, grid=8, scale=1, spread=0.0):
    """Errors of the clairvoyant greedy sampler at each checkpoint.

    Parameters
    ----------
    image : (M, N, 3) float32 ndarray
        The reference work image, read directly.
    checkpoints : str or sequence of float
        Percentages of the work-image pixels, in ``(0, 100]``
        (:func:`bench.run.config.parse_checkpoints`).
    rounds : int, keyword-only
        Equal batches from the starting grid to the largest checkpoint; more
        rounds are greedier (200 and 400 differ by 0.0006 in rel L1 at 6 % on
        office at default quality).
    grid : int, keyword-only
        Spacing of the starting corner grid (DCM's elementary block size).
    scale : int, keyword-only
        Filter-down factor from work to output image before scoring.
    spread : float, keyword-only
        Share in ``[0, 1]`` of each batch given to the unevaluated pixels
        furthest from an evaluated one (the rest goes to the largest L1
        error); 0 is the plain greedy probe, 1 farthest-point coverage.

    Returns
    -------
    rows : list of dict
        One per checkpoint: ``evaluated_pct``, ``n_evaluated`` and the output
        image's ``rel_l1``, ``rel_l2`` and ``flip`` (the greedy choice follows
        L1 only, so its FLIP is no bound). A checkpoint below the starting
        grid is scored on the first ``n`` pixels of the grid in raster order.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.float32:
        raise ValueError(f"image must be an (M, N, 3) float32 array, got shape {img.shape} and dtype {img.dtype}")
    if not np.isfinite(img).all():
        raise ValueError("image has non-finite values")
    if int(rounds) != rounds or rounds < 1:
        raise ValueError(f"rounds must be a positive integer, got {rounds!r}")
    if int(grid) != grid or grid < 1:
        raise ValueError(f"grid must be a positive integer, got {grid!r}")
    if not 0.0 <= spread <= 1.0:
        raise ValueError(f"spread must be in [0, 1], got {spread!r}")
    pts = parse_checkpoints(checkpoints)
    H, W = img.shape[:2]
    total = H * W
    target = {p: min(total, max(1, int(round(p / 100 * total)))) for p in pts}
    ref_out = output_image(img, scale=scale)

    def score(mask, p):
        r, c = np.nonzero(mask)
        approx = linear_fill(r, c, img[r, c], (H, W))
        m = compute_metrics(ref_out, output_image(approx, scale=scale), names=_METRICS)
        return {"evaluated_pct": p, "n_evaluated": int(r.size), **{k: float(v) for k, v in m.items()}}

    start = _corner_grid((H, W), int(grid))
    n0 = int(start.sum())
    out = []
    for p in pts:
        if target[p] <= n0:
            flat = np.flatnonzero(start)[: target[p]]
            m = np.zeros((H, W), bool)
            m.ravel()[flat] = True
            out.append(score(m, p))
    later = [p for p in pts if target[p] > n0]
    if not later:
        return out
    mask = start.copy()
    n_max = target[later[-1]]
    batch = max(1, -(-(n_max - n0) // int(rounds)))
    n = n0
    for p in later:
        while n < target[p]:
            r, c = np.nonzero(mask)
            err = np.abs(linear_fill(r, c, img[r, c], (H, W)) - img).sum(axis=-1)
            err[mask] = -1.0
            k = int(min(batch, target[p] - n))
            k_far = int(round(spread * k))
            if k > k_far:
                mask.ravel()[np.argpartition(err.ravel(), -(k - k_far))[-(k - k_far):]] = True
            if k_far:
                mask.ravel()[farthest_points(mask, k_far)] = True
            n += k
        out.append(score(mask, p))
    return out


def _ratios(row, prefix, others):
    """``{metric: ratio}`` of the ``prefix`` errors of a JSON row to the best of ``others``, with the floor rule."""
    return {m: floored_ratio(row[prefix + m], min(row[f"{o}_{m}"] for o in others), row.get(f"floor_{m}") or 0.0)
            for m in METRICS}


def probe_suite(rows, *, others=OTHERS):
    """Markdown lines: a suite's standing of the probe against the best of ``others``, as issue 24 counts it.

    Parameters
    ----------
    rows : list of dict
        Rows of ``--json`` files, of one or more scenes and spreads; a later
        row of the same scene, spread and checkpoint replaces an earlier one.
        Each must hold the errors of every sampler of ``others``.
    others : sequence of str, keyword-only
        The peers; the ratio is to the best of them, with the noise-floor rule.

    Returns
    -------
    lines : list of str
        One table per spread, over the scenes probed at it; one with the
        spread chosen per scene and checkpoint with the answer known (the
        one whose larger ratio is the smaller), which no placement rule
        could choose; and one for ``dcm`` when it was scored beside the probe.
    """
    probe, dcm = {}, {}
    for r in rows:
        miss = [o for o in others if f"{o}_rel_l1" not in r]
        if miss:
            raise ValueError(f"{r['scene']}: the rows have no errors of {miss}; run the probe with --sampler for each")
        key = (r["scene"], float(r["evaluated_pct"]))
        probe[(float(r["spread"]),) + key] = _ratios(r, "", others)
        if "dcm_rel_l1" in r:
            dcm[key] = _ratios(r, "dcm_", others)
    if not probe:
        raise ValueError("no probe rows to summarize")
    lines = []
    for sp in sorted({k[0] for k in probe}):
        lines += target_lines(f"clairvoyant, spread {sp:g}", {k[1:]: v for k, v in probe.items() if k[0] == sp})
    best = {}
    for (_, s, p), v in probe.items():
        if (s, p) not in best or max(v.values()) < max(best[s, p].values()):
            best[s, p] = v
    lines += target_lines("clairvoyant, the best spread of each scene and checkpoint", best)
    if dcm:
        lines += target_lines("dcm, scored beside it", dcm)
    return lines


def _sampler_series(ref, checkpoints, spec, *, scale, label):
    """The runner's own scoring of ``spec`` (seed 0) at ``checkpoints``: one dict of metrics each."""
    rows = run_one(ref, spec, 0, checkpoints, scene=label, scale=scale)
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        raise RuntimeError(f"{spec} on {label}: {bad[0]['error']}")
    return [{k: float(r[k]) for k in _METRICS} for r in rows]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", action="append", help="built-in name or .exr/.xml path (repeatable; default office, museum)")
    ap.add_argument("--quality", default="default")
    ap.add_argument("--checkpoints", default="4,6,8", help="comma-separated percentages (default 4,6,8)")
    ap.add_argument("--rounds", type=int, default=200)
    ap.add_argument("--grid", type=int, default=8, help="spacing of the starting corner grid (default 8, DCM's)")
    ap.add_argument("--spread", default="0",
                    help="comma-separated shares in [0, 1] of each batch given to the pixels furthest from an "
                         "evaluated one; one probe each (default 0, the plain greedy probe)")
    ap.add_argument("--sampler", action="append", help="sampler scored beside it, seed 0 (repeatable; default dcm)")
    ap.add_argument("--best-of", help="comma-separated named samplers that the last column compares the probe with "
                                      "(default: all of them)")
    ap.add_argument("--json", help="also write the rows to this JSON file (rewritten after each scene)")
    ap.add_argument("--summary", nargs="+", metavar="JSON",
                    help="probe nothing: print the suite tables of issue 24's target from these --json files "
                         "(they need painter, adaptive, stratified and random scored beside the probe)")
    args = ap.parse_args(argv)
    if args.summary:
        rows = []
        for path in args.summary:
            try:
                with open(path, encoding="utf-8") as f:
                    rows += json.load(f)
            except (OSError, ValueError) as e:
                ap.error(f"--summary: {path}: {e}")
        try:
            print("\n".join(probe_suite(rows)))
        except (KeyError, ValueError) as e:
            ap.error(f"--summary: {e}")
        return 0
    try:
        pts = parse_checkpoints(args.checkpoints)
    except ValueError as e:
        ap.error(f"--checkpoints: {e}")
    if args.rounds < 1:
        ap.error(f"--rounds must be a positive integer, got {args.rounds}")
    if args.grid < 1:
        ap.error(f"--grid must be a positive integer, got {args.grid}")
    try:
        spreads = [float(v) for v in args.spread.split(",")]
    except ValueError:
        ap.error(f"--spread: comma-separated numbers in [0, 1], got {args.spread!r}")
    if not all(0.0 <= v <= 1.0 for v in spreads):
        ap.error(f"--spread: every share must be in [0, 1], got {args.spread!r}")
    spreads = list(dict.fromkeys(spreads))
    specs = args.sampler or ["dcm"]
    for spec in specs:
        try:
            make_sampler(spec)
        except (ConfigError, ValueError) as e:
            ap.error(f"--sampler: {e}")
    best_of = specs if args.best_of is None else args.best_of.split(",")
    if not set(best_of) <= set(specs):
        ap.error(f"--best-of: {sorted(set(best_of) - set(specs))} not among the --sampler specs {specs}")
    try:
        sources = [scene_source(s, quality=args.quality) for s in (args.scene or ["office", "museum"])]
    except (ValueError, OSError) as e:
        ap.error(str(e))
    rows = []
    for src in sources:
        ref, _ = load_reference(src, progress=True)
        scale = scale_of(ref)
        H, W = ref.shape
        clairs = {}
        for spread in spreads:
            print(f"{src.label} ({H}x{W} work px, output / {scale}): clairvoyant greedy, {args.rounds} rounds, "
                  f"spread {spread:g} ...", file=sys.stderr, flush=True)
            clairs[spread] = clairvoyant_series(ref.radiance, pts, rounds=args.rounds, grid=args.grid, scale=scale,
                                                spread=spread)
        series = {}
        for spec in specs:
            print(f"{src.label}: {spec} (seed 0) ...", file=sys.stderr, flush=True)
            series[spec] = _sampler_series(ref, pts, spec, scale=scale, label=src.label)
        floor = reference_floor(ref, scale=scale, names=_METRICS)
        fl = "n/a" if floor is None else "/".join(f"{floor[k]:.4f}" for k in _METRICS)

        def trio(m):
            return "/".join(f"{m[k]:.4f}" for k in _METRICS)

        for spread, clair in clairs.items():
            print(f"\n{src.label}, {H}x{W}, grid {args.grid}, spread {spread:g}, noise floor (rel L1/L2/FLIP) {fl}")
            print(f"{'pct':>5}  {'clairvoyant L1/L2/FLIP':>22}"
                  + "".join(f"  {spec + ' L1/L2/FLIP':>22}" for spec in specs)
                  + "".join(f"  {spec} / clairvoyant (L1)" for spec in specs)
                  + f"  clairvoyant / best of {','.join(best_of)} (L1, FLIP, floor rule)"
                  + "".join(f"  {spec} / best (L1, FLIP)" for spec in specs if spec not in best_of))
            for i, c in enumerate(clair):
                line = f"{c['evaluated_pct']:5g}  {trio(c):>22}"
                line += "".join(f"  {trio(series[spec][i]):>22}" for spec in specs)
                line += "".join(f"  {series[spec][i]['rel_l1'] / max(c['rel_l1'], 1e-12):.2f}" for spec in specs)
                best = {k: min(series[spec][i][k] for spec in best_of) for k in ("rel_l1", "flip")}

                def vs_best(m):
                    # the leaderboard's rule: below the reference's noise floor two errors are a tie
                    return ", ".join(f"{floored_ratio(m[k], best[k], floor[k] if floor else 0.0):.2f}"
                                     for k in ("rel_l1", "flip"))

                line += f"  {vs_best(c)}" + "".join(f"  {vs_best(series[spec][i])}" for spec in specs
                                                    if spec not in best_of)
                print(line)
                row = {"scene": src.label, "quality": src.quality, "work_shape": [H, W], "rounds": args.rounds,
                       "grid": args.grid, "spread": spread, **c}
                for spec in specs:
                    row.update({f"{spec}_{k}": series[spec][i][k] for k in _METRICS})
                for k in _METRICS:
                    row[f"floor_{k}"] = None if floor is None else floor[k]
                rows.append(row)
        if args.json:
            # after every scene: a long run that is interrupted keeps the scenes it finished
            atomic_write_text(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
