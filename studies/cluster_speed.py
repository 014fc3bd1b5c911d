"""A LocalCluster of worker processes against the local run: a reference render in tiles and a sweep.

Run: ``python -m studies.cluster_speed [--quality paper|default|ci] [--spp N] [--render-scene office]
[--tile 192x256] [--sweep-scene office]... [--sweep-quality default] [--seeds 3] [--workers 2] [--no-render]
[--no-sweep]``.

Both sides run in this one invocation, the local one first:

- render: :func:`oracle.rendering.render.render_reference` (the local
  default, untiled) against :func:`oracle.rendering.tiles.render_reference_tiled`
  on the cluster (nothing cached by either);
- sweep: :func:`bench.run.runner.run_matrix` with ``jobs=1`` (the local default)
  against the same matrix with ``scheduler=`` the cluster, into temporary
  directories, with the references read from the cache (rendered first if
  missing, outside the timing).

It prints each wall time, the speed-up (local / cluster) and the overhead per
task: the worker time a task costs beyond its own computation,
``(workers x wall - sum of task compute times) / tasks``, from Dask's task
stream (scheduling, transfers, the client's recording and the idle tail).
The cluster is started before and closed after the timed parts, and both
sides are warmed up first (imports, Numba and Dr.Jit kernels) by an untimed
CI-quality run and tiled render; start-up and warm-up times are printed on
their own.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from oracle.rendering.render import render_reference
from oracle.rendering.tiles import DEFAULT_TILE, parse_tile, render_reference_tiled, tile_windows

from bench.measure.metrics import rel_l1
from bench.run import runner, sources
from bench.run.sources import output_image, reference_floor
from bench.store.results import read_results

__all__ = ["main"]


def _stream_compute_s(records, prefix):
    total, n = 0.0, 0
    for rec in records:
        if not str(rec.get("key", "")).startswith(prefix):
            continue
        n += 1
        total += sum(s["stop"] - s["start"] for s in rec.get("startstops", ()) if s.get("action") == "compute")
    return total, n


def _report(what, local_s, cluster_s, compute_s, n_tasks, workers):
    overhead = (workers * cluster_s - compute_s) / max(n_tasks, 1)
    print(f"{what}: local {local_s:.1f} s, cluster of {workers} workers {cluster_s:.1f} s, "
          f"speed-up {local_s / cluster_s:.2f}x; {n_tasks} tasks, task compute {compute_s:.1f} worker-s in all, "
          f"overhead {overhead:.2f} worker-s per task")


def bench_render(client, workers, *, scene, quality, spp, tile):
    from distributed import get_task_stream  # deferred: distributed, only cluster runs need it

    t0 = time.perf_counter()
    local = render_reference(scene, quality=quality, spp=spp, progress=False)
    local_s = time.perf_counter() - t0
    with get_task_stream(client) as ts:
        t0 = time.perf_counter()
        tiled = render_reference_tiled(scene, quality=quality, spp=spp, tile=tile, client=client, progress=False)
        cluster_s = time.perf_counter() - t0
    compute_s, n = _stream_compute_s(ts.data, "reference-")
    n_tiles = len(tile_windows(local.shape, tile))
    print(f"render {scene} at {quality} ({local.shape[0]}x{local.shape[1]} work pixels, {local.meta['spp']} spp), "
          f"{n_tiles} tiles of {tile[0]}x{tile[1]} plus one ids/lines task")
    _report("render", local_s, cluster_s, compute_s, n, workers)
    fa = reference_floor(local, scale=3)["rel_l1"]
    fb = reference_floor(tiled, scale=3)["rel_l1"]
    d = rel_l1(output_image(local.radiance, scale=3), output_image(tiled.radiance, scale=3))
    print(f"render: rel L1 local vs tiled {d:.5f}, predicted by the noise floors {np.hypot(fa, fb):.5f} "
          f"(ratio {d / np.hypot(fa, fb):.3f})")


def bench_sweep(client, workers, *, scenes, quality, seeds, samplers):
    from distributed import get_task_stream  # deferred: distributed, only cluster runs need it

    for s in scenes:  # outside the timing: both sides read the same cached reference
        sources.load_reference(sources.scene_source(s, quality=quality), progress=True)
    kw = dict(scenes=scenes, samplers=samplers, checkpoints=(1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30), seeds=seeds,
              quality=quality, progress=False)
    with tempfile.TemporaryDirectory(prefix="dcm-bench-cluster-speed-") as tmp:
        t0 = time.perf_counter()
        summary = runner.run_matrix(f"{tmp}/local", **kw)
        local_s = time.perf_counter() - t0
        with get_task_stream(client) as ts:
            t0 = time.perf_counter()
            runner.run_matrix(f"{tmp}/cluster", scheduler=client, **kw)
            cluster_s = time.perf_counter() - t0
        compute_s, n = _stream_compute_s(ts.data, "dcm-bench-run-")
        a = {(r["scene"], r["sampler"], r["seed"], r["checkpoint_pct"]): r["rel_l1"] for r in read_results(f"{tmp}/local")}
        b = {(r["scene"], r["sampler"], r["seed"], r["checkpoint_pct"]): r["rel_l1"] for r in read_results(f"{tmp}/cluster")}
    same = a.keys() == b.keys() and all(repr(a[k]) == repr(b[k]) for k in a)
    print(f"sweep {', '.join(scenes)} at {quality}: {len(samplers)} samplers x {seeds} seeds = {summary.n_runs} runs, "
          f"11 checkpoints each; rel L1 identical to the last digit: {same}")
    _report("sweep", local_s, cluster_s, compute_s, n, workers)


def warm_up(client, samplers):
    """Untimed: the same code paths at CI quality, here and on every worker."""
    t0 = time.perf_counter()
    ref = render_reference("cornell", quality="ci", spp=2, progress=False)
    render_reference_tiled("cornell", quality="ci", spp=2, tile=(48, 48), client=client, progress=False)
    kw = dict(scenes=[("warm", ref)], samplers=samplers, checkpoints=(5, 30), seeds=2, progress=False)
    with tempfile.TemporaryDirectory(prefix="dcm-bench-warm-") as tmp:
        runner.run_matrix(f"{tmp}/local", **kw)
        runner.run_matrix(f"{tmp}/cluster", scheduler=client, **kw)
    print(f"warm-up (untimed in the results below): {time.perf_counter() - t0:.1f} s")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quality", default="paper", help="render quality preset (default paper, ~20 min on 2 cores)")
    p.add_argument("--spp", type=int, default=None, help="render spp (default the preset's)")
    p.add_argument("--render-scene", default="office")
    p.add_argument("--tile", default=None, help="ROWSxCOLS work pixels per tile (default that of oracle.rendering.tiles)")
    p.add_argument("--sweep-scene", action="append", default=None, help="default: office")
    p.add_argument("--sweep-quality", default="default")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--samplers", default="dcm,painter,adaptive,stratified,random")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--no-render", action="store_true")
    p.add_argument("--no-sweep", action="store_true")
    args = p.parse_args(argv)
    from distributed import Client, LocalCluster  # deferred: distributed, only cluster runs need it

    tile = parse_tile(args.tile or DEFAULT_TILE)
    t0 = time.perf_counter()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=40) as lc, Client(lc, set_as_default=False) as client:
        client.wait_for_workers(args.workers, timeout=120)
        print(f"LocalCluster of {args.workers} worker processes (1 thread each) started in "
              f"{time.perf_counter() - t0:.1f} s")
        warm_up(client, args.samplers.split(","))
        if not args.no_sweep:
            bench_sweep(client, args.workers, scenes=args.sweep_scene or ["office"], quality=args.sweep_quality,
                        seeds=args.seeds, samplers=args.samplers.split(","))
        if not args.no_render:
            bench_render(client, args.workers, scene=args.render_scene, quality=args.quality, spp=args.spp, tile=tile)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
