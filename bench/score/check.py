"""Accuracy checks of a run directory against a thresholds file, and rewriting that file from a run.

A thresholds file (TOML) holds bounds and orderings::

    [[threshold]]                  # mean over seeds of one (scene, sampler, checkpoint, metric)
    scene = "office"
    sampler = "dcm"
    checkpoint = 6
    metric = "rel_l1"
    max = 0.012                    # and/or min = ... (for psnr, ssim)

    [[order]]                      # dcm < painter < stratified on rel_l1 at 6%
    scene = "office"
    checkpoint = 6
    metric = "rel_l1"
    samplers = ["dcm", "painter", "stratified"]
    direction = "ascending"        # optional; "descending" for psnr-like metrics

    [[leaderboard]]                # dcm wins at least 3 of the 4 scenes in flip at 6%
    sampler = "dcm"
    metric = "flip"
    checkpoint = 6
    scenes = 4                     # optional: the run must rank exactly this many scenes
    min_wins = 3                   # and/or max_wins, max_mean_rank, max_geomean_ratio
    among = ["dcm", "painter", "stratified", "random"]   # optional: rank these samplers only

A leaderboard statement is checked on :func:`bench.score.leaderboard.leaderboard`
of the run (wins shared on ties, mean rank, geometric mean of the error
ratio to each scene's best). With ``among``, the leaderboard ranks only
those samplers (the statement's own among them), so a statement about a
field keeps its meaning when a run adds contestants (the pixel samplers'
standings beside the equal-samples peers, for example).

Values are compared with the mean over the run's ``ok`` rows. A threshold or
order naming anything the run never measured is an error, not a pass. The
sampler specs a file names are parsed once, when it is read (``spec`` beside
``sampler`` in each entry), so ``dcm[tc=0.10]`` finds the run's ``dcm[tc=0.1]``
rows; the file is rewritten with the text it was written with.

``--update`` (:func:`update_thresholds`) scales each measured *error* by
``1 + margin``: ``max = m (1 + margin)`` for error metrics, ``min = m - 20
log10(1 + margin)`` dB for ``psnr`` (the same relative L2 growth) and ``min = 1
- (1 - m)(1 + margin)`` for ``ssim``. Orders are kept as written.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
from importlib import resources
from pathlib import Path

from oracle.errors import ConfigError

from bench.run.config import tomllib
from bench.run.registry import parse_spec
from bench.measure.metrics import HIGHER_IS_BETTER, METRIC_COLUMNS
from bench.score.leaderboard import leaderboard
from bench.store.results import ok_rows, read_results
from bench.store.rundir import read_floors, read_manifest

__all__ = [
    "CHECKABLE",
    "Thresholds",
    "CheckResult",
    "load_thresholds",
    "measured_values",
    "check_run",
    "format_results",
    "packaged_thresholds",
    "update_thresholds",
]

CHECKABLE = METRIC_COLUMNS
_THRESHOLD_KEYS = {"scene", "sampler", "checkpoint", "metric", "max", "min"}
_ORDER_KEYS = {"scene", "checkpoint", "metric", "samplers", "direction"}
# Leaderboard bounds: key -> (Standing field, comparison, wording).
_LEADERBOARD_BOUNDS = {
    "min_wins": ("wins", ">=", "wins"),
    "max_wins": ("wins", "<=", "wins"),
    "max_mean_rank": ("mean_rank", "<=", "mean rank"),
    "max_geomean_ratio": ("geomean_ratio_to_best", "<=", "geomean ratio to best"),
}
_LEADERBOARD_KEYS = {"sampler", "metric", "checkpoint", "scenes", "among", *_LEADERBOARD_BOUNDS}


@dataclasses.dataclass
class Thresholds:
    """The parsed contents of a thresholds file."""

    thresholds: list
    orders: list
    path: Path | None = None
    header: str = ""
    leaderboards: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class CheckResult:
    """The outcome of one bound or order."""

    kind: str  # "max", "min", "order" or "error"
    scene: str
    sampler: str
    checkpoint: float
    metric: str
    bound: object
    measured: object
    passed: bool
    detail: str = ""


def _fail(where, message):
    raise ConfigError(f"{where}: {message}")


def _number(where, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(where, f"{key} must be a finite number, got {value!r}")
    return float(value)


def _metric(where, value):
    if value not in CHECKABLE:
        _fail(where, f"unknown metric {value!r}; valid metrics: {', '.join(CHECKABLE)}")
    return value


def _check_keys(where, table, valid, required):
    bad = sorted(set(table) - valid)
    if bad:
        _fail(where, f"unknown key(s) {', '.join(bad)}; valid keys: {', '.join(sorted(valid))}")
    missing = [k for k in required if k not in table]
    if missing:
        _fail(where, f"missing {', '.join(missing)}")


def load_thresholds(path):
    """Read and validate a thresholds file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Thresholds
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"thresholds file {str(path)!r} is a directory, not a .toml file")
    if not path.is_file():
        raise ConfigError(f"thresholds file {str(path)!r} does not exist")
    text = path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"threshold", "order", "leaderboard"})
    if unknown:
        _fail(path, f"unknown table(s) {', '.join(unknown)}; expected [[threshold]], [[order]] and [[leaderboard]]")
    thresholds, orders = [], []
    for i, t in enumerate(data.get("threshold", [])):
        where = f"{path}: threshold {i + 1}"
        _check_keys(where, t, _THRESHOLD_KEYS, ("scene", "sampler", "checkpoint", "metric"))
        if "max" not in t and "min" not in t:
            _fail(where, "needs max and/or min")
        entry = {"scene": str(t["scene"]), "sampler": str(t["sampler"]), "spec": _spec_of(t["sampler"]),
                 "checkpoint": _number(where, "checkpoint", t["checkpoint"]), "metric": _metric(where, t["metric"])}
        for key in ("max", "min"):
            if key in t:
                entry[key] = _number(where, key, t[key])
        thresholds.append(entry)
    for i, o in enumerate(data.get("order", [])):
        where = f"{path}: order {i + 1}"
        _check_keys(where, o, _ORDER_KEYS, ("scene", "checkpoint", "metric", "samplers"))
        samplers = o["samplers"]
        if not isinstance(samplers, list) or len(samplers) < 2 or not all(isinstance(s, str) for s in samplers):
            _fail(where, f"samplers must list at least two sampler specs, got {samplers!r}")
        direction = o.get("direction", "ascending")
        if direction not in ("ascending", "descending"):
            _fail(where, f"direction must be 'ascending' or 'descending', got {direction!r}")
        orders.append({"scene": str(o["scene"]), "checkpoint": _number(where, "checkpoint", o["checkpoint"]),
                       "metric": _metric(where, o["metric"]), "samplers": list(samplers),
                       "specs": [_spec_of(s) for s in samplers], "direction": direction})
    leaderboards = [_leaderboard_entry(f"{path}: leaderboard {i + 1}", e)
                    for i, e in enumerate(data.get("leaderboard", []))]
    if not thresholds and not orders and not leaderboards:
        _fail(path, "no [[threshold]], [[order]] or [[leaderboard]] entries")
    return Thresholds(thresholds, orders, path, _leading_comments(text), leaderboards)


