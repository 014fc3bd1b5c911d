"""``dcm-spp``: samples per pixel placed by DCM's first-stage block classification (issue 23, item 5).

A spp sampler (``needs_renderer``): it spends passes of a renderer's
independent renders (a :class:`~oracle.noisy.NoisyStackOracle` or the live
oracle), never pixels of a converged image. Its image is every pixel's own
mean of its passes; a denoiser after ``+`` (``dcm-spp+oidn``) does the rest.

The rule:

1. every pixel gets ``base`` passes (default 2, so a half-buffer error
   estimate exists), in a seeded random order; until every pixel has them
   the image is the Delaunay-linear fill of those that have;
2. the image is then cut into DCM's elementary ``block x block`` blocks
   (closed rectangles whose corners are pixel centres, :mod:`dcm.blocks`)
   and a block is an *edge* block when DCM's first stage would call it so
   from what a renderer has at that point: the corner contrast of the base
   image (Mitchell's ``(max - min) / (max + min) > tc``, with DCM's
   ``abs_tc`` floor on the luminance range), a visible line inside the
   block (``oracle.lines``) or two object ids inside it (the ids the oracle
   returns with the base passes). The classification is made once;
3. every later step's allowance of pixel-passes is split: a share
   ``edge_share`` goes to the pixels of edge blocks, evenly (the ones with
   fewest passes first), the rest to every pixel in proportion to its
   half-buffer error estimate (Cycles' formula, as ``adaptive-spp``) to
   the power ``error_power``; with ``pool=True`` (default) a pixel's estimate is the
   mean estimate of its ``block x block`` tile (DCM's elementary grid), so
   the passes are even inside a tile and adaptive across tiles: a 2-pass
   estimate of one pixel is mostly noise, a tile's mean of 64 is not, and
   an even noise level is what a denoiser expects of a neighbourhood;
   what one part cannot place (its pixels are at K passes) goes to the
   other, then evenly to every pixel, so the budget is spent to the pass.

A pixel never has more than K passes (the oracle's ``n_passes``), so at
100 % every pixel is the mean of every pass.
"""

from __future__ import annotations

import numpy as np

from oracle.params import Param, flag, integer, number
from oracle.passes import PassLedger, half_buffer_error, pass_image, samples_per_pass
from oracle.protocol import Sampler, SamplerError
from oracle.stats import LUMA_709_F64

from .blocks import elementary_level, tile_index

__all__ = ["DCMSppSampler", "edge_pixels", "tile_mean"]


def edge_pixels(luma, shape, *, block=8, tc=0.05, abs_tc=0.03, lines=None, ids=None, contrast=True):
    """Pixels of the elementary blocks that DCM's first-stage tests call edges.

    Parameters
    ----------
    luma : (H, W) ndarray
        Luminance of the image the corner test reads.
    shape : tuple of int
        ``(H, W)``.
    block : int
        Side of the elementary blocks.
    tc, abs_tc : float
        Relative corner contrast and the floor on the corner range, as a
        fraction of the mean luminance (DCM's ``tc`` and ``abs_tc``).
    lines : (H, W) bool ndarray, optional
        Visible-line buffer: a block with a line pixel is an edge.
    ids : (H, W) ndarray, optional
        Object ids: a block with two ids is an edge.
    contrast : bool
        Whether the corner-contrast test is used.

    Returns
    -------
    edge : (H, W) bool ndarray
        True on every pixel of an edge block (block boundaries included).
    """
    H, W = shape
    out = np.zeros((H, W), bool)
    if H < 2 or W < 2:
        return out
    lv = elementary_level((H, W), int(block))
    r0, r1, c0, c1 = (a.astype(np.int64) for a in (lv.r0, lv.r1, lv.c0, lv.c1))
    is_edge = np.zeros(lv.n, bool)
    if contrast:
        y = np.asarray(luma, np.float64)
        g = np.stack([y[r0, c0], y[r0, c1], y[r1, c0], y[r1, c1]])
        mx, mn = g.max(axis=0), g.min(axis=0)
        floor = float(abs_tc) * float(np.mean(y))
        den = mx + mn
        is_edge |= (den > 0) & ((mx - mn) > tc * den) & ((mx - mn) > floor)

    def any_in_blocks(mask):
        # Summed-area table: count of mask pixels in each closed block.
        s = np.zeros((H + 1, W + 1), np.int64)
        s[1:, 1:] = np.cumsum(np.cumsum(mask.astype(np.int64), axis=0), axis=1)
        return (s[r1 + 1, c1 + 1] - s[r0, c1 + 1] - s[r1 + 1, c0] + s[r0, c0]) > 0

    if lines is not None:
        is_edge |= any_in_blocks(np.asarray(lines, bool))
    if ids is not None:
        ids = np.asarray(ids)
        # Both pixels of a pair with different ids, so any block holding either sees the change.
        change = np.zeros((H, W), bool)
        dh = ids[:, 1:] != ids[:, :-1]
        dv = ids[1:, :] != ids[:-1, :]
        change[:, 1:] |= dh
        change[:, :-1] |= dh
        change[1:, :] |= dv
        change[:-1, :] |= dv
        is_edge |= any_in_blocks(change)
    # Paint the closed rectangles of the edge blocks with a 2-D difference array.
    d = np.zeros((H + 1, W + 1), np.int64)
    e = np.flatnonzero(is_edge)
    np.add.at(d, (r0[e], c0[e]), 1)
    np.add.at(d, (r0[e], c1[e] + 1), -1)
    np.add.at(d, (r1[e] + 1, c0[e]), -1)
    np.add.at(d, (r1[e] + 1, c1[e] + 1), 1)
    out = np.cumsum(np.cumsum(d, axis=0), axis=1)[:H, :W] > 0
    return out


