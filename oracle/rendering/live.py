"""Live Mitsuba oracle: path-traces exactly the requested work pixels on demand, keeping per-pixel running means.

Cost is wall-clock time (``time_s``, the oracle's own) and samples. Work is
committed batch by batch, so an interrupted request keeps what it finished,
and the state can be saved and loaded to resume a run.

With ``aux=True``, each sample also records the first-hit albedo and
shading normal as Mitsuba's ``aov`` integrator gives them
(:func:`aux_integrator`), so a denoiser can be given what the renderer has
at the samples paid for.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from pathlib import Path

import numpy as np

from ..core import BudgetExceeded, OracleError, PixelOracle, Reference
from ..io.files import atomic_save_npz
from ..stats import LUMA_709_F64, ci_half_width, derive_seed, doubling_levels
from . import render
from .render import line_buffer
from .scenes import resolve_quality
from .variant import renderer_version

__all__ = ["LiveMitsubaOracle", "primary_ids", "trace_pixels", "scene_parts", "aux_integrator", "AOVS"]

# 2: the state holds the albedo and normal sums.
_STATE_FORMAT = 2

# Mitsuba 3's ``aov`` integrator: first-hit albedo (the BSDF's diffuse reflectance) and shading normal.
AOVS = "albedo:albedo,nn:sh_normal"


def aux_integrator(integrator):
    """Mitsuba's ``aov`` integrator giving albedo and shading normal for ``integrator``'s samples, or why not.

    The returned integrator traces primary rays only (no nested integrator).
    Rendered with the colour pass's sensor, seed and spp it sees the same
    samples (the render loop draws film position, time and aperture before
    the integrator runs, and AOVs draw nothing), so its albedo and normal are
    bit-identical to those of ``aov`` wrapping ``integrator``. The passes do
    not wrap because Mitsuba 3.9's ``aov.render`` traces the nested
    integrator twice (once for its colour, once inside its own ``sample``),
    doubling the cost of a pass.

    Parameters
    ----------
    integrator : mitsuba.Integrator

    Returns
    -------
    aov : mitsuba.Integrator or None
        None when ``aov`` cannot wrap ``integrator`` (it is not a sampling
        integrator, e.g. ``ptracer``): such a scene has no AOVs.
    reason : str
        Empty, or why there are none (for the one-line note).
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    try:
        # Building the wrapper is Mitsuba's own test of whether the integrator can give AOVs.
        mi.load_dict({"type": "aov", "aovs": AOVS, "integrator": integrator})
    except (RuntimeError, TypeError, ValueError) as exc:
        name = integrator.class_name() if hasattr(integrator, "class_name") else type(integrator).__name__
        text = str(exc).strip()
        first = text.splitlines()[-1].strip() if text else type(exc).__name__
        return None, f"Mitsuba's aov integrator cannot wrap its {name} integrator ({first})"
    return mi.load_dict({"type": "aov", "aovs": AOVS}), ""


