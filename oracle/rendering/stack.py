"""Rendering a noisy stack with Mitsuba: K independent passes of n spp and a converged reference."""

from __future__ import annotations

import sys
import time

import numpy as np

from ..noisy import NoisyStack
from ..stats import derive_seed
from . import render
from .live import aux_integrator, primary_ids, scene_parts
from .variant import renderer_version, variant

__all__ = ["render_stack"]


def _aux_note(scene_name, reason):
    print(f"dcm-bench: note: {scene_name or 'the scene'}: {reason}; the noisy passes have colour only, "
          "so denoisers get no albedo or normal", file=sys.stderr, flush=True)


def _film_dict(d):
    """The film sub-dict of a Mitsuba scene dict (the first sensor's)."""
    for v in d.values():
        if isinstance(v, dict) and isinstance(v.get("film"), dict):
            return v["film"]
    raise ValueError("scene dict has no sensor with a 'film' entry")


def _copy_dicts(d):
    """Copy the nested dicts of a scene dict; leaves (Mitsuba transforms, arrays) are shared, not copied."""
    return {k: _copy_dicts(v) if isinstance(v, dict) else v for k, v in d.items()}


def _prepare_dict(d, work_shape):
    d = _copy_dicts(d)
    film = _film_dict(d)
    if work_shape is not None:
        film["height"], film["width"] = int(work_shape[0]), int(work_shape[1])
    # Box filter: one work pixel is the mean of its own samples, as in the live oracle.
    film["rfilter"] = {"type": "box"}
    return d


def _load_mitsuba(scene, work_shape):
    """A Mitsuba dict or loaded scene -> (scene, sensor, integrator); dicts get the work shape and a box filter."""
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    if isinstance(scene, dict):
        if mi.variant() is None:
            variant()
        scene = mi.load_dict(_prepare_dict(scene, work_shape), optimize=False)
    if not isinstance(scene, mi.Scene):
        raise TypeError(
            "scene must be a built-in scene name, a Mitsuba XML path, a SceneDesc, a Mitsuba scene dict "
            f"or a loaded mitsuba Scene, got {type(scene).__name__}"
        )
    sensor = scene.sensors()[0]
    W, H = (int(v) for v in sensor.film().crop_size())
    if work_shape is not None and (H, W) != tuple(int(s) for s in work_shape):
        raise ValueError(f"work_shape {tuple(work_shape)} does not match the scene's film {H}x{W}")
    return scene, sensor, scene.integrator()


