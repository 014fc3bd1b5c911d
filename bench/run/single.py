"""One run: a sampler spec bound to a counting oracle on one reference, stepped once to its last checkpoint.

The reconstruction is scored at every checkpoint on the way (the rows of
``results.csv``, keyed by :data:`bench.store.results.COLUMNS`). The runner
calls it for each (scene, spec, seed) of a matrix, in-process, in a worker
process or on a cluster worker (:mod:`bench.run.cluster`); the studies call it
directly.
"""

from __future__ import annotations

import json
import time

import numpy as np

from oracle.core import PixelOracle
from oracle.io.files import atomic_save_npz, atomic_write_text
from oracle.noisy import NoisyStackOracle

from bench.measure.metrics import compute_metrics, rel_l1, rel_l2
from bench.run import registry
from bench.run.sources import output_image, scale_of
from bench.store.results import COLUMNS

__all__ = ["run_one", "spend_samples"]


def _params_json(spec):
    params = dict(spec.params)
    if spec.reconstructor and spec.recon_params:
        params["+" + spec.reconstructor] = dict(spec.recon_params)
    if spec.denoiser and spec.denoise_params:
        params["+" + spec.denoiser] = dict(spec.denoise_params)
    return json.dumps(params, sort_keys=True, default=str)


def _notes_of(sampler):
    """The sampler's notes; for a ``+denoiser`` spec, with this checkpoint's denoising time (part of reconstruct_s)."""
    notes = list(map(str, sampler.notes))
    denoise_s = getattr(sampler, "denoise_s", None)
    if denoise_s is not None:
        notes.append(f"reconstruct_s includes {sampler.denoiser.name}'s {denoise_s:.3f} s")
    return "; ".join(notes)


def _stage_of(sampler):
    for obj in (sampler, getattr(sampler, "inner", None)):
        stage = getattr(obj, "stage", None)
        if stage is not None:
            return str(stage)
    return ""


def spend_samples(sampler, oracle, target, *, unit=None):
    """Step ``sampler`` until it has spent ``target`` samples (the oracle's ``sample_budget``) or stops.

    Parameters
    ----------
    sampler : Sampler
        Bound to ``oracle``.
    oracle : NoisyStackOracle or LiveMitsubaOracle
    target : int
        Samples.
    unit : int, optional
        The most samples one unit of ``step(k)`` can cost, so ``k`` never
        overshoots ``target``; default one pass (``oracle.spp_per_pass``).
    """
    oracle.sample_budget = int(target)
    n = max(1, int(oracle.spp_per_pass if unit is None else unit))
    idle = 0
    while not sampler.finished:
        k = (target - oracle.n_samples) // n  # units still affordable
        if k <= 0:
            break
        before = oracle.n_samples
        if sampler.step(k) == 0 and oracle.n_samples == before:
            idle += 1
            if idle >= 8:
                break
        else:
            idle = 0