class _Tracer:
    """Ray generation, integration and primary-hit ids for one loaded scene."""

    def __init__(self, scene, *, sensor=None, integrator=None, id_table=None, aux=False):
        import drjit as dr  # deferred: drjit, only rendering needs it
        import mitsuba as mi

        variant = mi.variant()
        if variant is None:
            raise OracleError("no Mitsuba variant is set; call mitsuba.set_variant('llvm_ad_rgb') first")
        if not variant.endswith("_rgb"):
            raise OracleError(f"the live oracle needs an RGB Mitsuba variant (llvm_ad_rgb or scalar_rgb), got {variant}")
        if not isinstance(scene, mi.Scene):
            raise TypeError(f"scene must be a loaded mitsuba Scene, got {type(scene).__name__}")
        self.mi, self.dr = mi, dr
        self.variant = variant
        self.scalar = variant.startswith("scalar")
        self.scene = scene
        if sensor is None:
            if not scene.sensors():
                raise OracleError("the scene has no sensor; pass sensor=")
            sensor = scene.sensors()[0]
        self.sensor = sensor
        W, H = (int(v) for v in self.sensor.film().crop_size())
        self.shape = (H, W)
        self.integrator = scene.integrator() if integrator is None else integrator
        self.aov, self.aux_reason = aux_integrator(self.integrator) if aux else (None, "not asked for (aux=True)")
        self.shapes = list(scene.shapes())
        if id_table is None:
            self.object_of = np.arange(len(self.shapes) + 1, dtype=np.uint32)
        else:
            self.object_of = np.asarray(id_table, np.uint32)
            if self.object_of.shape != (len(self.shapes) + 1,):
                raise OracleError(
                    f"id_table must have n_shapes + 1 = {len(self.shapes) + 1} entries, got shape {self.object_of.shape}"
                )
        self.sampler = mi.load_dict({"type": "independent"})
        freeze = getattr(dr, "freeze", None)
        self._frozen = freeze(self._samples) if freeze is not None and not self.scalar else None
        self._frozen_aux = freeze(self._samples_aux) if freeze is not None and not self.scalar else None
        if not self.scalar and self.shapes:
            # Shape pointers are registry indices in the JIT variants; map them to index + 1.
            reg = np.asarray(dr.reinterpret_array(mi.UInt32, scene.shapes_dr()), dtype=np.int64)
            self.reg_to_object = np.zeros(int(reg.max()) + 1, np.uint32)
            self.reg_to_object[reg] = self.object_of[1:]
        else:
            self.reg_to_object = np.zeros(1, np.uint32)

    @staticmethod
    def _time(sensor, sampler):
        t = sensor.shutter_open()
        if sensor.shutter_open_time() > 0:
            t = t + sampler.next_1d() * sensor.shutter_open_time()
        return t

    def trace(self, rows, cols, counts, seed):
        """Sum of ``counts[i]`` jittered path samples at pixel ``(rows[i], cols[i])``.

        Returns
        -------
        sums : (m, 3) float64 ndarray
        sumsq_lum : (m,) float64 ndarray
            Sum of squared sample luminances (for confidence intervals).
        n_invalid : int
            Non-finite samples, counted as zero radiance.
        aux_sums : (m, 6) float64 ndarray or None
            Sums of the samples' albedo (columns 0-2) and shading normal
            (3-5); None without an AOV integrator.
        """
        counts = np.asarray(counts, np.int64)
        if self.scalar:
            vals, aux = self._trace_scalar(rows, cols, counts, seed)
        else:
            vals, aux = self._trace_jit(rows, cols, counts, seed)
        bad = ~np.isfinite(vals).all(axis=1)
        n_invalid = int(bad.sum())
        if n_invalid:
            vals[bad] = 0.0
        vals = vals.astype(np.float64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        sums = np.add.reduceat(vals, starts, axis=0)
        sumsq = np.add.reduceat((vals @ LUMA_709_F64) ** 2, starts)
        aux_sums = None
        if aux is not None:
            aux = np.where(np.isfinite(aux), aux, 0.0).astype(np.float64)
            aux_sums = np.add.reduceat(aux, starts, axis=0)
        return sums, sumsq, n_invalid, aux_sums

    def _camera_rays(self, sensor, sampler, r, c, scale, seed):
        """One jittered camera ray (and its weight) per entry of the pixel rows ``r`` and columns ``c``."""
        mi, dr = self.mi, self.dr
        H, W = self.shape
        sampler.seed(seed, dr.width(r))
        jitter = sampler.next_2d()
        # Film coordinates in [0, 1]^2 of the crop window; box filter: the sample stays in its pixel.
        pos = mi.Point2f((c + jitter.x) / W, (r + jitter.y) / H)
        t = self._time(sensor, sampler)
        aperture = sampler.next_2d() if sensor.needs_aperture_sample() else mi.Point2f(0.5)
        ray, weight = sensor.sample_ray_differential(t, 0.5, pos, aperture)
        ray.scale_differential(scale)
        return ray, weight

    def _samples(self, scene, sensor, integrator, sampler, r, c, scale, seed):
        """Radiance of one jittered path sample per entry of the pixel rows ``r`` and columns ``c``."""
        ray, weight = self._camera_rays(sensor, sampler, r, c, scale, seed)
        spec, _valid, _aovs = integrator.sample(scene, sampler, ray, None, True)
        return spec * weight

    def _samples_aux(self, scene, sensor, integrator, aov, sampler, r, c, scale, seed):
        """:meth:`_samples` plus the albedo and normal of the same rays (the AOVs draw no random numbers)."""
        ray, weight = self._camera_rays(sensor, sampler, r, c, scale, seed)
        spec, _valid, _aovs = integrator.sample(scene, sampler, ray, None, True)
        _, _, aovs = aov.sample(scene, sampler, ray, None, True)
        return spec * weight, aovs

    def _trace_jit(self, rows, cols, counts, seed):
        mi, dr = self.mi, self.dr
        N = int(counts.sum())
        args = (self.scene, self.sensor, self.integrator, self.sampler,
                mi.Float(np.repeat(rows, counts).astype(np.float32)),
                mi.Float(np.repeat(cols, counts).astype(np.float32)),
                mi.Float(np.repeat(1.0 / np.sqrt(counts), counts).astype(np.float32)), mi.UInt32(seed))
        if self.aov is not None:
            return self._trace_jit_aux(args, N)
        rgb = None
        if self._frozen is not None:
            # Tracing the path integrator into a kernel costs 0.1-0.5 s a call, more than the
            # samples of a small request; a frozen function records the kernels once and
            # replays them (same values to the bit), so DCM's many small requests stay cheap.
            try:
                rgb = self._frozen(*args)
            except Exception:  # noqa: BLE001 - an unsupported scene or Dr.Jit: trace every call
                self._frozen = None
        if rgb is None:
            rgb = self._samples(*args)
        dr.eval(rgb)
        return np.array(rgb, dtype=np.float32).reshape(3, N).T.copy(), None

    def _trace_jit_aux(self, args, N):
        dr = self.dr
        args = args[:3] + (self.aov,) + args[3:]
        out = None
        if self._frozen_aux is not None:
            try:
                out = self._frozen_aux(*args)
            except Exception:  # noqa: BLE001 - as in _trace_jit
                self._frozen_aux = None
        if out is None:
            out = self._samples_aux(*args)
        rgb, aovs = out
        dr.eval(rgb, aovs)
        aux = np.stack([np.array(a, dtype=np.float32).ravel() for a in aovs[-6:]], axis=1)
        return np.array(rgb, dtype=np.float32).reshape(3, N).T.copy(), aux

    def _trace_scalar(self, rows, cols, counts, seed):
        mi = self.mi
        H, W = self.shape
        sampler = self.sampler
        sampler.seed(seed, 1)
        out = np.empty((int(counts.sum()), 3), np.float32)
        aux = None if self.aov is None else np.empty((int(counts.sum()), 6), np.float32)
        j = 0
        for r, c, n in zip(rows, cols, counts):
            scale = 1.0 / np.sqrt(n)
            for _ in range(int(n)):
                jit = sampler.next_2d()
                pos = mi.Point2f((c + jit.x) / W, (r + jit.y) / H)
                t = self._time(self.sensor, sampler)
                aperture = sampler.next_2d() if self.sensor.needs_aperture_sample() else mi.Point2f(0.5)
                ray, weight = self.sensor.sample_ray_differential(t, 0.5, pos, aperture)
                ray.scale_differential(scale)
                spec, _valid, _aovs = self.integrator.sample(self.scene, sampler, ray, None, True)
                v = spec * weight
                out[j] = (v[0], v[1], v[2])
                if aux is not None:
                    aux[j] = [float(a) for a in self.aov.sample(self.scene, sampler, ray, None, True)[2][-6:]]
                j += 1
        return out, aux

    def ids(self, rows, cols):
        """Primary-hit shape id (``scene.shapes()`` index + 1, 0 = miss) of each pixel centre ray."""
        mi, dr = self.mi, self.dr
        H, W = self.shape
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        if rows.size == 0:
            return np.zeros(0, np.uint32)
        t = self.sensor.shutter_open()
        if self.scalar:
            index = {id(s): int(self.object_of[k + 1]) for k, s in enumerate(self.shapes)}
            out = np.zeros(rows.size, np.uint32)
            for i, (r, c) in enumerate(zip(rows, cols)):
                pos = mi.Point2f((c + 0.5) / W, (r + 0.5) / H)
                ray, _ = self.sensor.sample_ray(t, 0.5, pos, mi.Point2f(0.5))
                si = self.scene.ray_intersect(ray)
                if si.is_valid():
                    hit = si.instance if si.instance is not None else si.shape
                    out[i] = index.get(id(hit), 0)
            return out
        pos = mi.Point2f(
            mi.Float((cols.astype(np.float32) + 0.5) / W), mi.Float((rows.astype(np.float32) + 0.5) / H)
        )
        ray, _ = self.sensor.sample_ray(t, 0.5, pos, mi.Point2f(0.5))
        si = self.scene.ray_intersect(ray)
        # A hit through an instance names the instance (the object), not the shape inside its group.
        inst = dr.reinterpret_array(mi.UInt32, si.instance)
        reg = dr.select(inst != 0, inst, dr.reinterpret_array(mi.UInt32, si.shape))
        dr.eval(reg)
        reg = np.asarray(reg, dtype=np.int64)
        ok = reg < self.reg_to_object.size
        out = np.zeros(reg.size, np.uint32)
        out[ok] = self.reg_to_object[reg[ok]]
        return out


def primary_ids(scene, rows, cols, *, sensor=None, id_table=None):
    """Object id of the primary hit through each pixel centre.

    Parameters
    ----------
    scene : mitsuba.Scene
        Loaded with ``optimize=False`` so every object keeps its own shape.
    rows, cols : (n,) int ndarray
    sensor : mitsuba.Sensor, optional
        Default the scene's first sensor.
    id_table : (n_shapes + 1,) uint32 ndarray, optional
        Maps ``scene.shapes()`` index + 1 to an object id (as
        ``oracle.rendering.render.to_mitsuba`` returns); default the identity.

    Returns
    -------
    ids : (n,) uint32 ndarray
        ``id_table[scene.shapes() index + 1]``; 0 where the ray misses.
    """
    return _Tracer(scene, sensor=sensor, id_table=id_table).ids(rows, cols)


def trace_pixels(scene, rows, cols, spp, *, seed=0, sensor=None, integrator=None):
    """Mean of ``spp`` jittered path samples at each pixel, box filter (no oracle, no counting).

    Parameters
    ----------
    scene : mitsuba.Scene
    rows, cols : (n,) int ndarray
    spp : int
    seed : int
    sensor, integrator : optional
        Default the scene's own.

    Returns
    -------
    radiance : (n, 3) float32 ndarray
    """
    rows = np.asarray(rows, np.intp).ravel()
    cols = np.asarray(cols, np.intp).ravel()
    if int(spp) < 1:
        raise ValueError(f"spp must be >= 1, got {spp}")
    counts = np.full(rows.size, int(spp), np.int64)
    if rows.size == 0:
        return np.zeros((0, 3), np.float32)
    sums = _Tracer(scene, sensor=sensor, integrator=integrator).trace(rows, cols, counts, int(seed) & 0xFFFFFFFF)[0]
    return (sums / int(spp)).astype(np.float32)


def scene_parts(scene, *, quality="default", work_shape=None):
    """What the reference renderer traces for a scene: Mitsuba scene, sensor, integrator, id table.

    Parameters
    ----------
    scene : str, Path or SceneDesc
        Built-in scene name, Mitsuba XML file or description (``oracle.rendering.render.resolve_scene``).
    quality : {'ci', 'default', 'paper'}
        Preset giving the work shape when ``work_shape`` is None.
    work_shape : (2,) tuple of int, optional

    Returns
    -------
    scene : mitsuba.Scene
    sensor : mitsuba.Sensor
        Box-filtered film at the work shape (``oracle.rendering.render.make_sensor``).
    integrator : mitsuba.Integrator
        The description's integrator (``path`` or ``volpath``) and ``max_depth``, as the reference
        renderer uses (the XML's own for XML scenes).
    id_table : (n_shapes + 1,) uint32 ndarray
        ``scene.shapes()`` index + 1 -> object id.
    desc : SceneDesc
    """
    resolve_quality(quality)  # a bad preset name fails here, before any loading
    desc = render.resolve_scene(scene, work_shape=work_shape, quality=quality)
    shape = tuple(desc.work_shape)
    render.variant()

    mscene, table = render.to_mitsuba(desc)
    return mscene, render.make_sensor(desc, shape), render.scene_integrator(desc, mscene), table, desc


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C until the block ends, so a batch is committed whole or not at all."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda *a: caught.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            raise KeyboardInterrupt


class LiveMitsubaOracle(PixelOracle):
    """Counting oracle that path-traces the requested pixels with Mitsuba on demand.

    Parameters
    ----------
    scene : mitsuba.Scene
        Loaded with ``optimize=False`` (per-object ids) in an RGB variant.
        ``llvm_ad_rgb`` traces a batch as one wavefront (about 1 M samples/s
        on ``cornell`` on 2 cores, plus roughly 15 ms per batch of JIT
        overhead); ``scalar_rgb`` works through a Python loop per sample
        (about 45 k samples/s there, so some 25x slower on large requests).
        For the built-in scenes use :meth:`for_scene`.
    sensor : mitsuba.Sensor, optional
        Default the scene's first sensor; its film's crop size is the work
        shape.
    integrator : mitsuba.Integrator, optional
        Default the scene's integrator.
    id_table : (n_shapes + 1,) uint32 ndarray, optional
        Maps ``scene.shapes()`` index + 1 to the returned object id (as
        ``oracle.rendering.render.to_mitsuba`` gives it); default the identity.
    spp : int
        Samples a pixel gets when first evaluated (confidence 1).
    seed : int
        Batch ``b`` (counted over the oracle's life) is seeded with a value
        derived from ``(seed, b)``: the same sequence of requests gives the
        same values.
    lines : (H, W) bool ndarray, optional
        Visible-line buffer, if the caller has one (it is free for samplers).
    ids : bool
        Return the primary-hit shape id of each pixel (one extra centre ray
        per new pixel, inside ``time_s``).
    budget : int, optional
        Total distinct pixels that may be evaluated.
    sample_budget : int, optional
        Total path samples that may be spent.
    batch_samples : int
        Most path samples traced in one batch (one wavefront); a pixel's
        samples are never split over batches. The default 4M samples takes
        about 450 MB peak on ``office`` and is about 15 % faster than 1M.
    on_batch : callable, optional
        ``on_batch(oracle, info)`` after each committed batch; ``info`` holds
        ``batch``, ``pixels``, ``samples``, ``time_s``. An exception raised
        here, or anywhere inside a batch (KeyboardInterrupt included), stops
        the request; every batch committed by then is kept (the one just
        committed too, when ``on_batch`` raised).
    meta : dict, optional
        Extra metadata (scene name, ...) stored with the oracle's reference record.
    aux : bool
        Record each sample's first-hit albedo and shading normal
        (:meth:`aux` returns their means), for a denoiser run on this
        oracle. Their primary rays are traced in the same kernel as the
        colour, inside ``time_s``: about 15-19 % more oracle time on
        ``cornell`` and ``office`` (8 spp at every pixel, ``ci``), so it is
        off by default and the timings of samplers without a denoiser stay
        what they were. The colour is the same to the bit either way. An
        integrator that Mitsuba's ``aov`` cannot wrap gives none
        (``has_aux`` False, ``aux_reason`` says why).

    Notes
    -----
    Requests and costs:

    - ``evaluate(rows, cols)`` renders new pixels at ``spp`` samples; a pixel
      already evaluated returns its stored running mean for free.
    - ``evaluate(rows, cols, confidence=c)`` brings each pixel to at least
      ``c * spp`` samples (only the missing samples are traced) and returns
      the running mean of all its samples.
    - ``refine(rows, cols, spp)`` always adds ``spp`` new samples per distinct
      pixel (new ones included).
    - ``evaluate_adaptive`` adds samples until a Student-t test on the sample
      luminances passes.

    Each sample jitters its position uniformly inside the pixel and counts
    with weight one (box filter), so a pixel is the mean of its own samples,
    as in ``mi.render`` with a box ``rfilter``. Non-finite samples are counted
    as zero (``n_invalid_samples``). ``time_s`` is the oracle's own wall
    time; the sampler's time is the caller's total minus it.
    """

    def __init__(self, scene, *, sensor=None, integrator=None, id_table=None, spp=16, seed=0, lines=None,
                 ids=True, budget=None, sample_budget=None, batch_samples=1 << 22, on_batch=None, meta=None,
                 aux=False):
        self._tracer = _Tracer(scene, sensor=sensor, integrator=integrator, id_table=id_table, aux=bool(aux))
        H, W = self._tracer.shape
        self.spp = int(spp)
        if self.spp < 1:
            raise OracleError(f"spp must be >= 1, got {spp}")
        self.batch_samples = int(batch_samples)
        if self.batch_samples < 1:
            raise OracleError(f"batch_samples must be >= 1, got {batch_samples}")

        # The base class needs a Reference; this one carries only shape, lines and
        # metadata. Its (zero) radiance is never returned: every value is traced.
        placeholder = Reference(
            np.zeros((H, W, 3), np.float32),
            lines=lines,
            meta={**(meta or {}), "spp": self.spp,
                  "renderer": f"{renderer_version(self._tracer.variant)} (live)"},
        )
        super().__init__(placeholder, budget=budget)
        self.seed = int(seed)
        self._want_ids = bool(ids)
        self.sample_budget = None if sample_budget is None else int(sample_budget)
        self.on_batch = on_batch
        self._sum = np.zeros((H, W, 3), np.float64)
        self._sumsq = np.zeros((H, W), np.float64)
        self._count = np.zeros((H, W), np.int64)
        # Sums of the samples' albedo (0-2) and shading normal (3-5); empty without AOVs.
        self._aux_sum = np.zeros((H, W, 6) if self._tracer.aov is not None else (0, 0, 6), np.float64)
        self._ids = np.zeros((H, W), np.uint32)
        self.n_batches = 0
        self.n_invalid_samples = 0

    @classmethod
    def for_scene(cls, scene, *, quality="default", work_shape=None, with_lines=True, **kwargs):
        """A live oracle on a built-in scene, a Mitsuba XML file or a ``SceneDesc``.

        Uses :mod:`oracle.rendering.render` exactly as the reference renderer does: the
        same Mitsuba scene, box-filtered sensor, path integrator (the XML's
        own integrator for XML scenes) and object ids, so live values and
        ids are comparable with ``render_reference`` of the same scene.

        Parameters
        ----------
        scene : str, Path or SceneDesc
        quality : {'ci', 'default', 'paper'}
            Preset giving the work shape when ``work_shape`` is None.
        work_shape : (2,) tuple of int, optional
        with_lines : bool
            Rasterize the visible-line buffer (free for samplers).
        **kwargs
            ``spp``, ``seed``, ``budget``, ... of the constructor.

        Returns
        -------
        LiveMitsubaOracle
        """
        mscene, sensor, integrator, table, desc = scene_parts(scene, quality=quality, work_shape=work_shape)
        shape = tuple(desc.work_shape)
        lines = None
        if with_lines:
            lines = line_buffer(desc, shape)
        meta = {"scene": desc.name, "work_shape": f"{shape[0]}x{shape[1]}", **kwargs.pop("meta", {})}
        return cls(mscene, sensor=sensor, integrator=integrator, id_table=table, lines=lines, meta=meta, **kwargs)

    # -- free knowledge ---------------------------------------------------------------
    @property
    def has_ids(self):
        """Whether :meth:`evaluate` returns object ids."""
        return self._want_ids

    @property
    def variant(self):
        return self._tracer.variant

    @property
    def has_aux(self):
        """Whether :meth:`aux` answers (albedo and normal are recorded)."""
        return self._tracer.aov is not None

    @property
    def aux_reason(self):
        """Why there are no albedo and normal (empty when there are)."""
        return self._tracer.aux_reason

    def aux(self, rows, cols):
        """Mean albedo and shading normal of the samples each evaluated pixel has; free, like :meth:`recall`.

        They come from the very samples the pixel's colour averages (the
        renderer writes them beside it), so they cost nothing more than
        those samples and never show anything not paid for.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
            Pixels that must all have been evaluated.

        Returns
        -------
        albedo, normal : (n, 3) float32 ndarray
            The albedo clipped to [0, 1], as :meth:`oracle.noisy.NoisyStackOracle.aux` does (Mitsuba's albedo
            of a glossy conductor is its lobe's peak, far above 1).

        Raises
        ------
        OracleError
            A pixel never evaluated, or an oracle without AOVs.
        """
        rows, cols = self._evaluated(rows, cols, "aux")
        if not self.has_aux:
            raise OracleError(f"this live oracle records no albedo or normal: {self.aux_reason}")
        mean = self._aux_sum[rows, cols] / np.maximum(self._count[rows, cols], 1)[:, None]
        return np.clip(mean[:, :3], 0.0, 1.0).astype(np.float32), mean[:, 3:].astype(np.float32)

    @property
    def n_samples(self):
        """Path samples traced so far (all pixels)."""
        return int(self._count.sum())

    def samples_at(self, rows, cols):
        """Samples traced so far at each requested pixel (costs nothing).

        Returns
        -------
        samples : (n,) int64 ndarray
        """
        rows, cols = self._validate(rows, cols)
        return self._count[rows, cols].copy()

    # -- requests -----------------------------------------------------------------------
    def evaluate(self, rows, cols, *, confidence=None):
        """Radiance (running means) and ids of the given pixels; see the class notes for costs.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
        confidence : int or (n,) int ndarray, optional
            Bring each pixel to at least ``confidence * spp`` samples (default 1).

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
        """
        self._check_open()
        rows, cols = self._validate(rows, cols)
        c = self._confidences(confidence, rows.size)
        return self._request(rows, cols, target=c * self.spp)

    def refine(self, rows, cols, spp):
        """Add ``spp`` samples to each distinct requested pixel and return the new means.

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
        """
        self._check_open()
        rows, cols = self._validate(rows, cols)
        spp = int(spp)
        if spp < 1:
            raise OracleError(f"spp must be >= 1, got {spp}")
        return self._request(rows, cols, add=spp)

    def evaluate_adaptive(self, rows, cols, *, c_min=2, c_max=8, rel_ci=0.05, eps=1e-4, level=0.95):
        """Add samples per pixel until a confidence-interval test passes.

        Levels double: a pixel gets ``c_min * spp`` samples, then ``2 c_min *
        spp``, ... up to ``c_max * spp``, and stops at the first level where,
        over its ``N`` samples with luminance mean ``m`` and standard
        deviation ``s`` (ddof 1) ::

            t_{(1+level)/2, N-1} * s / sqrt(N) <= rel_ci * |m| + eps

        (Painter & Sloan's test, as Guo 1998, Section 5 uses it). Samples a
        pixel already has count toward its levels.

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
        confidence : (n,) int64 ndarray
            Level reached by each pixel, in units of ``spp``.
        """
        self._check_open()
        rows, cols = self._validate(rows, cols)
        c_min, c_max = int(c_min), int(c_max)
        if not 1 <= c_min <= c_max or c_min * self.spp < 2:
            raise OracleError(
                f"need 1 <= c_min <= c_max and c_min * spp >= 2 samples, got c_min={c_min}, c_max={c_max}, spp={self.spp}"
            )
        W = self.shape[1]
        uniq, inv = np.unique(rows * W + cols, return_inverse=True)

        def mean_and_half(c, idx):
            r, q = np.divmod(uniq[idx], W)
            self._request(r, q, target=np.full(idx.size, c * self.spp, np.int64))
            N, m, var = self._luminance_stats(r, q)
            return m, ci_half_width(np.sqrt(var), N, level=level)

        conf = doubling_levels(uniq.size, c_min, c_max, mean_and_half, rel_ci=rel_ci, eps=eps, level=level)
        rgb, ids = self._means(rows, cols)
        return rgb, ids, conf[inv]

    # -- internals -------------------------------------------------------------------------
    def _check_open(self):
        if self._frozen:
            raise OracleError("evaluate() called during reconstruct(); reconstruction must not evaluate")

    def _confidences(self, confidence, n):
        if confidence is None:
            return np.ones(n, np.int64)
        c = np.asarray(confidence)
        if c.dtype == bool or not np.issubdtype(c.dtype, np.integer):
            raise OracleError(f"confidence must be an integer (or one integer per pixel), got {confidence!r}")
        c = np.broadcast_to(c, (n,)) if c.ndim == 0 else c.ravel()
        if c.shape != (n,):
            raise OracleError(f"confidence must be a scalar or have one entry per pixel ({n}), got shape {c.shape}")
        if c.size and c.min() < 1:
            raise OracleError(f"confidence must be >= 1, got {c.min()}")
        return c.astype(np.int64)

    def _luminance_stats(self, rows, cols):
        """Sample count, mean and unbiased sample variance of each pixel's luminance samples."""
        n = self._count[rows, cols].astype(np.float64)
        m = (self._sum[rows, cols] @ LUMA_709_F64) / np.maximum(n, 1)
        var = np.maximum(0.0, self._sumsq[rows, cols] - n * m * m) / np.maximum(n - 1, 1)
        return n, m, var

    def _noise(self, rows, cols):
        # Standard error of the running mean; NaN below 2 samples.
        n, _, var = self._luminance_stats(rows, cols)
        return np.where(n >= 2, np.sqrt(var / np.maximum(n, 1)), np.nan).astype(np.float32)

    def _means(self, rows, cols):
        n = self._count[rows, cols]
        rgb = (self._sum[rows, cols] / np.maximum(n, 1)[:, None]).astype(np.float32)
        ids = self._ids[rows, cols].copy() if self._want_ids else None
        return rgb, ids

    def _request(self, rows, cols, *, target=None, add=None):
        """Trace what the request needs (batch by batch, committing each), then return the means."""
        t0 = time.perf_counter()
        try:
            W = self.shape[1]
            flat = rows * W + cols
            uniq, inv = np.unique(flat, return_inverse=True)
            have = self._count.ravel()[uniq]
            if add is not None:
                need = np.full(uniq.size, int(add), np.int64)
            else:
                want = np.zeros(uniq.size, np.int64)
                np.maximum.at(want, inv, target)
                need = np.maximum(0, want - have)
            new = uniq[~self._mask.ravel()[uniq]]
            if new.size > self.remaining:
                raise BudgetExceeded(
                    f"request holds {new.size} new pixels but only {self.remaining} may be evaluated"
                )
            cost = int(need.sum())
            left = self.samples_remaining
            if left is not None and cost > left:
                raise BudgetExceeded(f"request costs {cost} samples but only {left} remain in the sample budget")
            todo = np.flatnonzero(need > 0)
            for sel in self._batches(need[todo]):
                self._run_batch(uniq[todo[sel]], need[todo[sel]])
            self.n_requests += int(flat.size)
            self.n_calls += 1
            return self._means(rows, cols)
        finally:
            self.time_s += time.perf_counter() - t0

    def _batches(self, counts):
        """Consecutive index slices whose sample counts sum to at most ``batch_samples`` (one pixel at least)."""
        start, acc = 0, 0
        for i, n in enumerate(counts):
            if acc and acc + n > self.batch_samples:
                yield slice(start, i)
                start, acc = i, 0
            acc += int(n)
        if start < len(counts):
            yield slice(start, len(counts))

    def _run_batch(self, flat, counts):
        t0 = time.perf_counter()
        r, q = np.divmod(flat, self.shape[1])
        seed = derive_seed(self.seed, self.n_batches)
        sums, sumsq, n_bad, aux_sums = self._tracer.trace(r, q, counts, seed)
        fresh = ~self._mask[r, q]
        ids = self._tracer.ids(r[fresh], q[fresh]) if self._want_ids else None
        # Commit the whole batch at once: an interruption before this point leaves no trace of it.
        with _sigint_deferred():
            self._commit(r, q, fresh, sums, sumsq, counts, ids, n_bad, aux_sums)
        if self.on_batch is not None:
            self.on_batch(self, {"batch": self.n_batches - 1, "pixels": int(flat.size),
                                 "samples": int(counts.sum()), "time_s": time.perf_counter() - t0})

    def _commit(self, r, q, fresh, sums, sumsq, counts, ids, n_bad, aux_sums=None):
        self._sum[r, q] += sums
        if aux_sums is not None:
            self._aux_sum[r, q] += aux_sums
        self._sumsq[r, q] += sumsq
        self._count[r, q] += counts
        # recall() re-reads the current running mean for free.
        self._values[r, q] = (self._sum[r, q] / self._count[r, q][:, None]).astype(np.float32)
        if ids is not None:
            self._ids[r[fresh], q[fresh]] = ids
        self._mask[r[fresh], q[fresh]] = True
        self.n_evaluated += int(fresh.sum())
        self.n_invalid_samples += n_bad
        self.n_batches += 1

    # -- resumable state --------------------------------------------------------------------
    def save_state(self, path):
        """Write the per-pixel sums, counts, ids and counters to an ``.npz`` file, atomically."""
        atomic_save_npz(
            path, format=_STATE_FORMAT, shape=np.asarray(self.shape), seed=self.seed, spp=self.spp,
            has_ids=self._want_ids, sum=self._sum, sumsq=self._sumsq, count=self._count, ids=self._ids,
            mask=self._mask, has_aux=self.has_aux, aux_sum=self._aux_sum,
            counters=np.array([self.n_evaluated, self.n_requests, self.n_calls, self.n_batches,
                               self.n_invalid_samples], np.int64),
            time_s=self.time_s,
        )

    def load_state(self, path):
        """Restore a state written by :meth:`save_state` (same scene shape, seed and spp).

        The scene itself is not recorded; load a state only into an oracle
        built on the scene that produced it.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"oracle state file not found: {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise OracleError(f"{path}: not a live-oracle state file ({e})") from None
        with z:
            need = {"format", "shape", "seed", "spp", "has_ids", "sum", "sumsq", "count", "ids", "mask", "counters",
                    "time_s", "has_aux", "aux_sum"}
            if not need <= set(z.files):
                raise OracleError(f"{path}: not a live-oracle state file (missing {sorted(need - set(z.files))})")
            if int(z["format"]) != _STATE_FORMAT:
                raise OracleError(f"{path}: state format {int(z['format'])}, expected {_STATE_FORMAT}"
                                  + (" (format 1 has no albedo and normal; start the run again)"
                                     if int(z["format"]) == 1 else ""))
            for name, have, mine in (("shape", tuple(int(v) for v in z["shape"]), tuple(self.shape)),
                                     ("seed", int(z["seed"]), self.seed), ("spp", int(z["spp"]), self.spp),
                                     ("ids", bool(z["has_ids"]), self._want_ids),
                                     ("aux", bool(z["has_aux"]), self.has_aux)):
                if have != mine:
                    raise OracleError(f"{path}: state has {name}={have} but this oracle has {name}={mine}")
            self._sum[...] = z["sum"]
            self._sumsq[...] = z["sumsq"]
            self._count[...] = z["count"]
            self._aux_sum[...] = z["aux_sum"]
            self._ids[...] = z["ids"]
            self._mask[...] = z["mask"]
            (self.n_evaluated, self.n_requests, self.n_calls, self.n_batches,
             self.n_invalid_samples) = (int(v) for v in z["counters"])
            self.time_s = float(z["time_s"])
