"""What every spp sampler keeps per pixel: its passes, their even-indexed half, the half-buffer error, its image.

A spp sampler (``uniform-spp``, ``adaptive-spp``, ``dcm-spp``) spends passes
of a renderer's independent renders and shows each pixel's own mean. The
half estimate is the mean of the passes with even index (0, 2, 4, ...), as
the Mitsuba PR keeps every other sample; the error is the one Cycles' kernel
computes from the full and the half mean (``film_adaptive_sampling_convergence_check``).
"""

from __future__ import annotations

import numpy as np

from .protocol import SamplerError
from .reconstruct import linear_fill

__all__ = ["ERRORS", "half_buffer_error", "pixel_error", "samples_per_pass", "PassLedger", "pass_image"]

ERRORS = ("cycles", "relative")


def half_buffer_error(full, half, *, kind="cycles"):
    """Per-pixel error estimate from the full and the half-sample mean radiance, in float64.

    Parameters
    ----------
    full, half : (..., 3) ndarray
        Mean radiance of all of a pixel's passes, and of its even-indexed half.
    kind : {'cycles', 'relative'}
        ``'cycles'``: ``|I - A|_1 / (1e-4 + s)``, ``s = sqrt(I_r + I_g + I_b)``
        below 1, the sum itself above (a highly exposed pixel needs fewer
        samples); ``'relative'``: ``s`` is the sum.

    Returns
    -------
    error : (...) float64 ndarray
    """
    if kind not in ERRORS:
        raise SamplerError(f"error must be one of {', '.join(ERRORS)}, got {kind!r}")
    full = np.asarray(full, np.float64)
    diff = np.abs(full - np.asarray(half, np.float64)).sum(axis=-1)
    s = full.sum(axis=-1)
    if kind == "cycles":
        s = np.where(s < 1.0, np.sqrt(np.maximum(s, 0.0)), s)
    else:
        s = np.abs(s)
    return diff / (1e-4 + s)


def pixel_error(full, half, *, kind="cycles"):
    """:func:`half_buffer_error` as float32, the precision ``adaptive-spp`` keeps it in.

    Returns
    -------
    error : (...) float32 ndarray
    """
    return half_buffer_error(full, half, kind=kind).astype(np.float32)


def samples_per_pass(oracle):
    """Samples one pass of ``oracle`` costs a pixel (its ``spp_per_pass``, else ``spp``, else 1)."""
    n = getattr(oracle, "spp_per_pass", None)
    if n is None:
        n = getattr(oracle, "spp", 1)
    return max(1, int(n))


class PassLedger:
    """Running sums of each pixel's passes and of their even-indexed half (flat pixel indices).

    Parameters
    ----------
    n_pixels : int
    width : int
        Columns of the image, to turn flat indices into rows and columns.

    Attributes
    ----------
    count, n_half : (n_pixels,) int64 ndarray
        Passes of each pixel, and how many of them are even-indexed.
    sum, sum_half : (n_pixels, 3) float64 ndarray
        Their radiance sums.
    """

    def __init__(self, n_pixels, width):
        self.width = int(width)
        self.count = np.zeros(n_pixels, np.int64)
        self.n_half = np.zeros(n_pixels, np.int64)
        self.sum = np.zeros((n_pixels, 3), np.float64)
        self.sum_half = np.zeros((n_pixels, 3), np.float64)

    def bring_to(self, oracle, flat, target, *, ids_out=None):
        """Raise pixels ``flat`` to ``target`` passes each, their even-indexed share first.

        The oracle returns running means, so a pass's value is recovered as
        ``c_new * mean_new - c_old * mean_old`` (in float64); asking for the
        half estimate's passes first is what tells them apart.

        Parameters
        ----------
        oracle : NoisyStackOracle or LiveMitsubaOracle
        flat, target : (n,) int ndarray
            Flat pixel indices and the passes each must reach.
        ids_out : (n_pixels,) int ndarray, optional
            Filled with the ids the oracle returns, where it returns any.

        Returns
        -------
        got_ids : bool
            Whether the oracle returned ids.
        """
        rows, cols = np.divmod(flat, self.width)
        half_target = (target + 1) // 2  # passes 0, 2, 4, ... below target
        mid = np.maximum(self.count[flat] + np.maximum(0, half_target - self.n_half[flat]), 1)
        got_ids = False
        for goal, to_half in ((mid, True), (target, False)):
            step = goal > self.count[flat]
            if not step.any():
                continue
            f, g = flat[step], goal[step]
            rgb, ids = oracle.evaluate(rows[step], cols[step], confidence=g)
            if ids is not None and ids_out is not None:
                ids_out[f] = ids
                got_ids = True
            new_sum = rgb.astype(np.float64) * g[:, None]
            if to_half:
                self.sum_half[f] += new_sum - self.sum[f]
                self.n_half[f] += g - self.count[f]
            self.sum[f] = new_sum
            self.count[f] = g
        return got_ids


def pass_image(oracle, order, pos, shape):
    """A spp sampler's image: every pixel's own mean once all have passes, before that a linear fill.

    Parameters
    ----------
    oracle : PixelOracle
    order : (H * W,) int ndarray
        Flat pixel indices in the order they got their first passes.
    pos : int
        How many of them have.
    shape : (2,) tuple of int

    Returns
    -------
    image : (H, W, 3) float32 ndarray
        Black before any pass.
    """
    H, W = shape
    if pos == 0:
        return np.zeros((H, W, 3), np.float32)
    if pos < order.size:
        rows, cols = np.divmod(order[:pos], W)
        return linear_fill(rows, cols, oracle.recall(rows, cols), shape)
    rows, cols = np.divmod(np.arange(H * W), W)
    return oracle.recall(rows, cols).reshape(H, W, 3)
