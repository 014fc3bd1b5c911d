"""Wall-clock timing as Guo 1998 reports it (Table 1): a full Mitsuba render against DCM up to the end of its 4x4 blocks.

In one process and for each scene:

1. the full render: ``mi.render`` of the whole work image at the reference
   spp with the scene's box-filtered sensor and the integrator the reference
   renderer uses (``volpath`` for the window-lit built-in scenes; the live
   oracle gets the same one), in passes of powers of four
   of at most ``chunk_spp`` spp (64, as the reference renderer);
2. DCM on a :class:`~oracle.rendering.live.LiveMitsubaOracle` at the same spp,
   rendering only the pixels it asks for, stopped exactly when it records the
   stage mark (default ``end_4x4_blocks``): the mark is observed as DCM sets
   it, so no pixel after it is traced;
3. DCM's reconstruction at that point, filtered down like every benchmark
   image, and its relative L1 error against the filtered full render. For
   scale, ``render_noise_rel_l1`` is the full render's own relative L1
   against the cached reference of the same settings (another render at the
   same spp, other seeds), when the cache holds one.

4. the peers a renderer's user would pick instead, timed until their error
   is within DCM's (:mod:`bench.cost.timing_peers`): uniform spp (full frames,
   accumulated) and ``adaptive-spp`` on a live oracle of its own;
5. with ``denoise`` (``--denoise oidn``), both peers again with each image
   denoised, timed until the denoised image is within DCM's error, the
   denoiser's time included (``result["denoised"]``, ``timing_denoised.csv``).

``dcm_s`` is the wall time from binding the sampler to the mark (sampler and
oracle together; ``oracle_s`` is the oracle's share) plus the reconstruction;
``ratio = dcm_s / full_s``. The line buffer is rasterized before the clock
starts (the paper treats visible lines as given by a hardware renderer); its
time is reported as ``lines_s``. Both paths are warmed up first (Dr.Jit
kernels compiled or loaded from the kernel cache, the sampler's numba kernels
run once on a tiny image) so neither pays the compilation. The machine's load average is recorded before and after each
scene, because on a shared machine it moves the numbers; so is the process's
CPU time of each timed part (``*_cpu_s``, all its threads), which other
processes' load moves much less.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from oracle.core import PixelOracle, Reference
from oracle.errors import ConfigError
from oracle.io.cache import cache_paths
from oracle.io.exr import read_reference
from oracle.io.files import atomic_write_text, json_default, now_iso, versions
from oracle.rendering.live import LiveMitsubaOracle, aux_integrator, scene_parts, trace_pixels
from oracle.rendering.render import line_buffer, reference_key, spp_passes
from oracle.rendering.scenes import resolve_quality
from oracle.stats import derive_seed

from bench.cost.timing_peers import (
    DEFAULT_PEER,
    DEFAULT_UNIT_SPP,
    DENOISED_FIELDS,
    PEER_FIELDS,
    adaptive_time_to_reach,
    check_peer,
    denoised_time_to_reach,
    uniform_time_to_reach,
)
from bench.measure.metrics import rel_l1
from bench.run.denoisers import make_denoiser
from bench.run.registry import SamplerSpec, make_sampler, parse_denoiser, parse_spec
from bench.run.sources import output_image

__all__ = ["FIELDS", "TARGET_RATIO", "TARGET_REL_L1", "StopAtMark", "TimingSettings", "run_to_stage", "time_scene",
           "time_scenes", "write_timing"]

#: The time target: DCM at most 1/7 of the full render's time at a relative L1 of at most 0.01 (Guo 98 reports 1/4 to 1/15).
TARGET_RATIO = 1.0 / 7.0
TARGET_REL_L1 = 0.01

FIELDS = (
    "scene", "quality", "work_height", "work_width", "spp", "full_s", "dcm_s", "ratio", "rel_l1",
    "render_noise_rel_l1", "meets_target",
    "stage", "reached", "evaluated_pct", "n_evaluated", "n_samples", "full_samples", "sampler_s", "oracle_s",
    "reconstruct_s", "lines_s", "warmup_s", "oracle_samples_per_s", "full_samples_per_s", "load_before",
    "load_after", "variant", "integrator", "seed", "full_cpu_s", "dcm_cpu_s",
) + PEER_FIELDS


class StopAtMark(Exception):
    """Raised from a sampler's ``stage_marks`` when the watched stage is recorded."""


