"""A leaderboard across the scenes of a run: per metric and checkpoint, who wins, by how much, and at what cost.

For one metric and checkpoint, each scene ranks the samplers by their mean
over seeds. Two samplers **tie** on a scene when their ranges over seeds
(min to max) overlap, or when their means differ by no more than the
reference's noise floor (``references.json``: the metric between the
reference and its own half renders, so no difference below it can be told
apart from the reference's own Monte Carlo error). A sampler's rank on a
scene is 1 + the number of samplers strictly better than it (better and not
tied); the samplers of rank 1 are the scene's winners and share its win
(two winners get half each). Per sampler over the scenes:

``wins``
    scenes won, ties shared;
``mean_rank``
    mean of its ranks;
``geomean_ratio_to_best``
    geometric mean over scenes of its error divided by the scene's lowest
    error (1 = best everywhere). Errors below the noise floor count as the
    floor; a scene whose best error is exactly 0 with no floor (a noise-free
    reference reproduced exactly) gives no ratio and is left out of the mean.

Errors are compared in error form: ``psnr`` as mean squared error
``10 ** (-psnr / 10)`` and ``ssim`` as ``1 - ssim``, so ratios and noise
floors mean the same for every metric.

The equal-quality view (:func:`pixels_to_target`) answers the other
question: how many pixels each sampler needs to reach an error, per scene,
interpolated linearly in log(error) against log(pixels) between the two
checkpoints around the target.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math

import numpy as np

from oracle.errors import ConfigError

from bench.measure.metrics import HIGHER_IS_BETTER, METRIC_INFO, metric_label
from bench.store.results import ok_rows, read_results
from bench.store.rundir import read_floors, sampler_order

__all__ = [
    "CSV_COLUMNS",
    "TARGET_COLUMNS",
    "Standing",
    "TargetResult",
    "error_form",
    "scene_table",
    "leaderboard",
    "parse_target",
    "pixels_to_target",
    "format_leaderboard",
    "format_targets",
    "run_leaderboard",
]

CSV_COLUMNS = ("metric", "checkpoint_pct", "sampler", "scenes", "wins", "mean_rank", "geomean_ratio_to_best")
TARGET_COLUMNS = ("metric", "target", "scene", "sampler", "pixels_pct", "reached")
#: Metrics on the output image, the default of a leaderboard (the work-image norms are diagnostics).
DEFAULT_METRICS = tuple(m for m, info in METRIC_INFO.items() if info.image == "output")


@dataclasses.dataclass(frozen=True)
class Standing:
    """One sampler's line of the leaderboard at one metric and checkpoint."""

    metric: str
    checkpoint_pct: float
    sampler: str
    scenes: int
    wins: float
    mean_rank: float
    geomean_ratio_to_best: float


@dataclasses.dataclass(frozen=True)
class TargetResult:
    """Pixels one sampler needs on one scene to reach a target error.

    ``reached`` is ``"yes"`` (interpolated between two checkpoints),
    ``"first"`` (already at the first checkpoint: ``pixels_pct`` is that
    checkpoint's, an upper bound) or ``"never"`` (not by its last
    checkpoint: ``pixels_pct`` is NaN).
    """

    metric: str
    target: float
    scene: str
    sampler: str
    pixels_pct: float
    reached: str


def error_form(metric, value):
    """A metric value as an error, lower is better (``psnr`` -> MSE, ``ssim`` -> 1 - ssim)."""
    value = float(value)
    if metric == "psnr":
        return 10.0 ** (-value / 10.0)
    if metric == "ssim":
        return 1.0 - value
    if metric in HIGHER_IS_BETTER:  # pragma: no cover - a future higher-is-better metric must be added here
        raise ConfigError(f"metric {metric!r}: no error form defined")
    return value


def _measured(rows, metric, checkpoint):
    """scene -> sampler -> list of finite per-seed values in error form."""
    out = {}
    for r in rows:
        if r["checkpoint_pct"] != checkpoint:
            continue
        v = r.get(metric, math.nan)
        if isinstance(v, float) and math.isfinite(v):
            out.setdefault(r["scene"], {}).setdefault(r["sampler"], []).append(error_form(metric, v))
    return out


