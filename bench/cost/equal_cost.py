"""Equal-cost comparison on a noisy stack: the renderer's all-pixel images against samplers with confidence relocation.

Guo 1998, Sections 5 and 6.2 (Fig. 12): a few pixels evaluated with many
samples can beat every pixel evaluated with few. Here every contestant
spends samples of one :class:`~oracle.noisy.NoisyStack` (K passes of n spp):

- ``allpixel[c=k]`` is the renderer's image at ``k * n`` spp, the mean of the
  first k passes at every pixel (cost ``k * n * H * W`` samples), for every
  whole-pass budget k;
- a sampler spec such as ``dcm[confidence=8]`` or ``stratified[confidence=auto]``
  runs on a :class:`~oracle.noisy.NoisyStackOracle` and is stopped when its
  spent samples reach each budget;
- ``adaptive-spp`` (:mod:`baselines.adaptive_spp`) is the production peer:
  every pixel, passes added where its half-buffer error is high (Cycles,
  Mitsuba PR #1731). It is not relocation, so :func:`summarize` reports it
  apart from the relocation contestants;
- with ``denoise=("oidn", ...)`` (``--denoise``), each denoiser adds
  ``allpixel[c=k]+NAME`` (the renderer's image at k passes, denoised with the
  albedo and normal of the same k passes when its ``aux`` asks) and
  ``SPEC+NAME`` for every contestant (the same run, its image denoised:
  :class:`~bench.run.registry.DenoisedSampler`). :func:`summarize` keeps the
  denoised rows apart from the verdict, which stays undenoised against
  undenoised, and names the best of them.

Budgets are given in *passes*: budget ``b`` is ``b * n * H * W`` samples, the
cost of ``allpixel[c=b]``. All images are scored with :mod:`bench.measure.metrics` on
the filtered output image against the stack's converged reference, and the
rows follow :data:`bench.store.results.COLUMNS` with these meanings:

- ``checkpoint_pct``: the budget as a percentage of the stack's whole cost
  (K passes at every pixel), so one budget has one checkpoint across
  contestants and ``allpixel[c=k]`` sits at ``100 k / K``;
- ``n_samples``: samples actually spent (the equal-cost abscissa);
- ``oracle_s``: modelled render time of those samples, at the full-frame
  throughput measured when the stack was rendered (``allpixel[c=k]`` gets the
  measured time of its k passes). This is optimistic for pixel subsets, which
  trace at about half that throughput (``dcm-bench timing`` measures it);
- ``sampler_s``, ``reconstruct_s``: the sampler's own measured times; a
  denoiser's time is part of ``reconstruct_s`` (the notes give its share);
- ``wall_s``: ``sampler_s + reconstruct_s + oracle_s``, the modelled wall time
  of producing the image.

Stacks of built-in scenes are rendered once and cached beside the reference
cache (``oracle.io.cache.cache_dir() / "stacks"``) by
:func:`bench.run.stacks.get_stack` (``get_stack`` and ``stack_key`` are
re-exported here).
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from oracle.errors import ConfigError
from oracle.io.files import (
    atomic_save_npz,
    atomic_write_text,
    json_default,
    now_iso,
    versions,
)
from oracle.noisy import NoisyStack, NoisyStackOracle
from oracle.rendering.render import get_reference
from oracle.rendering.scenes import resolve_quality

from bench.cost.equal_cost_table import ALLPIXEL, PEERS, allpixel_column, is_denoised, write_tables
from bench.measure.metrics import HIGHER_IS_BETTER, compute_metrics, rel_l1, rel_l2
from bench.run import registry
from bench.run.single import spend_samples
from bench.run.sources import DEFAULT_SCALE, output_image, reference_floor
from bench.run.stacks import get_stack, stack_key
from bench.show import plots
from bench.show.report import write_report
from bench.store import rundir
from bench.store.layout import RunLayout, slug
from bench.store.results import COLUMNS, append_rows, ok_rows, read_results, update_json

__all__ = [
    "default_samplers",
    "default_budgets",
    "allpixel_levels",
    "stack_key",
    "get_stack",
    "check_relocation_specs",
    "check_budgets",
    "check_denoisers",
    "run_equal_cost",
    "equal_cost_figures",
    "summarize",
]



def default_samplers(passes):
    """The contestants: DCM and stratified at full confidence K and with the stopping rule, and adaptive-spp."""
    K = int(passes)
    out = [f"dcm[confidence={K}]", f"stratified[confidence={K}]"]
    if K >= 2:
        out += ["dcm[confidence=auto]", "stratified[confidence=auto]", "adaptive-spp"]
    return out


def default_budgets(passes):
    """Budgets in passes: 1/4, 1/2 and the powers of two up to K, plus K itself."""
    K = int(passes)
    return sorted({0.25, 0.5, *allpixel_levels(K)})


def allpixel_levels(passes):
    """Confidences of the all-pixel images: powers of two up to K, plus K."""
    K = int(passes)
    out, c = [], 1
    while c <= K:
        out.append(c)
        c *= 2
    if out[-1] != K:
        out.append(K)
    return out


# -- validation ---------------------------------------------------------------------------------------------------
def _confidence_of(spec):
    return dict(spec.params).get("confidence", 1)


def check_relocation_specs(samplers, passes):
    """Parse sampler specs and check their confidence against the stack's K.

    Parameters
    ----------
    samplers : sequence of str
    passes : int
        K of the stack.

    Returns
    -------
    specs : list of registry.Spec
        Deduplicated, in the given order.

    Raises
    ------
    ValueError
        An unknown sampler or parameter, an ``allpixel`` spec (it is always
        included), or a confidence that is not ``auto`` or an integer in
        ``1..K``.
    """
    K = int(passes)
    out = {}
    for text in samplers:
        if str(text).strip().split("[")[0].strip() == ALLPIXEL:
            raise ConfigError(f"sampler {text!r}: the all-pixel images are always included; do not list them")
        spec = registry.parse_spec(text)
        c = _confidence_of(spec)
        if c == "auto":
            if K < 2:
                raise ConfigError(f"sampler {spec.text!r}: confidence=auto needs a stack of at least 2 passes, "
                                 f"this one has K={K}")
        elif isinstance(c, bool) or not isinstance(c, (int, np.integer)):
            raise ConfigError(f"sampler {spec.text!r}: confidence must be an integer or 'auto', got {c!r}")
        elif not 1 <= c <= K:
            raise ConfigError(f"sampler {spec.text!r}: confidence={c} is beyond the stack's K={K} passes "
                             "(use --passes to render more, or a lower confidence)")
        out.setdefault(spec.text, spec)
    if not out:
        raise ConfigError("samplers: expected at least one sampler spec")
    return list(out.values())


def check_denoisers(denoise):
    """Denoiser stages (``--denoise``) parsed and checked, deduplicated in order.

    Parameters
    ----------
    denoise : sequence of str
        ``NAME[key=value,...]``, as ``--denoise`` takes them.

    Returns
    -------
    denoisers : list of (str, tuple, str)
        ``(name, params, text)`` of :func:`bench.run.registry.parse_denoiser`.

    Raises
    ------
    SamplerError
        An unknown or uninstalled denoiser (listing the valid ones) or a bad parameter.
    """
    out = {}
    for item in denoise or ():
        name, params, text = registry.parse_denoiser(item)
        out.setdefault(text, (name, params, text))
    return list(out.values())


def _stack_denoisers(stack, denoise):
    """``(name, params, text, Denoiser)`` of each denoiser; one that asks for aux on a stack without them is refused."""
    out = [(name, params, text, registry.make_denoiser(name, **dict(params)))
           for name, params, text in check_denoisers(denoise)]
    for name, _, text, den in out:
        if den.aux and not stack.has_aux:
            why = stack.meta.get("aux") or "it was rendered without albedo and normal"
            raise ConfigError(f"--denoise {text}: {name} uses {' and '.join(den.aux)} images and this stack has "
                              f"none ({why}); use {name} without aux")
    return out


def check_budgets(budgets, K):
    """Budgets in passes, sorted and deduplicated; each must lie in ``(0, K]``."""
    K = int(K)
    try:
        vals = sorted({float(b) for b in budgets})
    except (TypeError, ValueError):
        raise ConfigError(f"budgets: expected numbers of passes, got {budgets!r}") from None
    if not vals:
        raise ConfigError("budgets: expected at least one budget")
    bad = [b for b in vals if not (math.isfinite(b) and 0 < b <= K)]
    if bad:
        raise ConfigError(f"budgets: each must be in (0, K={K}] passes, got {', '.join(f'{b:g}' for b in bad)}")
    return vals


# -- one contestant -----------------------------------------------------------------------------------------------
def _base_row(scene, quality, shape):
    row = {c: "" for c in COLUMNS}
    row.update(scene=scene, quality=quality, work_height=int(shape[0]), work_width=int(shape[1]))
    return row


def _score(row, ref_work, ref_out, work, scale):
    out = output_image(work, scale=scale)
    row.update(compute_metrics(ref_out, out))
    row.update(rel_l1_work=rel_l1(ref_work, work), rel_l2_work=rel_l2(ref_work, work))
    return out


def _allpixel_rows(stack, ctx, denoiser=None):
    K, n = stack.n_passes, stack.spp_per_pass
    H, W = stack.shape
    times = ctx["pass_times"]
    rows = []
    for c in ctx["allpixel"]:
        t0 = time.perf_counter()
        work = stack.mean_of(c)
        params = {"c": c}
        spec = f"{ALLPIXEL}[c={c}]"
        extra = ""
        if denoiser is not None:
            name, dparams, text, den = denoiser
            # The albedo and normal of the same c passes: what the renderer wrote beside this colour.
            albedo, normal = stack.aux_of(c) if den.aux else (None, None)
            work = den.denoise(work, albedo=albedo, normal=normal)
            spec += "+" + text
            if dparams:
                params["+" + name] = dict(dparams)
            extra = f"; reconstruct_s includes {name}'s {den.last_s:.3f} s"
        recon_s = time.perf_counter() - t0
        row = _base_row(ctx["scene"], ctx["quality"], (H, W))
        row.update(sampler=spec, params=json.dumps(params, sort_keys=True, default=str), seed=0)
        out = _score(row, stack.reference, ctx["ref_out"], work, ctx["scale"])
        render_s = float(sum(times[:c])) if times is not None else math.nan
        pct = 100.0 * c / K
        row.update(checkpoint_pct=pct, evaluated_pct=100.0, n_evaluated=H * W, n_requests=H * W,
                   n_samples=c * n * H * W, sampler_s=0.0, reconstruct_s=recon_s, oracle_s=render_s,
                   wall_s=recon_s + (render_s if math.isfinite(render_s) else 0.0), stage="all pixels",
                   notes=f"mean of passes 0..{c - 1} at every pixel ({c * n} spp); oracle_s: their measured "
                         "render time" + extra,
                   status="ok")
        if ctx["layout"] is not None:
            atomic_save_npz(ctx["layout"].checkpoint_npz(ctx["scene"], spec, 0, pct), out=out,
                             mask=np.packbits(np.ones(H * W, bool)), work_shape=np.array([H, W]))
        rows.append(row)
    return rows


def _sampler_rows(stack, spec, seed, ctx):
    K, n = stack.n_passes, stack.spp_per_pass
    H, W = stack.shape
    c = _confidence_of(spec)
    # The most a new pixel can cost; stepping by budget // bound never overshoots a budget.
    bound = n * (K if c == "auto" else int(c))
    s_per_sample = ctx["s_per_sample"]
    base = _base_row(ctx["scene"], ctx["quality"], (H, W))
    params = dict(spec.params)  # (a reconstructor's parameters have never been written here)
    if spec.denoiser and spec.denoise_params:
        params["+" + spec.denoiser] = dict(spec.denoise_params)
    base.update(sampler=spec.text, params=json.dumps(params, sort_keys=True, default=str), seed=int(seed))
    rows = []
    sampler = None
    t_start = time.perf_counter()
    sampler_s = 0.0
    try:
        oracle = NoisyStackOracle(stack)
        sampler = registry.make_sampler(spec)
        sampler.bind(oracle, seed=int(seed))
        sampler_s = time.perf_counter() - t_start - oracle.time_s
        for b in ctx["budgets"]:
            target = int(round(b * n * H * W))
            # Samplers that spend passes on pixels they already have (adaptive-spp) read the budget as their limit.
            o0, t0 = oracle.time_s, time.perf_counter()
            spend_samples(sampler, oracle, target, unit=bound)
            sampler_s += time.perf_counter() - t0 - (oracle.time_s - o0)
            t0 = time.perf_counter()
            work = sampler.reconstruct()
            recon_s = time.perf_counter() - t0
            if work.shape != (H, W, 3) or not np.isfinite(work).all():
                raise ConfigError(f"{spec.text}: reconstruct() returned shape {work.shape} or non-finite values")
            row = dict(base)
            out = _score(row, stack.reference, ctx["ref_out"], work, ctx["scale"])
            if math.isfinite(s_per_sample):
                oracle_s = oracle.n_samples * s_per_sample
                how = "oracle_s: modelled at the stack's full-frame render throughput"
            else:
                oracle_s = oracle.time_s
                how = "oracle_s: stack look-ups (the stack has no render times)"
            pct = 100.0 * b / K
            notes = list(map(str, sampler.notes)) + [how]
            if getattr(sampler, "denoise_s", None) is not None:
                notes.append(f"reconstruct_s includes {sampler.denoiser.name}'s {sampler.denoise_s:.3f} s")
            if oracle.n_samples < target - bound:
                notes.append(f"finished at {oracle.n_samples} samples, below the budget of {target}")
            row.update(checkpoint_pct=pct, evaluated_pct=100.0 * oracle.n_evaluated / (H * W),
                       n_evaluated=oracle.n_evaluated, n_requests=oracle.n_requests, n_samples=oracle.n_samples,
                       sampler_s=sampler_s, reconstruct_s=recon_s, oracle_s=oracle_s,
                       wall_s=sampler_s + recon_s + oracle_s, stage=str(getattr(sampler, "stage", "") or ""),
                       notes="; ".join(notes), status="ok")
            if ctx["layout"] is not None:
                atomic_save_npz(ctx["layout"].checkpoint_npz(ctx["scene"], spec.text, seed, pct), out=out,
                                 mask=np.packbits(oracle.mask.ravel()), work_shape=np.array([H, W]))
            rows.append(row)
            if sampler.finished:
                break  # every pixel is paid for at its confidence: larger budgets cannot be spent
        if ctx["layout"] is not None:
            marks = {str(k): int(v) for k, v in dict(sampler.stage_marks).items()}
            atomic_write_text(ctx["layout"].stages_json(ctx["scene"], spec.text, seed), json.dumps(marks, indent=1))
    except Exception as exc:  # one failing contestant must not lose the others: it becomes error rows
        message = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        done = {r["checkpoint_pct"] for r in rows}
        for b in ctx["budgets"]:
            pct = 100.0 * b / K
            if pct in done:
                continue
            row = dict(base)
            row.update(checkpoint_pct=pct, status="error", error=message, wall_s=time.perf_counter() - t_start)
            if sampler is not None:
                row["notes"] = "; ".join(map(str, sampler.notes))
            rows.append(row)
    return rows


# -- the comparison -----------------------------------------------------------------------------------------------
def run_equal_cost(stack, out_dir, *, scene, samplers=None, budgets=None, seeds=(0,), quality="", scale=None,
                   stack_path=None, floor=None, command=None, progress=False, denoise=()):
    """Run the equal-cost comparison on one stack and write a run directory.

    Parameters
    ----------
    stack : NoisyStack
    out_dir : str or Path
        Run directory (:mod:`bench.store.layout`); ``results.csv`` rows of the same
        (scene, sampler, seed) are replaced.
    scene : str
        Scene label of the rows.
    samplers : sequence of str, optional
        Relocation contestants; default :func:`default_samplers`.
    budgets : sequence of float, optional
        Budgets in passes, each in ``(0, K]``; default :func:`default_budgets`.
    seeds : sequence of int, optional
        Sampler seeds (the all-pixel images are deterministic: seed 0 only).
    quality : str, optional
        Written in the ``quality`` column.
    scale : int, optional
        Filter-down factor of the output image; default the stack's
        ``meta["scale"]`` (3), or 1 for images smaller than it.
    stack_path : str or Path, optional
        Recorded in references.json and the manifest.
    floor : dict, optional
        Noise-floor metrics of the converged reference (references.json).
    command : str, optional
        Command line for the manifest (default ``sys.argv``).
    progress : bool, optional
        One line per contestant on stderr.
    denoise : sequence of str, optional
        Denoisers, ``NAME[key=value,...]`` (``oidn``, ``oidn[aux=albedo+normal]``):
        each adds ``allpixel[c=k]+NAME`` and ``SPEC+NAME`` for every
        contestant that has no denoiser of its own.

    Returns
    -------
    rows : list of dict
        Every row written, keyed by :data:`bench.store.results.COLUMNS`.

    Raises
    ------
    ConfigError
        A denoiser whose ``aux`` asks for albedo and normal on a stack
        without them, before any row is written.
    """
    if not isinstance(stack, NoisyStack):
        raise TypeError(f"stack must be a NoisyStack, got {type(stack).__name__}")
    K = stack.n_passes
    specs = check_relocation_specs(default_samplers(K) if samplers is None else list(samplers), K)
    budgets = check_budgets(default_budgets(K) if budgets is None else budgets, K)
    denoisers = _stack_denoisers(stack, denoise)
    denoised = [registry.with_denoiser(spec, name, params) for name, params, _, _ in denoisers
                for spec in specs if spec.denoiser is None]
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ConfigError("seeds: expected at least one seed")
    H, W = stack.shape
    if scale is None:
        try:
            scale = int(stack.meta.get("scale", DEFAULT_SCALE))
        except (TypeError, ValueError):
            scale = DEFAULT_SCALE
        scale = scale if H >= scale and W >= scale else 1
    layout = RunLayout(out_dir)
    layout.root.mkdir(parents=True, exist_ok=True)
    times = stack.meta.get("pass_time_s")
    if isinstance(times, (list, tuple)) and len(times) == K and all(isinstance(t, (int, float)) for t in times):
        times = [float(t) for t in times]
        s_per_sample = sum(times) / (K * stack.spp_per_pass * H * W)
    else:
        times, s_per_sample = None, math.nan
    ref_out = output_image(stack.reference, scale=scale)
    layout.scene_dir(scene).mkdir(parents=True, exist_ok=True)
    atomic_save_npz(layout.reference_npz(scene), out=ref_out, work_shape=np.array([H, W]))
    ctx = {"scene": scene, "quality": quality, "scale": int(scale), "ref_out": ref_out, "layout": layout,
           "budgets": budgets, "allpixel": [int(b) for b in budgets if b == int(b)], "pass_times": times, "s_per_sample": s_per_sample}

    ref = stack.as_reference()
    entry = {
        "path": None if stack_path is None else str(stack_path),
        "kind": "noisy stack",
        "quality": quality,
        "sha256": ref.digest(),
        "work_shape": [H, W],
        "output_shape": list(ref_out.shape[:2]),
        "scale": int(scale),
        "meta": stack.meta,
        "floor": floor,
        "stack": {"passes": K, "spp_per_pass": stack.spp_per_pass, "render_s_per_sample": s_per_sample},
    }
    update_json(layout.references, lambda refs: {**refs, scene: entry})
    stamps = versions(("mitsuba", "drjit"))
    manifest = {
        "toolkit": stamps["toolkit"],
        "versions": stamps,
        "command": command if command is not None else shlex.join(sys.argv),
        "kind": "equal-cost",
        "scenes": [scene],
        "samplers": [f"{ALLPIXEL}[c={c}]" for c in ctx["allpixel"]] + [s.text for s in specs]
                    + [f"{ALLPIXEL}[c={c}]+{text}" for _, _, text, _ in denoisers for c in ctx["allpixel"]]
                    + [s.text for s in denoised],
        "denoisers": [text for _, _, text, _ in denoisers],
        "checkpoints": [100.0 * b / K for b in budgets],
        "budgets_passes": budgets,
        "seeds": seeds,
        "quality": quality,
        "stack": {"path": None if stack_path is None else str(stack_path), "passes": K,
                  "spp_per_pass": stack.spp_per_pass},
        "references": {scene: entry["sha256"]},
        "start_time": now_iso(),
        "end_time": None,
        "status": "running",
    }
    atomic_write_text(layout.manifest, json.dumps(manifest, indent=1, default=json_default))

    written = []
    status = "interrupted"
    try:
        rows = _allpixel_rows(stack, ctx)
        append_rows(layout.root, rows)
        written += rows
        for den in denoisers:
            rows = _allpixel_rows(stack, ctx, den)
            append_rows(layout.root, rows)
            written += rows
        for spec in specs + denoised:
            for seed in seeds:
                if progress:
                    print(f"equal-cost: {scene} {spec.text} seed {seed}", file=sys.stderr)
                rows = _sampler_rows(stack, spec, seed, ctx)
                append_rows(layout.root, rows)
                written += rows
                errors = [r["error"] for r in rows if r["status"] != "ok"]
                if errors:
                    print(f"dcm-bench: run failed: {scene} {spec.text} seed {seed}: {errors[0]}", file=sys.stderr)
        status = "complete"
    finally:
        manifest.update(end_time=now_iso(), status=status)
        atomic_write_text(layout.manifest, json.dumps(manifest, indent=1, default=json_default))
    return written


def equal_cost_figures(run_dir, *, metrics=("rel_l1", "relmse", "flip"), out_dir=None, formats=("png", "svg")):
    """The equal-cost plots: error against samples, log-log, the all-pixel images joined as one curve.

    ``allpixel[c=1]``, ``allpixel[c=2]``, ... become one curve labelled
    ``allpixel (c passes)``; stage marks are left out so the curves stay readable.

    Parameters
    ----------
    run_dir : str or Path
        A run directory written by :func:`run_equal_cost`.
    metrics : sequence of str
    out_dir : str or Path, optional
        Default ``RUN_DIR/plots``.
    formats : sequence of str

    Returns
    -------
    paths : list of Path
        ``SCENE__equal_cost__METRIC.FORMAT``.
    """
    from matplotlib.ticker import NullFormatter  # deferred: matplotlib, only figures need it

    rows = ok_rows(read_results(run_dir))
    if not rows:
        raise ConfigError(f"run_dir: {str(run_dir)!r} has no successful rows to plot")
    metrics = plots.check_metrics(metrics, rows)
    refs = rundir.read_references(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else RunLayout(run_dir).plots
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for scene in rundir.scene_names(rows):
        for metric in metrics:
            curves = plots.curve_data(rows, metric=metric, scene=scene, x="n_samples")
            joined = {}
            # allpixel[c=1], allpixel[c=2], ... join as one curve; allpixel[c=k]+oidn as another.
            for col in sorted({allpixel_column(k) for k in curves} - {None}, key=lambda c: (c != ALLPIXEL, c)):
                parts = [v for k, v in curves.items() if allpixel_column(k) == col]
                order = np.argsort(np.concatenate([p["x"] for p in parts]))
                joined[f"{col} (c passes)"] = {k: np.concatenate([p[k] for p in parts])[order] for k in parts[0]}
            joined.update({k: v for k, v in curves.items() if allpixel_column(k) is None})
            colors = plots.sampler_colors([k for k in joined if not k.startswith(f"{ALLPIXEL} (")])
            colors[f"{ALLPIXEL} (c passes)"] = "k"  # the renderer's own images: the line to beat
            fig = plots.metric_figure(joined, metric=metric, scene=f"{scene} at equal cost", x="n_samples",
                                      log=metric not in HIGHER_IS_BETTER,
                                      floor=rundir.noise_floor_of(refs, scene, metric), colors=colors)
            ax = fig.axes[0]
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            for fmt in formats:
                path = out_dir / f"{slug(scene)}__equal_cost__{metric}.{fmt}"
                fig.savefig(path, format=fmt)
                paths.append(path)
    return paths


def summarize(rows, *, metric="rel_l1", tie_rtol=1e-3):
    """Does relocation win at equal cost? One line per all-pixel budget.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run_equal_cost` (or read back from results.csv).
    metric : str
        Lower-is-better metric column.
    tie_rtol : float
        Relative difference below which the two count as a tie (at budget K a
        fixed-confidence sampler evaluates every pixel: the same image).

    Returns
    -------
    lines : list of dict
        Per ``allpixel[c=k]``: ``budget_pct``, ``n_samples``, ``allpixel``
        (its error), ``best`` (the best relocation contestant at that budget,
        mean over seeds), ``best_value``, ``verdict`` (``"relocation"``,
        ``"all-pixel"`` or ``"tie"``) and ``wins`` (verdict is relocation).
        ``peer`` and ``peer_value``: the best of :data:`PEERS` (adaptive-spp)
        at that budget, or None and NaN; it is not a relocation contestant.
        ``denoised`` and ``denoised_value``: the best denoised row
        (``allpixel[c=k]+NAME`` or ``SPEC+NAME``) at that budget, or None and
        NaN; denoised rows take no part in the verdict.
    """
    ok = ok_rows(rows)
    out = []
    for r in ok:
        if allpixel_column(r["sampler"]) != ALLPIXEL:
            continue
        pct = float(r["checkpoint_pct"])
        means, den = {}, {}
        for q in ok:
            if abs(float(q["checkpoint_pct"]) - pct) > 1e-9:
                continue
            if is_denoised(q["sampler"]):
                den.setdefault(q["sampler"], []).append(float(q[metric]))
            elif allpixel_column(q["sampler"]) is None:
                means.setdefault(q["sampler"], []).append(float(q[metric]))
        denoised, denoised_v = None, math.nan
        for name, vals in den.items():
            v = float(np.mean(vals))
            if denoised is None or v < denoised_v:
                denoised, denoised_v = name, v
        best, best_v = None, math.nan
        peer, peer_v = None, math.nan
        for name, vals in means.items():
            if str(name).split("[")[0] in PEERS:
                v = float(np.mean(vals))
                if peer is None or v < peer_v:
                    peer, peer_v = name, v
                continue
            v = float(np.mean(vals))
            if best is None or v < best_v:
                best, best_v = name, v
        ref_v = float(r[metric])
        if best is None or not math.isfinite(best_v):
            verdict = "all-pixel"
        elif abs(best_v - ref_v) <= tie_rtol * abs(ref_v):
            verdict = "tie"
        else:
            verdict = "relocation" if best_v < ref_v else "all-pixel"
        out.append({"budget_pct": pct, "n_samples": int(float(r["n_samples"])), "allpixel_spec": r["sampler"],
                    "allpixel": ref_v, "best": best, "best_value": best_v, "verdict": verdict,
                    "wins": verdict == "relocation", "peer": peer, "peer_value": peer_v,
                    "denoised": denoised, "denoised_value": denoised_v})
    return sorted(out, key=lambda d: d["budget_pct"])


def parse_budgets(text):
    """``"0.5,1,2"`` -> ``[0.5, 1.0, 2.0]`` (budgets in passes over every pixel)."""
    try:
        return [float(b) for b in str(text).split(",") if b.strip()]
    except ValueError:
        raise ConfigError(f"--budgets: expected comma-separated numbers of passes, got {text!r}") from None


def run_scene(scene, out, *, label, quality="default", passes=8, spp_per_pass=4, reference_spp=None, samplers=None,
              budgets=None, seeds=(0,), report=False, command=None, denoise=()):
    """Render or load the scene's stack, run the comparison into ``out``, draw its figures.

    Returns
    -------
    summary : list of str
        One verdict line per metric and budget.
    paths : list of Path
        The figures (and the report when ``report``).
    """
    stack, path = get_stack(scene, quality=quality, passes=passes, spp_per_pass=spp_per_pass,
                            reference_spp=reference_spp)
    _stack_denoisers(stack, denoise)  # aux on a stack without albedo and normal: refused before any other work
    floor = None
    scale = int(resolve_quality(quality)["scale"])
    try:
        ref, _ = get_reference(scene, quality=quality, spp=stack.meta.get("reference_spp"), progress=False)
        if ref.radiance.shape == stack.reference.shape:
            floor = reference_floor(ref, scale=scale)
    except (OSError, ValueError):
        floor = None
    rows = run_equal_cost(stack, out, scene=label, samplers=samplers, budgets=budgets, seeds=seeds,
                          quality=quality, scale=scale, stack_path=path, floor=floor, command=command, progress=True,
                          denoise=denoise)
    words = {"relocation": "relocation wins", "all-pixel": "all-pixel wins", "tie": "tie"}
    summary = []
    for metric in ("rel_l1", "relmse", "flip"):
        for line in summarize(rows, metric=metric):
            reloc = (f"best relocation {line['best']} {line['best_value']:.4f}: {words[line['verdict']]}"
                     if line["best"] else "no relocation contestant")
            summary.append(f"{metric} at {line['n_samples']} samples: {line['allpixel_spec']} {line['allpixel']:.4f}, "
                           f"{reloc}" + (f"; {line['peer']} {line['peer_value']:.4f}" if line["peer"] else "")
                           + (f"; best denoised {line['denoised']} {line['denoised_value']:.4f}"
                              if line["denoised"] else ""))
    write_tables(out)
    paths = [Path(out) / "equal_cost_tables.md"] + equal_cost_figures(out) + plots.plot_run(out, x="n_samples", log=True,
                                                     metrics=["rel_l1", "rel_l2", "relmse", "flip"])
    if report:
        paths.append(write_report(out))
    return summary, paths