class _WatchedMarks(dict):
    """``stage_marks`` that raises :class:`StopAtMark` right after recording ``stage``."""

    def __init__(self, stage, initial=()):
        super().__init__(initial)
        self.stage = stage

    def __setitem__(self, key, value):
        super().__setitem__(key, value)
        if key == self.stage:
            raise StopAtMark(key)


def run_to_stage(sampler, stage, *, max_idle=8):
    """Step a bound sampler until it records ``stage`` in its ``stage_marks``, and not one pixel further.

    The sampler's ``stage_marks`` is replaced by a dict that raises
    :class:`StopAtMark` as the mark is set, which unwinds the step right
    there; the sampler's state is then exactly that of the mark (its
    schedule cannot be resumed, but :meth:`~oracle.protocol.Sampler.reconstruct`
    works).

    Parameters
    ----------
    sampler : Sampler
        Bound, not yet stepped past ``stage``.
    stage : str
        Stage-mark name, e.g. DCM's ``end_4x4_blocks``.
    max_idle : int
        Steps without progress after which the run is given up.

    Returns
    -------
    reached : bool
        False if the sampler finished (or stalled) without recording ``stage``.
    """
    if sampler.oracle is None:
        raise ValueError("sampler: bind it to an oracle before run_to_stage()")
    if stage in sampler.stage_marks:
        return True
    sampler.stage_marks = _WatchedMarks(stage, sampler.stage_marks)
    idle = 0
    try:
        while not sampler.finished:
            if sampler.step(sampler.oracle.n_pixels) == 0:
                idle += 1
                if idle >= max_idle:
                    break
            else:
                idle = 0
    except StopAtMark:
        return True
    return stage in sampler.stage_marks


def _floor(scene, quality, work_shape, spp, full_out, scale):
    """Relative L1 of the full render against the cached reference of the same settings (NaN if not cached).

    Two independent renders at the same spp differ by their Monte Carlo
    noise; this is the scale below which DCM's error cannot be told from it.
    Nothing is rendered: only an existing cache entry is read.
    """
    try:
        key = reference_key(scene, quality=quality, spp=spp, work_shape=work_shape)
        path, _ = cache_paths(key)
        if not path.is_file():
            return math.nan
        ref = read_reference(path)
    except (OSError, ValueError):
        return math.nan
    ref_out = output_image(ref.radiance, scale=scale)
    return rel_l1(ref_out, full_out) if ref_out.shape == full_out.shape else math.nan


def _load():
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover - not available on this platform
        return math.nan


def _full_render(mscene, sensor, integrator, spp, *, seed, chunk_spp):
    """Mean of a full render at ``spp`` in passes of at most ``chunk_spp``; returns (image, seconds)."""
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    acc = None
    t0 = time.perf_counter()
    for k, n in enumerate(spp_passes(spp, max_pass=chunk_spp)):
        img = np.asarray(mi.render(mscene, sensor=sensor, integrator=integrator, spp=n,
                                   seed=derive_seed(seed, 1 << 20, k)), dtype=np.float64)[..., :3]
        acc = img * n if acc is None else acc + img * n
    return (acc / spp).astype(np.float32), time.perf_counter() - t0


def _check_denoise(denoise):
    """``(name, params, text)`` per denoiser, deduplicated; parsed text or tuples already parsed."""
    if isinstance(denoise, str):
        denoise = (denoise,)
    out = {}
    for item in denoise or ():
        parsed = parse_denoiser(item if isinstance(item, str) else item[2])
        out.setdefault(parsed[2], parsed)
    return tuple(out.values())


