"""DCM bookkeeping speed at the paper's work-image size, beside Mitsuba's time for the same pixels.

Run: ``python -m studies.dcm_speed [--rows 1026 --cols 1536] [--spp N] [--spp-measure 4] [--scene office]
[--sampler 'dcm[tail=6]'] [--no-render]``.
Reports the DCM time from 0 % to the end of the 4x4 blocks (sampler time
minus the oracle's own time), one ``reconstruct()``, and the render time of
the same number of evaluated pixels at the reference spp, and their ratios.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench.run.registry import parse_spec
from dcm import DCMSampler
from oracle import PixelOracle, Reference, SamplerError
from oracle.rendering.live import scene_parts, trace_pixels
from oracle.rendering.scenes import resolve_quality

__all__ = ["scene_like", "time_dcm", "main"]


def scene_like(shape, *, seed=0, n_polygons=14, n_lines=4, noise=0.002, ss=3):
    """A synthetic scene-like work image with ids and a visible-line buffer.

    Convex polygons with smooth linear shading over a shaded background,
    anti-aliased like a box-filtered render (``ss x ss`` coverage samples per
    pixel), a few thin dark lines (one pixel wide) and mild Gaussian noise.

    Returns
    -------
    reference : Reference
        Radiance ``(H, W, 3)`` float32, ids ``(H, W)`` uint32 (0 background,
        polygon ``k`` is ``k + 1``, lines ``n_polygons + 1``; the id of the
        pixel centre), lines ``(H, W)`` bool (id changes and the thin lines).
    """
    H, W = shape
    rng = np.random.default_rng(seed)
    o = ((np.arange(ss) + 0.5) / ss - 0.5).astype(np.float32)
    # pixel centres plus ss x ss sub-pixel offsets, in [0, 1] image units
    rr = (np.arange(H, dtype=np.float32)[:, None, None, None] + o[None, None, :, None]) / max(H - 1, 1)
    cc = (np.arange(W, dtype=np.float32)[None, :, None, None] + o[None, None, None, :]) / max(W - 1, 1)
    rc = (np.arange(H, dtype=np.float32)[:, None] / max(H - 1, 1), np.arange(W, dtype=np.float32)[None, :] / max(W - 1, 1))
    img = (0.3 + 0.2 * rc[0] + 0.1 * rc[1])[..., None] * np.array([0.9, 0.95, 1.0], np.float32)
    ids = np.zeros((H, W), np.uint32)
    for k in range(n_polygons):
        cr, cw = rng.uniform(0.1, 0.9, 2)
        rad = rng.uniform(0.06, 0.22)
        nv = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, nv))
        vr = cr + rad * np.sin(ang)
        vc = cw + rad * np.cos(ang) * H / W
        inside = np.ones((H, W, ss, ss), bool)
        centre = np.ones((H, W), bool)
        for i in range(nv):
            j = (i + 1) % nv
            # counter-clockwise vertices: the interior is on the left of each edge
            inside &= (vc[j] - vc[i]) * (rr - vr[i]) - (vr[j] - vr[i]) * (cc - vc[i]) >= 0
            centre &= (vc[j] - vc[i]) * (rc[0] - vr[i]) - (vr[j] - vr[i]) * (rc[1] - vc[i]) >= 0
        cov = inside.mean(axis=(2, 3), dtype=np.float32)[..., None]
        base = rng.uniform(0.2, 1.5, 3).astype(np.float32)
        g = rng.uniform(-0.6, 0.6, 2)
        shade = (1.0 + g[0] * (rc[0] - cr) + g[1] * (rc[1] - cw)).astype(np.float32)
        img = (1 - cov) * img + cov * (shade[..., None] * base)
        ids[centre] = k + 1
    edges = np.zeros((H, W), bool)
    edges[:-1] |= ids[:-1] != ids[1:]
    edges[:, :-1] |= ids[:, :-1] != ids[:, 1:]
    for _ in range(n_lines):
        r0, c0, r1, c1 = rng.uniform(0, 1, 4) * np.array([H - 1, W - 1, H - 1, W - 1])
        n = int(max(abs(r1 - r0), abs(c1 - c0))) + 1
        lr = np.rint(np.linspace(r0, r1, n)).astype(int)
        lc = np.rint(np.linspace(c0, c1, n)).astype(int)
        img[lr, lc] = 0.02
        ids[lr, lc] = n_polygons + 1
        edges[lr, lc] = True
    img = img + rng.normal(0.0, noise, img.shape).astype(np.float32) * img
    return Reference(np.clip(img, 0, None).astype(np.float32), ids=ids, lines=edges,
                     meta={"scene": "scene_like", "seed": seed})


def time_dcm(reference, *, seed=0, stop_mark="end_4x4_blocks", repeat=3, **params):
    """Run DCM from 0 to ``stop_mark``, timed, best of ``repeat`` runs (the machine is shared).

    A first untimed run finds the pixel count of the mark; each timed run
    then asks for exactly that many pixels in one ``step`` (same seed, same
    schedule), so it stops on the mark.

    Returns
    -------
    sampler : DCMSampler
        The last timed run, stopped on the mark.
    bookkeeping_s : float
        Best sampler time minus the oracle's own time.
    reconstruct_s : (repeat,) list of float
        ``reconstruct()`` times at the mark, one call each.
    cpu_s, reconstruct_cpu_s : float
        Best process CPU times of the run (oracle included) and of one
        ``reconstruct()``: less sensitive than wall time to other processes.
    """
    probe = DCMSampler(**params).bind(PixelOracle(reference), seed=seed)
    while stop_mark not in probe.stage_marks and not probe.finished:
        probe.step(1000)
    n = probe.stage_marks.get(stop_mark, probe.oracle.n_evaluated)
    book = []
    cpu = []
    for _ in range(int(repeat)):
        oracle = PixelOracle(reference)
        s = DCMSampler(**params).bind(oracle, seed=seed)
        t0 = time.perf_counter()
        c0 = time.process_time()
        s.step(n)
        cpu.append(time.process_time() - c0)
        book.append(time.perf_counter() - t0 - oracle.time_s)
    rec = []
    rec_cpu = []
    for _ in range(int(repeat)):
        t1 = time.perf_counter()
        c1 = time.process_time()
        s.reconstruct()
        rec_cpu.append(time.process_time() - c1)
        rec.append(time.perf_counter() - t1)
    return s, min(book), rec, min(cpu), min(rec_cpu)


def _warm_up():
    ref = scene_like((40, 56), seed=1)
    s = DCMSampler().bind(PixelOracle(ref), seed=0)
    s.run_to(ref.radiance.shape[0] * ref.radiance.shape[1])
    s.reconstruct()


def _mitsuba_time(rows, cols, shape, *, scene, spp, spp_measure):
    """Seconds Mitsuba needs for pixels ``(rows, cols)`` at ``spp``, two ways, with how they were measured.

    Rendering at the reference spp would take minutes on two cores, so both
    timings are taken at ``spp_measure`` and scaled linearly in spp (path
    tracing cost is linear in the sample count): ``mi.render`` of the full
    frame scaled by ``n / (H W)``, and ``oracle.rendering.live.trace_pixels`` of exactly
    these pixels.
    """
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    mscene, sensor, integ, _, desc = scene_parts(scene, work_shape=shape)
    H, W = shape
    scale = spp / spp_measure
    mi.render(mscene, sensor=sensor, integrator=integ, spp=1)  # kernel compilation, not timed
    t0 = time.perf_counter()
    img = mi.render(mscene, sensor=sensor, integrator=integ, spp=spp_measure, seed=1)
    np.asarray(img)
    full = time.perf_counter() - t0
    trace_pixels(mscene, rows[:1000], cols[:1000], 1, sensor=sensor, integrator=integ)  # warm-up
    t0 = time.perf_counter()
    trace_pixels(mscene, rows, cols, spp_measure, sensor=sensor, integrator=integ, seed=2)
    traced = time.perf_counter() - t0
    n = rows.size
    return {
        "frame": full * scale * n / (H * W),
        "frame_how": f"mi.render {W}x{H} at {spp_measure} spp took {full:.2f} s; x {scale:g} (spp) x {n}/{H * W} (pixels)",
        "traced": traced * scale,
        "traced_how": f"trace_pixels of the {n} DCM pixels at {spp_measure} spp took {traced:.2f} s; x {scale:g} (spp)",
        "scene": desc.name,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1026)
    ap.add_argument("--cols", type=int, default=1536)
    ap.add_argument("--spp", type=int, default=None, help="reference spp (default: the 'paper' preset's)")
    ap.add_argument("--spp-measure", type=int, default=4, help="spp actually rendered; scaled linearly to --spp")
    ap.add_argument("--scene", default="office")
    ap.add_argument("--no-render", action="store_true", help="skip the Mitsuba measurement")
    ap.add_argument("--sampler", default="dcm", help="a spelling of dcm with its options, e.g. 'dcm[tail=6]'")
    args = ap.parse_args(argv)
    try:
        spec = parse_spec(args.sampler)
    except SamplerError as e:
        ap.error(f"--sampler: {e}")
    if spec.sampler != "dcm" or len(spec.parts()) > 1:
        ap.error(f"--sampler: {spec} is not dcm with options (no other sampler, reconstructor or denoiser)")
    shape = (args.rows, args.cols)
    _warm_up()
    ref = scene_like(shape, seed=0)
    try:
        load = f"{os.getloadavg()[0]:.1f}"
    except OSError:
        load = "unknown"
    print(f"load average at start: {load} on {os.cpu_count()} cores (wall times grow with the load)")
    s, book, recs, cpu, rec_cpu = time_dcm(ref, **dict(spec.params))
    rec = min(recs)
    n = s.oracle.n_evaluated
    print(f"sampler {spec}; work image {shape[0]}x{shape[1]} (synthetic scene_like); marks: {s.stage_marks}")
    print(f"DCM bookkeeping 0% -> end of 4x4 blocks (best of 3): {book * 1e3:.1f} ms for {n} px "
          f"({100 * n / ref.radiance[..., 0].size:.2f}%)")
    print(f"one reconstruct(): best {rec * 1e3:.1f} ms, all {', '.join(f'{r * 1e3:.1f}' for r in recs)} ms   "
          f"(target <= 100 ms: {'ok' if rec <= 0.1 else 'MISSED'})")
    print(f"CPU time (process): run {cpu * 1e3:.1f} ms incl. oracle, reconstruct {rec_cpu * 1e3:.1f} ms")
    if args.no_render:
        return 0
    spp = int(args.spp or resolve_quality("paper")["spp"])
    rows, cols = np.nonzero(s.oracle.mask)
    m = _mitsuba_time(rows, cols, shape, scene=args.scene, spp=spp, spp_measure=args.spp_measure)
    print(f"Mitsuba, scene {m['scene']}, the same {n} px at {spp} spp:")
    print(f"  full-frame rate: {m['frame']:.2f} s  ({m['frame_how']})")
    print(f"  traced pixels:   {m['traced']:.2f} s  ({m['traced_how']})")
    t = min(m["frame"], m["traced"])
    r = book / t
    print(f"ratio DCM bookkeeping / render (faster render) = {r:.4f}   (target <= 0.05: {'ok' if r <= 0.05 else 'MISSED'})")
    print(f"ratio reconstruct / render = {rec / t:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
