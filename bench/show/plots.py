"""Figures of a run directory: error curves from the CSV, and sample patterns, error maps and crops from its artifacts.

Plot data is built first (:func:`curve_data`, :func:`stage_points`: plain
arrays from the tidy rows), then drawn (:func:`metric_figure`), so the report
and the ``plot`` command draw the same thing.

Display tone mapping (every picture here and in the report) is
:mod:`bench.measure.tonemap`, the one PSNR and SSIM are computed on: one
exposure per scene, from the **reference**, so all samplers are shown alike.
Error maps show the channel mean of ``|F - A|`` on the same exposure (1.0 =
the reference's 99th-percentile luminance).

What a run directory holds is read by :mod:`bench.store.rundir`; this module only draws.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import LogFormatter

from oracle.errors import ConfigError

from bench.store.layout import RunLayout, slug
from bench.measure.metrics import HIGHER_IS_BETTER, METRIC_COLUMNS, metric_label
from bench.measure.tonemap import exposure_scale, tonemap
from bench.store.results import ok_rows, read_results
from bench.store.rundir import (
    checkpoint_images,
    checkpoints_of,
    load_reference,
    noise_floor_of,
    read_references,
    read_stages,
    sampler_base,
    sampler_order,
    scene_names,
)

__all__ = [
    "X_AXES",
    "STAGE_SAMPLERS",
    "check_metrics",
    "pick_checkpoint",
    "curve_data",
    "stage_points",
    "metric_figure",
    "plot_run",
    "abs_error",
    "error_scale",
    "find_region",
    "parse_region",
    "sample_pattern_figure",
    "error_maps",
    "crop_figure",
    "zoom_crops",
    "sampler_colors",
    "picture_figures",
]

# The paper's x-axis is the pixel percentage (Section 3.3), which is the share of a full render's samples a pixel
# sampler spends, and so the axis of the spp peers too; samples and seconds compare oracles of different cost.
X_AXES = {
    "evaluated_pct": "share of a full render's samples, % (= pixels evaluated, for pixel samplers)",
    "n_samples": "samples",
    "wall_s": "wall time (s)",
    "oracle_s": "oracle time (s)",
}
# Samplers whose stage marks the plots draw (stage_points' default).
STAGE_SAMPLERS = ("dcm",)


def pick_checkpoint(checkpoints, target=6.0):
    """The checkpoint nearest ``target`` (the paper's headline comparison is at 6 %)."""
    if not checkpoints:
        raise ConfigError("checkpoints: expected at least one checkpoint")
    return min(checkpoints, key=lambda c: (abs(c - target), c))


def sampler_colors(samplers):
    """A fixed colour per sampler spec, in the given order."""
    palette = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#7f7f7f", "#9467bd", "#8c564b", "#e377c2",
               "#bcbd22", "#17becf")
    return {s: palette[i % len(palette)] for i, s in enumerate(samplers)}


# -- plot data -------------------------------------------------------------------------------------
def curve_data(rows, *, metric, scene, x="evaluated_pct"):
    """Per-sampler curves of ``metric`` against ``x`` for one scene: mean and spread over seeds.

    Parameters
    ----------
    rows : list of dict
        Rows as returned by :func:`read_results`; failed rows are ignored.
    metric : str
        A metric column, one of :data:`METRIC_COLUMNS`.
    scene : str
    x : {'evaluated_pct', 'n_samples', 'wall_s', 'oracle_s'}
        Abscissa. Rows are grouped by checkpoint; ``x`` is averaged over seeds
        like the metric (it differs between seeds for samples and seconds).

    Returns
    -------
    curves : dict
        Sampler spec -> dict of (K,) float arrays sorted by checkpoint:
        ``checkpoint_pct``, ``x``, ``n_evaluated``, ``mean``, ``std``, ``min``,
        ``max`` and ``n`` (seeds counted). Samplers without a finite value are
        left out.
    """
    if metric not in METRIC_COLUMNS:
        raise ConfigError(f"metric: unknown metric {metric!r}; valid metrics: {', '.join(METRIC_COLUMNS)}")
    if x not in X_AXES:
        raise ConfigError(f"x: unknown axis {x!r}; valid axes: {', '.join(X_AXES)}")
    mine = [r for r in ok_rows(rows) if r["scene"] == scene]
    curves = {}
    for sampler in sampler_order(mine):
        groups = {}
        for r in mine:
            if r["sampler"] != sampler:
                continue
            val, xv = r.get(metric, math.nan), r.get(x, math.nan)
            if math.isfinite(val) and math.isfinite(xv):
                groups.setdefault(r["checkpoint_pct"], []).append((xv, val, r.get("n_evaluated", math.nan)))
        if not groups:
            continue
        cps = sorted(groups)
        arr = [np.array(groups[c], float) for c in cps]
        curves[sampler] = {
            "checkpoint_pct": np.array(cps, float),
            "x": np.array([a[:, 0].mean() for a in arr]),
            "n_evaluated": np.array([np.nanmean(a[:, 2]) if np.isfinite(a[:, 2]).any() else np.nan for a in arr]),
            "mean": np.array([a[:, 1].mean() for a in arr]),
            "std": np.array([a[:, 1].std() for a in arr]),
            "min": np.array([a[:, 1].min() for a in arr]),
            "max": np.array([a[:, 1].max() for a in arr]),
            "n": np.array([len(a) for a in arr], float),
        }
    return curves


