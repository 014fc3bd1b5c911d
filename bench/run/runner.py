"""Run a benchmark matrix (scenes x sampler specs x seeds) and write its rows, artifacts and manifest.

Each (scene, spec, seed) run binds a fresh sampler to a counting oracle and
steps it once from 0% to its largest checkpoint, scoring the reconstruction at
every checkpoint on the way. A run's rows reach ``DIR/results.csv`` as soon as
the run ends (appended under an exclusive lock and fsync'ed), so an
interrupted matrix keeps every finished run and ``resume=True`` runs only what
is missing. The files follow :mod:`bench.store.layout`.
The columns of ``results.csv`` are :data:`bench.store.results.COLUMNS`.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import errno
import multiprocessing
import os
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from oracle.core import Reference
from oracle.errors import ConfigError, DcmBenchError, SceneError
from oracle.io.files import (
    atomic_save_npz,
    now_iso,
    versions,
)
from oracle.noisy import read_stack

from bench.run.cluster import connect, run_on_cluster, write_files
from bench.run.config import parse_checkpoints, parse_seeds
from bench.run.registry import make_sampler, parse_specs
from bench.run.single import run_one
from bench.run.stacks import is_spp_peer, run_stack
from bench.store.layout import RunLayout
from bench.run.sources import SceneSource, load_reference, output_image, reference_floor, scale_of, scene_source
from bench.store.results import (
    COLUMNS,
    RowsNotWritten,
    append_rows,
    check_header,
    check_outputs,
    completed_runs,
    update_json,
)

__all__ = [
    "RunSettings",
    "RunSummary",
    "run_matrix",
]


# -- manifest and references.json ---------------------------------------------------------------------------------


def _git_revision():
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return (res.stdout.strip() or None) if res.returncode == 0 else None


# -- the matrix --------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """What a matrix runs and records besides its scenes, parsed and validated once by :func:`run_matrix`.

    Parameters
    ----------
    specs : tuple of SamplerSpec
    checkpoints : tuple of float
        Sorted, in (0, 100].
    seeds : tuple of int
    quality : str
        Preset of rendered scenes.
    jobs : int
        Worker processes (unused on a cluster).
    resume : bool
        Skip runs already complete in the run directory.
    progress : bool
        Show the progress bar (and the renderer's).
    command, matrix_name, config : str or None
        Recorded in the manifest.
    """

    specs: tuple
    checkpoints: tuple
    seeds: tuple
    quality: str = "default"
    jobs: int = 1
    resume: bool = False
    progress: bool = False
    command: str | None = None
    matrix_name: str | None = None
    config: str | None = None


@dataclasses.dataclass
class RunSummary:
    """What :func:`run_matrix` did."""

    run_dir: Path
    n_runs: int
    n_skipped: int
    n_failed: int
    failures: list


_WORKER_REFS: dict = {}
_WORKER_STACKS: dict = {}


def _worker_reference(source):
    key = (source.label, source.kind, str(source.value) if source.kind != "object" else id(source.value))
    if key not in _WORKER_REFS:
        ref, _ = load_reference(source, progress=False)
        scale = scale_of(ref)
        _WORKER_REFS.clear()  # one scene at a time keeps a worker's memory flat
        _WORKER_REFS[key] = (ref, output_image(ref.radiance, scale=scale), scale)
    return _WORKER_REFS[key]


def _worker_stack(path):
    if path is None:
        return None
    if path not in _WORKER_STACKS:
        _WORKER_STACKS.clear()
        _WORKER_STACKS[path] = read_stack(path)
    return _WORKER_STACKS[path]


def _run_task(task):
    source, spec, seed, checkpoints, root, stack_path = task
    ref, ref_out, scale = _worker_reference(source)
    return run_one(ref, spec, seed, checkpoints, scene=source.label, quality=source.quality,
                   layout=RunLayout(root), reference_out=ref_out, scale=scale, stack=_worker_stack(stack_path))


def _first_missing(path):
    """The outermost folder of ``path`` that does not exist yet (None if ``path`` exists)."""
    path = Path(path).absolute()
    missing = None
    while not path.exists() and path != path.parent:
        missing, path = path, path.parent
    return missing


def _check_writable(root, scenes=()):
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise ConfigError(f"output path {str(root)!r} is a file, not a directory")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = exc.strerror or str(exc)
        above = next((p for p in root.parents if p.exists()), None)
        if above is not None and not above.is_dir():
            why = f"{str(above)!r} is a file, not a directory"
        raise ConfigError(f"output directory {str(root)!r} is not writable: {why}") from None
    # Every file the run will write, before any work: a read-only results.csv found after the last run
    # would cost all of it.
    check_outputs(root, scenes)


_FULL_OR_READ_ONLY = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM)


def _remove_made(root, created):
    """Remove run directory ``root`` and the empty folders above it up to ``created``, if this call made them
    and no row reached it."""
    root = Path(root).absolute()
    if created is None or (root / "results.csv").exists():
        return
    shutil.rmtree(root, ignore_errors=True)
    for folder in root.parents:
        if not folder.is_relative_to(created):
            break
        try:
            folder.rmdir()
        except OSError:
            break  # not empty: another run's, keep it


# Below this many output pixels a side, SSIM has no window (and the other metrics little meaning).
_MIN_OUTPUT_SIDE = 3


def _check_scorable(label, work_shape, out_shape, scale):
    if min(out_shape[:2]) >= _MIN_OUTPUT_SIDE:
        return
    h, w = work_shape
    n = _MIN_OUTPUT_SIDE
    need = f"{n}x{n} pixels" if scale == 1 else (f"{n}x{n} output pixels (a {n * scale}x{n * scale} work image "
                                                 f"at filter-down scale {scale})")
    raise SceneError(f"scene {label!r}: its {h}x{w} image is too small to score; the metrics need at least {need}")


def _refuse_renderer_peers(specs, sources, *, cluster=False):
    """Refuse, before any work, what a run cannot give a spec: passes on a scene without a renderer, or ``aux``.

    A spp peer (:func:`bench.run.stacks.is_spp_peer`: ``uniform-spp``,
    ``adaptive-spp+DENOISER``) spends a rendered scene's independent passes;
    a photograph, a user's EXR or an in-memory reference has no renderer. A
    pixel sampler is scored on the converged reference, which has no albedo
    or normal for a denoiser's ``aux``.
    """
    peers = [spec for spec in specs if is_spp_peer(spec)]
    for spec in specs:
        if spec in peers:
            continue
        sampler = make_sampler(spec)
        if getattr(getattr(sampler, "denoiser", None), "aux", ()):
            raise ConfigError(f"sampler {spec.text!r}: {spec.denoiser} uses {' and '.join(sampler.denoiser.aux)} "
                              "images from a renderer's passes, and dcm-bench run scores pixel samplers on converged "
                              "references, which have none; use aux=none here (uniform-spp and adaptive-spp+DENOISER "
                              "get them from their passes)")
    if not peers:
        return
    what = {"exr": "a reference EXR (a photograph or a user's image)", "object": "an in-memory reference"}
    for src in sources:
        if src.kind in what:
            raise ConfigError(f"sampler {peers[0].text!r} spends a renderer's independent passes, and scene "
                              f"{src.label!r} is {what[src.kind]} with no renderer; run it on a built-in or .xml "
                              "scene, or drop it")
        extra = sorted(set(dict(src.options)) - {"work_shape"})
        if extra:
            raise ConfigError(f"sampler {peers[0].text!r}: its passes are rendered without "
                              f"--{' and --'.join(extra)} (scene {src.label!r}); drop them or the peer")
    if cluster:
        raise ConfigError(f"sampler {peers[0].text!r}: spp peers run locally (their stack is not sent to a "
                          "cluster); drop --scheduler or the peer")


def run_matrix(out_dir, *, scenes, samplers, checkpoints, seeds=1, quality="default", jobs=1, resume=False,
               progress=None, command=None, matrix_name=None, config=None, scheduler=None, scheduler_file=None):
    """Run every (scene, sampler spec, seed) and write the run directory.

    Everything is validated before any work starts: scene names and files,
    sampler specs, checkpoints, seeds, the output directory and the
    references' radiance.

    Spp peers (:func:`bench.run.stacks.is_spp_peer`: ``uniform-spp``,
    ``adaptive-spp+DENOISER``, any ``+denoiser`` on them) spend a noisy
    stack of the scene, rendered with seeds independent of the reference's
    and cached (:func:`bench.run.stacks.run_stack`); at checkpoint p % they
    have spent p % of the reference's samples and are scored against the
    reference as the pixel samplers are. On a reference EXR or an in-memory
    reference (no renderer), on a cluster, or with ``--define``/``--sensor``
    they are refused before any work.

    Parameters
    ----------
    out_dir : str or Path
        Run directory (created); see :mod:`bench.store.layout`.
    scenes : sequence
        Items accepted by :func:`bench.run.sources.scene_source` (names, paths, ``(label, Reference)``).
    samplers : sequence of SamplerSpec or str
        Specs (a :class:`~bench.run.config.Matrix`'s), or their text, e.g. ``"dcm"``,
        ``"random+linear"``, ``"dcm[tc=0.1]"``, parsed here by :func:`bench.run.registry.parse_specs`.
    checkpoints : str or sequence of float
        Percentages in (0, 100].
    seeds : int or sequence of int, optional
        A count ``N`` (seeds ``0..N-1``) or explicit seeds.
    quality : str, optional
        Preset for rendered scenes.
    jobs : int, optional
        Worker processes; runs are independent, each worker loads the
        reference from its file once.
    resume : bool, optional
        Skip runs already complete (all checkpoints ``ok``) in ``out_dir``.
    progress : bool or None, optional
        Progress bar on stderr; ``None`` shows it on a terminal only.
    command : str, optional
        Command line recorded in the manifest (default ``sys.argv``).
    matrix_name, config : str, optional
        Recorded in the manifest; ``dcm-bench check`` picks thresholds by matrix name.
    scheduler : str or distributed.Client, optional
        Run on this Dask cluster instead (``jobs`` is then unused): an
        address, or a connected client (left open). Missing references are
        rendered there in tiles. See :mod:`bench.run.cluster`.
    scheduler_file : str or Path, optional
        The scheduler's JSON file, instead of ``scheduler``.

    Returns
    -------
    RunSummary
    """
    checkpoints = parse_checkpoints(checkpoints)
    seeds = parse_seeds(seeds)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs must be a positive integer, got {jobs!r}")
    specs = parse_specs(samplers)  # SamplerSpec objects pass through; text is parsed here, once
    if isinstance(scenes, (str, Path, Reference)) or (
        isinstance(scenes, tuple) and len(scenes) == 2 and isinstance(scenes[1], Reference)
    ):
        scenes = [scenes]
    sources = [scene_source(s, quality=quality) for s in scenes]
    if not sources:
        raise ConfigError("scenes: expected at least one scene")
    labels = [s.label for s in sources]
    dupes = sorted({x for x in labels if labels.count(x) > 1})
    if dupes:
        raise ConfigError(f"scenes: two scenes share the label(s) {', '.join(dupes)}; rename a file")
    _refuse_renderer_peers(specs, sources, cluster=scheduler is not None or scheduler_file is not None)
    layout = RunLayout(out_dir)
    created = _first_missing(layout.root)
    client, own_client = None, False
    try:
        _check_writable(layout.root, labels)
        check_header(layout.results)
        settings = RunSettings(specs, checkpoints, seeds, quality=quality, jobs=jobs, resume=bool(resume),
                               progress=sys.stderr.isatty() if progress is None else bool(progress),
                               command=command, matrix_name=matrix_name,
                               config=None if config is None else str(config))
        if scheduler is not None or scheduler_file is not None:
            if scheduler is not None and not isinstance(scheduler, (str, Path)):
                client = scheduler
            else:
                client, own_client = connect(scheduler, scheduler_file=scheduler_file), True
        return _run_matrix(layout, sources, settings, client)
    except OSError as exc:
        if exc.errno not in _FULL_OR_READ_ONLY:
            raise
        # A disk that fills, or turns read-only, while the run sets up or ends: the user's to mend, not a bug.
        _remove_made(layout.root, created)
        raise ConfigError(f"{exc.filename or layout.root}: {exc.strerror}") from None
    except DcmBenchError as exc:
        # A refusal before any row (a scene too small, a header the reader refuses) leaves no folder behind
        # that this call made.
        if not isinstance(exc, RowsNotWritten):
            _remove_made(layout.root, created)
        raise
    finally:
        if own_client:
            client.close()


def _run_matrix(layout, sources, settings, client):
    labels = [s.label for s in sources]
    specs, checkpoints, seeds, show = settings.specs, settings.checkpoints, settings.seeds, settings.progress

    # References first: a NaN radiance or an unreadable file fails before any sampler runs.
    loaded = {}
    for src in sources:
        ref, path = load_reference(src, progress=show, client=client)
        scale = scale_of(ref)
        ref_out = output_image(ref.radiance, scale=scale)
        _check_scorable(src.label, ref.shape, ref_out.shape, scale)
        floor = reference_floor(ref, scale=scale, ref_out=ref_out)
        loaded[src.label] = (src, ref, path, ref_out, scale, floor)
        layout.scene_dir(src.label).mkdir(parents=True, exist_ok=True)
        atomic_save_npz(layout.reference_npz(src.label), out=ref_out, work_shape=np.array(ref.shape))

    # The spp peers' independent passes (cached like references), and a denoiser's aux checked against them,
    # before any run.
    stacks = {}
    peers = {spec for spec in specs if is_spp_peer(spec)}
    if peers:
        for label, (src, ref, *_rest) in loaded.items():
            stack, stack_path = run_stack(src, ref, checkpoints, progress=show)
            for spec in peers:
                den = getattr(make_sampler(spec), "denoiser", None)
                if getattr(den, "aux", ()) and not stack.has_aux:
                    raise ConfigError(f"sampler {spec.text!r}: {spec.denoiser} uses {' and '.join(den.aux)}, and "
                                      f"the passes of scene {label!r} have none ({stack.meta.get('aux', '')}); "
                                      "use aux=none")
            stacks[label] = (stack, stack_path)

    def stack_entry(label):
        if label not in stacks:
            return {}
        stack, stack_path = stacks[label]
        return {"stack": {"path": str(stack_path), "passes": stack.n_passes, "spp_per_pass": stack.spp_per_pass,
                          "reference_spp": int(stack.meta["reference_spp"]),
                          "pass_tag": stack.meta.get("pass_tag"), "aux": stack.meta.get("aux")}}

    def add_refs(current):
        for label, (src, ref, path, ref_out, scale, floor) in loaded.items():
            current[label] = {
                "path": None if path is None else str(path),
                "kind": src.kind,
                "quality": src.quality,
                "sha256": ref.digest(),
                "work_shape": list(ref.shape),
                "output_shape": list(ref_out.shape[:2]),
                "scale": scale,
                "meta": ref.meta,
                "floor": floor,
                **stack_entry(label),
            }
        return current

    update_json(layout.references, add_refs)
    started = now_iso()
    invocation = {
        "invocation": f"{socket.gethostname()}:{os.getpid()}:{time.time_ns()}",
        "command": settings.command if settings.command is not None else shlex.join(sys.argv),
        "matrix": settings.matrix_name,
        "config": settings.config,
        "scenes": labels,
        "scene_sources": {s.label: {"kind": s.kind, "source": None if s.kind == "object" else str(s.value),
                                    "entry": s.entry or None,
                                    **({"options": s.render_options()} if s.options else {})} for s in sources},
        "samplers": [str(spec) for spec in specs],
        "checkpoints": list(checkpoints),
        "seeds": list(seeds),
        "quality": settings.quality,
        "jobs": settings.jobs,
        **({} if client is None else {"scheduler": client.scheduler.address}),
        "resume": settings.resume,
        "git_revision": _git_revision(),
        "references": {label: v[1].digest() for label, v in loaded.items()},
        "start_time": started,
        "end_time": None,
        "status": "running",
    }

    def add_manifest(current):
        history = list(current.get("history", []))
        if current.get("start_time"):
            history.append({k: current.get(k) for k in invocation})
        stamps = versions()
        refs = dict(current.get("references", {}))
        refs.update(invocation["references"])
        return {"toolkit": stamps["toolkit"], "versions": stamps, **invocation,
                "references": refs, "history": history}

    update_json(layout.manifest, add_manifest)

    # results.csv holds the specs' canonical text, which is what a spec is equal by.
    done = completed_runs(layout.root, checkpoints) if settings.resume else set()
    tasks, skipped = [], 0
    for label in labels:
        for spec in specs:
            for seed in seeds:
                if (label, str(spec), seed) in done:
                    skipped += 1
                    continue
                tasks.append((label, spec, seed))

    failures = []
    status = "interrupted"
    bar = tqdm(total=len(tasks), desc="runs", unit="run", file=sys.stderr, disable=not show, dynamic_ncols=True)

    def record(label, spec, seed, rows, files=None):
        if files:
            write_files(layout.root, files)  # before the rows: a row on disk has its artifacts
        append_rows(layout.root, rows)
        errors = [r["error"] for r in rows if r["status"] != "ok"]
        if errors:
            failures.append((label, str(spec), seed, errors[0]))
            bar.write(f"dcm-bench: run failed: {label} {spec} seed {seed}: {errors[0]}", file=sys.stderr)
        bar.update(1)

    try:
        if client is not None:
            run_on_cluster(client, tasks, {label: (v[1], v[0].quality) for label, v in loaded.items()},
                           checkpoints, record=record, bar=bar,
                           error_rows=lambda label, spec, seed, exc: _error_rows(loaded[label], spec, seed,
                                                                                 checkpoints, exc))
        elif settings.jobs == 1 or len(tasks) <= 1:
            for label, spec, seed in tasks:
                src, ref, _, ref_out, scale, _ = loaded[label]
                bar.set_postfix_str(f"{label} {spec} s{seed}")

                def tick(pct, what=f"{label} {spec} s{seed}"):
                    bar.set_postfix_str(f"{what} {pct:g}%")

                rows = run_one(ref, spec, seed, checkpoints, scene=label, quality=src.quality, layout=layout,
                               reference_out=ref_out, scale=scale, on_checkpoint=tick,
                               stack=stacks[label][0] if spec in peers else None)
                record(label, spec, seed, rows)
        else:
            # Workers reload the reference from its file (the cache) rather than receive pickled arrays;
            # spawn, because forking a process that has run OpenMP (FLIP) or Dr.Jit threads can deadlock.
            worker_src = {}
            for label, (src, ref, path, *_rest) in loaded.items():
                worker_src[label] = src if path is None else SceneSource(label, "exr", str(path), src.quality)
            ctx = multiprocessing.get_context("spawn")
            n_workers = min(settings.jobs, len(tasks))
            with concurrent.futures.ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx) as pool:
                futures = {
                    pool.submit(_run_task, (worker_src[label], spec, seed, checkpoints, str(layout.root),
                                            str(stacks[label][1]) if spec in peers else None)):
                        (label, spec, seed)
                    for label, spec, seed in tasks
                }
                try:
                    for fut in concurrent.futures.as_completed(futures):
                        label, spec, seed = futures[fut]
                        try:
                            rows = fut.result()
                        except Exception as exc:  # a worker that died: its run becomes error rows
                            rows = _error_rows(loaded[label], spec, seed, checkpoints, exc)
                        record(label, spec, seed, rows)
                except BaseException:
                    # Ctrl-C or kill: stop the workers now rather than let their runs finish unrecorded.
                    for proc in list(getattr(pool, "_processes", {}).values()):
                        proc.terminate()
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
        status = "complete"
    finally:
        bar.close()
        end = now_iso()
        try:
            update_json(layout.manifest, lambda m: _finish_manifest(m, invocation["invocation"], end, status))
        except OSError:
            # The disk that refused the rows refuses this too; the error on its way says where the rows are.
            if status == "complete":
                raise
    return RunSummary(layout.root, len(tasks), skipped, len(failures), failures)


def _finish_manifest(manifest, invocation, end, status):
    # Another run may have started in the same directory meanwhile: then ours is in its history.
    for entry in [manifest, *manifest.get("history", [])]:
        if entry.get("invocation") == invocation:
            entry.update(end_time=end, status=status)
    return manifest


def _error_rows(entry, spec, seed, checkpoints, exc):
    src, ref, *_ = entry
    message = f"{type(exc).__name__}: {exc}".replace("\n", " ")
    rows = []
    for pct in checkpoints:
        row = {c: "" for c in COLUMNS}
        row.update(scene=src.label, sampler=str(spec), params="", seed=seed, checkpoint_pct=pct, quality=src.quality,
                   work_height=ref.shape[0], work_width=ref.shape[1], status="error", error=message)
        rows.append(row)
    return rows