def run_one(reference, spec, seed, checkpoints, *, scene, quality="", layout=None, reference_out=None, scale=None,
            on_checkpoint=None, stack=None):
    """Run one sampler spec on one reference and score it at every checkpoint.

    Parameters
    ----------
    reference : Reference
        Finite work-image reference.
    spec : SamplerSpec or str
        The spec, as the runner parsed it; text (from a script) is parsed here.
    seed : int
    checkpoints : tuple of float
        Sorted percentages in (0, 100], as :func:`bench.run.config.parse_checkpoints`
        returns them (not parsed again); the run goes once to the largest.
    scene : str
        Label written in the ``scene`` column.
    quality : str, optional
        Written in the ``quality`` column.
    layout : RunLayout, optional
        Where to write the checkpoint artifacts and ``stages.json``; none if omitted.
    reference_out : (h, w, 3) float32 ndarray, optional
        The filtered reference, if already computed.
    scale : int, optional
        Filter-down factor; default the reference's ``meta["scale"]`` (3).
    on_checkpoint : callable, optional
        Called with each checkpoint percentage once it is scored (progress display).
    stack : NoisyStack, optional
        For a spp peer (:func:`bench.run.stacks.is_spp_peer`): the independent
        passes it spends (:func:`bench.run.stacks.run_stack`), instead of the
        reference's pixels.

    Returns
    -------
    rows : list of dict
        One per checkpoint, keyed by :data:`COLUMNS`. A failure does not
        raise: checkpoints after it get ``status="error"`` rows.

    Notes
    -----
    A ``+denoiser`` spec (``dcm+oidn``) is denoised inside ``reconstruct()``
    (:class:`~bench.run.registry.DenoisedSampler`): the denoiser gets the
    reconstructed colour, so its time is part of ``reconstruct_s`` and
    ``wall_s``, and each row's notes give its share. The oracle here is a
    converged reference, which has no albedo or normal: a denoiser whose
    ``aux`` asks for them fails at bind, before any pixel is evaluated
    (``dcm-bench run`` refuses such a spec before any work).

    A spp peer (``uniform-spp``, ``adaptive-spp+oidn``, given a ``stack``)
    runs on a :class:`~oracle.noisy.NoisyStackOracle` of that stack: at
    checkpoint p % its oracle's ``sample_budget`` is p % of the reference's
    samples (``p / 100 * reference_spp * H * W``) and it steps until that is
    spent. It is scored as a pixel sampler is, against the converged
    reference. Its ``evaluated_pct`` is the share of the reference's samples
    spent (for a pixel sampler the two are equal: p % of the pixels at the
    reference's spp); ``n_evaluated`` stays the distinct pixels it reached,
    ``n_samples`` the samples it spent.
    """
    scale = scale_of(reference) if scale is None else int(scale)
    if reference_out is None:
        reference_out = output_image(reference.radiance, scale=scale)
    h, w = reference.shape
    n_pix = h * w
    base = {c: "" for c in COLUMNS}
    base.update(scene=scene, seed=int(seed), quality=quality, work_height=h, work_width=w)
    rows = []
    sampler_s = oracle_s = 0.0
    spec_text = str(spec)
    t_start = time.perf_counter()
    sampler = None
    try:
        spec = registry.parse_spec(spec)  # a SamplerSpec is returned as it is
        spec_text = str(spec)
        base.update(sampler=spec_text, params=_params_json(spec))
        if stack is None:
            oracle = PixelOracle(reference)
            full_samples = None
        else:
            oracle = NoisyStackOracle(stack)
            full_samples = int(stack.meta["reference_spp"]) * n_pix
        sampler = registry.make_sampler(spec)
        sampler.bind(oracle, seed=int(seed))
        sampler_s += time.perf_counter() - t_start - oracle.time_s
        oracle_s = oracle.time_s
        for pct in checkpoints:
            target = n_pix if pct >= 100 else min(n_pix, max(1, int(round(pct / 100 * n_pix))))
            o0, t0 = oracle.time_s, time.perf_counter()
            if full_samples is None:
                sampler.run_to(target)
            else:
                spend_samples(sampler, oracle, int(round(pct / 100 * full_samples)))
            d_oracle = oracle.time_s - o0
            sampler_s += time.perf_counter() - t0 - d_oracle
            oracle_s += d_oracle
            if pct >= 100 and full_samples is None and not sampler.finished:
                raise RuntimeError(
                    f"{spec_text} stopped at {oracle.n_evaluated} of {n_pix} pixels without finishing "
                    "(the 100% checkpoint requires a finished sampler)"
                )
            t0 = time.perf_counter()
            work = sampler.reconstruct()
            reconstruct_s = time.perf_counter() - t0
            if work.shape != reference.radiance.shape:
                raise ValueError(f"{spec_text}: reconstruct() returned shape {work.shape}, "
                                 f"expected {reference.radiance.shape}")
            if not np.isfinite(work).all():
                raise ValueError(f"{spec_text}: reconstruct() returned non-finite values")
            out = output_image(work, scale=scale)
            row = dict(base)
            row.update(compute_metrics(reference_out, out))
            if full_samples is None:
                evaluated_pct, notes = 100.0 * oracle.n_evaluated / n_pix, _notes_of(sampler)
            else:
                evaluated_pct = 100.0 * oracle.n_samples / full_samples
                notes = "; ".join(filter(None, [
                    _notes_of(sampler),
                    f"spp peer: {evaluated_pct:.4g}% of the reference's samples in passes of {stack.spp_per_pass} "
                    f"spp of {stack.n_passes} independent passes, {100.0 * oracle.n_evaluated / n_pix:.4g}% of "
                    "the pixels reached",
                    # A peer that stopped early is at fewer samples than its column: say so where it is read.
                    f"stopped below its {pct:g}% share" if evaluated_pct < 0.99 * pct else ""]))
            row.update(
                checkpoint_pct=pct,
                evaluated_pct=evaluated_pct,
                n_evaluated=oracle.n_evaluated,
                n_requests=oracle.n_requests,
                n_samples=oracle.n_samples,
                rel_l1_work=rel_l1(reference.radiance, work),
                rel_l2_work=rel_l2(reference.radiance, work),
                sampler_s=sampler_s,
                reconstruct_s=reconstruct_s,
                oracle_s=oracle_s,
                stage=_stage_of(sampler),
                notes=notes,
                status="ok",
            )
            if layout is not None:
                atomic_save_npz(layout.checkpoint_npz(scene, spec_text, seed, pct), out=out,
                                 mask=np.packbits(oracle.mask.ravel()), work_shape=np.array([h, w]))
            row["wall_s"] = time.perf_counter() - t_start
            rows.append(row)
            if on_checkpoint is not None:
                on_checkpoint(pct)
        if layout is not None:
            marks = {str(k): int(v) for k, v in dict(sampler.stage_marks).items()}
            atomic_write_text(layout.stages_json(scene, spec_text, seed), json.dumps(marks, indent=1))
    except Exception as exc:  # a failing sampler must not stop the matrix: it becomes error rows
        done = {r["checkpoint_pct"] for r in rows}
        message = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        for pct in checkpoints:
            if pct in done:
                continue
            row = dict(base)
            row.update(sampler=spec_text, checkpoint_pct=pct, status="error", error=message,
                       wall_s=time.perf_counter() - t_start)
            if sampler is not None:
                row["notes"] = "; ".join(map(str, sampler.notes))
            rows.append(row)
    return rows
