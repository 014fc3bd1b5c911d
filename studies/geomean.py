"""Per scene, a sampler's error against the best of the others at one checkpoint, and the geometric mean of the ratios.

Usage::

    python -m studies.geomean RUN_DIR [RUN_DIR ...] [--target dcm] [--others painter,adaptive,...]
        [--checkpoint 6] [--split tune|confirm] [--curve 2,4,6,8,10,15,20,30]

Each value is the mean over the seeds of a run. ``--split`` keeps the scenes
of that half of ``bench/configs/split.toml``. The ratio is ``target /
min(others)`` per scene and metric, with errors below the reference's noise
floor (``references.json``) counted as the floor, as ``dcm-bench
leaderboard`` does: below it no difference can be told from the reference's
own Monte Carlo error, so two such errors are a tie (ratio 1), not a ratio
of two noises. ``dcm-bench leaderboard`` divides by the best of all
samplers, the target included; this divides by the best of the others, so
a ratio below 1 is a win. ``--curve`` prints, instead of one checkpoint's
rows, the geometric mean and the worst scene at each of several
checkpoints, as measured and with the floor (issue 24's target table), and
at which of them the target holds (geomean <= 1 and worst <= 1.25).
"""

from __future__ import annotations

import argparse
import math
import tomllib
from collections import defaultdict
from pathlib import Path

from bench.store.results import ok_rows, read_results
from bench.store.rundir import read_floors

SPLIT = Path(__file__).resolve().parents[1] / "bench" / "configs" / "split.toml"
OTHERS = ("painter", "adaptive", "stratified", "random")
METRICS = ("rel_l1", "flip")
# issue 24's target at each checkpoint and metric: the geomean ratio at most 1, the worst scene at most 1.25
GEOMEAN_MAX, WORST_MAX = 1.0, 1.25


def meets_target(geomean, worst):
    """Issue 24's target on one checkpoint and metric, judged on the cells as printed (two decimals)."""
    return round(geomean, 2) <= GEOMEAN_MAX and round(worst, 2) <= WORST_MAX


def split_scenes(half, path=SPLIT):
    """Scene names (file stems for EXR paths) of ``half`` ('tune' or 'confirm') of the split."""
    with open(path, "rb") as fh:
        table = tomllib.load(fh)["matrix"][half]
    return [Path(s).stem if s.lower().endswith((".exr", ".xml")) else s for s in table["scenes"]]


def means(run_dirs, checkpoint):
    """``{(scene, sampler, metric): seed mean}`` at ``checkpoint`` percent."""
    acc = defaultdict(list)
    for d in run_dirs:
        for r in ok_rows(read_results(d)):
            if abs(r["checkpoint_pct"] - checkpoint) > 1e-9:
                continue
            for m in METRICS:
                v = r.get(m)
                if v is not None and math.isfinite(v):
                    acc[(r["scene"], r["sampler"], m)].append(v)
    return {k: sum(v) / len(v) for k, v in acc.items()}


def floors(run_dirs):
    """``{(scene, metric): noise floor}`` of the references of the runs (later runs win)."""
    return {(scene, metric): v for d in run_dirs for scene, fl in read_floors(d).items()
            for metric, v in fl.items() if v > 0}


def floored_ratio(value, other, floor=0.0):
    """``value / other`` with each error below ``floor`` counted as the floor (inf if both are 0)."""
    lo = max(other, floor)
    return max(value, floor) / lo if lo > 0 else math.inf


def table(run_dirs, *, target="dcm", others=OTHERS, checkpoint=6.0, scenes=None, use_floor=True):
    """Rows ``(scene, metric, target value, best other, its value, ratio, floored)`` and ``{metric: geomean}``.

    ``floored``: the floor, where it raised either value (``use_floor``), else 0.
    The geomean leaves out the rows of ratio 0: the target exact where the
    best other is not, which a noise floor rules out, so only on a scene
    without one (or with ``use_floor=False``).
    """
    m = means(run_dirs, checkpoint)
    fl = floors(run_dirs) if use_floor else {}
    all_scenes = sorted({k[0] for k in m})
    if scenes is not None:
        all_scenes = [s for s in scenes if s in all_scenes]
    rows, logs = [], defaultdict(list)
    for s in all_scenes:
        for metric in METRICS:
            t = m.get((s, target, metric))
            cand = [(m[(s, o, metric)], o) for o in others if (s, o, metric) in m]
            if t is None or not cand:
                continue
            best, who = min(cand)
            f = fl.get((s, metric), 0.0)
            ratio = floored_ratio(t, best, f)
            rows.append((s, metric, t, who, best, ratio, f if min(t, best) < f else 0.0))
            if ratio > 0:  # 0: the target is exact where the best other is not; no log, counted by the callers
                logs[metric].append(math.log(ratio))
    geo = {k: math.exp(sum(v) / len(v)) for k, v in logs.items()}
    return rows, geo