def scene_table(values, *, floor=None):
    """Rank the samplers of one scene.

    Parameters
    ----------
    values : dict of str to sequence of float
        Sampler -> its per-seed errors (error form, lower is better).
    floor : float, optional
        The reference's noise floor in the same form; means this close tie.

    Returns
    -------
    table : dict of str to dict
        Sampler -> ``mean``, ``lo``, ``hi`` (range over seeds), ``rank``,
        ``win`` (its share of the scene's win) and ``ratio`` (mean / best mean).
    """
    stats = {s: {"mean": float(np.mean(v)), "lo": float(np.min(v)), "hi": float(np.max(v))}
             for s, v in values.items() if len(v)}
    tol = float(floor) if floor is not None and math.isfinite(floor) and floor > 0 else 0.0

    def tied(a, b):
        return (a["lo"] <= b["hi"] and b["lo"] <= a["hi"]) or abs(a["mean"] - b["mean"]) <= tol

    for s, a in stats.items():
        a["rank"] = 1 + sum(1 for t, b in stats.items() if t != s and b["mean"] < a["mean"] and not tied(a, b))
    winners = [s for s, a in stats.items() if a["rank"] == 1]
    best = min((a["mean"] for a in stats.values()), default=math.nan)
    denom = max(best, tol)
    for s, a in stats.items():
        a["win"] = 1.0 / len(winners) if s in winners else 0.0
        if denom > 0:
            a["ratio"] = max(a["mean"], denom) / denom
        else:  # an exact answer on a noise-free reference: no scale to divide by, for anyone
            a["ratio"] = math.nan
    return stats


def leaderboard(rows, *, floors=None, metrics=None, checkpoints=None):
    """Every sampler's standing per metric and checkpoint over the scenes of a run (module docstring).

    Parameters
    ----------
    rows : list of dict
        As :func:`bench.store.results.read_results` returns them (error rows are ignored).
    floors : dict, optional
        Scene -> metric -> noise floor (:func:`read_floors`).
    metrics : sequence of str, optional
        Default: every measured metric of the output image.
    checkpoints : sequence of float, optional
        Default: every measured checkpoint.

    Returns
    -------
    standings : list of Standing
        By metric, then checkpoint, then best first (wins, mean rank, ratio).
    """
    rows = ok_rows(rows)
    if not rows:
        raise ConfigError("the run has no successful rows to rank")
    floors = floors or {}
    measured_metrics = [m for m in METRIC_INFO if any(math.isfinite(r.get(m, math.nan)) for r in rows)]
    if metrics is None:
        metrics = [m for m in DEFAULT_METRICS if m in measured_metrics]
    else:
        metrics = list(dict.fromkeys(metrics))
        bad = [m for m in metrics if m not in measured_metrics]
        if bad:
            raise ConfigError(f"--metric: {', '.join(bad)} not measured in this run; measured: "
                              f"{', '.join(measured_metrics)}")
    measured_cps = sorted({r["checkpoint_pct"] for r in rows})
    if checkpoints is None:
        checkpoints = measured_cps
    else:
        checkpoints = sorted({float(c) for c in checkpoints})
        bad = [c for c in checkpoints if c not in measured_cps]
        if bad:
            raise ConfigError(f"--checkpoint: {', '.join(f'{c:g}' for c in bad)} not measured in this run; "
                              f"measured: {', '.join(f'{c:g}' for c in measured_cps)}")
    order = sampler_order(rows)
    out = []
    for metric in metrics:
        for cp in checkpoints:
            per = {s: {"ranks": [], "wins": 0.0, "logs": []} for s in order}
            for scene, values in _measured(rows, metric, cp).items():
                floor = floors.get(scene, {}).get(metric)
                table = scene_table(values, floor=None if floor is None else error_form(metric, floor))
                for s, a in table.items():
                    per[s]["ranks"].append(a["rank"])
                    per[s]["wins"] += a["win"]
                    if math.isfinite(a["ratio"]):
                        per[s]["logs"].append(math.log(a["ratio"]))
            block = []
            for s in order:
                p = per[s]
                if not p["ranks"]:
                    continue
                gm = math.exp(sum(p["logs"]) / len(p["logs"])) if p["logs"] else math.nan
                block.append(Standing(metric, cp, s, len(p["ranks"]), p["wins"],
                                      float(np.mean(p["ranks"])), gm))
            block.sort(key=lambda t: (-t.wins, t.mean_rank, t.geomean_ratio_to_best))
            out.extend(block)
    return out


