"""DCM's residual tail: past a share of the pixels, point samples where DCM's own image is furthest off.

Not in the paper. DCM's schedule spends its budget on block boundaries, one
pixel apart (Fig. 9), and on complex blocks' quad boundaries; past about 8 %
of the pixels the error sits inside blocks that get no pixel until the next
iteration (docs/results/curve-diagnosis.md). The tail freezes DCM's image
at the switch, the *base*, and from then on evaluates single pixels drawn
in batches, with probability proportional to::

    err[tile] ** err_pow * gap ** gap_pow

``err`` is the mean absolute luminance residual (evaluated minus base) of
the tail pixels seen in the pixel's ``tile x tile`` block, or the base's
luminance range there before any; ``gap`` is the pixel's distance to the
nearest evaluated pixel, which spreads a batch like a stratified pattern.
The image is the base plus the Delaunay-linear interpolation of the
residuals (zero at the pixels DCM evaluated, whose values the base holds).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from oracle.reconstruct import linear_fill

from .contour import LUMA

__all__ = ["tile_index", "tile_range", "draw_batch", "residual_image", "Tail"]


def tile_index(shape, tile):
    """(M, N) int64 ndarray: the raster index of each pixel's ``tile x tile`` block."""
    H, W = shape
    tw = -(-W // tile)
    return (np.arange(H)[:, None] // tile) * tw + (np.arange(W)[None, :] // tile)


def tile_range(luma, tiles, n_tiles):
    """(n_tiles,) float64 ndarray: the luminance range of ``luma`` (M, N) over each tile."""
    mx = np.full(n_tiles, -np.inf)
    mn = np.full(n_tiles, np.inf)
    np.maximum.at(mx, tiles.ravel(), luma.ravel())
    np.minimum.at(mn, tiles.ravel(), luma.ravel())
    return np.where(np.isfinite(mx), mx - mn, 0.0)


def draw_batch(weight, k, rng):
    """Flat indices of ``k`` pixels drawn without replacement with probability proportional to ``weight``.

    Efraimidis and Spirakis' keys (``-log(u) / w``, the ``k`` smallest), so a
    batch is one pass over the image; pixels of weight 0 are never drawn.
    """
    w = np.asarray(weight, np.float64).ravel()
    live = np.flatnonzero(w > 0)
    if live.size <= k:
        return live
    keys = -np.log(rng.random(live.size)) / w[live]
    pick = np.argpartition(keys, k - 1)[:k]
    return live[pick[np.argsort(keys[pick], kind="stable")]]


def residual_image(base, values, mask):
    """``base`` plus the Delaunay-linear interpolation of ``values - base`` at the pixels of ``mask``.

    Parameters
    ----------
    base : (M, N, 3) float32 ndarray
    values : (M, N, 3) float32 ndarray
        Evaluated radiance where ``mask`` is set.
    mask : (M, N) bool ndarray

    Returns
    -------
    image : (M, N, 3) float32 ndarray
        Evaluated pixels hold their values; radiance is clipped at 0 where
        the interpolated residual would make it negative.
    """
    rows, cols = np.nonzero(mask)
    res = values[rows, cols] - base[rows, cols]
    img = base + linear_fill(rows, cols, res, mask.shape)
    np.maximum(img, 0.0, out=img, where=img < 0)
    img[rows, cols] = values[rows, cols]
    return img


class Tail:
    """The tail's state: the frozen base, the per-tile residual statistics and the batch in progress.

    Parameters
    ----------
    base : (M, N, 3) float32 ndarray
        DCM's image at the switch.
    mask : (M, N) bool ndarray
        Pixels evaluated at the switch (their residual is 0).
    tile : int
    err_pow, gap_pow : float
    batch : int
        Pixels per batch; the order does not depend on how the budget is stepped.
    """

    def __init__(self, base, mask, *, tile, err_pow, gap_pow, batch):
        self.base = base
        self.shape = mask.shape
        self.tiles = tile_index(self.shape, tile)
        self.n_tiles = int(self.tiles.max()) + 1
        self.prior = tile_range(base @ LUMA, self.tiles, self.n_tiles)
        self.err_sum = np.zeros(self.n_tiles)
        self.err_n = np.zeros(self.n_tiles)
        self.err_pow = float(err_pow)
        self.gap_pow = float(gap_pow)
        self.batch = int(batch)
        # a floor so that a tile whose residuals were all 0 is still drawn, at a low rate
        self.floor = 1e-3 * max(float((base[mask] @ LUMA).mean()) if mask.any() else 0.0, 1e-12)
        self.queue = np.empty(0, np.int64)
        self.pos = 0
        self.recorded = True

    def next_batch(self, mask, rng):
        """Draw the next batch of unevaluated pixels (flat indices) given the evaluated ``mask``."""
        est = np.where(self.err_n > 0, self.err_sum / np.maximum(self.err_n, 1.0), self.prior)
        w = (est + self.floor) ** self.err_pow
        weight = w[self.tiles]
        if self.gap_pow:
            weight = weight * distance_transform_edt(~mask) ** self.gap_pow
        weight[mask] = 0.0
        self.queue = draw_batch(weight, self.batch, rng)
        self.pos = 0
        self.recorded = False
        return self.queue

    def record(self, flat, values):
        """Add the residuals of the evaluated pixels ``flat`` with radiance ``values`` (n, 3)."""
        r, c = np.divmod(flat, self.shape[1])
        d = np.abs((values - self.base[r, c]) @ LUMA).astype(np.float64)
        t = self.tiles[r, c]
        np.add.at(self.err_sum, t, d)
        np.add.at(self.err_n, t, 1.0)
        self.recorded = True
