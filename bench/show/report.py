"""The self-contained HTML report of a run directory: plots, metric tables and an interactive image comparison.

Everything is inlined (images as base64 PNG, CSS and JS from
``bench/show/templates``), so the page opens from any copy of the file, offline.
"""

from __future__ import annotations

import base64
import datetime
import html
import io
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from PIL import Image

from oracle.errors import ConfigError

from bench.score.leaderboard import leaderboard
from bench.show import plots
from bench.store import rundir
from bench.store.layout import RunLayout
from bench.measure.metrics import HIGHER_IS_BETTER, METRIC_COLUMNS, metric_label
from bench.measure.tonemap import exposure_scale, srgb8
from bench.store.results import ok_rows, read_results

__all__ = ["write_report", "png_data_url", "metric_table", "leaderboard_html"]

# Error curves in the report: every metric against the pixel percentage, the paper's two relative norms
# against samples and seconds too (``dcm-bench plot --x`` draws any metric on any axis); errors on a log
# axis, PSNR and SSIM linear.
_REPORT_X = ("evaluated_pct", "n_samples", "wall_s")
_SECONDARY_METRICS = ("rel_l1", "rel_l2")
_MAGMA = (np.asarray(colormaps["magma"](np.linspace(0, 1, 256))[:, :3]) * 255).round().astype(np.uint8)


def _template(name):
    return (resources.files("bench.show") / "templates" / name).read_text(encoding="utf-8")


def embedded_json(value):
    """``value`` as JSON text safe inside a ``<script>`` element.

    ``<``, ``>`` and ``&`` become ``\\u003c``, ``\\u003e`` and ``\\u0026`` (the
    same string to ``JSON.parse``), so no file or scene name can close the
    element or open an HTML comment in it (``<!--<script>`` would make the
    parser swallow the page's own script).
    """
    text = json.dumps(value, allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def png_data_url(image):
    """A ``data:image/png;base64,...`` URL of an image.

    Parameters
    ----------
    image : (M, N) bool, (M, N) uint8, (M, N, 3) uint8 ndarray, PIL.Image or bytes
        Bool becomes a 1-bit PNG; bytes are taken as an encoded PNG.

    Returns
    -------
    url : str
    """
    if isinstance(image, bytes):
        data = image
    else:
        if isinstance(image, np.ndarray):
            if image.dtype == bool:
                image = Image.fromarray(image).convert("1")
            elif image.dtype == np.uint8 and image.ndim in (2, 3):
                image = Image.fromarray(image)
            else:
                raise ConfigError(f"image: expected bool or uint8 (M, N[, 3]) array, got {image.dtype} {image.shape}")
        buf = io.BytesIO()
        image.save(buf, format="PNG", optimize=False, compress_level=6)
        data = buf.getvalue()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _error_png(err, vmax):
    idx = np.clip(np.nan_to_num(err / vmax) * 255 + 0.5, 0, 255).astype(np.uint8)
    im = Image.fromarray(idx).convert("P")
    im.putpalette(_MAGMA.ravel().tolist())
    return png_data_url(im)


def _figure_url(fig):
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return png_data_url(buf.getvalue())


def _wins(value):
    """Scenes won: a whole number as such, a shared win (ties split it) with two decimals."""
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.2f}"


def _fmt(value):
    if value is None or not math.isfinite(value):
        return ""
    if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
        return f"{value:.3e}"
    return f"{value:.4g}"


def metric_table(rows, *, scene, floor=None):
    """Mean over seeds of every measured metric, per checkpoint and sampler, for one scene.

    Parameters
    ----------
    rows : list of dict
        As returned by :func:`bench.store.results.read_results`.
    scene : str
    floor : dict, optional
        Metric -> the reference's noise-floor value.

    Returns
    -------
    table : dict
        ``metrics`` (column names), ``floor`` (list, None where absent) and
        ``rows``: dicts with ``checkpoint_pct``, ``sampler``, ``evaluated_pct``,
        ``seeds``, ``values`` (list, NaN where missing) and ``best`` (list of
        bool: best mean at that checkpoint, lower or higher per metric).
    """
    ok = [r for r in ok_rows(rows) if r["scene"] == scene]
    metrics = [m for m in METRIC_COLUMNS if any(math.isfinite(r.get(m, math.nan)) for r in ok)]
    out = []
    for cp in rundir.checkpoints_of(ok, scene):
        block = []
        for sampler in rundir.sampler_order(ok):
            mine = [r for r in ok if r["sampler"] == sampler and r["checkpoint_pct"] == cp]
            if not mine:
                continue
            vals = []
            for m in metrics:
                v = [r[m] for r in mine if math.isfinite(r.get(m, math.nan))]
                vals.append(float(np.mean(v)) if v else math.nan)
            pct = [r["evaluated_pct"] for r in mine if math.isfinite(r.get("evaluated_pct", math.nan))]
            block.append({"checkpoint_pct": cp, "sampler": sampler, "evaluated_pct": float(np.mean(pct)) if pct
                          else math.nan, "seeds": len({r["seed"] for r in mine}), "values": vals,
                          "best": [False] * len(metrics)})
        for j, m in enumerate(metrics):
            cand = [(b["values"][j], i) for i, b in enumerate(block) if math.isfinite(b["values"][j])]
            if len(cand) > 1:
                best = (max if m in HIGHER_IS_BETTER else min)(cand)[0]
                for v, i in cand:
                    block[i]["best"][j] = v == best
        out.extend(block)
    floor_vals = [None if not floor or floor.get(m) is None else float(floor[m]) for m in metrics]
    return {"metrics": metrics, "floor": floor_vals, "rows": out}