def parse_target(text):
    """``"rel_l1=0.02"`` -> ``("rel_l1", 0.02)``, validated."""
    name, sep, value = str(text).partition("=")
    name = name.strip()
    if not sep:
        raise ConfigError(f"--target: expected METRIC=VALUE such as rel_l1=0.02, got {text!r}")
    if name not in METRIC_INFO:
        raise ConfigError(f"--target: unknown metric {name!r}; valid metrics: {', '.join(METRIC_INFO)}")
    try:
        target = float(value)
    except ValueError:
        raise ConfigError(f"--target: {value.strip()!r} is not a number (in {text!r})") from None
    if not math.isfinite(target) or (name != "psnr" and target <= 0) or (name == "ssim" and target >= 1):
        raise ConfigError(f"--target: {text!r} is not an error the metric can reach")
    return name, target


def pixels_to_target(rows, *, metric, target):
    """Per scene and sampler, the pixel percentage at which its mean error first reaches ``target``.

    The curve is the mean over seeds at each checkpoint, against the mean
    evaluated percentage there; the crossing is interpolated linearly in
    log(error) against log(pixels).

    Parameters
    ----------
    rows : list of dict
    metric : str
    target : float
        In the metric's own units (dB for ``psnr``).

    Returns
    -------
    results : list of TargetResult
        By scene, then sampler in display order.
    """
    rows = ok_rows(rows)
    goal = error_form(metric, target)
    out = []
    order = sampler_order(rows)
    for scene in dict.fromkeys(r["scene"] for r in rows):
        for sampler in order:
            mine = [r for r in rows if r["scene"] == scene and r["sampler"] == sampler
                    and math.isfinite(r.get(metric, math.nan))]
            if not mine:
                continue
            curve = []
            for cp in sorted({r["checkpoint_pct"] for r in mine}):
                at = [r for r in mine if r["checkpoint_pct"] == cp]
                x = [r["evaluated_pct"] for r in at if math.isfinite(r.get("evaluated_pct", math.nan))]
                curve.append((float(np.mean(x)) if x else cp,
                              float(np.mean([error_form(metric, r[metric]) for r in at]))))
            out.append(TargetResult(metric, target, scene, sampler, *_crossing(curve, goal)))
    return out


def _crossing(curve, goal):
    if curve[0][1] <= goal:
        return curve[0][0], "first"
    for (x0, e0), (x1, e1) in zip(curve, curve[1:]):
        if e1 <= goal < e0:
            if x0 > 0 and x1 > 0 and e1 > 0:
                t = (math.log(e0) - math.log(goal)) / (math.log(e0) - math.log(e1))
                return math.exp(math.log(x0) + t * (math.log(x1) - math.log(x0))), "yes"
            t = (e0 - goal) / (e0 - e1)
            return x0 + t * (x1 - x0), "yes"
    return math.nan, "never"


def _num(x, digits=4):
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else ("nan" if math.isnan(x) else "-inf")
    return f"{x:.{digits}g}"


def _aligned(table):
    widths = [max(len(str(row[i])) for row in table) for i in range(len(table[0]))]
    return ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip() for row in table]


def _markdown(table):
    lines = ["| " + " | ".join(table[0]) + " |", "|" + "---|" * len(table[0])]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in table[1:]]
    return lines