def tile_mean(values, tile):
    """Each pixel's value replaced by the mean over its ``tile x tile`` tile (tiles from the top left corner).

    Parameters
    ----------
    values : (H, W) ndarray
    tile : int

    Returns
    -------
    (H, W) float64 ndarray
        Constant on every tile; the tiles of the last rows and columns may be smaller.
    """
    v = np.asarray(values, np.float64)
    H, W = v.shape
    key = tile_index((H, W), tile).ravel()
    sums = np.bincount(key, weights=v.ravel())
    counts = np.bincount(key)
    return (sums / counts)[key].reshape(H, W)


def _water_fill(count, weight, budget, cap):
    """Passes to add to pixels so that ``count + add`` is near ``t * weight``, at most ``cap``, ``budget`` in all.

    Parameters
    ----------
    count : (n,) int64 ndarray
        Passes each pixel has.
    weight : (n,) float64 ndarray
        Positive weights; passes end up in proportion to them where the cap allows.
    budget : int
        Pixel-passes to place.
    cap : int
        Most passes of one pixel.

    Returns
    -------
    add : (n,) int64 ndarray
        Sums to ``min(budget, sum(cap - count))``.
    """
    room = np.maximum(cap - count, 0)
    budget = int(min(budget, int(room.sum())))
    add = np.zeros(count.size, np.int64)
    if budget <= 0:
        return add
    w = np.maximum(np.asarray(weight, np.float64), 1e-12)

    def placed(t):
        return np.clip(np.floor(t * w).astype(np.int64), count, cap) - count

    lo, hi = 0.0, float(cap) / float(w.min()) + 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if int(placed(mid).sum()) <= budget:
            lo = mid
        else:
            hi = mid
    add = placed(lo)
    rest = budget - int(add.sum())
    if rest > 0:
        # One more pass each to the pixels whose next pass has the lowest key (next count / weight).
        cand = np.flatnonzero(count + add < cap)
        key = (count[cand] + add[cand] + 1) / w[cand]
        pick = cand[np.argsort(key, kind="stable")[:rest]]
        add[pick] += 1
    return add