def _table_html(table):
    metrics = table["metrics"]
    head = "".join(f"<th>{html.escape(metric_label(m))}</th>" for m in metrics)
    lines = [f'<table class="metrics"><thead><tr><th>checkpoint %</th><th>sampler</th><th>evaluated %</th>'
             f'<th>seeds</th>{head}</tr></thead><tbody>']
    if any(v is not None for v in table["floor"]):
        cells = "".join(f"<td>{_fmt(v) if v is not None else ''}</td>" for v in table["floor"])
        lines.append(f'<tr class="floor"><td></td><td class="name">reference noise floor</td><td></td><td></td>'
                     f'{cells}</tr>')
    prev = None
    for r in table["rows"]:
        cls = ' class="cp-start"' if r["checkpoint_pct"] != prev else ""
        prev = r["checkpoint_pct"]
        cells = "".join(f'<td{" class=best" if b else ""}>{_fmt(v)}</td>' for v, b in zip(r["values"], r["best"]))
        lines.append(f'<tr{cls}><td>{r["checkpoint_pct"]:g}</td><td class="name">{html.escape(r["sampler"])}</td>'
                     f'<td>{_fmt(r["evaluated_pct"])}</td><td>{r["seeds"]}</td>{cells}</tr>')
    lines.append("</tbody></table>")
    return "\n".join(lines)


def _plots_html(run_dir, rows, refs, scene, box_id, colors, chosen):
    metrics = [m for m in METRIC_COLUMNS if (chosen is None or m in chosen) and
               any(math.isfinite(r.get(m, math.nan)) for r in rows if r["scene"] == scene)]
    axes = [x for x in _REPORT_X if any(math.isfinite(r.get(x, math.nan)) for r in rows if r["scene"] == scene)]
    blocks = []
    for x in axes:
        figs = []
        for metric in metrics:
            if x != "evaluated_pct" and metric not in _SECONDARY_METRICS:
                continue
            curves = plots.curve_data(rows, metric=metric, scene=scene, x=x)
            if not curves:
                continue
            stages = plots.stage_points(run_dir, rows, curves, scene=scene, x=x)
            fig = plots.metric_figure(curves, metric=metric, scene=scene, x=x,
                                      log=metric not in HIGHER_IS_BETTER,
                                      floor=rundir.noise_floor_of(refs, scene, metric), stages=stages, colors=colors)
            figs.append(f'<img alt="{html.escape(f"{scene} {metric} vs {x}")}" src="{_figure_url(fig)}">')
        hidden = "" if x == axes[0] else " hidden"
        blocks.append(f'<div class="plots" data-x="{x}"{hidden}>{"".join(figs)}</div>')
    options = "".join(f'<option value="{x}">{html.escape(plots.X_AXES[x])}</option>' for x in axes)
    select = (f'<label>x axis: <select class="x-axis" data-target="{box_id}">{options}</select></label>'
              if len(axes) > 1 else "")
    return f'<div id="{box_id}">{select}{"".join(blocks)}</div>'