def stage_points(run_dir, rows, curves, *, scene, x="evaluated_pct", bases=STAGE_SAMPLERS):
    """Stage marks (``stages.json``) of the samplers of ``scene`` named in ``bases``, placed on their curves.

    Parameters
    ----------
    run_dir : str or Path
    rows : list of dict
    curves : dict
        Output of :func:`curve_data` for the same scene and ``x``.
    scene : str
    x : str
        As in :func:`curve_data`. For ``evaluated_pct`` a mark's position is
        exact (its evaluated count over the work-image size); for samples and
        seconds it is interpolated along the curve's evaluated counts.
    bases : sequence of str, optional
        Sampler names (without parameters or ``+reconstructor``) whose marks
        are drawn; default DCM's, whose stages the paper discusses (end of
        regular subdivision, of 8x8 boundaries, of 4x4 blocks).

    Returns
    -------
    stages : dict
        Sampler spec -> list of ``(name, n_evaluated, x, y)``; marks are
        averaged over seeds; ``y`` (the curve's mean interpolated at ``x``)
        is NaN outside the curve's range, and a mark whose ``x`` cannot be
        placed (samples or seconds outside the curve) is left out.
    """
    mine = [r for r in ok_rows(rows) if r["scene"] == scene]
    out = {}
    for sampler, curve in curves.items():
        if bases is not None and sampler_base(sampler) not in bases:
            continue
        marks = {}
        sizes = []
        for seed in sorted({r["seed"] for r in mine if r["sampler"] == sampler}):
            data = read_stages(run_dir, scene, sampler, seed)
            if data is None:
                continue
            for name, n in data.items():
                if isinstance(n, (int, float)) and math.isfinite(n):
                    marks.setdefault(name, []).append(float(n))
        for r in mine:
            if r["sampler"] == sampler:
                sizes.append(r.get("work_height", math.nan) * r.get("work_width", math.nan))
        if not marks:
            continue
        n_pix = float(np.nanmedian(sizes)) if sizes else math.nan
        cx, cy, cn = curve["x"], curve["mean"], curve["n_evaluated"]
        pts = []
        for name, ns in sorted(marks.items(), key=lambda kv: np.mean(kv[1])):
            n = float(np.mean(ns))
            if x == "evaluated_pct":
                if not (math.isfinite(n_pix) and n_pix > 0):
                    continue
                xv = 100.0 * n / n_pix
            else:
                good = np.isfinite(cn)
                if good.sum() < 2 or not cn[good][0] <= n <= cn[good][-1]:
                    continue
                xv = float(np.interp(n, cn[good], cx[good]))
            # Outside the measured range the mark keeps its abscissa but has no point on the curve.
            yv = float(np.interp(xv, cx, cy)) if cx[0] <= xv <= cx[-1] else math.nan
            pts.append((name, n, xv, yv))
        if pts:
            out[sampler] = pts
    return out