def render_stack(scene, *, work_shape=None, quality="default", passes=8, spp_per_pass=4, reference_spp=1024,
                 seed=0, pass_tag=None, cache_dir=None, progress=True):
    """Render K independent noisy passes and a converged reference with Mitsuba.

    Parameters
    ----------
    scene : str, Path, SceneDesc, dict or mitsuba.Scene
        A built-in scene name, Mitsuba XML file or ``SceneDesc`` (rendered
        through :mod:`oracle.rendering.render`, whose cached reference at
        ``reference_spp`` supplies the converged image, ids and lines); a
        Mitsuba scene dict (its film is resized to ``work_shape`` and given a
        box filter); or a scene loaded with ``optimize=False`` (used as is; a
        box ``rfilter`` keeps the passes pixel-independent).
    work_shape : (2,) tuple of int, optional
        ``(rows, cols)``; default the ``quality`` preset's for named scenes.
    quality : {'ci', 'default', 'paper'}
        Preset of named scenes.
    passes : int
        K, number of independent passes.
    spp_per_pass : int
        n, samples per pixel of each pass.
    reference_spp : int
        Samples per pixel of the converged reference (scoring only; even for named scenes).
    seed : int
        Pass ``k`` uses a seed derived from ``(seed, k)``; the reference (named scenes) is the one
        rendered at ``seed``. :func:`oracle.stats.derive_seed` pads its tags with zeros, so
        ``(seed, 0)`` and ``(seed, 1)`` are the seeds of the reference's first chunk of each half:
        give ``pass_tag`` for passes that share no seed with the reference.
    pass_tag : int, optional
        Pass ``k`` uses a seed derived from ``(seed, pass_tag, k)`` instead; any ``pass_tag`` >= 2
        shares no seed with the reference's chunks ``(seed, half, k)``, ``half`` in {0, 1}.
    cache_dir : str or Path, optional
        Reference cache of :func:`oracle.rendering.render.get_reference` (named scenes).
    progress : bool
        Print one line per pass to stderr.

    Returns
    -------
    stack : NoisyStack
        ``ids`` are primary-hit object ids at pixel centres; ``lines`` only for named scenes.
        ``albedo`` and ``normal`` of every pass come from Mitsuba's ``aov``
        integrator at the pass's own seed and spp (:func:`aux_integrator`);
        the colour passes are rendered exactly as without them. A scene whose
        integrator cannot give AOVs gets colour-only passes, ``meta["aux"]``
        says why, and one note is printed on stderr. ``meta["aux_time_s"]``
        holds the AOV passes' times (``pass_time_s`` stays the colour's).
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    passes, spp_per_pass, reference_spp = int(passes), int(spp_per_pass), int(reference_spp)
    for name, v in (("passes", passes), ("spp_per_pass", spp_per_pass), ("reference_spp", reference_spp)):
        if v < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    if pass_tag is not None and int(pass_tag) < 2:
        raise ValueError(f"pass_tag must be >= 2 (0 and 1 are the reference's halves), got {pass_tag}")
    tags = () if pass_tag is None else (int(pass_tag),)
    named = not (isinstance(scene, dict) or (mi.variant() is not None and isinstance(scene, mi.Scene)))
    if named:
        mscene, sensor, integrator, table, desc = scene_parts(scene, quality=quality, work_shape=work_shape)
        work_shape = tuple(desc.work_shape)
    else:
        mscene, sensor, integrator = _load_mitsuba(scene, work_shape)
        table = None
    W, H = (int(v) for v in sensor.film().crop_size())
    out = np.empty((passes, H, W, 3), np.float32)
    aov, why_not = aux_integrator(integrator)
    albedo = normal = None
    if aov is not None:
        albedo = np.empty((passes, H, W, 3), np.float32)
        normal = np.empty((passes, H, W, 3), np.float32)
    times, aux_times = [], []
    for k in range(passes):
        t0 = time.perf_counter()
        img = mi.render(mscene, sensor=sensor, integrator=integrator, spp=spp_per_pass,
                        seed=derive_seed(seed, *tags, k))
        out[k] = np.asarray(img, dtype=np.float32)[..., :3]
        times.append(time.perf_counter() - t0)
        if aov is not None:
            t0 = time.perf_counter()
            # Same sensor, seed and spp as the colour: the same samples (see aux_integrator).
            a = np.asarray(mi.render(mscene, sensor=sensor, integrator=aov, spp=spp_per_pass,
                                     seed=derive_seed(seed, *tags, k)), dtype=np.float32)
            albedo[k], normal[k] = a[..., -6:-3], a[..., -3:]
            aux_times.append(time.perf_counter() - t0)
        if progress:
            print(f"render_stack: pass {k + 1}/{passes} at {spp_per_pass} spp, {times[-1]:.2f} s", file=sys.stderr)
    t0 = time.perf_counter()
    lines = None
    meta = {}
    if named:
        ref_obj, _ = render.get_reference(scene, quality=quality, spp=reference_spp, seed=seed,
                                          work_shape=work_shape, cache_dir=cache_dir, progress=progress)
        ref, ids, lines, meta = ref_obj.radiance, ref_obj.ids, ref_obj.lines, dict(ref_obj.meta)
    else:
        ref = np.asarray(mi.render(mscene, sensor=sensor, integrator=integrator, spp=reference_spp,
                                   seed=derive_seed(seed, 1 << 30)), np.float32)[..., :3]
        rr, cc = np.divmod(np.arange(H * W), W)
        ids = primary_ids(mscene, rr, cc, sensor=sensor, id_table=table).reshape(H, W)
        meta["renderer"] = renderer_version(mi.variant())
    t_ref = time.perf_counter() - t0
    if progress:
        print(f"render_stack: reference at {reference_spp} spp, {t_ref:.2f} s", file=sys.stderr)
    meta.update({
        "seed": int(seed),
        **({} if pass_tag is None else {"pass_tag": int(pass_tag)}),
        "spp": reference_spp,
        "reference_spp": reference_spp,
        "rfilter": str(sensor.film().rfilter()).split("[")[0].strip(),
        "pass_time_s": times,
        "reference_time_s": t_ref,
        "aux": "albedo,normal" if aov is not None else f"none: {why_not}",
        "aux_time_s": aux_times,
    })
    meta.setdefault("scene", "")
    if aov is None:
        _aux_note(meta["scene"], why_not)
    return NoisyStack(out, spp_per_pass, ref, ids=ids, lines=lines, meta=meta, albedo=albedo, normal=normal)