@dataclasses.dataclass(frozen=True)
class TimingSettings:
    """How :func:`time_scene` measures, the same for every scene; validated once, when built.

    Parameters
    ----------
    quality : {'ci', 'default', 'paper'}
        Preset of the work shape, the reference spp and the output scale.
    spp : int, optional
        Samples per pixel of both the full render and each DCM pixel, a
        multiple of 4; default (None) the preset's reference spp, filled in here.
    seed : int
        Seeds the live oracle, the full render and the sampler.
    work_shape : (2,) tuple of int, optional
        Overrides the preset's shape (tests use tiny ones).
    stage : str
        DCM stage mark at which the clock stops.
    sampler : SamplerSpec or str
        The DCM spec timed (its ``stage_marks`` must name ``stage``); text is parsed here.
    chunk_spp : int
        Most spp of one ``mi.render`` pass of the full render (passes are
        powers of four, as the reference renderer's).
    peers : bool
        Also time uniform spp and ``peer`` up to DCM's error
        (:mod:`bench.cost.timing_peers`); their fields are NaN otherwise.
    peer : SamplerSpec or str
        The ``adaptive-spp`` spec of the adaptive peer (:func:`~bench.cost.timing_peers.check_peer`).
    peer_unit_spp : int
        Samples of one pass of the adaptive peer.
    denoise : sequence of str
        Denoisers, ``NAME[key=value,...]``: both peers are timed again with
        each one after them (:func:`~bench.cost.timing_peers.denoised_time_to_reach`).
        Parsed here into ``(name, params, text)`` tuples (an unknown or
        uninstalled one is refused, listing the valid ones); needs ``peers``.
    progress : bool
        One line per step on stderr.
    """

    quality: str = "default"
    spp: int | None = None
    seed: int = 0
    work_shape: tuple | None = None
    stage: str = "end_4x4_blocks"
    sampler: SamplerSpec | str = "dcm"
    chunk_spp: int = 64
    peers: bool = True
    peer: SamplerSpec | str = DEFAULT_PEER
    peer_unit_spp: int = DEFAULT_UNIT_SPP
    denoise: tuple = ()
    progress: bool = False

    def __post_init__(self):
        preset = resolve_quality(self.quality)
        spp = int(preset["spp"] if self.spp is None else self.spp)
        if spp < 4 or spp % 4:
            # The reference sensor's ldsampler renders at least 4 spp per pass, in powers of four.
            raise ConfigError(f"spp must be a positive multiple of 4 (the full render's ldsampler), got {spp}")
        if int(self.chunk_spp) < 4:
            raise ConfigError(f"chunk_spp must be at least 4, got {self.chunk_spp}")
        fields = {"spp": spp, "chunk_spp": int(self.chunk_spp), "seed": int(self.seed),
                  "sampler": parse_spec(self.sampler), "peer": check_peer(self.peer),
                  "work_shape": None if self.work_shape is None else tuple(int(v) for v in self.work_shape),
                  "denoise": _check_denoise(self.denoise)}
        if fields["denoise"] and not self.peers:
            raise ConfigError("--denoise times the peers denoised; it cannot go with --no-peers")
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    @property
    def scale(self):
        """The preset's filter-down factor of the output image (before a too-small image falls back to 1)."""
        return int(resolve_quality(self.quality)["scale"])


@dataclasses.dataclass
class _LiveScene:
    """A scene ready to time: its Mitsuba parts, its line buffer and a live oracle on it."""

    mscene: object
    sensor: object
    integrator: object
    desc: object
    lines: object
    lines_s: float
    oracle: object
    scale: int

    @property
    def shape(self):
        return tuple(int(v) for v in self.desc.work_shape)


def _live_scene(scene, settings):
    """Mitsuba parts, the line buffer (timed: the paper takes it from a hardware renderer) and the live oracle."""
    mscene, sensor, integrator, table, desc = scene_parts(scene, quality=settings.quality,
                                                          work_shape=settings.work_shape)
    H, W = (int(v) for v in desc.work_shape)
    t0 = time.perf_counter()
    lines = line_buffer(desc, (H, W))
    lines_s = time.perf_counter() - t0
    oracle = LiveMitsubaOracle(mscene, sensor=sensor, integrator=integrator, id_table=table, lines=lines,
                               spp=settings.spp, seed=settings.seed,
                               meta={"scene": desc.name, "work_shape": f"{H}x{W}"})
    scale = settings.scale if H >= settings.scale and W >= settings.scale else 1
    return _LiveScene(mscene, sensor, integrator, desc, lines, lines_s, oracle, scale)