def curve(run_dirs, checkpoints, *, target="dcm", others=OTHERS, scenes=None):
    """Markdown lines: geomean and worst scene per checkpoint and metric, as measured and with the noise floor."""
    lines = []
    for use_floor in (False, True):
        ratios = defaultdict(dict)
        for c in checkpoints:
            rows, _ = table(run_dirs, target=target, others=others, checkpoint=c, scenes=scenes, use_floor=use_floor)
            for s, metric, *_, ratio, _f in rows:
                ratios[s, c][metric] = ratio
        lines += target_lines("with the noise-floor rule" if use_floor else "as measured", ratios, pcts=checkpoints)
    return lines


def target_lines(title, ratios, *, pcts=None):
    """Markdown lines under ``title``: the geomean and worst scene of ``{(scene, pct): {metric: ratio}}``, and the target.

    The table of :func:`curve`, also for ratios that a study computed itself
    (``studies.clairvoyant --summary``, ``studies.coverage_after``). Ratios of
    0 (exact where the best other is not) are left out of the geomean and
    counted beside it; a metric exact on every scene has no geomean, and
    meets the target. ``pcts`` (default: those of ``ratios``) are the columns.
    """
    pcts = sorted({p for _, p in ratios}) if pcts is None else list(pcts)
    n_scenes = len({s for s, _ in ratios})
    lines = [f"{title} ({n_scenes} scene{'s' if n_scenes != 1 else ''})", "",
             "| | " + " | ".join(f"{p:g}%" for p in pcts) + " |", "|---|" + "---|" * len(pcts)]
    met = {p: [] for p in pcts}
    for m in METRICS:
        geos, worst = [], []
        for p in pcts:
            mine = {s: r[m] for (s, q), r in ratios.items() if q == p and m in r}
            vals = {s: v for s, v in mine.items() if v > 0}
            if not vals:
                geos.append("")
                worst.append("")
                if mine:  # exact on every scene
                    met[p].append(m)
                continue
            g = math.exp(sum(math.log(v) for v in vals.values()) / len(vals))
            w = max(vals, key=vals.get)
            exact = len(mine) - len(vals)
            geos.append(f"{g:.2f} (+{exact} exact)" if exact else f"{g:.2f}")
            worst.append(f"{vals[w]:.2f} ({w})")
            if meets_target(g, vals[w]):
                met[p].append(m)
        lines.append(f"| {m}, geomean | " + " | ".join(geos) + " |")
        lines.append(f"| {m}, worst | " + " | ".join(worst) + " |")
    lines.append("| target met | " + " | ".join(" + ".join(met[p]) or "no" for p in pcts) + " |")
    n = sum(len(v) for v in met.values())
    return lines + ["", f"target met (geomean <= {GEOMEAN_MAX:g} and worst <= {WORST_MAX:g}) in {n} of "
                        f"{len(METRICS) * len(pcts)} checkpoint-metric cells", ""]


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.geomean", description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR")
    ap.add_argument("--target", default="dcm")
    ap.add_argument("--others", default=",".join(OTHERS))
    ap.add_argument("--checkpoint", type=float, default=6.0)
    ap.add_argument("--split", choices=("tune", "confirm"))
    ap.add_argument("--no-floor", action="store_true", help="plain ratios, ignoring the references' noise floors")
    ap.add_argument("--curve", metavar="CHECKPOINTS", help="geomean and worst scene at each of these checkpoints")
    a = ap.parse_args(argv)
    scenes = split_scenes(a.split) if a.split else None
    if a.curve:
        cps = [float(c) for c in a.curve.split(",")]
        print("\n".join(curve(a.runs, cps, target=a.target, others=tuple(a.others.split(",")), scenes=scenes)))
        return
    rows, geo = table(a.runs, target=a.target, others=tuple(a.others.split(",")), checkpoint=a.checkpoint,
                      scenes=scenes, use_floor=not a.no_floor)
    print(f"{'scene':<16} {'metric':<7} {a.target:>10} {'best other':>12} {'value':>10} {'ratio':>7}")
    for s, metric, t, who, best, ratio, f in rows:
        note = f"  (noise floor {f:.4g})" if f else ""
        print(f"{s:<16} {metric:<7} {t:>10.4f} {who:>12} {best:>10.4f} {ratio:>7.3f}{note}")
    for metric, g in geo.items():
        wins = sum(1 for r in rows if r[1] == metric and r[5] < 1)
        n = sum(1 for r in rows if r[1] == metric)
        exact = sum(1 for r in rows if r[1] == metric and r[5] == 0)
        also = f"; exact on {exact} of them, left out of the geomean" if exact else ""
        print(f"geomean ratio {metric}: {g:.3f}  (lowest on {wins} of {n} scenes{also})")


if __name__ == "__main__":
    main()