def _leaderboard_entry(where, e):
    _check_keys(where, e, _LEADERBOARD_KEYS, ("sampler", "metric", "checkpoint"))
    bounds = {k: _number(where, k, e[k]) for k in _LEADERBOARD_BOUNDS if k in e}
    if not bounds:
        _fail(where, f"needs at least one of {', '.join(_LEADERBOARD_BOUNDS)}")
    entry = {"sampler": str(e["sampler"]), "spec": _spec_of(e["sampler"]), "metric": _metric(where, e["metric"]),
             "checkpoint": _number(where, "checkpoint", e["checkpoint"]), **bounds}
    if "scenes" in e:
        n = e["scenes"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            _fail(where, f"scenes must be a positive integer, got {n!r}")
        entry["scenes"] = n
    if "among" in e:
        among = e["among"]
        if not isinstance(among, list) or len(among) < 2 or not all(isinstance(x, str) for x in among):
            _fail(where, f"among must list at least two sampler specs, got {among!r}")
        names = {n for x in among for n in _names(x, _spec_of(x))}
        if not set(_names(entry["sampler"], entry["spec"])) & names:
            _fail(where, f"among must name the statement's own sampler {entry['sampler']!r}")
        entry["among"] = list(among)
    return entry


def _leading_comments(text):
    out = []
    for line in text.splitlines():
        if line.startswith("#"):
            out.append(line)
        elif line.strip():
            break
    return "\n".join(out)


def measured_values(run_dir):
    """Mean over seeds of every measured value in a run.

    Returns
    -------
    values : dict
        ``(scene, sampler, checkpoint, metric) -> mean`` over ``ok`` rows.
    errors : dict
        ``(scene, sampler, checkpoint) -> error message`` where only error rows exist.
    """
    rows = read_results(run_dir, missing_ok=True)
    if not rows:
        raise ConfigError(f"{run_dir}: no results.csv rows; run 'dcm-bench run -o {run_dir}' first")
    sums, errors = {}, {}
    for r in rows:
        key = (r["scene"], r["sampler"], float(r["checkpoint_pct"]))
        if r["status"] != "ok":
            errors.setdefault(key, r["error"])
            continue
        for m in CHECKABLE:
            v = r.get(m, math.nan)
            if not math.isfinite(v):
                continue
            acc = sums.setdefault(key + (m,), [0.0, 0])
            acc[0] += v
            acc[1] += 1
    values = {k: s / n for k, (s, n) in sums.items()}
    measured_keys = {k[:3] for k in values}
    return values, {k: e for k, e in errors.items() if k not in measured_keys}


def _spec_of(sampler):
    """The :class:`~bench.run.registry.SamplerSpec` a thresholds file names, or None if it does not parse."""
    try:
        return parse_spec(sampler)
    except Exception:  # an unavailable plugin still matches by its literal text
        return None


def _names(sampler, spec):
    """What a run's ``sampler`` column may hold for an entry: its text as written, then its canonical text."""
    return (sampler,) if spec is None or str(spec) == sampler else (sampler, str(spec))


def _lookup(values, errors, scene, sampler, spec, checkpoint, metric, where):
    names = _names(sampler, spec)
    for s in names:
        if (scene, s, checkpoint, metric) in values:
            return values[(scene, s, checkpoint, metric)], None
    for s in names:
        if (scene, s, checkpoint) in errors:
            return None, errors[(scene, s, checkpoint)]
    scenes = sorted({k[0] for k in values} | {k[0] for k in errors})
    samplers = sorted({k[1] for k in values if k[0] == scene})
    cps = sorted({k[2] for k in values if k[0] == scene and k[1] in names})
    if scene not in scenes:
        hint = f"measured scenes: {', '.join(scenes)}"
    elif not set(names) & set(samplers):
        hint = f"samplers measured on {scene}: {', '.join(samplers)}"
    elif checkpoint not in cps:
        hint = f"checkpoints measured: {', '.join(f'{c:g}' for c in cps)}"
    else:
        hint = f"metric {metric!r} has no value"
    raise ConfigError(f"{where} names {scene} / {sampler} / {checkpoint:g}% / {metric}, "
                     f"which the run never measured ({hint})")


def check_run(run_dir, thresholds):
    """Evaluate every bound and order of ``thresholds`` on a run.

    Parameters
    ----------
    run_dir : str or Path
    thresholds : Thresholds or str or Path

    Returns
    -------
    results : list of CheckResult

    Raises
    ------
    ValueError
        An entry names something the run never measured.
    """
    th = thresholds if isinstance(thresholds, Thresholds) else load_thresholds(thresholds)
    values, errors = measured_values(run_dir)
    results = []
    for i, t in enumerate(th.thresholds):
        where = f"threshold {i + 1}"
        v, err = _lookup(values, errors, t["scene"], t["sampler"], t.get("spec"), t["checkpoint"], t["metric"],
                         where)
        for kind in ("max", "min"):
            if kind not in t:
                continue
            bound = t[kind]
            if err is not None:
                results.append(CheckResult("error", t["scene"], t["sampler"], t["checkpoint"], t["metric"],
                                           bound, None, False, f"run failed: {err}"))
                continue
            ok = v <= bound if kind == "max" else v >= bound
            over = v - bound
            rel = f" ({100 * over / abs(bound):+.1f}%)" if bound else ""
            results.append(CheckResult(kind, t["scene"], t["sampler"], t["checkpoint"], t["metric"], bound, v, ok,
                                       "" if ok else f"by {over:+.4g}{rel}"))
    for i, o in enumerate(th.orders):
        where = f"order {i + 1}"
        vals, errs = [], []
        for s, spec in zip(o["samplers"], o.get("specs") or [None] * len(o["samplers"])):
            v, err = _lookup(values, errors, o["scene"], s, spec, o["checkpoint"], o["metric"], where)
            vals.append(v)
            if err is not None:
                errs.append(f"{s}: {err}")
        sign = "<" if o["direction"] == "ascending" else ">"
        chain = f" {sign} ".join(o["samplers"])
        if errs:
            results.append(CheckResult("error", o["scene"], chain, o["checkpoint"], o["metric"], "order", None,
                                       False, "run failed: " + "; ".join(errs)))
            continue
        bad = []
        for (a, va), (b, vb) in zip(zip(o["samplers"], vals), zip(o["samplers"][1:], vals[1:])):
            holds = va < vb if o["direction"] == "ascending" else va > vb
            if not holds:
                bad.append(f"{a}={va:.4g} not {sign} {b}={vb:.4g}")
        measured = ", ".join(f"{v:.4g}" for v in vals)
        results.append(CheckResult("order", o["scene"], chain, o["checkpoint"], o["metric"], sign, measured,
                                   not bad, "; ".join(bad)))
    if th.leaderboards:
        rows, floors = ok_rows(read_results(run_dir, missing_ok=True)), read_floors(run_dir)
        for i, e in enumerate(th.leaderboards):
            results.extend(_check_leaderboard(rows, floors, e, f"leaderboard {i + 1}"))
    return results


def _check_leaderboard(rows, floors, e, where):
    cps = sorted({r["checkpoint_pct"] for r in rows})
    if e["checkpoint"] not in cps:
        raise ConfigError(f"{where} names checkpoint {e['checkpoint']:g}%, which the run never measured "
                          f"(checkpoints measured: {', '.join(f'{c:g}' for c in cps)})")
    among = e.get("among")
    if among:
        names = {n for x in among for n in _names(x, _spec_of(x))}
        rows = [r for r in rows if r["sampler"] in names]
    try:
        board = leaderboard(rows, floors=floors, metrics=[e["metric"]], checkpoints=[e["checkpoint"]])
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    by_sampler = {t.sampler: t for t in board}
    t = next((by_sampler[s] for s in _names(e["sampler"], e.get("spec")) if s in by_sampler), None)
    if t is None:
        raise ConfigError(f"{where} names sampler {e['sampler']!r}, which the run never ranked on "
                          f"{e['metric']} at {e['checkpoint']:g}% (ranked: {', '.join(by_sampler)})")
    n_scenes = max(s.scenes for s in board)
    label = f"leaderboard ({t.scenes} of {n_scenes} scenes{f', among {len(among)}' if among else ''})"
    out = []
    if "scenes" in e:
        ok = n_scenes == e["scenes"]
        out.append(CheckResult("leaderboard", label, t.sampler, e["checkpoint"], e["metric"], f"scenes = {e['scenes']}",
                               f"{n_scenes} scenes", ok, "" if ok else "the run ranks another number of scenes"))
    for key, (field, op, words) in _LEADERBOARD_BOUNDS.items():
        if key not in e:
            continue
        v, bound = getattr(t, field), e[key]
        ok = v >= bound if op == ">=" else v <= bound
        shown = f"{v:g} of {n_scenes}" if field == "wins" else f"{v:.4g}"
        out.append(CheckResult("leaderboard", label, t.sampler, e["checkpoint"], e["metric"], f"{words} {op} {bound:g}",
                               shown, ok, "" if ok else f"{t.sampler} {words} {shown}, needs {op} {bound:g}"))
    return out


def format_results(results, *, failures_only=True):
    """A plain-text table of check results (by default only the failures) and a summary line."""
    shown = [r for r in results if not (failures_only and r.passed)]
    lines = []
    if shown:
        head = ("status", "scene", "sampler", "ckpt%", "metric", "bound", "measured", "detail")
        table = [head]
        for r in shown:
            bound = r.bound if isinstance(r.bound, str) else f"{r.kind} {r.bound:.4g}"
            measured = r.measured if isinstance(r.measured, str) or r.measured is None else f"{r.measured:.4g}"
            table.append(("ok" if r.passed else "FAIL", r.scene, r.sampler, f"{r.checkpoint:g}", r.metric, bound,
                          "-" if measured is None else measured, r.detail))
        widths = [max(len(str(row[i])) for row in table) for i in range(len(head))]
        for row in table:
            lines.append("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
    n_fail = sum(not r.passed for r in results)
    lines.append(f"{len(results) - n_fail} of {len(results)} checks passed" + (f", {n_fail} failed" if n_fail else ""))
    return "\n".join(lines)


def packaged_thresholds(run_dir):
    """The packaged thresholds file for the matrix a run was made from (``bench/thresholds/MATRIX.toml``)."""
    try:
        manifest = read_manifest(run_dir)
    except ConfigError as exc:
        raise ConfigError(f"{exc}; pass --thresholds FILE.toml") from None
    if manifest is None:
        raise ConfigError(f"{run_dir}: no manifest.json; pass --thresholds FILE.toml")
    name = manifest.get("matrix")
    folder = resources.files("bench").joinpath("thresholds")
    available = sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))
    if not name or name not in available:
        raise ConfigError(f"{run_dir} was run from matrix {name!r}, which has no packaged thresholds "
                         f"(packaged: {', '.join(available)}); pass --thresholds FILE.toml")
    return Path(str(folder.joinpath(f"{name}.toml")))