def _viewer_data(run_dir, rows, scene, viewer_id, seed, checkpoints):
    ref = rundir.load_reference(run_dir, scene)
    exposure = exposure_scale(ref)
    items, samplers, cps = {}, [], []
    for cp in rundir.checkpoints_of(rows, scene):
        if checkpoints is not None and cp not in checkpoints:
            continue
        try:
            found = rundir.checkpoint_images(run_dir, scene, cp, rows=rows, seed=seed)
        except ValueError:
            continue
        errs = [plots.abs_error(ref, f["out"]) * exposure for f in found]
        # One colour scale per checkpoint, shared by the samplers, so their maps compare directly.
        vmax = plots.error_scale(errs)
        key = f"{cp:g}"
        cps.append(key)
        for f, e in zip(found, errs):
            if f["sampler"] not in samplers:
                samplers.append(f["sampler"])
            r = f["row"]
            rel = r.get("rel_l1", math.nan)
            items.setdefault(f["sampler"], {})[key] = {
                "out": png_data_url(srgb8(f["out"], exposure=exposure)),
                "mask": png_data_url(~f["mask"]),
                "err": _error_png(e, vmax),
                "err_max": vmax,
                "evaluated_pct": float(r.get("evaluated_pct", math.nan)) if math.isfinite(
                    r.get("evaluated_pct", math.nan)) else 100.0 * float(f["mask"].mean()),
                "n_evaluated": int(f["mask"].sum()),
                "seed": f["seed"],
                "rel_l1": rel if math.isfinite(rel) else None,
            }
    if not items:
        return None
    h, w = ref.shape[:2]
    # Integer up-scaling keeps pixels square and sharp; fit about 780x540 CSS pixels.
    scale = max(1, min(780 // w, 540 // h)) if w <= 780 and h <= 540 else min(780 / w, 540 / h)
    default_cp = f"{plots.pick_checkpoint([float(c) for c in cps]):g}"
    default_sampler = next((s for s in samplers if default_cp in items[s]), samplers[0])
    return {
        "name": scene, "viewer_id": viewer_id, "reference": png_data_url(srgb8(ref, exposure=exposure)),
        "width": w, "height": h, "display_scale": scale, "samplers": samplers, "checkpoints": cps,
        "default": {"sampler": default_sampler, "cp": default_cp if default_cp in items[default_sampler]
                    else next(iter(items[default_sampler]))},
        "items": items, "exposure": exposure,
    }


def _viewer_html(data):
    opts = "".join(f'<option value="{html.escape(s)}">{html.escape(s)}</option>' for s in data["samplers"])
    cps = "".join(f'<option value="{c}">{c}%</option>' for c in data["checkpoints"])
    cw = int(round(data["width"] * data["display_scale"]))
    ch = int(round(data["height"] * data["display_scale"]))
    vid = html.escape(data["viewer_id"])
    sw, sh = 320, max(1, int(round(320 * data["height"] / data["width"])))
    return f"""
<div class="viewer" id="{vid}" data-scene="{html.escape(data['name'])}">
  <div class="v-main">
    <div class="v-controls">
      <label>sampler <select class="v-sampler">{opts}</select></label>
      <label>checkpoint <select class="v-cp">{cps}</select></label>
      <label><input type="radio" class="v-mode" name="{vid}-mode" value="wipe" checked> wipe</label>
      <input type="range" class="v-wipe" min="0" max="1000" value="500" aria-label="wipe position">
      <label><input type="radio" class="v-mode" name="{vid}-mode" value="flip"> flip</label>
      <button type="button" class="v-flip">flip (F)</button>
      <button type="button" class="v-reset">reset view</button>
    </div>
    <canvas class="v-canvas" width="{cw}" height="{ch}"></canvas>
    <div class="v-status"></div>
    <div class="hint">Wheel: zoom. Drag: pan. Double-click: reset. F: flip between approximation and reference.</div>
  </div>
  <div class="v-side">
    <figure><canvas class="v-mask" width="{sw}" height="{sh}"></canvas><figcaption class="v-mask-caption">
    </figcaption></figure>
    <figure><canvas class="v-err" width="{sw}" height="{sh}"></canvas><figcaption class="v-err-caption">
    </figcaption></figure>
  </div>
</div>"""


def leaderboard_html(run_dir, rows):
    """The report's leaderboard section (:mod:`bench.score.leaderboard`): one table per checkpoint, a select between them.

    Returns
    -------
    html : str
        Empty for a run of one scene.
    """
    scenes = rundir.scene_names(rows)
    if len(scenes) < 2:
        return ""
    board = leaderboard(rows, floors=rundir.read_floors(run_dir))
    metrics = list(dict.fromkeys(t.metric for t in board))
    cps = sorted({t.checkpoint_pct for t in board})
    shown = plots.pick_checkpoint(cps)
    samplers = rundir.sampler_order(rows)
    cell = {(t.metric, t.checkpoint_pct, t.sampler): t for t in board}
    head1 = "".join(f'<th colspan="3">{html.escape(metric_label(m))}</th>' for m in metrics)
    head2 = "<th>wins</th><th>mean rank</th><th>ratio to best</th>" * len(metrics)
    blocks = []
    for cp in cps:
        best = {}
        for m in metrics:
            here = [cell[m, cp, s] for s in samplers if (m, cp, s) in cell]
            best[m] = max((t.wins for t in here), default=None)
        lines = []
        for s in samplers:
            cells = []
            for m in metrics:
                t = cell.get((m, cp, s))
                if t is None:
                    cells.append("<td></td><td></td><td></td>")
                    continue
                cls = " class=best" if t.wins == best[m] else ""
                cells.append(f"<td{cls}>{_wins(t.wins)}</td><td>{t.mean_rank:.2f}</td><td>{_fmt(t.geomean_ratio_to_best)}</td>")
            lines.append(f'<tr><td class="name">{html.escape(s)}</td>{"".join(cells)}</tr>')
        hidden = "" if cp == shown else " hidden"
        blocks.append(f'<div class="lb" data-cp="{cp:g}"{hidden}><table class="metrics leaderboard"><thead>'
                      f'<tr><th rowspan="2">sampler</th>{head1}</tr><tr>{head2}</tr></thead><tbody>'
                      f'{"".join(lines)}</tbody></table></div>')
    options = "".join(f'<option value="{cp:g}"{" selected" if cp == shown else ""}>{cp:g}%</option>' for cp in cps)
    return (f'<section class="leaderboard" id="leaderboard"><h2>Leaderboard over {len(scenes)} scenes</h2>'
            '<p class="meta">Per metric at one checkpoint: scenes won (lowest mean error over seeds; ties shared), '
            "mean rank, and the geometric mean over scenes of the error divided by the scene's best. Samplers "
            "whose seed ranges overlap, or whose means differ by less than the reference's noise floor, tie. "
            "PSNR is compared as mean squared error and SSIM as 1 - SSIM. Most wins in bold. "
            "<code>dcm-bench leaderboard RUN_DIR</code> prints the same.</p>"
            f'<label>checkpoint <select class="lb-cp" data-target="leaderboard">{options}</select></label>'
            f'{"".join(blocks)}</section>')


def _manifest_html(lay):
    try:
        man = rundir.read_manifest(lay.root)
    except ConfigError:  # an unreadable manifest leaves its section out, not the report
        return ""
    if man is None:
        return ""
    parts = []
    for key in ("command", "matrix", "quality", "seeds", "toolkit", "git_revision", "start_time", "end_time",
                "status", "versions"):
        if man.get(key) not in (None, "", [], {}):
            val = man[key]
            text = json.dumps(val) if isinstance(val, (dict, list)) else str(val)
            parts.append(f"{html.escape(key)}: <code>{html.escape(text)}</code>")
    if not parts:
        return ""
    summary = html.escape(str(man.get("command", "run manifest")))
    return (f'<details class="meta"><summary>run: <code>{summary}</code></summary><p>' + "<br>".join(parts)
            + "</p></details>")


def write_report(run_dir, *, output=None, seed=None, metrics=None, checkpoints=None):
    """Write one self-contained HTML page for a run directory.

    Parameters
    ----------
    run_dir : str or Path
    output : str or Path, optional
        Default ``RUN_DIR/report.html``.
    seed : int, optional
        Seed whose images the comparison shows; default each sampler's
        smallest seed with artifacts.
    metrics : sequence of str, optional
        Metrics drawn as error curves (default every measured one); the
        tables always show every measured metric.
    checkpoints : sequence of float, optional
        Checkpoints whose images the comparison embeds (default all; fewer
        keep a paper-quality page small). Each must have been measured.

    Returns
    -------
    path : Path
    """
    lay = RunLayout(run_dir)
    all_rows = read_results(run_dir)
    rows = ok_rows(all_rows)
    if not rows:
        raise ConfigError(f"run_dir: {str(run_dir)!r} has no successful rows to report")
    chosen = None if metrics is None else plots.check_metrics(metrics, rows)
    if checkpoints is not None:
        checkpoints = {float(c) for c in checkpoints}
        measured = {r["checkpoint_pct"] for r in rows}
        missing = sorted(checkpoints - measured)
        if missing:
            raise ConfigError(f"checkpoints: {', '.join(f'{c:g}' for c in missing)} never measured; measured: "
                             f"{', '.join(f'{c:g}' for c in sorted(measured))}")
    refs = rundir.read_references(run_dir)
    colors = plots.sampler_colors(rundir.sampler_order(rows))
    scenes = rundir.scene_names(rows)
    sections, data = [], []
    for i, scene in enumerate(scenes):
        sid = f"scene-{i}"
        parts = [f'<section class="scene" id="{sid}"><h2>{html.escape(scene)}</h2>']
        floor = (refs.get(scene) or {}).get("floor")
        view = None
        if lay.reference_npz(scene).is_file():
            view = _viewer_data(run_dir, rows, scene, f"viewer-{i}", seed, checkpoints)
        if view is not None:
            data.append(view)
            parts.append("<h3>Image comparison</h3>" + _viewer_html(view))
        else:
            parts.append('<p class="meta">No image artifacts for this scene; the comparison is unavailable.</p>')
        parts.append("<h3>Error curves</h3>" + _plots_html(run_dir, rows, refs, scene, f"plots-{i}", colors, chosen))
        parts.append("<h3>Metrics at each checkpoint (mean over seeds; best in bold)</h3>"
                     + _table_html(metric_table(rows, scene=scene, floor=floor)))
        if view is not None:
            cp = float(view["default"]["cp"])
            ref = rundir.load_reference(run_dir, scene)
            found = rundir.checkpoint_images(run_dir, scene, cp, rows=rows, seed=seed)
            region = plots.find_region(ref, [f["out"] for f in found])
            crop_fig = plots.crop_figure(ref, found, region, scene=scene, checkpoint=cp)
            parts.append(f"<h3>Zoomed crops at {cp:g}% (where the samplers differ most: rows {region[0]}:"
                         f"{region[0] + region[2]}, cols {region[1]}:{region[1] + region[3]})</h3>"
                         f'<div class="crops"><img alt="zoomed crops" src="{_figure_url(crop_fig)}"></div>')
        failed = [r for r in all_rows if r["scene"] == scene and r.get("status", "ok") != "ok"]
        if failed:
            items = "".join(f"<li>{html.escape(r['sampler'])} seed {r['seed']}: {html.escape(r.get('error', ''))}"
                            f"</li>" for r in failed)
            parts.append(f'<h3>Failed runs</h3><ul class="failed">{items}</ul>')
        parts.append("</section>")
        sections.append("\n".join(parts))
    board = leaderboard_html(run_dir, rows)
    nav = "".join(f'<a href="#scene-{i}">{html.escape(s)}</a>' for i, s in enumerate(scenes))
    if board:
        nav = '<a href="#leaderboard">leaderboard</a>' + nav
    payload = embedded_json({"scenes": data})
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>dcm-bench report: {html.escape(lay.root.name)}</title>
<style>{_template("report.css")}</style></head>
<body>
<h1>dcm-bench report: {html.escape(lay.root.name)}</h1>
<p class="meta">Generated {now}. Percentages are shares of a full render's samples: for a pixel sampler, the
distinct work-image pixels evaluated by the oracle (each at the reference's spp); for a spp peer (uniform-spp,
adaptive-spp+DENOISER), the samples of its independent passes over the reference's. Metrics are on the filtered
output image. Display: exposure maps the reference's 99th-percentile luminance to 1, clip to [0, 1], sRGB OETF
(the tone mapping PSNR and SSIM use). Shaded bands: min-max over seeds; dashed line:
the reference's own noise floor; large markers: sampler stages (DCM's end of regular subdivision, of 8x8 boundaries,
of 4x4 blocks).</p>
{_manifest_html(lay)}
<nav>{nav}</nav>
{board}
{"".join(sections)}
<script type="application/json" id="report-data">{payload}</script>
<script>{_template("report.js")}</script>
</body></html>
"""
    path = Path(output) if output is not None else lay.report
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path


def plots_and_report(run_dir):
    """Draw a finished run's plots and write its report; a failure of either is reported, never raised.

    The results are on disk before this runs, so a plotting bug must not lose them.

    Returns
    -------
    ok : bool
    messages : list of str
        What was written, and what failed with its error.
    """
    ok, messages = True, []
    try:
        paths = plots.plot_run(run_dir)
        messages.append(f"{len(paths)} plot(s): {Path(run_dir) / 'plots'}")
    except Exception as exc:
        ok = False
        messages.append(f"dcm-bench: error: plots failed ({type(exc).__name__}: {exc}); results are kept")
    try:
        messages.append(f"report: {write_report(run_dir)}")
    except Exception as exc:
        ok = False
        messages.append(f"dcm-bench: error: report failed ({type(exc).__name__}: {exc}); results are kept")
    return ok, messages