def _warm_up(live, spec):
    """Compile (or load from ~/.drjit and numba's cache) both paths' kernels outside the clocks; returns seconds."""
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    H, W = live.shape
    t0 = time.perf_counter()
    mi.render(live.mscene, sensor=live.sensor, integrator=live.integrator, spp=4, seed=1)
    trace_pixels(live.mscene, np.arange(8) % H, np.arange(8) % W, 1, sensor=live.sensor, integrator=live.integrator)
    # The sampler's numba kernels too, on a tiny converged image.
    rng = np.random.default_rng(0)
    tiny = Reference(np.repeat(rng.random((24, 36, 1), np.float32), 3, axis=2))
    make_sampler(spec).bind(PixelOracle(tiny), seed=0).run_to(24 * 36)
    return time.perf_counter() - t0


def _time_full(live, settings):
    """The full render, timed on the wall and the process's CPU clocks: (image, wall s, CPU s)."""
    c0 = time.process_time()
    full, full_s = _full_render(live.mscene, live.sensor, live.integrator, settings.spp, seed=settings.seed,
                                chunk_spp=settings.chunk_spp)
    return full, full_s, time.process_time() - c0


def _time_sampler(live, settings):
    """The sampler on the live oracle up to ``settings.stage``, then its reconstruction, timed."""
    smp = make_sampler(settings.sampler)
    c0 = time.process_time()
    t0 = time.perf_counter()
    smp.bind(live.oracle, seed=settings.seed)
    reached = run_to_stage(smp, settings.stage)
    run_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    work = smp.reconstruct()
    reconstruct_s = time.perf_counter() - t1
    return {"work": work, "reached": reached, "run_s": run_s, "reconstruct_s": reconstruct_s,
            "dcm_s": run_s + reconstruct_s, "dcm_cpu_s": time.process_time() - c0}


def _time_peers(live, settings, full_out, err, say):
    """Uniform spp and the adaptive peer up to DCM's error ``err`` (NaN fields without ``settings.peers``)."""
    out = {k: math.nan for k in PEER_FIELDS}
    if not settings.peers:
        return out
    say(f"{live.desc.name}: uniform spp and {settings.peer} up to DCM's rel L1 {err:.4f}")
    common = {"spp": settings.spp, "seed": settings.seed, "scale": live.scale, "say": say}
    out.update(uniform_time_to_reach(live.mscene, live.sensor, live.integrator, full_out, err,
                                     chunk_spp=settings.chunk_spp, **common))
    out.update(adaptive_time_to_reach(live.mscene, live.sensor, live.integrator, full_out, err, spec=settings.peer,
                                      unit_spp=settings.peer_unit_spp, lines=live.lines, **common))
    return out


def _check_aux(live, settings):
    """Refuse, before anything is timed, a denoiser whose ``aux`` the scene's integrator cannot give."""
    needs = [(name, text) for name, params, text in settings.denoise if _aux_of(name, params)]
    if not needs:
        return
    aov, why = aux_integrator(live.integrator)
    if aov is None:
        name, text = needs[0]
        raise ConfigError(f"--denoise {text}: {name} uses albedo and normal images and {why}; use {name} without aux")


def _aux_of(name, params):
    """The auxiliary images the denoiser ``name[params]`` asks for."""
    return make_denoiser(name, **dict(params)).aux


def _time_denoised(live, settings, full_out, err, say):
    """Both peers again, each image denoised by each of ``settings.denoise``, up to DCM's error."""
    out = []
    for den in settings.denoise:
        say(f"{live.desc.name}: uniform spp and {settings.peer}, denoised by {den[2]}, up to DCM's rel L1 {err:.4f}")
        out.append({"scene": live.desc.name,
                    **denoised_time_to_reach(live.mscene, live.sensor, live.integrator, full_out, err, denoiser=den,
                                             spp=settings.spp, seed=settings.seed, scale=live.scale,
                                             chunk_spp=settings.chunk_spp, spec=settings.peer,
                                             unit_spp=settings.peer_unit_spp, lines=live.lines, say=say)})
    return out