def _round_sig(x, *, up, digits=3):
    if x == 0 or not math.isfinite(x):
        return x
    e = math.floor(math.log10(abs(x))) - digits + 1
    q = 10.0**e
    r = (math.ceil(x / q) if up else math.floor(x / q)) * q
    return float(f"{r:.{digits}g}")


def _new_bound(metric, kind, measured, margin):
    if metric == "psnr":
        return _round_sig(measured - 20 * math.log10(1 + margin), up=False, digits=4)
    if metric == "ssim":
        return _round_sig(1 - (1 - measured) * (1 + margin), up=False, digits=4)
    if kind == "max":
        return _round_sig(measured * (1 + margin), up=True)
    return _round_sig(measured * (1 - margin), up=False)


def _toml_str(s):
    return json.dumps(str(s))


def _toml_num(x):
    return f"{x:g}" if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


def _write_toml(path, th, header):
    out = [header.rstrip("\n"), ""] if header else []
    for t in th.thresholds:
        out.append("[[threshold]]")
        out += [f"scene = {_toml_str(t['scene'])}", f"sampler = {_toml_str(t['sampler'])}",
                f"checkpoint = {_toml_num(t['checkpoint'])}", f"metric = {_toml_str(t['metric'])}"]
        for key in ("max", "min"):
            if key in t:
                out.append(f"{key} = {t[key]!r}")
        out.append("")
    for o in th.orders:
        out.append("[[order]]")
        out += [f"scene = {_toml_str(o['scene'])}", f"checkpoint = {_toml_num(o['checkpoint'])}",
                f"metric = {_toml_str(o['metric'])}",
                "samplers = [" + ", ".join(_toml_str(s) for s in o["samplers"]) + "]"]
        if o["direction"] != "ascending":
            out.append(f"direction = {_toml_str(o['direction'])}")
        out.append("")
    for e in th.leaderboards:
        out.append("[[leaderboard]]")
        out += [f"sampler = {_toml_str(e['sampler'])}", f"metric = {_toml_str(e['metric'])}",
                f"checkpoint = {_toml_num(e['checkpoint'])}"]
        for key in ("scenes", *_LEADERBOARD_BOUNDS):
            if key in e:
                out.append(f"{key} = {_toml_num(e[key])}")
        if "among" in e:
            out.append("among = [" + ", ".join(_toml_str(x) for x in e["among"]) + "]")
        out.append("")
    Path(path).write_text("\n".join(out), encoding="utf-8")


