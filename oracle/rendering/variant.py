"""The process-wide Mitsuba variant switch: chosen once, from what this machine's LLVM supports."""

from __future__ import annotations

import os

from ..errors import SceneError

__all__ = ["variant", "renderer_version"]

_VARIANT = None

# Dr.Jit's LLVM backend aborts the process on LLVM 15 and 16 (instruction selection of fminimum) and
# rejects 14; 19 is the version measured to work (environment notes, sec. 2).
_MIN_LLVM = (19,)


def variant():
    """Select the Mitsuba variant once per process and return its name.

    ``llvm_ad_rgb`` when Dr.Jit's LLVM backend is present with libLLVM >= 19,
    else ``scalar_rgb``. The environment variable ``DCM_BENCH_MITSUBA_VARIANT``
    forces a variant.
    """
    global _VARIANT
    if _VARIANT is not None:
        return _VARIANT
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    forced = os.environ.get("DCM_BENCH_MITSUBA_VARIANT")
    if forced:
        if forced not in mi.variants():
            raise SceneError(f"DCM_BENCH_MITSUBA_VARIANT={forced!r} is not a Mitsuba variant; "
                             f"available: {', '.join(mi.variants())}")
        chosen = forced
    else:
        chosen = "scalar_rgb"
        try:
            import drjit as dr  # deferred: drjit, only rendering needs it

            if "llvm_ad_rgb" in mi.variants() and dr.has_backend(dr.JitBackend.LLVM):
                if tuple(dr.detail.llvm_version()) >= _MIN_LLVM:
                    chosen = "llvm_ad_rgb"
        except (ImportError, AttributeError, RuntimeError):
            chosen = "scalar_rgb"
    mi.set_variant(chosen)
    _VARIANT = chosen
    return chosen


def renderer_version(name=None):
    """E.g. ``'mitsuba 3.9.1 llvm_ad_rgb'``: of the variant ``name``, by default the one :func:`variant` selects."""
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    return f"mitsuba {mi.__version__} {name or variant()}"