def time_scene(scene, settings=None):
    """Time a full render and DCM up to ``settings.stage`` on one scene, with the live oracle.

    Parameters
    ----------
    scene : str, Path or SceneDesc
        Built-in scene name, Mitsuba XML file or description.
    settings : TimingSettings, optional
        What to time and how; default ``TimingSettings()``.

    Returns
    -------
    result : dict
        Keyed by :data:`FIELDS`. ``reached`` is False when the sampler
        finished without recording ``stage`` (then the times are those of
        the whole run). With ``settings.denoise``, also ``denoised``: one
        dict per denoiser, keyed by :data:`~bench.cost.timing_peers.DENOISED_FIELDS`.

    Raises
    ------
    ConfigError
        A denoiser asks for albedo and normal the scene's integrator cannot
        give (refused before anything is timed).
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    s = TimingSettings() if settings is None else settings

    def say(msg):
        if s.progress:
            print(f"timing: {msg}", file=sys.stderr, flush=True)

    load_before = _load()
    live = _live_scene(scene, s)
    _check_aux(live, s)
    name, (H, W) = live.desc.name, live.shape
    warmup_s = _warm_up(live, s.sampler)
    say(f"{name}: full render {W}x{H} at {s.spp} spp")
    full, full_s, full_cpu_s = _time_full(live, s)
    say(f"{name}: {s.sampler} on the live oracle up to {s.stage}")
    dcm = _time_sampler(live, s)
    full_out = output_image(full, scale=live.scale)
    err = rel_l1(full_out, output_image(dcm["work"], scale=live.scale))
    floor = _floor(scene, s.quality, s.work_shape, s.spp, full_out, live.scale)
    ratio = dcm["dcm_s"] / full_s if full_s > 0 else math.nan
    peer_result = _time_peers(live, s, full_out, err, say)
    denoised = _time_denoised(live, s, full_out, err, say)
    oracle = live.oracle
    result = {
        "scene": name,
        "quality": s.quality if s.work_shape is None else f"{s.quality} (custom)",
        "work_height": H,
        "work_width": W,
        "spp": s.spp,
        "full_s": full_s,
        "dcm_s": dcm["dcm_s"],
        "full_cpu_s": full_cpu_s,
        "dcm_cpu_s": dcm["dcm_cpu_s"],
        "ratio": ratio,
        "rel_l1": err,
        "render_noise_rel_l1": floor,
        "meets_target": bool(dcm["reached"] and ratio <= TARGET_RATIO and err <= TARGET_REL_L1),
        "stage": s.stage,
        "reached": dcm["reached"],
        "evaluated_pct": 100.0 * oracle.n_evaluated / (H * W),
        "n_evaluated": int(oracle.n_evaluated),
        "n_samples": int(oracle.n_samples),
        "full_samples": int(s.spp * H * W),
        "sampler_s": dcm["run_s"] - oracle.time_s,
        "oracle_s": oracle.time_s,
        "reconstruct_s": dcm["reconstruct_s"],
        "lines_s": live.lines_s,
        "warmup_s": warmup_s,
        "oracle_samples_per_s": oracle.n_samples / oracle.time_s if oracle.time_s > 0 else math.nan,
        "full_samples_per_s": s.spp * H * W / full_s if full_s > 0 else math.nan,
        "load_before": load_before,
        "load_after": _load(),
        "variant": mi.variant(),
        "integrator": str(live.desc.integrator if live.desc.xml_path is None else "xml"),
        "seed": s.seed,
        **peer_result,
    }
    if s.denoise:
        result["denoised"] = denoised
    say(f"{name}: full {full_s:.2f} s, DCM {dcm['dcm_s']:.2f} s at {result['evaluated_pct']:.1f}% "
        f"(ratio {ratio:.3f}), rel L1 {err:.4f}")
    return result


def time_scenes(scenes, settings=None):
    """:func:`time_scene` for each scene, one after the other in this process, with the same settings."""
    return [time_scene(s, settings) for s in scenes]


def write_timing(results, out_dir, *, command=None):
    """Write ``timing.json`` (results, machine, versions) and ``timing.csv`` (one row per scene).

    With denoised peers (``result["denoised"]``) also ``timing_denoised.csv``,
    one row per scene and denoiser (:data:`~bench.cost.timing_peers.DENOISED_FIELDS`).

    Returns
    -------
    paths : tuple of Path
        ``(json_path, csv_path)``, then the denoised CSV's path when written.
    """
    out = Path(out_dir)
    doc = {
        "command": command,
        "time": now_iso(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
        "versions": versions(("mitsuba", "drjit")),
        "target": {"ratio": TARGET_RATIO, "rel_l1": TARGET_REL_L1},
        "results": list(results),
    }
    json_path = atomic_write_text(out / "timing.json", json.dumps(doc, indent=1, default=json_default) + "\n")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for r in results:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    csv_path = atomic_write_text(out / "timing.csv", buf.getvalue())
    denoised = [d for r in results for d in r.get("denoised", ())]
    if not denoised:
        return json_path, csv_path
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=DENOISED_FIELDS, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for d in denoised:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in d.items()})
    return json_path, csv_path, atomic_write_text(out / "timing_denoised.csv", buf.getvalue())


def format_summary(results, *, peers=True):
    """The table ``dcm-bench timing`` prints, one line per scene under a header, then the peers' times."""
    out = [f"{'scene':<10} {'full_s':>8} {'dcm_s':>8} {'ratio':>7} {'pixels':>7} {'rel_l1':>8}  target "
           f"(ratio <= 1/{1 / TARGET_RATIO:g}, rel L1 <= {TARGET_REL_L1:g})"]
    for r in results:
        mark = "met" if r["meets_target"] else "not met"
        if not r["reached"]:
            mark += f" ({r['stage']} never reached)"
        frac = f"1/{1 / r['ratio']:.1f}" if r["ratio"] > 0 else "-"
        out.append(f"{r['scene']:<10} {r['full_s']:8.2f} {r['dcm_s']:8.2f} {r['ratio']:7.3f} "
                   f"{r['evaluated_pct']:6.1f}% {r['rel_l1']:8.4f}  {mark}  ({frac}; load average "
                   f"{r['load_before']:.1f})")
    if peers:
        out.append(f"time to reach DCM's rel L1: {'scene':<10} {'dcm_s':>8} {'uniform_s':>10} {'spp':>5} "
                   f"{'adaptive_s':>11} {'mean spp':>8} {'threshold':>9} (earlier tries)")
        for r in results:
            u = f"{r['uniform_s']:10.2f}" + ("" if r["uniform_reached"] else "+")
            a = f"{r['adaptive_s']:11.2f}" + ("" if r["adaptive_reached"] else "+")
            out.append(f"{'':27}{r['scene']:<10} {r['dcm_s']:8.2f} {u} {r['uniform_spp']:5d} {a} "
                       f"{r['adaptive_mean_spp']:8.1f} {r['adaptive_threshold']:9.4g} ({r['adaptive_tries'] - 1}: "
                       f"{r['adaptive_tries_s']:.2f} s)")
        denoised = [d for r in results for d in r.get("denoised", ())]
        if denoised:
            out.append(f"denoised, denoise time included: {'scene':<10} {'denoiser':<24} {'uniform_s':>10} "
                       f"{'spp':>5} {'adaptive_s':>11} {'mean spp':>8}")
            for d in denoised:
                u = f"{d['uniform_s']:10.2f}" + ("" if d["uniform_reached"] else "+")
                a = f"{d['adaptive_s']:11.2f}" + ("" if d["adaptive_reached"] else "+")
                out.append(f"{'':32}{d['scene']:<10} {d['denoiser']:<24} {u} {d['uniform_spp']:5d} {a} "
                           f"{d['adaptive_mean_spp']:8.1f}")
        out.append("(+: the target was not reached; the time is that of the whole run)")
    return out
