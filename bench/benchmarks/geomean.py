"""Per scene, a sampler's error against the best of the others at one checkpoint, and the geometric mean of the ratios.

Usage::

    python -m bench.benchmarks.geomean RUN_DIR [RUN_DIR ...] [--target dcm] [--others painter,adaptive,...]
        [--checkpoint 6] [--split tune|confirm]

Each value is the mean over the seeds of a run. ``--split`` keeps the scenes
of that half of ``bench/configs/split.toml``. A stand-in until a leaderboard
command exists; the ratio is ``target / min(others)`` per scene and metric.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from collections import defaultdict
from pathlib import Path

from bench.results import ok_rows, read_results

SPLIT = Path(__file__).resolve().parents[1] / "configs" / "split.toml"
OTHERS = ("painter", "adaptive", "stratified", "random")
METRICS = ("rel_l1", "flip")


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


def table(run_dirs, *, target="dcm", others=OTHERS, checkpoint=6.0, scenes=None):
    """Rows ``(scene, metric, target value, best other, its value, ratio)`` and ``{metric: geomean}``."""
    m = means(run_dirs, checkpoint)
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
            ratio = t / best if best > 0 else math.inf
            rows.append((s, metric, t, who, best, ratio))
            logs[metric].append(math.log(ratio))
    geo = {k: math.exp(sum(v) / len(v)) for k, v in logs.items()}
    return rows, geo


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.benchmarks.geomean", description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR")
    ap.add_argument("--target", default="dcm")
    ap.add_argument("--others", default=",".join(OTHERS))
    ap.add_argument("--checkpoint", type=float, default=6.0)
    ap.add_argument("--split", choices=("tune", "confirm"))
    a = ap.parse_args(argv)
    scenes = split_scenes(a.split) if a.split else None
    rows, geo = table(a.runs, target=a.target, others=tuple(a.others.split(",")), checkpoint=a.checkpoint,
                      scenes=scenes)
    print(f"{'scene':<16} {'metric':<7} {a.target:>10} {'best other':>12} {'value':>10} {'ratio':>7}")
    for s, metric, t, who, best, ratio in rows:
        print(f"{s:<16} {metric:<7} {t:>10.4f} {who:>12} {best:>10.4f} {ratio:>7.3f}")
    for metric, g in geo.items():
        wins = sum(1 for r in rows if r[1] == metric and r[5] < 1)
        n = sum(1 for r in rows if r[1] == metric)
        print(f"geomean ratio {metric}: {g:.3f}  (lowest on {wins} of {n} scenes)")


if __name__ == "__main__":
    main()
