"""DCM's residual tail: past a share of the pixels, point samples where DCM's own image is furthest off.

Not in the paper. DCM's schedule spends its budget on block boundaries one
pixel apart (Fig. 9) and on the quad boundaries of complex blocks. Past
about 8 % of the pixels the error sits inside blocks that get no pixel until
the next iteration (docs/results/curve-diagnosis.md). From the switch on,
the tail draws single pixels in batches, with probability proportional to::

    err[tile] ** err_pow * gap ** gap_pow

- ``err`` is the mean absolute luminance residual (evaluated minus DCM's
  image, the *base*) of the tail pixels seen in the pixel's ``tile x tile``
  block, or the base's luminance range there before any. With ``explore``,
  a tile not yet sampled counts at least ``explore`` times the mean
  residual of all tail pixels so far: a flat tile (range 0) may still hide
  a feature smaller than its corner spacing, which DCM's corner test cannot
  see (the Mitsuba test scenes at 15 %, docs/results/curve-diagnosis.md).
- ``gap`` is the pixel's distance to the nearest evaluated pixel, which
  spreads a batch like a stratified pattern. With ``spread``, that share of
  a batch goes to the pixels furthest from an evaluated one first, as the
  clairvoyant probe's coverage share does (studies.clairvoyant).

The image is the base corrected by the interpolated residuals. They are zero
at the pixels DCM evaluated, whose values the base holds. The residual is
additive or relative (``gain``), and it is interpolated by Delaunay or by
pull-push.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.ndimage import distance_transform_edt

from oracle.reconstruct import linear_fill

from .blocks import tile_index
from .contour import LUMA

# coarsest pull-push level of the residual fill (a 4x4 box)
_PULL_LEVELS = 2
# largest relative residual spread by the gain fill
_GAIN_MAX = 4.0
# weight of a tile's mean residual in its half-size tiles' means, in residuals (``fine``)
_FINE_PRIOR = 2.0
# halvings of the tile that ``fine`` follows (1: 4x4 quarters of an 8x8 tile; 2: their 2x2 quarters too)
_FINE_LEVELS = 1

__all__ = ["tile_range", "draw_batch", "farthest_points", "residual_image", "pull_push", "Tail"]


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


def farthest_points(mask, k, *, passes=4):
    """Flat indices of ``k`` unevaluated pixels, each pass taking those furthest from an evaluated one."""
    if k <= 0:
        return np.empty(0, np.int64)
    m = mask.copy()
    out = []
    for j in range(passes):
        kj = k * (j + 1) // passes - k * j // passes
        if kj == 0:
            continue
        dist = distance_transform_edt(~m).ravel()
        dist[m.ravel()] = -1.0
        pick = np.argpartition(dist, -kj)[-kj:]
        pick = pick[dist[pick] > 0]
        m.ravel()[pick] = True
        out.append(np.sort(pick))
    return np.concatenate(out)


def residual_image(base, values, mask, *, fill="linear", gain=False):
    """``base`` corrected by the interpolated residuals of ``values`` at the pixels of ``mask``.

    The residual is ``values - base``, added back, or with ``gain`` the
    relative ``values / base - 1`` (0 where the base is black, clipped to
    ``[-1, _GAIN_MAX]``), multiplied back.

    Parameters
    ----------
    base : (M, N, 3) float32 ndarray
    values : (M, N, 3) float32 ndarray
        Evaluated radiance where ``mask`` is set.
    mask : (M, N) bool ndarray
    fill : {'linear', 'pullpush'}, keyword-only
        Delaunay-linear (:func:`oracle.reconstruct.linear_fill`) or
        :func:`pull_push`, which is linear in the pixels.

    Returns
    -------
    image : (M, N, 3) float32 ndarray
        Evaluated pixels hold their values; radiance is clipped at 0 where
        the interpolated residual would make it negative.
    """
    # a relative residual, so a correction never lights a pixel the base has black
    eps = np.float32(1e-3 * max(float(base.mean()), 1e-12)) if gain else np.float32(0.0)
    if fill == "pullpush":
        # a residual reaches about 4 pixels: as good as 8 on office and Garden, and it smears less across edges.
        # pull_push's first and last levels are fused with the residual and the correction (the same bits), so
        # no full-size residual or correction array is made (the fill's time: docs/results/curve-diagnosis.md)
        s1, w1 = _pull_residual(base, values, mask, gain, eps, np.float32(_GAIN_MAX))
        coarse = _pull_push_from([(s1, w1)], _PULL_LEVELS - 1)
        return _push_compose(base, values, mask, coarse, gain)
    if gain:
        res = _gain_residual(base, values, mask, eps, np.float32(_GAIN_MAX))
    else:
        res = values - base
    rows, cols = np.nonzero(mask)
    corr = linear_fill(rows, cols, res[rows, cols], mask.shape)
    return _compose(base, corr, values, mask, gain)


@numba.njit(cache=True)
def _gain_residual(base, values, mask, eps, gmax):
    """``values / base - 1`` clipped to ``[-1, gmax]`` at the pixels of ``mask`` where ``base > eps``, else 0."""
    h, w, C = base.shape
    out = np.zeros((h, w, C), np.float32)
    one = np.float32(1.0)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                for k in range(C):
                    b = base[r, c, k]
                    if b > eps:
                        out[r, c, k] = min(max(values[r, c, k] / b - one, -one), gmax)
    return out


@numba.njit(cache=True)
def _compose(base, corr, values, mask, gain):
    """The corrected base (times ``1 + corr`` or plus ``corr``), at least 0, with the evaluated pixels' values."""
    h, w, C = base.shape
    out = np.empty((h, w, C), np.float32)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for r in range(h):
        for c in range(w):
            for k in range(C):
                if mask[r, c]:
                    out[r, c, k] = values[r, c, k]
                else:
                    v = base[r, c, k] * (one + corr[r, c, k]) if gain else base[r, c, k] + corr[r, c, k]
                    out[r, c, k] = v if v >= zero else zero
    return out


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
    explore : float
        Floor of an unsampled tile's ``err``, as a multiple of the mean
        residual of all tail pixels so far (0: the base's range alone).
    spread : float
        Share of each batch taken by farthest-point coverage before the
        weighted draw.
    fine : bool
        Residual means also on the half-size tiles, each shrunk toward its
        tile's mean as if that were ``_FINE_PRIOR`` more residuals, so the
        draw follows the residual inside a tile once it has seen some.
    tone : bool
        Residuals and ranges of ``log(1 + luminance / mean)`` (the mean of
        the base), not of luminance: relative where the image is bright,
        absolute where it is dark, as an HDR viewer's exposures (and
        HDR-FLIP's) weigh it.
    """

    def __init__(self, base, mask, *, tile, err_pow, gap_pow, batch, explore=0.0, spread=0.0, tone=False,
                 fine=False):
        self.base = base
        self.shape = mask.shape
        self.tiles = tile_index(self.shape, tile)
        self.n_tiles = int(self.tiles.max()) + 1
        self.mean = max(float((base @ LUMA).mean()), 1e-12) if tone else None
        self.prior = tile_range(self._tone(base @ LUMA), self.tiles, self.n_tiles)
        self.err_sum = np.zeros(self.n_tiles)
        self.err_n = np.zeros(self.n_tiles)
        # fine: per halving, (tile index, parent of each tile, residual sums, counts)
        self.fine = []
        up = self.tiles
        for j in range(1, _FINE_LEVELS + 1 if fine else 1):
            if tile >> j < 1:
                break
            idx = tile_index(self.shape, tile >> j)
            n_fine = int(idx.max()) + 1
            parent = np.zeros(n_fine, np.int64)
            parent[idx.ravel()] = up.ravel()
            self.fine.append((idx, parent, np.zeros(n_fine), np.zeros(n_fine)))
            up = idx
        self.err_pow = float(err_pow)
        self.gap_pow = float(gap_pow)
        self.batch = int(batch)
        self.explore = float(explore)
        self.spread = float(spread)
        # a floor so that a tile whose residuals were all 0 is still drawn, at a low rate
        self.floor = 1e-3 * max(float(self._tone(base[mask] @ LUMA).mean()) if mask.any() else 0.0, 1e-12)
        self.queue = np.empty(0, np.int64)
        self.pos = 0
        self.recorded = True
        self.last_err = None  # mean residual of the last batch (tail_share='auto')

    def _tone(self, luma):
        """Luminance as the tail weighs it: itself, or ``log(1 + luma / mean)`` with ``tone``."""
        if self.mean is None:
            return luma
        return np.log1p(np.maximum(luma, 0.0) / self.mean)

    def next_batch(self, mask, rng):
        """Draw the next batch of unevaluated pixels (flat indices) given the evaluated ``mask``."""
        prior = self.prior
        n = self.err_n.sum()
        if self.explore and n > 0:
            prior = np.maximum(prior, self.explore * self.err_sum.sum() / n)
        est = np.where(self.err_n > 0, self.err_sum / np.maximum(self.err_n, 1.0), prior)
        far = farthest_points(mask, int(round(self.spread * self.batch)))
        taken = mask
        if far.size:
            taken = mask.copy()
            taken.ravel()[far] = True
        if not self.fine:
            weight = ((est + self.floor) ** self.err_pow)[self.tiles]
        else:
            for _, parent, fsum, fn in self.fine:
                est = (fsum + _FINE_PRIOR * est[parent]) / (fn + _FINE_PRIOR)
            weight = ((est + self.floor) ** self.err_pow)[self.fine[-1][0]]
        if self.gap_pow:
            weight = weight * distance_transform_edt(~taken) ** self.gap_pow
        weight[taken] = 0.0
        self.queue = np.concatenate([far, draw_batch(weight, self.batch - far.size, rng)])
        self.pos = 0
        self.recorded = False
        return self.queue

    def record(self, flat, values, pred=None):
        """Add the residuals of the evaluated pixels ``flat`` with radiance ``values`` (n, 3).

        With ``pred`` (n, 3), the radiance the image predicted there when the
        batch was drawn, the tiles the batch reached forget their earlier
        residuals and keep this batch's prediction errors (``tail_track``).
        """
        r, c = np.divmod(flat, self.shape[1])
        d = np.abs((values - self.base[r, c]) @ LUMA).astype(np.float64)
        t = self.tiles[r, c]
        if self.mean is not None:
            ref = self.base[r, c] if pred is None else pred
            e = np.abs(self._tone(values @ LUMA) - self._tone(ref @ LUMA)).astype(np.float64)
        else:
            e = d if pred is None else np.abs((values - pred) @ LUMA).astype(np.float64)
        if pred is None:
            np.add.at(self.err_sum, t, e)
            np.add.at(self.err_n, t, 1.0)
            for idx, _, fsum, fn in self.fine:
                f = idx[r, c]
                np.add.at(fsum, f, e)
                np.add.at(fn, f, 1.0)
        else:
            self.err_sum[t] = 0.0
            self.err_n[t] = 0.0
            np.add.at(self.err_sum, t, e)
            np.add.at(self.err_n, t, 1.0)
        self.recorded = True
        self.last_err = float(d.mean()) if d.size else None  # in luminance, as the share rule compares it


@numba.njit(cache=True)
def _clamp_row(s2, w2a, rr):
    """Row ``rr`` of a pulled level: a sum whose weight is over 1 becomes a mean of weight 1 (Gortler et al.)."""
    for c in range(s2.shape[1]):
        wt = w2a[rr, c]
        if wt > 1:
            for k in range(s2.shape[2]):
                s2[rr, c, k] /= wt
            w2a[rr, c] = 1.0


@numba.njit(cache=True)
def _pull(s, w):
    """One pull level: 2x2 sums of ``s`` (h, w, C) and of ``w`` (h, w); weights clamped at 1 (Gortler et al.).

    ``s`` is read only where ``w > 0``.
    """
    h, wd, C = s.shape
    h2, w2 = (h + 1) // 2, (wd + 1) // 2
    s2 = np.zeros((h2, w2, C), np.float32)
    w2a = np.zeros((h2, w2), np.float32)
    for rr in range(h2):
        for r in range(2 * rr, min(2 * rr + 2, h)):
            for c in range(wd):
                wt = w[r, c]
                if wt > 0:
                    w2a[rr, c // 2] += wt
                    for k in range(C):
                        s2[rr, c // 2, k] += s[r, c, k]
        _clamp_row(s2, w2a, rr)
    return s2, w2a


@numba.njit(cache=True)
def _tap(i, n_coarse):
    """The two coarse pixels under fine pixel ``i`` and the second one's weight.

    Fine pixel ``i`` sits at coarse coordinate ``(i - 0.5) / 2`` (coarse pixel ``j`` covers fine ``2j`` and
    ``2j + 1``).
    """
    x = min(max((i - 0.5) / 2.0, 0.0), n_coarse - 1.0)
    i0 = int(x)
    return i0, min(i0 + 1, n_coarse - 1), x - i0


@numba.njit(cache=True)
def _col_taps(width, n_coarse):
    """:func:`_tap` of every column, found once since every row has the same."""
    c0s = np.empty(width, np.int64)
    c1s = np.empty(width, np.int64)
    fxs = np.empty(width, np.float64)
    for c in range(width):
        c0s[c], c1s[c], fxs[c] = _tap(c, n_coarse)
    return c0s, c1s, fxs


@numba.njit(cache=True)
def _bilinear(coarse, r0, r1, fy, c0, c1, fx, k):
    """Channel ``k`` of ``coarse`` between its pixels (r0 or r1, c0 or c1), in float64."""
    return ((1 - fy) * ((1 - fx) * coarse[r0, c0, k] + fx * coarse[r0, c1, k])
            + fy * ((1 - fx) * coarse[r1, c0, k] + fx * coarse[r1, c1, k]))


@numba.njit(cache=True)
def _push(s, w, coarse):
    """One push level: ``s / w`` where the weight is full, blended with the bilinear coarse value elsewhere.

    ``s`` is read only where ``w > 0``.
    """
    h, wd, C = s.shape
    hc, wc = coarse.shape[0], coarse.shape[1]
    out = np.empty((h, wd, C), np.float32)
    c0s, c1s, fxs = _col_taps(wd, wc)
    for r in range(h):
        r0, r1, fy = _tap(r, hc)
        for c in range(wd):
            wt = w[r, c]
            if wt >= 1:
                for k in range(C):
                    out[r, c, k] = s[r, c, k] / wt
                continue
            c0, c1, fx = c0s[c], c1s[c], fxs[c]
            for k in range(C):
                up = _bilinear(coarse, r0, r1, fy, c0, c1, fx, k)
                own = s[r, c, k] / wt if wt > 0 else 0.0
                out[r, c, k] = wt * own + (1 - wt) * up
    return out


@numba.njit(cache=True)
def _pull_residual(base, values, mask, gain, eps, gmax):
    """:func:`_pull` of the residual of ``values`` against ``base`` at ``mask``, the residual made on the fly.

    The residual is that of :func:`_gain_residual` with ``gain``, else ``values - base``; the sums are
    added in :func:`_pull`'s order, so the level is the same to the bit.
    """
    h, wd, C = base.shape
    h2, w2 = (h + 1) // 2, (wd + 1) // 2
    s2 = np.zeros((h2, w2, C), np.float32)
    w2a = np.zeros((h2, w2), np.float32)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for rr in range(h2):
        for r in range(2 * rr, min(2 * rr + 2, h)):
            for c in range(wd):
                if mask[r, c]:
                    w2a[rr, c // 2] += one
                    for k in range(C):
                        b = base[r, c, k]
                        if gain:
                            v = min(max(values[r, c, k] / b - one, -one), gmax) if b > eps else zero
                        else:
                            v = values[r, c, k] - b
                        s2[rr, c // 2, k] += v
        _clamp_row(s2, w2a, rr)
    return s2, w2a


@numba.njit(cache=True)
def _push_compose(base, values, mask, coarse, gain):
    """:func:`_push` to the full size fused with :func:`_compose`: the evaluated pixels' values, elsewhere the
    base corrected by the bilinear ``coarse`` residual, the same to the bit."""
    h, wd, C = base.shape
    hc, wc = coarse.shape[0], coarse.shape[1]
    out = np.empty((h, wd, C), np.float32)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    c0s, c1s, fxs = _col_taps(wd, wc)
    for r in range(h):
        r0, r1, fy = _tap(r, hc)
        for c in range(wd):
            if mask[r, c]:
                for k in range(C):
                    out[r, c, k] = values[r, c, k]
                continue
            c0, c1, fx = c0s[c], c1s[c], fxs[c]
            for k in range(C):
                up = _bilinear(coarse, r0, r1, fy, c0, c1, fx, k)
                corr = np.float32(0.0 + up)  # _push's blend at weight 0
                v = base[r, c, k] * (one + corr) if gain else base[r, c, k] + corr
                out[r, c, k] = v if v >= zero else zero
    return out


def pull_push(values, mask, *, levels=None):
    """Scattered-data interpolation of ``values`` known at ``mask`` by pull-push (Gortler et al. 1996).

    Parameters
    ----------
    values : (M, N, C) float32 ndarray
        Known where ``mask`` is set (other entries are ignored).
    mask : (M, N) bool ndarray
    levels : int, optional, keyword-only
        Coarsest level (a ``2**levels`` box); None goes to one pixel. A pixel
        with no known pixel within that box gets 0, so a value reaches no
        further than about ``2**levels`` pixels.

    Returns
    -------
    image : (M, N, C) float32 ndarray
        Exact at the known pixels; elsewhere a blend of 2x2-box averages over
        ever coarser levels, upsampled bilinearly. Linear time, unlike a
        triangulation: a few tens of milliseconds for 1.5 megapixels.
    """
    w = mask.astype(np.float32)
    s = np.ascontiguousarray(values, np.float32)  # the kernels read it only where w > 0
    return _pull_push_from([(s, w)], levels)


def _pull_push_from(pyr, levels):
    """Pull from the last level of ``pyr`` (a list of (sums, weights), finest first) and push back to the first.

    ``levels`` counts the pulls after the first level of ``pyr``; None goes to one pixel.
    """
    s, w = pyr[-1]
    while (s.shape[0] > 1 or s.shape[1] > 1) and (levels is None or len(pyr) <= levels):
        s, w = _pull(s, w)
        pyr.append((s, w))
    top_s, top_w = pyr[-1]
    img = np.where(top_w[..., None] > 0, top_s / np.maximum(top_w[..., None], 1e-30), 0).astype(np.float32)
    for s, w in reversed(pyr[:-1]):
        img = _push(s, w, img)
    return img
