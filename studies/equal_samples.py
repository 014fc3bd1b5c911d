"""Equal-samples tables of a run: rel L1 / FLIP / wall s per scene, sampler and checkpoint, the lowest in bold.

Usage::

    python -m studies.equal_samples RUN_DIR [RUN_DIR ...] [--sampler SPEC ...] [--checkpoints 2,6,20]
        [--method SPEC --peer SPEC]

Prints, in markdown, one table per scene (cells ``rel L1 / FLIP / wall s``,
``spent X%`` where a spp peer ended below its share of the reference's
samples), then who is lowest at each checkpoint, and with ``--method`` and
``--peer`` the ratio method / peer per scene in both metrics, the scenes
where the method is lower in both, and the geometric mean of the ratios
(plain, and with the references' noise floors as ``dcm-bench leaderboard``
counts them). Values are means over the seeds of the runs; later runs win
for the same (scene, sampler).
"""

from __future__ import annotations

import argparse
import math
from collections import Counter, defaultdict

from bench.store.results import ok_rows, read_results

from .geomean import floored_ratio, floors

METRICS = ("rel_l1", "flip")


def collect(run_dirs):
    """``{(scene, sampler, checkpoint): {column: seed mean}}`` over the runs' ok rows (later runs win)."""
    out = {}
    for d in run_dirs:
        acc = defaultdict(lambda: defaultdict(list))
        for r in ok_rows(read_results(d)):
            key = (r["scene"], r["sampler"], float(r["checkpoint_pct"]))
            for c in (*METRICS, "wall_s", "evaluated_pct"):
                v = r.get(c)
                if v is not None and math.isfinite(float(v)):
                    acc[key][c].append(float(v))
        for key, cols in acc.items():
            out[key] = {c: sum(v) / len(v) for c, v in cols.items()}
    return out


def scene_tables(data, *, samplers, checkpoints):
    """Markdown lines: one table per scene, then the count of lowest per checkpoint and metric."""
    scenes = sorted({k[0] for k in data}, key=lambda s: s.lower())
    lines, lowest = [], defaultdict(Counter)
    for scene in scenes:
        present = [s for s in samplers if any((scene, s, p) in data for p in checkpoints)]
        if not present:
            continue
        best = {}
        for p in checkpoints:
            for m in METRICS:
                vals = [(data[(scene, s, p)][m], s) for s in present if m in data.get((scene, s, p), {})]
                if vals:
                    best[(p, m)] = min(vals)[1]
                    lowest[(p, m)][min(vals)[1]] += 1
        lines += [f"### `{scene}`", "", "| sampler | " + " | ".join(f"{p:g}%: rel L1 / FLIP / wall s"
                                                                      for p in checkpoints) + " |",
                  "|---|" + "---|" * len(checkpoints)]
        for s in present:
            cells = []
            for p in checkpoints:
                d = data.get((scene, s, p))
                if d is None:
                    cells.append("")
                    continue
                a = f"{d['rel_l1']:.4f}"
                b = f"{d['flip']:.3f}"
                if best.get((p, "rel_l1")) == s:
                    a = f"**{a}**"
                if best.get((p, "flip")) == s:
                    b = f"**{b}**"
                cell = f"{a} / {b} / {d.get('wall_s', math.nan):.1f}"
                if d.get("evaluated_pct", p) < 0.99 * p:
                    cell += f" (spent {d['evaluated_pct']:.3g}%)"
                cells.append(cell)
            lines.append(f"| `{s}` | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["| share | lowest rel L1 (scenes) | lowest FLIP (scenes) |", "|---|---|---|"]
    for p in checkpoints:
        parts = [", ".join(f"`{s}` {n}" for s, n in lowest[(p, m)].most_common()) for m in METRICS]
        lines.append(f"| {p:g}% | {parts[0]} | {parts[1]} |")
    return lines


def ratios(data, fl, *, method, peer, checkpoints):
    """Markdown lines: method / peer per scene and checkpoint, wins in both metrics, geomeans plain and floored."""
    scenes = sorted({k[0] for k in data if k[1] == method}, key=lambda s: s.lower())
    lines = [f"`{method}` / `{peer}` (rel L1, FLIP; below 1: `{method}` lower):", "",
             "| scene | " + " | ".join(f"{p:g}%" for p in checkpoints) + " |", "|---|" + "---|" * len(checkpoints)]
    logs = defaultdict(list)
    wins = Counter()
    for scene in scenes:
        cells = []
        for p in checkpoints:
            a, b = data.get((scene, method, p)), data.get((scene, peer, p))
            if a is None or b is None:
                cells.append("")
                continue
            rs = []
            for m in METRICS:
                r = floored_ratio(a[m], b[m])
                rf = floored_ratio(a[m], b[m], fl.get((scene, m), 0.0))
                logs[(p, m, "plain")].append(math.log(r))
                logs[(p, m, "floor")].append(math.log(rf))
                rs.append(r)
            wins[p] += all(r < 1 for r in rs)
            cells.append(" / ".join(f"{r:.2f}" for r in rs))
        lines.append(f"| `{scene}` | " + " | ".join(cells) + " |")
    lines += ["", "| share | lower in both | geomean rel L1 | geomean FLIP | with noise floors: rel L1 | FLIP |",
              "|---|---|---|---|---|---|"]
    for p in checkpoints:
        n = len(logs[(p, "rel_l1", "plain")])
        if not n:
            continue
        g = [math.exp(sum(logs[(p, m, k)]) / n) for k in ("plain", "floor") for m in METRICS]
        lines.append(f"| {p:g}% | {wins[p]} of {n} | {g[0]:.3f} | {g[1]:.3f} | {g[2]:.3f} | {g[3]:.3f} |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.equal_samples", description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR")
    ap.add_argument("--sampler", action="append", help="rows, in this order (default: every sampler of the runs)")
    ap.add_argument("--checkpoints", default="2,6,20")
    ap.add_argument("--method", help="the sampler whose ratios to --peer are printed")
    ap.add_argument("--peer", action="append", help="peer of --method (repeatable)")
    a = ap.parse_args(argv)
    data = collect(a.runs)
    cps = [float(c) for c in a.checkpoints.split(",")]
    samplers = a.sampler or sorted({k[1] for k in data})
    print("\n".join(scene_tables(data, samplers=samplers, checkpoints=cps)))
    for peer in a.peer or ():
        print()
        print("\n".join(ratios(data, floors(a.runs), method=a.method, peer=peer, checkpoints=cps)))


if __name__ == "__main__":
    main()