# -- drawing curves --------------------------------------------------------------------------------
class _PlainLogFormatter(LogFormatter):
    """Log-axis labels as plain numbers (0.06, not 6x10^-2), short enough for the fixed margins.

    Which minor ticks get a label is still matplotlib's choice, so labels do not crowd.
    """

    def _num_to_string(self, x, vmin, vmax):
        return f"{x:g}"


def metric_figure(curves, *, metric, scene, x="evaluated_pct", log=False, floor=None, stages=None, colors=None):
    """Draw one metric of one scene: every sampler's mean as a line, its min-max over seeds as a band.

    Parameters
    ----------
    curves : dict
        Output of :func:`curve_data`.
    metric, scene, x : str
    log : bool
        Logarithmic error axis.
    floor : float, optional
        The reference's noise floor for this metric, drawn as a horizontal line.
    stages : dict, optional
        Output of :func:`stage_points`, drawn as markers on the curves (as a
        dotted vertical line where the mark lies outside its curve).
    colors : dict, optional
        Sampler spec -> colour; defaults to a fixed palette in curve order.

    Returns
    -------
    fig : matplotlib.figure.Figure
    """
    colors = colors or sampler_colors(list(curves))
    # Fixed margins: constrained layout costs as much as drawing, and these figures all look alike.
    fig = Figure(figsize=(6.4, 4.2), dpi=100)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.12, top=0.92)
    ax = fig.add_subplot()
    for sampler, c in curves.items():
        col = colors.get(sampler, "k")
        ax.plot(c["x"], c["mean"], "-o", color=col, ms=3, lw=1.5, label=sampler)
        if (c["n"] > 1).any():
            ax.fill_between(c["x"], c["min"], c["max"], color=col, alpha=0.18, lw=0)
    markers = "v^sDP*X"
    for sampler, pts in (stages or {}).items():
        col = colors.get(sampler, "k")
        for k, (name, _n, xv, yv) in enumerate(pts):
            label = f"{sampler}: {name.replace('_', ' ')}"
            if math.isfinite(yv):
                ax.plot([xv], [yv], markers[k % len(markers)], color=col, ms=7, mec="k", mew=0.6,
                        label=label, zorder=5)
            else:
                ax.axvline(xv, color=col, ls=":", lw=1.2, label=label)
    if floor is not None and math.isfinite(floor) and (floor > 0 or not log):
        ax.axhline(floor, color="0.35", ls="--", lw=1, label="reference noise floor")
    if log:
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(_PlainLogFormatter())
        ax.yaxis.set_minor_formatter(_PlainLogFormatter(labelOnlyBase=False))
    better = "higher is better" if metric in HIGHER_IS_BETTER else "lower is better"
    ax.set_xlabel(X_AXES.get(x, x))
    ax.set_ylabel(metric_label(metric))
    ax.set_title(f"{scene}: {metric_label(metric)} ({better})", fontsize=11)
    ax.grid(True, which="both", alpha=0.3)
    if curves:
        ax.legend(fontsize=7, loc="best")
    return fig


def _metrics_present(rows):
    return [m for m in METRIC_COLUMNS if any(math.isfinite(r.get(m, math.nan)) for r in rows)]


def check_metrics(metrics, rows):
    """Validate metric names against :data:`METRIC_COLUMNS` and the run's rows; None means every measured one."""
    present = _metrics_present(rows)
    if metrics is None:
        return present
    metrics = list(metrics)
    bad = [m for m in metrics if m not in METRIC_COLUMNS]
    if bad:
        raise ConfigError(f"metrics: unknown metric(s) {', '.join(bad)}; valid metrics: {', '.join(METRIC_COLUMNS)}")
    unmeasured = [m for m in metrics if m not in present]
    if unmeasured:
        raise ConfigError(f"metrics: {', '.join(unmeasured)} never measured in this run; "
                         f"measured: {', '.join(present) or '(none)'}")
    return metrics