def format_leaderboard(standings, *, fmt="text"):
    """The leaderboard as ``text``, ``markdown`` (one table per metric and checkpoint) or ``csv`` (:data:`CSV_COLUMNS`)."""
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for t in standings:
            w.writerow([t.metric, f"{t.checkpoint_pct:g}", t.sampler, t.scenes, f"{t.wins:g}",
                        repr(t.mean_rank), repr(t.geomean_ratio_to_best)])
        return buf.getvalue()
    if fmt not in ("text", "markdown"):
        raise ConfigError(f"--format: expected text, markdown or csv, got {fmt!r}")
    lines = []
    groups = {}
    for t in standings:
        groups.setdefault((t.metric, t.checkpoint_pct), []).append(t)
    for (metric, cp), block in groups.items():
        n = max(t.scenes for t in block)
        title = f"{metric} ({metric_label(metric)}) at {cp:g}%: {n} scene{'s' if n != 1 else ''}"
        table = [("sampler", "scenes", "wins", "mean rank", "geomean ratio to best")]
        table += [(t.sampler, t.scenes, f"{t.wins:.3g}", f"{t.mean_rank:.2f}", _num(t.geomean_ratio_to_best, 3))
                  for t in block]
        if fmt == "markdown":
            lines += [f"**{title}**", "", *_markdown(table), ""]
        else:
            lines += [title, *("  " + line for line in _aligned(table)), ""]
    return "\n".join(lines).rstrip("\n") + "\n"


def format_targets(results, *, fmt="text"):
    """The equal-quality view: per scene, each sampler's pixel percentage to reach the target."""
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TARGET_COLUMNS)
        for r in results:
            w.writerow([r.metric, f"{r.target:g}", r.scene, r.sampler,
                        "" if math.isnan(r.pixels_pct) else repr(r.pixels_pct), r.reached])
        return buf.getvalue()
    if fmt not in ("text", "markdown"):
        raise ConfigError(f"--format: expected text, markdown or csv, got {fmt!r}")
    if not results:
        return "no measured values for the target metric\n"
    samplers = list(dict.fromkeys(r.sampler for r in results))
    scenes = list(dict.fromkeys(r.scene for r in results))
    cell = {(r.scene, r.sampler): r for r in results}

    def show(r):
        if r is None:
            return ""
        if r.reached == "never":
            return "never"
        return ("<=" if r.reached == "first" else "") + f"{r.pixels_pct:.3g}"

    metric, target = results[0].metric, results[0].target
    table = [("scene", *samplers)] + [(s, *(show(cell.get((s, p))) for p in samplers)) for s in scenes]
    title = (f"pixels (%) to reach {metric} = {target:g}, interpolated between checkpoints "
             "(never: not by the last checkpoint; <=: already at the first)")
    body = _markdown(table) if fmt == "markdown" else ["  " + line for line in _aligned(table)]
    return "\n".join([title, "", *body] if fmt == "markdown" else [title, *body]) + "\n"


def run_leaderboard(run_dir, *, metrics=None, checkpoints=None, targets=(), fmt="text"):
    """The text of ``dcm-bench leaderboard``: the standings, or with ``targets`` the equal-quality view.

    Parameters
    ----------
    run_dir : str or Path
    metrics, checkpoints : sequence, optional
        As in :func:`leaderboard`; not with ``targets``.
    targets : sequence of str
        ``METRIC=VALUE`` texts (:func:`parse_target`); one table each (CSV: one header, rows of all).
    fmt : {"text", "markdown", "csv"}

    Returns
    -------
    text : str
    """
    if fmt not in ("text", "markdown", "csv"):
        raise ConfigError(f"--format: expected text, markdown or csv, got {fmt!r}")
    parsed = [parse_target(t) for t in targets]
    if parsed and (metrics or checkpoints):
        raise ConfigError("--target is its own view (pixels per scene); give it without --metric/--checkpoint")
    rows = read_results(run_dir)
    if not parsed:
        standings = leaderboard(rows, floors=read_floors(run_dir), metrics=metrics or None,
                                checkpoints=checkpoints or None)
        return format_leaderboard(standings, fmt=fmt)
    found = []
    for metric, target in parsed:
        if not any(math.isfinite(r.get(metric, math.nan)) for r in ok_rows(rows)):
            raise ConfigError(f"--target: {metric} was not measured in this run")
        found.append(pixels_to_target(rows, metric=metric, target=target))
    if fmt == "csv":
        return format_targets([r for block in found for r in block], fmt="csv")
    return "\n".join(format_targets(block, fmt=fmt) for block in found)
