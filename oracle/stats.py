"""Colour and statistics constants and helpers shared by the oracles, samplers and metrics."""

from __future__ import annotations

import numpy as np

from .errors import OracleError

__all__ = ["REC709_WEIGHTS", "LUMA_709", "LUMA_709_F64", "derive_seed", "ci_half_width", "doubling_levels"]

#: Rec. 709 luminance weights of linear RGB, ``Y = 0.2126 R + 0.7152 G + 0.0722 B``.
REC709_WEIGHTS = (0.2126, 0.7152, 0.0722)
LUMA_709 = np.array(REC709_WEIGHTS, dtype=np.float32)
#: The same weights in float64, for statistics accumulated in float64.
LUMA_709_F64 = np.array(REC709_WEIGHTS, dtype=np.float64)


def derive_seed(seed, *tags):
    """A 32-bit seed derived from ``seed`` and integer tags (half, pass or batch index)."""
    return int(np.random.SeedSequence([int(seed), *(int(t) for t in tags)]).generate_state(1, np.uint32)[0])


def ci_half_width(std, n, *, level=0.95):
    """Student-t half-width ``t_{(1+level)/2, n-1} * std / sqrt(n)`` of a mean of ``n`` values (n >= 2)."""
    from scipy import stats  # deferred: scipy.stats (0.8 s), only intervals need it

    n = np.asarray(n, np.float64)
    return stats.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1)) * np.asarray(std) / np.sqrt(n)


def doubling_levels(n, c_min, c_max, mean_and_half, *, rel_ci, eps, level):
    """Hierarchical sampling levels: ``c_min, 2 c_min, ...`` up to ``c_max`` until a CI test passes.

    Painter and Sloan's stopping rule shared by the noisy stack and the live
    oracle: a pixel stops at the first level whose Student-t half-width is at
    most ``rel_ci * |mean| + eps``.

    Parameters
    ----------
    n : int
        Number of pixels.
    c_min, c_max : int
    mean_and_half : callable
        ``mean_and_half(c, open_idx) -> (mean, half)`` for the pixels still
        open, at level ``c`` (it may spend samples to get there).
    rel_ci, eps : float
        Relative and absolute half-width allowed, >= 0.
    level : float
        Two-sided confidence level in (0, 1).

    Returns
    -------
    c : (n,) int64 ndarray
        The level each pixel stopped at (``c_max`` when it never passed).
    """
    if not rel_ci >= 0 or not eps >= 0:
        raise OracleError(f"rel_ci and eps must be >= 0, got rel_ci={rel_ci}, eps={eps}")
    if not 0 < level < 1:
        raise OracleError(f"level must be in (0, 1), got {level}")
    out = np.full(n, c_max, dtype=np.int64)
    open_ = np.ones(n, dtype=bool)
    c = c_min
    while True:
        c = min(c, c_max)
        idx = np.flatnonzero(open_)
        m, half = mean_and_half(c, idx)
        done = idx[half <= rel_ci * np.abs(m) + eps]
        out[done] = c
        open_[done] = False
        if c == c_max or not open_.any():
            return out
        c *= 2
