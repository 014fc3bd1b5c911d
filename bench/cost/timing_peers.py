"""Time to reach DCM's error for what a renderer's user would do instead: uniform spp, and adaptive spp.

:mod:`bench.cost.timing` measures DCM up to the end of its 4x4 blocks against a
full render. That answers "how much faster than a full render". This module
answers "how much faster than what I would do anyway": for the same scene,
in the same process, against the same full render, the wall time each peer
needs before its filtered output image is within DCM's relative L1 error.

- ``uniform``: ``mi.render`` of the whole frame, accumulated in passes
  (16 spp up to 64, then ``chunk_spp``); the error is checked after each pass,
  so the time is an upper bound with the granularity of one pass.
- ``adaptive``: :class:`baselines.adaptive_spp.AdaptiveSppSampler` on a
  :class:`~oracle.rendering.live.LiveMitsubaOracle` whose pass is ``unit_spp``
  samples; its error is checked after each of its passes (each ``step``).
  When every pixel has stopped under its noise threshold before the error
  is reached, the run is repeated with half the threshold (at most
  ``tries`` runs), as a user lowers Cycles' noise threshold until the image
  is good enough; the time reported is that of the run that reached it
  (the earlier runs are the price of not knowing the threshold, and are
  reported apart).

Wall time and the process's CPU time (all threads) are both recorded; on a
shared machine the second is the steadier. Only the peer's own work is on the clock: rendering, the sampler's
bookkeeping and the image it returns. Scoring it against the full render
(filtering and the error) is not; neither is it for DCM in :mod:`bench.cost.timing`.
Neither peer may go past the full render's spp per pixel.
"""

from __future__ import annotations

import math
import time

import numpy as np

from oracle.errors import ConfigError
from oracle.rendering.live import LiveMitsubaOracle, aux_integrator
from oracle.stats import derive_seed

from bench.measure.metrics import rel_l1
from bench.run.denoisers import make_denoiser
from bench.run.registry import SamplerSpec, make_sampler, parse_spec
from bench.run.sources import output_image

__all__ = ["DEFAULT_PEER", "PEER_FIELDS", "DENOISED_FIELDS", "uniform_time_to_reach", "adaptive_time_to_reach",
           "denoised_time_to_reach"]

#: Cycles' defaults in the live oracle's units of 16 spp: 64 spp everywhere first (its automatic
#: minimum at noise threshold 0.01), a check every 16 samples, threshold 0.05 (0.01 times Cycles' 5).
DEFAULT_PEER = "adaptive-spp[min_passes=4]"
DEFAULT_UNIT_SPP = 16

PEER_FIELDS = (
    "uniform_s", "uniform_spp", "uniform_reached", "uniform_rel_l1",
    "adaptive_spec", "adaptive_unit_spp", "adaptive_s", "adaptive_reached", "adaptive_rel_l1", "adaptive_samples",
    "adaptive_mean_spp", "adaptive_oracle_s", "adaptive_threshold", "adaptive_tries", "adaptive_tries_s",
    "uniform_cpu_s", "adaptive_cpu_s",
)


#: One row per (scene, denoiser) of ``timing_denoised.csv``: the two peers again, each image denoised.
DENOISED_FIELDS = (
    "scene", "denoiser", "target_rel_l1",
    "uniform_s", "uniform_spp", "uniform_reached", "uniform_rel_l1", "uniform_denoise_s", "uniform_cpu_s",
    "adaptive_spec", "adaptive_s", "adaptive_reached", "adaptive_rel_l1", "adaptive_samples", "adaptive_mean_spp",
    "adaptive_denoise_s", "adaptive_threshold", "adaptive_tries", "adaptive_tries_s", "adaptive_cpu_s",
)


def check_peer(spec=None):
    """The adaptive peer's :class:`~bench.run.registry.SamplerSpec` (default :data:`DEFAULT_PEER`).

    Text (``--peer``) is parsed here; anything but an ``adaptive-spp`` spec is refused.
    """
    peer = parse_spec(spec or DEFAULT_PEER)
    if peer.sampler != "adaptive-spp":
        raise ConfigError(f"--peer: expected an adaptive-spp spec, got {str(peer)!r}")
    return peer


def _uniform_passes(spp, chunk_spp):
    """Pass sizes: 16 up to 64 spp, then ``chunk_spp`` (powers of four for the ldsampler, as the full render)."""
    out, done = [], 0
    while done < spp:
        n = 16 if done < 64 else int(chunk_spp)
        n = min(n, spp - done)
        out.append(n)
        done += n
    return out


