"""``adaptive-spp``: adaptive samples per pixel as production renderers do it (Cycles, Mitsuba 3 PR #1731).

This is the peer a renderer's user picks instead of confidence relocation
(Guo 1998, Section 5): every pixel is rendered, and passes go to the pixels
whose own error estimate is still high. Following "Global adaptive sampling
hierarchies in production ray tracing" (SIGGRAPH 2019 talk) as Cycles and
the Mitsuba pull request implement it:

1. every pixel gets ``min_passes`` passes (in stratified order, see below);
2. each pixel's error comes from the difference between its full estimate
   ``I`` (all its passes) and the estimate ``A`` from half of them;
3. a pixel stops when its error is below ``threshold``; the mask of
   pixels still running is dilated (``dilation``) and/or grouped in square
   tiles (``tile``) so that no isolated pixel is left behind;
4. passes of ``pass_size`` go to the running pixels until none is left, a
   pixel reaches ``max_passes``, or the budget is spent.

A *pass* is the oracle's unit of confidence: one pass of a
:class:`~oracle.noisy.NoisyStackOracle` (n spp; cost counted in samples) or
``spp`` samples of a :class:`~oracle.rendering.live.LiveMitsubaOracle` (cost is
wall time). On a converged :class:`~oracle.core.PixelOracle` there is nothing
to adapt: the sampler evaluates every pixel once.

Error estimate (``error``)
--------------------------
``'cycles'`` is the formula Cycles' kernel uses
(``film_adaptive_sampling_convergence_check``) and the Mitsuba PR copies
(``compute_error_metric``), on the mean radiance of a pixel::

    e = (|I_r - A_r| + |I_g - A_g| + |I_b - A_b|) / (1e-4 + s),
    s = sqrt(I_r + I_g + I_b) if I_r + I_g + I_b < 1 else I_r + I_g + I_b

(exposure 1: our radiance is used as is). ``'relative'`` divides by
``1e-4 + I_r + I_g + I_b`` instead: a plain relative error, which weighs dark
pixels as the relative metrics of :mod:`bench.measure.metrics` do.

The half estimate ``A`` is the mean of the passes with even index (0, 2,
4, ...) of each pixel, as the Mitsuba PR keeps every other sample (Cycles
keeps the samples of one of two classes of its sample pattern, scaled by 2).
A pass of ``pass_size`` > 1 is asked for in two requests (its A part, then
its other part) so each pass's share of A is known; per-pass values are
recovered from the running means the oracle returns
(``c_new * mean_new - c_old * mean_old``, summed in float64).

Where the talk, Cycles and the PR differ, and what this peer does
------------------------------------------------------------------
- *Threshold scale and default.* Cycles multiplies the user's noise
  threshold (default 0.01) by 5 before comparing it with ``e``; the PR
  compares ``e`` with its ``threshold`` as given (code default 1e-3, its
  example 0.05). Here ``threshold`` is compared with ``e`` directly and
  defaults to 0.05: Cycles' default as its kernel sees it, and the PR's
  example.
- *Minimum samples.* Cycles renders ``max(4, ceil(16 / t**0.3))`` samples
  before the first check (64 at t = 0.01); the PR checks after its first
  pass of ``pass_spp`` (8). Here ``min_passes`` (default 2, the fewest
  that give a half estimate).
- *Check cadence.* Cycles checks every 16 samples; the PR after every pass.
  Here after every pass of ``pass_size`` passes (default 1).
- *Pass growth.* The PR raises its pass size as pixels stop, so each
  pass traces as many samples as the first (``pass_spp * initial pixels /
  active pixels``, even); Cycles keeps its step. ``grow=True`` does the
  former, ``False`` (default) the latter.
- *Dilation.* Cycles runs a one-pixel box filter in x, then y (a 3x3
  square dilation); the PR ORs the non-converged mask over an
  ``error_filter_size`` square (default 3). ``dilation`` is the radius
  (default 1, i.e. 3x3, as both). In both, a pixel that stopped is never
  restarted (Cycles without a reset, the PR's ``active &= ...``); so here.
- *Tiles.* The talk groups pixels in a hierarchy of tiles; Cycles and the
  PR do not (Cycles' tiles are for scheduling only). ``tile`` > 0 keeps a
  whole ``tile x tile`` block running while any pixel of it is (after the
  dilation); 0 (default) turns it off.
- *Budget.* Neither renderer splits a pass at a budget (Cycles stops at its
  time limit after the current samples). Here a step never spends more than
  ``max_evals`` pixel-passes in its adaptive phase (and never more than the
  oracle's ``samples_remaining``), and a pass that does not fit goes to the
  running pixels of highest error first, so an equal-cost budget is met
  exactly.
- *Spending a budget.* Both renderers stop once every pixel is below the
  threshold, so at equal samples a threshold that converges early leaves
  samples unspent (``dcm-bench run``'s "spent" share says how many).
  ``spend=True`` is what a user with a sample budget does instead of
  guessing a lower threshold: when no pixel is running and samples remain,
  the threshold is halved (or set to half the highest error left, if that
  is lower) and every pixel still above it resumes, dilated as before,
  until the budget is spent or every pixel is at ``max_passes`` or has a
  zero estimate. Default False, the renderers' behaviour.
- *The first pass.* Renderers render all pixels at once. To fit the
  progressive ``step(max_evals)`` contract, the first ``min_passes`` are
  given in the hierarchically stratified order of
  :func:`baselines.stratified.stratified_order`, and until every pixel has
  them the image is their Delaunay-linear fill; after that it is every
  pixel's own running mean.

Not taken from the talk itself: its text could not be consulted, so the
decisions above are made against the Cycles source and the PR's code.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from oracle.params import Param, choice, flag, integer, number
from oracle.passes import ERRORS, PassLedger, pass_image, pixel_error, samples_per_pass
from oracle.protocol import Sampler, SamplerError

from .stratified import stratified_order

__all__ = ["grow_mask", "AdaptiveSppSampler"]

def grow_mask(mask, *, dilation=1, tile=0):
    """Dilate a boolean mask by a square of radius ``dilation``, then grow it to whole ``tile x tile`` blocks.

    Parameters
    ----------
    mask : (H, W) bool ndarray
    dilation : int
        Radius in pixels (1: 3x3, as Cycles and the Mitsuba PR); 0 leaves it.
    tile : int
        Side of the tiles; 0 for none.

    Returns
    -------
    grown : (H, W) bool ndarray
    """
    out = np.asarray(mask, bool)
    if dilation > 0:
        out = ndimage.binary_dilation(out, structure=np.ones((2 * dilation + 1,) * 2, bool))
    if tile > 0:
        H, W = out.shape
        th, tw = -(-H // tile), -(-W // tile)
        pad = np.zeros((th * tile, tw * tile), bool)
        pad[:H, :W] = out
        blocks = pad.reshape(th, tile, tw, tile).any(axis=(1, 3))
        out = np.repeat(np.repeat(blocks, tile, axis=0), tile, axis=1)[:H, :W]
    return out


class AdaptiveSppSampler(Sampler):
    """Adaptive samples per pixel with a half-buffer error estimate (Cycles, Mitsuba PR #1731).

    Parameters
    ----------
    min_passes : int
        Passes every pixel gets before its first error check (>= 2 on a
        noisy oracle; default 2).
    max_passes : int, optional
        Most passes of one pixel; default the oracle's ``n_passes`` (a noisy
        stack's K), else 16.
    threshold : float
        A pixel stops when its error estimate is below it (default 0.05).
    pass_size : int
        Passes added to each running pixel between two checks (default 1).
    grow : bool
        Raise the pass size as pixels stop, keeping the samples of a pass
        constant (the Mitsuba PR); default False (Cycles).
    dilation : int
        Radius of the square dilation of the running mask (default 1: 3x3).
    tile : int
        Keep whole ``tile x tile`` blocks running (0, default: no tiles).
    error : {'cycles', 'relative'}
        The error estimate (module docstring).
    spend : bool
        Lower the threshold and resume when every pixel has stopped and
        samples remain, so a budget is spent (module docstring); default
        False (the renderers stop).

    Notes
    -----
    ``step(max_evals)`` spends at most ``max_evals`` *new* pixels while the
    first passes are given; afterwards it evaluates no new pixel, and spends
    at most ``max_evals`` pixel-passes (one pixel raised by one pass), so a
    driver that budgets ``max_evals`` times the samples of one pass stays
    within its budget.
    """

    name = "adaptive-spp"
    params = {
        "min_passes": Param(2, integer(min=2)),
        "max_passes": Param(None, integer(min=1, optional=True)),
        "threshold": Param(0.05, number(min=0)),
        "pass_size": Param(1, integer(min=1)),
        "grow": Param(False, flag()),
        "dilation": Param(1, integer(min=0)),
        "tile": Param(0, integer(min=0)),
        "error": Param("cycles", choice(*ERRORS)),
        "spend": Param(False, flag()),
    }

    # -- set-up ------------------------------------------------------------------------
    def _setup(self):
        cfg = self.config
        self.threshold = float(cfg["threshold"])
        self.pass_size = int(cfg["pass_size"])
        self.dilation = int(cfg["dilation"])
        self.tile = int(cfg["tile"])
        min_passes = int(cfg["min_passes"])
        max_passes = None if cfg["max_passes"] is None else int(cfg["max_passes"])
        # A noisy oracle answers confidence > 1; a converged reference has one value per pixel.
        self.noisy = callable(getattr(self.oracle, "evaluate_adaptive", None))
        if not self.noisy:
            self.min_passes = self.max_passes = 1
            self.notes.append("converged oracle: one pass per pixel, nothing to adapt")
        else:
            if max_passes is None:
                max_passes = int(getattr(self.oracle, "n_passes", 16))
            limit = getattr(self.oracle, "n_passes", None)
            if limit is not None and max_passes > int(limit):
                raise SamplerError(f"adaptive-spp: max_passes={max_passes} is beyond the oracle's {limit} passes")
            if max_passes < min_passes:
                raise SamplerError(f"adaptive-spp: max_passes={max_passes} is below min_passes={min_passes}")
            self.min_passes, self.max_passes = min_passes, max_passes
        H, W = self.shape
        self._order, _ = stratified_order(self.shape, self.rng)
        self._pos = 0
        self._ledger = PassLedger(H * W, W)
        # The ledger's arrays under the names the rest of the sampler reads (the same arrays, updated in place).
        self._count, self._n_half = self._ledger.count, self._ledger.n_half
        self._sum, self._sum_half = self._ledger.sum, self._ledger.sum_half
        self._error = np.full(H * W, np.inf, np.float32)
        self._active = np.zeros(H * W, bool)
        self._passes_done = 0
        self._first_active = 0
        self.n_adaptive_passes = 0
        self.n_lowered = 0
        self._spend_note = None

    # -- evaluation ----------------------------------------------------------------------
    def _bring_to(self, flat, target):
        """Raise pixels ``flat`` to ``target`` passes (per pixel), their even-indexed share first."""
        H, W = self.shape
        rows, cols = np.divmod(flat, W)
        if not self.noisy:
            rgb, _ = self.oracle.evaluate(rows, cols)
            self._sum[flat] = rgb
            self._count[flat] = 1
            return
        self._ledger.bring_to(self.oracle, flat, target)

    def _update_error(self, flat):
        ok = self._n_half[flat] > 0
        f = flat[ok]
        full = self._sum[f] / self._count[f][:, None]
        half = self._sum_half[f] / self._n_half[f][:, None]
        self._error[f] = pixel_error(full, half, kind=self.config["error"])

    def _refresh_mask(self):
        """Running pixels: error above the threshold, dilated / tiled, never restarted, below max_passes."""
        H, W = self.shape
        hot = (self._error > self.threshold).reshape(H, W)
        grown = grow_mask(hot, dilation=self.dilation, tile=self.tile).ravel()
        self._active &= grown
        self._active &= self._count < self.max_passes

    # -- the plugin's part ------------------------------------------------------------------
    def step(self, max_evals):
        spent = super().step(max_evals)
        # The base class calls a sampler finished once every pixel is evaluated; here passes go on after that.
        self.finished = self._done()
        return spent

    def _done(self):
        return self._pos >= self._order.size and not self._active.any() and not self._resumable().any()

    def _resumable(self):
        """Pixels ``spend`` could resume: below ``max_passes``, with a nonzero estimate (none without ``spend``)."""
        if not (self.config["spend"] and self.noisy):
            return np.zeros(0, bool)
        return (self._count < self.max_passes) & (self._error > 0)

    def _lower_threshold(self):
        """``spend``: halve the threshold (at most half the highest error left) and resume the pixels above it."""
        left = self._resumable()
        if not left.any():
            return False
        self.threshold = min(self.threshold / 2.0, float(self._error[left].max()) / 2.0)
        self._active = self._count < self.max_passes
        self._refresh_mask()
        self.n_lowered += 1
        note = f"spend: threshold lowered {self.n_lowered} times, to {self.threshold:.3g}"
        if self._spend_note is None:
            self._spend_note = len(self.notes)
            self.notes.append(note)
        else:
            self.notes[self._spend_note] = note
        return True

    def _step(self, max_evals):
        if self._pos < self._order.size:
            self._first_passes(max_evals)
            return
        self._adaptive_passes(int(max_evals))

    def _first_passes(self, max_evals):
        left = self.oracle.samples_remaining
        if left is not None and self.noisy:
            per = self._samples_per_pass() * self.min_passes
            max_evals = min(int(max_evals), left // per) if per > 0 else max_evals
        rows, cols = self._next_in_order(self._order, self._pos, max_evals)
        if rows.size == 0:
            return
        flat = self._order[self._pos:self._pos + rows.size]
        self._bring_to(flat, np.full(flat.size, self.min_passes, np.int64))
        self._pos += rows.size
        if self._pos >= self._order.size:
            self.stage_marks["end_min_passes"] = int(self.oracle.n_evaluated)
            if self.noisy:
                all_px = np.arange(self._order.size)
                self._update_error(all_px)
                self._active[:] = True
                self._refresh_mask()
                self._first_active = int(self._active.sum())
                self.notes.append(f"after {self.min_passes} passes {100.0 * self._first_active / all_px.size:.1f}% "
                                  f"of the pixels are above threshold {self.threshold:g} (dilated)")

    def _samples_per_pass(self):
        return samples_per_pass(self.oracle)

    def _adaptive_passes(self, allowance):
        """Passes over the running pixels until none is left or ``allowance`` pixel-passes are spent."""
        per = self._samples_per_pass()
        while allowance > 0 and (self._active.any() or self._lower_threshold()):
            left = self.oracle.samples_remaining
            cap = allowance if left is None else min(allowance, left // max(per, 1))
            if cap <= 0:
                return
            flat = np.flatnonzero(self._active)
            size = self.pass_size
            if self.config["grow"] and self._first_active:
                size = max(self.pass_size, int(self.pass_size * self._first_active / flat.size))
            target = np.minimum(self._count[flat] + size, self.max_passes)
            cost = target - self._count[flat]
            if int(cost.sum()) > cap:
                # The pass does not fit the budget: the running pixels of highest error get it first.
                order = np.argsort(-self._error[flat], kind="stable")
                fits = np.cumsum(cost[order]) <= cap
                keep = order[fits]
                if keep.size == 0:
                    return
                flat, target, cost = flat[keep], target[keep], cost[keep]
            self._bring_to(flat, target)
            allowance -= int(cost.sum())
            self._update_error(flat)
            self._refresh_mask()
            self.n_adaptive_passes += 1

    def _reconstruct(self):
        return pass_image(self.oracle, self._order, self._pos, self.shape)

    # -- free read-outs -----------------------------------------------------------------------
    @property
    def passes(self):
        """(H, W) int64 passes given to each pixel so far."""
        return self._count.reshape(self.shape).copy()

    @property
    def error(self):
        """(H, W) float32 current error estimate (inf before a pixel's first check)."""
        return self._error.reshape(self.shape).copy()

    @property
    def active(self):
        """(H, W) bool pixels still running."""
        return self._active.reshape(self.shape).copy()
