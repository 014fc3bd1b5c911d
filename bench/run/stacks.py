"""Noisy stacks of rendered scenes: the independent passes that equal-samples peers spend, cached like references.

A :class:`~oracle.noisy.NoisyStack` holds K independent passes of n spp of a
scene beside its converged reference. :func:`get_stack` renders one once and
caches it beside the reference cache; ``dcm-bench equal-cost`` and the
studies take theirs from here, and so does ``dcm-bench run`` for its
*spp peers* (:func:`is_spp_peer`): ``uniform-spp``, ``adaptive-spp`` with a
denoiser, and any ``+denoiser`` on them.

The run's stack (:func:`run_stack`). At checkpoint p %, a spp peer may spend
p % of the reference's samples, ``p / 100 * reference_spp * H * W``; so the
stack holds at least the reference's spp at the highest checkpoint:
:func:`run_stack_plan` takes passes of n = 4 spp (the fewest Mitsuba's
``ldsampler``, the reference's sampler, draws: it rounds 1, 2 or 3 up to 4),
multiplied by 4 until at most :data:`MAX_RUN_PASSES` passes are needed, and
``K = max(2, ceil(RUN_HEADROOM * reference_spp * max_checkpoint / 100 / n))``
of them (2: ``adaptive-spp``'s fewest). :data:`RUN_HEADROOM` (2) is room
for the adaptive peers: a stack of exactly the last checkpoint's samples
caps every pixel at the average there, so at that checkpoint an adaptive
sampler could not put more passes on a hard pixel than a uniform one does.
``uniform-spp`` takes the same passes from either stack (pass k is seeded
by k alone), so its rows do not depend on the headroom. Its cost is about
twice the highest checkpoint's share of a reference render, plus the
albedo and normal passes. Its passes are
seeded with :data:`RUN_PASS_TAG` (``oracle.rendering.stack.render_stack``'s
``pass_tag``), so they share no seed, hence no sample, with the reference
they are scored against; equal-cost's stacks keep their seeds (and their
cache entries).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from baselines.adaptive_spp import AdaptiveSppSampler
from oracle.errors import ConfigError
from oracle.io.cache import cache_dir as default_cache_dir
from oracle.io.cache import cache_paths
from oracle.io.files import atomic_write_text, file_lock
from oracle.noisy import STACK_VERSION, read_stack, write_stack
from oracle.rendering.render import reference_key
from oracle.rendering.scenes import resolve_quality
from oracle.rendering.stack import render_stack

from bench.run.registry import base_sampler, make_sampler

__all__ = [
    "MAX_RUN_PASSES",
    "RUN_HEADROOM",
    "RUN_PASS_TAG",
    "stack_key",
    "get_stack",
    "is_spp_peer",
    "run_stack_plan",
    "run_stack",
]

# The passes of a run's stack derive their seeds from (seed, RUN_PASS_TAG, k): never the reference's (seed, half, k).
RUN_PASS_TAG = 23
# At most this many passes in a run's stack; past it a pass holds 4 times the samples.
MAX_RUN_PASSES = 64
# The run's stack holds this many times the last checkpoint's samples, so adaptive peers are not capped at the mean.
RUN_HEADROOM = 2


def stack_key(scene, *, quality="default", passes=8, spp_per_pass=4, reference_spp=None, seed=0, work_shape=None,
              pass_tag=None):
    """Cache key of a scene's noisy stack: the reference's key plus the passes' settings.

    ``stack_version`` (:data:`oracle.noisy.STACK_VERSION`) changes whenever
    what a stack holds changes (version 2: albedo and normal per pass), so a
    stack cached by an older version is rendered again instead of served.
    ``pass_tag`` (the run's stacks) is in the key only when given, so
    equal-cost's keys are what they were.
    """
    key = reference_key(scene, quality=quality, spp=reference_spp, seed=seed, work_shape=work_shape)
    key.update(kind="noisy stack", passes=int(passes), spp_per_pass=int(spp_per_pass), stack_version=STACK_VERSION)
    if pass_tag is not None:
        key["pass_tag"] = int(pass_tag)
    return key


def get_stack(scene, *, quality="default", passes=8, spp_per_pass=4, reference_spp=None, seed=0, cache_dir=None,
              progress=True, work_shape=None, pass_tag=None):
    """The noisy stack of a scene from the cache, rendering it only if absent.

    Parameters
    ----------
    scene : str or Path
        Built-in scene name or Mitsuba XML file.
    quality : {'ci', 'default', 'paper'}
    passes : int
        K, independent passes.
    spp_per_pass : int
        n, samples per pixel of each pass.
    reference_spp : int, optional
        Samples per pixel of the converged reference; default the quality
        preset's, so the reference cache is reused.
    seed : int
    cache_dir : str or Path, optional
        Default ``oracle.io.cache.cache_dir() / "stacks"``.
    progress : bool
    work_shape : (2,) tuple of int or 'film', optional
        An XML scene's work shape (``run --size``); default the preset's.
    pass_tag : int, optional
        Seeds the passes apart from the reference
        (:func:`oracle.rendering.stack.render_stack`).

    Returns
    -------
    stack : NoisyStack
    path : Path
        The cached stack file.
    """
    for name, v in (("passes", passes), ("spp_per_pass", spp_per_pass)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ConfigError(f"{name} must be a positive integer, got {v!r}")
    if reference_spp is None:
        reference_spp = resolve_quality(quality)["spp"]
    key = stack_key(scene, quality=quality, passes=passes, spp_per_pass=spp_per_pass,
                    reference_spp=reference_spp, seed=seed, work_shape=work_shape, pass_tag=pass_tag)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir() / "stacks"
    exr_path, json_path = cache_paths(key, cache_dir=root)
    if exr_path.is_file():
        return read_stack(exr_path), exr_path
    root.mkdir(parents=True, exist_ok=True)
    with file_lock(exr_path.with_name(exr_path.name + ".lock")):
        if exr_path.is_file():  # another process rendered it while we waited
            return read_stack(exr_path), exr_path
        stack = render_stack(scene, quality=quality, passes=int(passes), spp_per_pass=int(spp_per_pass),
                             reference_spp=int(reference_spp), seed=seed, progress=progress, work_shape=work_shape,
                             pass_tag=pass_tag)
        stack.meta.setdefault("quality", quality)
        atomic_write_text(json_path, json.dumps(key, indent=2, sort_keys=True, default=str) + "\n")
        write_stack(exr_path, stack)
    return read_stack(exr_path), exr_path


def is_spp_peer(spec):
    """Whether ``dcm-bench run`` runs this spec on a stack's independent passes (at equal samples).

    True for a spec whose source needs a renderer (``uniform-spp``, with any
    reconstructor or denoiser) and for ``adaptive-spp`` with a denoiser
    (``adaptive-spp+oidn``). Plain ``adaptive-spp`` (and ``adaptive-spp+RECON``)
    stays what it was in ``run``: on the converged reference, every pixel
    once, its rows unchanged.

    Parameters
    ----------
    spec : SamplerSpec
    """
    base = base_sampler(make_sampler(spec))
    return bool(getattr(base, "needs_renderer", False)) or (
        isinstance(base, AdaptiveSppSampler) and bool(spec.denoiser))


def run_stack_plan(reference_spp, max_checkpoint):
    """K passes of n spp for a run whose reference has ``reference_spp`` and whose last checkpoint is given.

    Returns
    -------
    passes, spp_per_pass : int
        ``K * n >= RUN_HEADROOM * reference_spp * max_checkpoint / 100``; see
        the module docstring.
    """
    need = float(reference_spp) * float(max_checkpoint) / 100.0
    n = 4
    while math.ceil(need / n - 1e-9) > MAX_RUN_PASSES:
        n *= 4
    return max(2, math.ceil(RUN_HEADROOM * need / n - 1e-9)), n


def run_stack(source, reference, checkpoints, *, progress=True, cache_dir=None):
    """The stack a run's spp peers spend on one rendered scene, from the cache or rendered.

    Parameters
    ----------
    source : SceneSource
        A ``"builtin"`` or ``"xml"`` source.
    reference : Reference
        The run's converged reference of that source (its ``spp`` and ``seed``
        pick the stack's reference, which is the same cache entry).
    checkpoints : tuple of float
    progress : bool
    cache_dir : str or Path, optional

    Returns
    -------
    stack : NoisyStack
    path : Path
    """
    ref_spp = int(reference.meta.get("spp"))
    K, n = run_stack_plan(ref_spp, max(checkpoints))
    opts = source.render_options()
    stack, path = get_stack(source.value, quality=source.quality, passes=K, spp_per_pass=n, reference_spp=ref_spp,
                            seed=int(reference.meta.get("seed", 0)), cache_dir=cache_dir, progress=progress,
                            work_shape=opts.get("work_shape"), pass_tag=RUN_PASS_TAG)
    if tuple(stack.shape) != tuple(reference.shape):
        raise ConfigError(f"scene {source.label!r}: its stack is {stack.shape[0]}x{stack.shape[1]}, its reference "
                          f"{reference.shape[0]}x{reference.shape[1]}")
    return stack, path