def plot_run(run_dir, *, log=False, metrics=None, x="evaluated_pct", out_dir=None, formats=("png", "svg")):
    """Draw one figure per metric and scene of a run, from its CSV (and stage marks if present).

    Parameters
    ----------
    run_dir : str or Path
    log : bool, optional
        Logarithmic error axis.
    metrics : sequence of str, optional
        Metric columns to draw; default every metric measured in the run.
    x : {'evaluated_pct', 'n_samples', 'wall_s', 'oracle_s'}, optional
    out_dir : str or Path, optional
        Default ``RUN_DIR/plots``.
    formats : sequence of str, optional
        Matplotlib file formats.

    Returns
    -------
    paths : list of Path
        Files written, ``SCENE__METRIC__X[__log].FORMAT``.
    """
    if x not in X_AXES:
        raise ConfigError(f"x: unknown axis {x!r}; valid axes: {', '.join(X_AXES)}")
    rows = ok_rows(read_results(run_dir))
    if not rows:
        raise ConfigError(f"run_dir: {str(run_dir)!r} has no successful rows to plot")
    metrics = check_metrics(metrics, rows)
    refs = read_references(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else RunLayout(run_dir).plots
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = sampler_colors(sampler_order(rows))
    paths = []
    for scene in scene_names(rows):
        for metric in metrics:
            curves = curve_data(rows, metric=metric, scene=scene, x=x)
            if not curves:
                continue
            stages = stage_points(run_dir, rows, curves, scene=scene, x=x)
            fig = metric_figure(curves, metric=metric, scene=scene, x=x, log=log,
                                floor=noise_floor_of(refs, scene, metric), stages=stages, colors=colors)
            stem = f"{slug(scene)}__{metric}__{x}" + ("__log" if log else "")
            for fmt in formats:
                path = out_dir / f"{stem}.{fmt}"
                fig.savefig(path, format=fmt)
                paths.append(path)
    return paths


# -- images ----------------------------------------------------------------------------------------
def abs_error(reference, approx):
    """Channel mean of the absolute error, the quantity of the paper's Fig. 11.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray

    Returns
    -------
    error : (M, N) float32 ndarray
    """
    reference, approx = np.asarray(reference), np.asarray(approx)
    if reference.shape != approx.shape or reference.ndim != 3:
        raise ConfigError(f"approx: expected shape {reference.shape} like reference, got {approx.shape}")
    return np.abs(approx.astype(np.float32) - reference.astype(np.float32)).mean(axis=-1)


def error_scale(errors):
    """Shared colour-scale top of error maps: the 99th percentile over all of them (1.0 if none is positive).

    Parameters
    ----------
    errors : sequence of (M, N) ndarray

    Returns
    -------
    vmax : float
    """
    vmax = float(np.nanpercentile(np.concatenate([np.ravel(e) for e in errors]), 99))
    return vmax if math.isfinite(vmax) and vmax > 0 else 1.0


def _window_sums(img, rows, cols):
    s = np.zeros((img.shape[0] + 1, img.shape[1] + 1), np.float64)
    s[1:, 1:] = img.cumsum(0).cumsum(1)
    return s[rows:, cols:] - s[:-rows, cols:] - s[rows:, :-cols] + s[:-rows, :-cols]


def find_region(reference, approximations, *, size=None):
    """The crop where the samplers differ most: the window maximizing the across-sampler variance of local error.

    Parameters
    ----------
    reference : (M, N, 3) ndarray
    approximations : sequence of (M, N, 3) ndarray
        One per sampler. With a single one the window of largest error is chosen.
    size : (int, int), optional
        Window ``(rows, cols)``; default a square of a third of the shorter side.

    Returns
    -------
    region : tuple of int
        ``(row0, col0, rows, cols)``.
    """
    reference = np.asarray(reference)
    h, w = reference.shape[:2]
    if not approximations:
        raise ConfigError("approximations: expected at least one image")
    if size is None:
        side = max(4, min(h, w) // 3)
        size = (min(side, h), min(side, w))
    rows, cols = int(size[0]), int(size[1])
    if not (0 < rows <= h and 0 < cols <= w):
        raise ConfigError(f"size: expected a window inside the {h}x{w} image, got {rows}x{cols}")
    local = np.stack([_window_sums(abs_error(reference, a), rows, cols) for a in approximations])
    score = local.var(axis=0) if len(approximations) > 1 else local[0]
    if not np.any(score > 0):
        score = local.mean(axis=0)
    r0, c0 = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(r0), int(c0), rows, cols


def parse_region(text):
    """``"row0,col0,rows,cols"`` -> tuple of 4 ints (sizes positive, origin non-negative)."""
    try:
        vals = tuple(int(v) for v in str(text).split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4 or vals[0] < 0 or vals[1] < 0 or vals[2] <= 0 or vals[3] <= 0:
        raise ConfigError(f"region: expected row0,col0,rows,cols (non-negative integers, positive sizes), got {text!r}")
    return vals


def _check_region(region, shape):
    r0, c0, rows, cols = region
    if r0 + rows > shape[0] or c0 + cols > shape[1]:
        raise ConfigError(f"region: {r0},{c0},{rows},{cols} does not fit the {shape[0]}x{shape[1]} output image")
    return region


def _panel_figure(n, aspect, *, width=3.0, extra_h=0.6):
    fig = Figure(figsize=(width * n, width * aspect + extra_h), dpi=110, layout="constrained")
    axes = [fig.add_subplot(1, n, k + 1) for k in range(n)]
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    return fig, axes


def _caption(item):
    pct = item["row"].get("evaluated_pct", math.nan)
    return f"{item['sampler']}\n{pct:.2f}% evaluated"


def _save(fig, path):
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _picture_path(run_dir, scene, kind, checkpoint, out_dir):
    out_dir = Path(out_dir) if out_dir is not None else RunLayout(run_dir).plots
    return out_dir / f"{slug(scene)}__{kind}__{float(checkpoint):g}.png"


def sample_pattern_figure(run_dir, scene, checkpoint, *, seed=None, samplers=None, out_dir=None):
    """Evaluated-pixel masks of every sampler side by side (the paper's Fig. 5); evaluated pixels are black.

    Returns
    -------
    path : Path
        ``SCENE__pattern__PCT.png`` in ``out_dir`` (default ``RUN_DIR/plots``).
    """
    items = checkpoint_images(run_dir, scene, checkpoint, seed=seed, samplers=samplers)
    h, w = items[0]["mask"].shape
    fig, axes = _panel_figure(len(items), h / w)
    for ax, it in zip(axes, items):
        ax.imshow(~it["mask"], cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(_caption(it), fontsize=9)
    fig.suptitle(f"{scene}: sample patterns at {float(checkpoint):g}%", fontsize=11)
    return _save(fig, _picture_path(run_dir, scene, "pattern", checkpoint, out_dir))


def error_maps(run_dir, scene, checkpoint, *, seed=None, samplers=None, out_dir=None):
    """Absolute error of each sampler's approximation against the reference (the paper's Fig. 11).

    All maps share one colour scale (the 99th percentile over the samplers),
    in display-exposure units (see the module docstring).

    Returns
    -------
    path : Path
        ``SCENE__error__PCT.png``.
    """
    ref = load_reference(run_dir, scene)
    items = checkpoint_images(run_dir, scene, checkpoint, seed=seed, samplers=samplers)
    exposure = exposure_scale(ref)
    errs = [abs_error(ref, it["out"]) * exposure for it in items]
    vmax = error_scale(errs)
    h, w = ref.shape[:2]
    fig, axes = _panel_figure(len(items) + 1, h / w)
    axes[0].imshow(tonemap(ref, exposure=exposure), interpolation="nearest")
    axes[0].set_title("reference", fontsize=9)
    im = None
    for ax, it, e in zip(axes[1:], items, errs):
        im = ax.imshow(e, cmap="magma", vmin=0, vmax=vmax, interpolation="nearest")
        ax.set_title(f"{_caption(it)}, rel L1 {it['row'].get('rel_l1', math.nan):.4g}", fontsize=9)
    fig.colorbar(im, ax=axes[1:], shrink=0.8, label="|F - A| (display exposure)")
    fig.suptitle(f"{scene}: absolute error at {float(checkpoint):g}%", fontsize=11)
    return _save(fig, _picture_path(run_dir, scene, "error", checkpoint, out_dir))


def crop_figure(reference, items, region, *, scene, checkpoint):
    """Draw the reference with the crop outlined, its crop, and each sampler's crop (the paper's Fig. 4).

    Parameters
    ----------
    reference : (M, N, 3) ndarray
    items : list of dict
        As returned by :func:`checkpoint_images`.
    region : (int, int, int, int)
        ``(row0, col0, rows, cols)`` on the output image.
    scene : str
    checkpoint : float

    Returns
    -------
    fig : matplotlib.figure.Figure
    """
    r0, c0, rows, cols = _check_region(tuple(int(v) for v in region), reference.shape)
    exposure = exposure_scale(reference)
    crop = (slice(r0, r0 + rows), slice(c0, c0 + cols))
    h, w = reference.shape[:2]
    n = len(items) + 2
    fig = Figure(figsize=(2.8 * n, 3.3), dpi=110, layout="constrained")
    axes = [fig.add_subplot(1, n, k + 1) for k in range(n)]
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].imshow(tonemap(reference, exposure=exposure), interpolation="nearest")
    axes[0].add_patch(Rectangle((c0 - 0.5, r0 - 0.5), cols, rows, fill=False, ec="#00e5ff", lw=1.5))
    axes[0].set_title(f"reference {h}x{w}\ncrop rows {r0}:{r0 + rows}, cols {c0}:{c0 + cols}", fontsize=9)
    axes[1].imshow(tonemap(reference[crop], exposure=exposure), interpolation="nearest")
    axes[1].set_title("reference (crop)", fontsize=9)
    for ax, it in zip(axes[2:], items):
        ax.imshow(tonemap(it["out"][crop], exposure=exposure), interpolation="nearest")
        ax.set_title(f"{_caption(it)}\nrel L1 {it['row'].get('rel_l1', math.nan):.4g}", fontsize=9)
    fig.suptitle(f"{scene}: zoomed crops at {float(checkpoint):g}%", fontsize=11)
    return fig


def zoom_crops(run_dir, scene, checkpoint, *, region=None, seed=None, samplers=None, out_dir=None):
    """The same region of every sampler's approximation, beside the reference's (the paper's Fig. 4).

    Parameters
    ----------
    region : (int, int, int, int) or str, optional
        ``(row0, col0, rows, cols)`` on the output image, or the same as a
        comma-separated string. Default: :func:`find_region` (where the
        samplers differ most).

    Returns
    -------
    path : Path
        ``SCENE__crops__PCT.png``.
    """
    ref = load_reference(run_dir, scene)
    items = checkpoint_images(run_dir, scene, checkpoint, seed=seed, samplers=samplers)
    if region is None:
        region = find_region(ref, [it["out"] for it in items])
    elif isinstance(region, str):
        region = parse_region(region)
    fig = crop_figure(ref, items, region, scene=scene, checkpoint=checkpoint)
    return _save(fig, _picture_path(run_dir, scene, "crops", checkpoint, out_dir))


def picture_figures(run_dir, *, checkpoint=None, region=None, seed=None, out_dir=None):
    """Sample patterns, error maps and crops of every scene that has image artifacts.

    Parameters
    ----------
    checkpoint : float, optional
        Default: the measured checkpoint nearest 6 % in each scene.
    region : tuple or str, optional
        Crop region for :func:`zoom_crops` (the same for all scenes).

    Returns
    -------
    paths : list of Path
    """
    rows = ok_rows(read_results(run_dir))
    lay = RunLayout(run_dir)
    if isinstance(region, str):
        region = parse_region(region)
    paths = []
    for scene in scene_names(rows):
        if not lay.reference_npz(scene).is_file():
            continue
        cps = checkpoints_of(rows, scene)
        if not cps:
            continue
        cp = pick_checkpoint(cps) if checkpoint is None else float(checkpoint)
        if cp not in cps:
            raise ConfigError(f"checkpoint: {cp:g}% was not measured on scene {scene!r}; measured: "
                             f"{', '.join(f'{c:g}' for c in cps)}")
        try:
            checkpoint_images(run_dir, scene, cp, rows=rows)
        except ValueError:
            continue  # this scene's runs kept no image artifacts
        paths.append(sample_pattern_figure(run_dir, scene, cp, seed=seed, out_dir=out_dir))
        paths.append(error_maps(run_dir, scene, cp, seed=seed, out_dir=out_dir))
        paths.append(zoom_crops(run_dir, scene, cp, region=region, seed=seed, out_dir=out_dir))
    return paths
