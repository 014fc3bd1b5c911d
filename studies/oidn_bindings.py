"""The two OIDN 2.x bindings side by side: speed and output on the same noisy renders, CPU device.

Run: ``python -m studies.oidn_bindings [--scene office] [--spp 16] [--repeat 3]``.

Renders ``--scene`` at ``--spp`` (colour only) at the default work shape
288x432 and at twice that, 576x864, then denoises each image with
``pyoidn`` (cffi over OIDN's C API) and ``mitsuba-oidn`` (nanobind, on
Dr.Jit's thread pool): ``hdr=True``, quality high, no auxiliary images, CPU
device. Prints the first call (filter build included) and the best of
``--repeat`` warm calls of each, and the largest absolute and relative
difference between their outputs. Both packages must be installed; the
toolkit keeps only one (see ``docs/results/denoisers.md``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from oracle.rendering.render import make_sensor, resolve_scene, scene_integrator, to_mitsuba
from oracle.rendering.variant import variant

__all__ = ["render_noisy", "denoise_pyoidn", "denoise_mitsuba_oidn", "main"]


def render_noisy(scene, shape, spp, *, seed=7):
    """A colour-only render of a built-in scene at ``spp``, (H, W, 3) float32."""
    variant()
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    desc = resolve_scene(scene, work_shape=shape)
    mscene, _ = to_mitsuba(desc)
    img = mi.render(mscene, sensor=make_sensor(desc, shape), integrator=scene_integrator(desc, mscene),
                    seed=seed, spp=spp)
    return np.ascontiguousarray(np.array(img)[..., :3], dtype=np.float32)


def denoise_pyoidn(color, *, quality="high"):
    import pyoidn  # deferred: optional OIDN binding; its Device() default is the CPU device

    return pyoidn.denoise(color, hdr=True, quality=quality)


def denoise_mitsuba_oidn(color, *, quality="high", _device={}):
    import mitsuba_oidn as mo  # deferred: OIDN binding

    if "cpu" not in _device:
        _device["cpu"] = mo.Device(mo.DeviceType.CPU)
    q = {"high": mo.Quality.High, "balanced": mo.Quality.Balanced, "fast": mo.Quality.Fast}[quality]
    return np.asarray(mo.denoise(color, hdr=True, quality=q, device=_device["cpu"]))


def _time_both(fns, color, repeat):
    """First call and best of ``repeat`` warm calls of each of ``fns``, alternated so that a load
    change on the shared machine hits both alike."""
    outs, first, best = [], [], [np.inf] * len(fns)
    for fn in fns:
        t0 = time.perf_counter()
        outs.append(fn(color))
        first.append(time.perf_counter() - t0)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            again = fn(color)
            best[k] = min(best[k], time.perf_counter() - t0)
            if not np.array_equal(outs[k], again):
                print(f"  note: {fn.__name__} is not bit-deterministic across calls")
    return outs, first, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="office")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--images", metavar="NPZ", help="keep the renders in this .npz and reuse them on the next run")
    args = ap.parse_args(argv)
    import mitsuba_oidn  # deferred: OIDN binding
    import pyoidn

    print(f"pyoidn (OIDN {pyoidn.version.oidn_version}); "
          f"mitsuba-oidn {mitsuba_oidn.__version__} (OIDN {mitsuba_oidn.oidn_version()})")
    kept = dict(np.load(args.images)) if args.images and os.path.exists(args.images) else {}
    for shape in ((288, 432), (576, 864)):
        key = f"{args.scene}_{args.spp}_{shape[0]}x{shape[1]}"
        if key not in kept:
            t0 = time.perf_counter()
            kept[key] = render_noisy(args.scene, shape, args.spp)
            print(f"rendered in {time.perf_counter() - t0:.1f} s")
            if args.images:
                np.savez(args.images, **kept)
        color = kept[key]
        print(f"{args.scene} {shape[0]}x{shape[1]} at {args.spp} spp, mean {color.mean():.4f}")
        (a, b), (fa, fb), (ba, bb) = _time_both((denoise_pyoidn, denoise_mitsuba_oidn), color, args.repeat)
        diff = np.abs(a.astype(np.float64) - b)
        rel = diff / np.maximum(np.abs(a), 1e-3)
        print(f"  pyoidn        first {fa:.3f} s, best of {args.repeat} {ba:.3f} s")
        print(f"  mitsuba-oidn  first {fb:.3f} s, best of {args.repeat} {bb:.3f} s")
        print(f"  outputs: max abs diff {diff.max():.3g} (output max {a.max():.3g}), "
              f"max rel diff {rel.max():.3g}, mean rel diff {rel.mean():.3g}, bit-equal {np.array_equal(a, b)}")
        print(f"  noise removed: input-output mean abs {np.abs(color - a).mean():.4g}; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