def update_thresholds(run_dir, path, *, margin=0.1, metrics=("rel_l1", "rel_l2")):
    """Rewrite a thresholds file's bounds from a run, with a stated margin; keep its orders.

    An absent file is created with bounds on ``metrics`` (``min`` for
    :data:`HIGHER_IS_BETTER`, else ``max``) for every (scene, sampler,
    checkpoint) the run measured.

    Parameters
    ----------
    run_dir : str or Path
    path : str or Path
        Thresholds file to rewrite (or create).
    margin : float, optional
        Relative growth of the measured error allowed (see the module docstring).
    metrics : sequence of str, optional
        Metrics of the bounds of a new file.

    Returns
    -------
    changes : list of str
        One line per bound (old -> new) and per order that does not hold in this run.
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not 0 <= margin < 10:
        raise ConfigError(f"margin must be a number in [0, 10), got {margin!r}")
    path = Path(path)
    values, errors = measured_values(run_dir)
    if path.is_file():
        th = load_thresholds(path)
    else:
        for m in metrics:
            _metric("metrics", m)
        combos = sorted({k[:3] for k in values})
        th = Thresholds([{"scene": s, "sampler": p, "checkpoint": c, "metric": m,
                          ("min" if m in HIGHER_IS_BETTER else "max"): None}
                         for s, p, c in combos for m in metrics], [], path, "")
    changes = []
    for i, t in enumerate(th.thresholds):
        v, err = _lookup(values, errors, t["scene"], t["sampler"], t.get("spec"), t["checkpoint"], t["metric"],
                         f"threshold {i + 1}")
        label = f"{t['scene']} {t['sampler']} {t['checkpoint']:g}% {t['metric']}"
        if err is not None:
            raise ConfigError(f"cannot update {label}: the run failed there ({err})")
        for kind in ("max", "min"):
            if kind in t:
                new = _new_bound(t["metric"], kind, v, margin)
                old = t[kind]
                t[kind] = new
                was = "new" if old is None else f"{old:.4g} ->"
                changes.append(f"{label}: {kind} {was} {new:.4g} (measured {v:.4g})")
    kept = Thresholds([], th.orders, path, "", th.leaderboards)
    for r in check_run(run_dir, kept) if th.orders or th.leaderboards else []:
        if not r.passed:
            what = "order" if r.kind == "order" else "leaderboard statement"
            changes.append(f"{what} kept but does not hold in this run: {r.scene} {r.checkpoint:g}% {r.metric} "
                           f"{r.sampler}: {r.detail}")
    header = [line for line in th.header.splitlines() if not line.startswith("# updated:")]
    today = datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    header.append(f"# updated: {today}, bounds from run {Path(run_dir).name} with margin {margin:g} "
                  f"(each measured error may grow by {100 * margin:g}%; see bench/score/check.py)")
    _write_toml(path, th, "\n".join(header))
    return changes