def uniform_time_to_reach(mscene, sensor, integrator, full_out, target, *, spp, seed, scale, chunk_spp=64,
                          say=None, denoiser=None, aov=None):
    """Wall time of full-frame rendering until its output image is within ``target`` rel L1 of ``full_out``.

    Parameters
    ----------
    mscene, sensor, integrator
        As :func:`oracle.rendering.live.scene_parts` returns them.
    full_out : (M, N, 3) float32 ndarray
        The filtered full render being compared against (other seeds).
    target : float
        Relative L1 to reach (DCM's).
    spp : int
        Most spp per pixel (the full render's).
    seed : int
    scale : int
        Filter-down factor of the output image.
    chunk_spp : int
    denoiser : Denoiser, optional
        Denoise the accumulated image after each pass before scoring it. The
        time of denoising the image that is reported (the one within target,
        or the last) is counted once; denoising earlier passes to check them
        is off the clock, like the scoring.
    aov : mitsuba.Integrator, optional
        Mitsuba's ``aov`` integrator (:func:`oracle.rendering.live.aux_integrator`),
        needed when ``denoiser.aux`` asks for albedo and normal: each pass is
        rendered with it too, at the same seed and spp (the same samples), on
        the clock.

    Returns
    -------
    result : dict
        ``uniform_s`` (rendering time up to the first pass within target, or
        of all passes), ``uniform_spp``, ``uniform_reached``, ``uniform_rel_l1``;
        with a denoiser also ``uniform_denoise_s`` (part of ``uniform_s``).
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    use_aux = denoiser is not None and bool(denoiser.aux)
    if use_aux and aov is None:
        raise ConfigError(f"{denoiser.name} uses {' and '.join(denoiser.aux)} images and this scene's integrator "
                          "gives none")
    acc = acc_aux = None
    done = 0
    clock = cpu = 0.0
    den_s = den_cpu = 0.0
    err = math.nan
    for k, n in enumerate(_uniform_passes(spp, chunk_spp)):
        c0 = time.process_time()
        t0 = time.perf_counter()
        img = np.asarray(mi.render(mscene, sensor=sensor, integrator=integrator, spp=n,
                                   seed=derive_seed(seed, 1 << 21, k)), dtype=np.float64)[..., :3]
        acc = img * n if acc is None else acc + img * n
        if use_aux:
            # Same sensor, seed and spp as the colour pass: the albedo and normal of the same samples.
            a = np.asarray(mi.render(mscene, sensor=sensor, integrator=aov, spp=n,
                                     seed=derive_seed(seed, 1 << 21, k)), dtype=np.float64)[..., -6:]
            acc_aux = a * n if acc_aux is None else acc_aux + a * n
        done += n
        work = (acc / done).astype(np.float32)
        clock += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if denoiser is not None:
            c0 = time.process_time()
            t0 = time.perf_counter()
            aux = {}
            if use_aux:
                mean = (acc_aux / done).astype(np.float32)
                aux = {"albedo": np.clip(mean[..., :3], 0.0, 1.0), "normal": np.ascontiguousarray(mean[..., 3:])}
            work = denoiser.denoise(work, **aux)
            den_s, den_cpu = time.perf_counter() - t0, time.process_time() - c0
        err = rel_l1(full_out, output_image(work, scale=scale))
        if err <= target:
            break
    clock += den_s
    cpu += den_cpu
    label = "uniform" if denoiser is None else f"uniform+{denoiser.name}"
    if say is not None:
        say(f"{label}: {done} spp in {clock:.2f} s, rel L1 {err:.4f} (target {target:.4f})")
    out = {"uniform_s": clock, "uniform_cpu_s": cpu, "uniform_spp": done, "uniform_reached": bool(err <= target),
           "uniform_rel_l1": err}
    if denoiser is not None:
        out["uniform_denoise_s"] = den_s
    return out


def adaptive_time_to_reach(mscene, sensor, integrator, full_out, target, *, spp, seed, scale, spec=None,
                           unit_spp=DEFAULT_UNIT_SPP, lines=None, tries=3, say=None, denoiser=None):
    """Wall time of ``adaptive-spp`` on the live oracle until its output image is within ``target`` of ``full_out``.

    Parameters
    ----------
    spec : SamplerSpec, optional
        An ``adaptive-spp`` spec, as :func:`check_peer` returns it (default :data:`DEFAULT_PEER`);
        ``max_passes`` defaults to ``spp // unit_spp``.
    unit_spp : int
        Samples of one pass of the live oracle (at most ``spp // 8``, at least 1).
    tries : int
        Most runs, the threshold halved after each run that stopped short of ``target``.
    denoiser : tuple (name, params), optional
        Run ``adaptive-spp[...]+name[params]`` (its image denoised at every
        check; albedo and normal from the live oracle's own samples when its
        ``aux`` asks). As for :func:`uniform_time_to_reach`, the denoising of
        the reported image is counted once, the earlier ones are off the clock.
    Other parameters as :func:`uniform_time_to_reach`.

    Returns
    -------
    result : dict
        ``adaptive_s`` (sampler and oracle time up to the first check within
        target, or to its end), ``adaptive_reached``, ``adaptive_rel_l1``,
        ``adaptive_samples``, ``adaptive_mean_spp``, ``adaptive_oracle_s``,
        ``adaptive_threshold`` (of that run), ``adaptive_tries`` and
        ``adaptive_tries_s`` (the time of the runs before it); with a
        denoiser also ``adaptive_denoise_s`` (part of ``adaptive_s``).
    """
    # At small spp (tests, ci quality) the pass shrinks so that a few passes still fit under spp.
    unit_spp = max(1, min(int(unit_spp), spp // 8))
    if spp % unit_spp:
        raise ValueError(f"unit_spp must divide spp={spp}, got {unit_spp}")
    spec = check_peer(spec)
    params = dict(spec.params)
    params.setdefault("max_passes", spp // unit_spp)
    if params["max_passes"] * unit_spp > spp:
        raise ValueError(f"{spec}: max_passes x {unit_spp} spp is beyond the full render's {spp} spp")
    threshold = float(params.get("threshold", 0.05))
    before_s = 0.0
    for k in range(max(1, int(tries))):
        params["threshold"] = threshold
        den = {} if denoiser is None else {"denoiser": denoiser[0], "denoise_params": denoiser[1]}
        result = _adaptive_run(SamplerSpec("adaptive-spp", params, **den), mscene, sensor, integrator, full_out,
                               target, unit_spp=unit_spp, seed=seed, scale=scale, lines=lines, say=say)
        result.update(adaptive_threshold=threshold, adaptive_tries=k + 1, adaptive_tries_s=before_s)
        if result["adaptive_reached"] or result["adaptive_mean_spp"] >= params["max_passes"] * unit_spp:
            break  # reached, or every pixel at its most passes: a lower threshold cannot help
        before_s += result["adaptive_s"]
        threshold /= 2
    return result


def denoised_time_to_reach(mscene, sensor, integrator, full_out, target, *, denoiser, spp, seed, scale, chunk_spp=64,
                           spec=None, unit_spp=DEFAULT_UNIT_SPP, lines=None, say=None):
    """Both peers, each image denoised by ``denoiser``: the times to reach ``target``, denoising included.

    Parameters
    ----------
    denoiser : tuple (name, params, text)
        As :func:`bench.run.registry.parse_denoiser` returns it.
    Other parameters as :func:`uniform_time_to_reach` and :func:`adaptive_time_to_reach`.

    Returns
    -------
    result : dict
        Keyed by :data:`DENOISED_FIELDS` but ``scene``.

    Raises
    ------
    ConfigError
        The denoiser asks for albedo and normal and the scene's integrator gives none.
    """
    name, params, text = denoiser
    den = make_denoiser(name, **dict(params))
    aov = None
    if den.aux:
        aov, why = aux_integrator(integrator)
        if aov is None:
            raise ConfigError(f"--denoise {text}: {name} uses {' and '.join(den.aux)} images and {why}; "
                              f"use {name} without aux")
    common = {"spp": spp, "seed": seed, "scale": scale, "say": say}
    out = {"denoiser": text, "target_rel_l1": target}
    out.update(uniform_time_to_reach(mscene, sensor, integrator, full_out, target, chunk_spp=chunk_spp,
                                     denoiser=den, aov=aov, **common))
    out.update(adaptive_time_to_reach(mscene, sensor, integrator, full_out, target, spec=spec, unit_spp=unit_spp,
                                      lines=lines, denoiser=(name, params), **common))
    return {k: out.get(k, math.nan) for k in DENOISED_FIELDS if k != "scene"}


def _adaptive_run(spec, mscene, sensor, integrator, full_out, target, *, unit_spp, seed, scale, lines, say):
    smp = make_sampler(spec)
    aux = bool(getattr(getattr(smp, "denoiser", None), "aux", ()))
    # Only a denoiser that asks for albedo and normal has the oracle record them (they cost primary rays).
    extra = {"aux": True} if aux else {}
    oracle = LiveMitsubaOracle(mscene, sensor=sensor, integrator=integrator, spp=unit_spp, seed=seed + 7919,
                               lines=lines, ids=False, **extra)
    H, W = oracle.shape
    clock = cpu = 0.0
    den_s = 0.0
    c0 = time.process_time()
    t0 = time.perf_counter()
    smp.bind(oracle, seed=seed)
    err = math.nan
    while not smp.finished:
        before = oracle.n_samples
        smp.step(oracle.n_pixels)
        work = smp.reconstruct()
        clock += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if spec.denoiser is not None:
            # Denoising to check is off the clock; that of the image reported is added back below.
            den_s = float(smp.denoise_s)
            clock -= den_s
        err = rel_l1(full_out, output_image(work, scale=scale))
        if err <= target or oracle.n_samples == before:
            break
        c0 = time.process_time()
        t0 = time.perf_counter()
    clock += den_s
    if say is not None:
        say(f"{spec}: {clock:.2f} s, {oracle.n_samples / (H * W):.1f} spp on average, rel L1 {err:.4f} "
            f"(target {target:.4f})")
    return {"adaptive_spec": str(spec), "adaptive_unit_spp": unit_spp, "adaptive_s": clock, "adaptive_cpu_s": cpu,
            "adaptive_reached": bool(err <= target), "adaptive_rel_l1": err, "adaptive_samples": int(oracle.n_samples),
            "adaptive_mean_spp": oracle.n_samples / (H * W), "adaptive_oracle_s": oracle.time_s,
            **({"adaptive_denoise_s": den_s} if spec.denoiser is not None else {})}