class DCMSppSampler(Sampler):
    """Extra passes where DCM's block classification finds discontinuities, the rest by half-buffer error.

    Parameters
    ----------
    base : int
        Passes every pixel gets first (default 2; at most K).
    edge_share : float
        Share of each later step's passes given to the pixels of edge
        blocks, evenly (default 0.5); the rest by error.
    block : int
        Side of DCM's elementary blocks (default 8).
    tc : float
        Relative corner contrast of an edge block (DCM's ``tc``, default 0.05).
    abs_tc : float
        Floor on an edge block's corner range, as a fraction of the mean
        luminance (DCM's ``abs_tc``, default 0.03).
    contrast : bool
        Use the corner-contrast test (default True); lines and ids are used
        whenever the oracle has them.
    error_power : float
        The passes not given to edges go in proportion to the error
        estimate to this power (default 1; 0: evenly).
    pool : bool
        Pool the error estimate over ``block x block`` tiles (default True,
        chosen on office and cornell at 2, 6 and 20 % of the samples:
        ``docs/results/equal-samples.md``).
    max_passes : int, optional
        Most passes of one pixel; default the oracle's ``n_passes``.

    Notes
    -----
    See the module docstring. ``step(max_evals)`` spends at most
    ``max_evals`` new pixels while the base passes are given (each at
    ``base`` passes, within the oracle's ``samples_remaining``); afterwards
    it evaluates no new pixel and spends at most ``max_evals`` pixel-passes.
    """

    name = "dcm-spp"
    needs_renderer = True
    params = {
        "base": Param(2, integer(min=1)),
        "edge_share": Param(0.5, number(min=0, max=1)),
        "block": Param(8, integer(min=2)),
        "tc": Param(0.05, number(min=0)),
        "abs_tc": Param(0.03, number(min=0)),
        "contrast": Param(True, flag()),
        "error_power": Param(1.0, number(min=0)),
        "pool": Param(True, flag()),
        "max_passes": Param(None, integer(min=1, optional=True)),
    }

    def _setup(self):
        cfg = self.config
        limit = getattr(self.oracle, "n_passes", None)
        K = cfg["max_passes"]
        if K is None:
            K = int(limit) if limit is not None else 16
        K = int(K)
        if limit is not None and K > int(limit):
            raise SamplerError(f"dcm-spp: max_passes={K} is beyond the oracle's {int(limit)} passes")
        self.K = K
        self.base = min(int(cfg["base"]), K)
        self.edge_share = float(cfg["edge_share"])
        H, W = self.shape
        n = H * W
        self._order = self.rng.permutation(n)
        self._pos = 0
        self._ledger = PassLedger(n, W)
        # The ledger's arrays under the names the rest of the sampler reads (the same arrays, updated in place).
        self._count, self._n_half = self._ledger.count, self._ledger.n_half
        self._sum, self._sum_half = self._ledger.sum, self._ledger.sum_half
        self._ids = np.zeros(n, np.int64)
        self._got_ids = False
        self.edge = None  # (H, W) bool, set once the base passes are everywhere

    # -- evaluation (as adaptive-spp: even-indexed passes make the half estimate) ----------------
    def _bring_to(self, flat, target):
        if self._ledger.bring_to(self.oracle, flat, target, ids_out=self._ids):
            self._got_ids = True

    def _per_pass(self):
        return samples_per_pass(self.oracle)

    def _error(self):
        ok = self._n_half > 0
        full = self._sum / np.maximum(self._count, 1)[:, None]
        half = self._sum_half / np.maximum(self._n_half, 1)[:, None]
        return np.where(ok, half_buffer_error(full, half), np.inf)

    # -- the plugin's part --------------------------------------------------------------------
    def step(self, max_evals):
        spent = super().step(max_evals)
        self.finished = self._pos >= self._order.size and bool((self._count >= self.K).all())
        return spent

    def _step(self, max_evals):
        if self._pos < self._order.size:
            self._base_passes(int(max_evals))
        else:
            self._extra_passes(int(max_evals))

    def _base_passes(self, max_evals):
        left = self.oracle.samples_remaining
        if left is not None:
            max_evals = min(max_evals, left // (self._per_pass() * self.base))
        take = max(0, min(max_evals, self.oracle.remaining, self._order.size - self._pos))
        if take == 0:
            return
        flat = self._order[self._pos:self._pos + take]
        self._bring_to(flat, np.full(flat.size, self.base, np.int64))
        self._pos += take
        if self._pos >= self._order.size:
            self.stage_marks["end_base_passes"] = int(self.oracle.n_evaluated)
            self._classify()

    def _classify(self):
        H, W = self.shape
        mean = (self._sum / np.maximum(self._count, 1)[:, None]).reshape(H, W, 3)
        cfg = self.config
        self.edge = edge_pixels(mean @ LUMA_709_F64, (H, W), block=int(cfg["block"]), tc=float(cfg["tc"]),
                                abs_tc=float(cfg["abs_tc"]), lines=self.lines,
                                ids=self._ids.reshape(H, W) if self._got_ids else None,
                                contrast=bool(cfg["contrast"]))
        self.notes.append(f"{100.0 * self.edge.mean():.1f}% of the pixels are in edge blocks "
                          f"(contrast {'on' if cfg['contrast'] else 'off'}, lines "
                          f"{'yes' if self.lines is not None else 'no'}, ids {'yes' if self._got_ids else 'no'})")

    def _extra_passes(self, allowance):
        left = self.oracle.samples_remaining
        if left is not None:
            allowance = min(allowance, left // self._per_pass())
        if allowance <= 0:
            return
        K = self.K
        count = self._count
        add = np.zeros(count.size, np.int64)
        edge = np.flatnonzero(self.edge.ravel())
        b_edge = int(round(self.edge_share * allowance))
        if edge.size and b_edge > 0:
            add[edge] = _water_fill(count[edge], np.ones(edge.size), b_edge, K)
        err = self._error()
        finite = np.isfinite(err)
        w = np.where(finite, err, err[finite].max() if finite.any() else 1.0)
        if self.config["pool"]:
            w = tile_mean(w.reshape(self.shape), int(self.config["block"])).ravel()
        w = np.maximum(w, 1e-3 * max(float(np.median(w)), 1e-12)) ** float(self.config["error_power"])
        rest = allowance - int(add.sum())
        add += _water_fill(count + add, w, rest, K)
        rest = allowance - int(add.sum())
        if rest > 0:
            add += _water_fill(count + add, np.ones(count.size), rest, K)
        flat = np.flatnonzero(add)
        if flat.size:
            self._bring_to(flat, count[flat] + add[flat])

    def _reconstruct(self):
        return pass_image(self.oracle, self._order, self._pos, self.shape)

    # -- free read-outs -----------------------------------------------------------------------
    @property
    def passes(self):
        """(H, W) int64 passes given to each pixel so far."""
        return self._count.reshape(self.shape).copy()
