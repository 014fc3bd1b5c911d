"""``uniform-spp``: the same samples per pixel everywhere, the plain render a path tracer makes at a given cost.

This is the equal-samples peer of the pixel samplers (issue 23): at p % of a
full render's samples every pixel has p % of its passes. A *full render* is
``K`` passes at every pixel, ``K`` the oracle's ``n_passes`` (a noisy stack's
K) or the ``passes`` parameter; a pass is the oracle's unit of confidence (n
spp of a :class:`~oracle.noisy.NoisyStackOracle`, ``spp`` samples of a
:class:`~oracle.rendering.live.LiveMitsubaOracle`). Pass ``j`` of a pixel is
always the stack's pass ``j``, so the passes a pixel averages are independent
renders, never the converged reference's own samples.

The rule, with ``N`` pixels and ``P`` pixel-passes spent (``P = round(p / 100
* K * N)`` at p %):

- every pixel has ``k = P // N`` passes, the mean of passes ``0..k-1``;
- the remainder ``r = P % N`` goes, one more pass each, to the first ``r``
  pixels of the hierarchically stratified order of
  :func:`baselines.stratified.stratified_order` (fixed at bind, from the
  seed), so the pixels one pass ahead are spread evenly over the image and
  the budget is spent to the pass;
- below one pass per pixel (``P < N``, p < 100 / K %) the pixels not reached
  yet are the Delaunay-linear fill of those reached (as ``adaptive-spp``
  before its first passes are complete).

So at 100 % the image is exactly the mean of every pass at every pixel
(:meth:`oracle.noisy.NoisyStack.mean_of` at K), and at ``100 k / K`` % it is
``mean_of(k)``.

Driving it. ``step(max_evals)`` spends at most ``max_evals`` pixel-passes
(so at most that many new pixels, as the :class:`~oracle.protocol.Sampler`
contract asks) and never more than the oracle's ``samples_remaining``; it
finishes after K passes at every pixel. :meth:`UniformSppSampler.run_to_share`
spends up to p % of a full render. An equal-cost driver that sets the
oracle's ``sample_budget`` and steps until nothing is spent
(:mod:`bench.cost.equal_cost`, and ``dcm-bench run`` at p % of the
reference's samples: :mod:`bench.run.single`) gets the same images.

A converged oracle (an HDR photograph, a user's EXR, a cached reference)
has no passes to spend: :meth:`bind` refuses it in one line
(``needs_renderer``). ``adaptive-spp`` does not refuse it: there it
evaluates every pixel once and notes that there is nothing to adapt.
"""

from __future__ import annotations

import numpy as np

from oracle.params import Param, integer
from oracle.passes import pass_image, samples_per_pass
from oracle.protocol import Sampler, SamplerError

from .stratified import stratified_order

__all__ = ["UniformSppSampler"]


class UniformSppSampler(Sampler):
    """The same number of independent passes at every pixel (a plain render at p % of the samples).

    Parameters
    ----------
    passes : int, optional
        K, the passes of a full render (100 %); default the oracle's
        ``n_passes`` (a noisy stack's K), else 16 (the live oracle). At most
        the oracle's ``n_passes``.

    Notes
    -----
    See the module docstring for the rule at a share that is not a whole
    number of passes.
    """

    name = "uniform-spp"
    needs_renderer = True
    params = {
        "passes": Param(None, integer(min=1, optional=True)),
    }

    def _setup(self):
        limit = getattr(self.oracle, "n_passes", None)
        K = self.config["passes"]
        if K is None:
            K = int(limit) if limit is not None else 16
        K = int(K)
        if limit is not None and K > int(limit):
            raise SamplerError(f"uniform-spp: passes={K} is beyond the oracle's {int(limit)} passes")
        self.n_full = K
        H, W = self.shape
        self._n = H * W
        self._order, _ = stratified_order(self.shape, self.rng)
        self._spent = 0  # pixel-passes

    # -- read-outs ------------------------------------------------------------------------
    @property
    def pixel_passes(self):
        """Pixel-passes spent so far (K * N at 100 %)."""
        return self._spent

    @property
    def share(self):
        """Percentage of a full render's samples spent so far."""
        return 100.0 * self._spent / (self.n_full * self._n)

    @property
    def passes(self):
        """(H, W) int64 passes each pixel has."""
        k, r = divmod(self._spent, self._n)
        out = np.full(self._n, k, np.int64)
        out[self._order[:r]] += 1
        return out.reshape(self.shape)

    # -- driving ----------------------------------------------------------------------------
    def step(self, max_evals):
        spent = super().step(max_evals)
        # The base class calls a sampler finished once every pixel is evaluated; passes go on after that.
        self.finished = self._spent >= self.n_full * self._n
        return spent

    def run_to_share(self, pct):
        """Spend until ``pct`` % of a full render's samples are spent (or the oracle's budget ends).

        Parameters
        ----------
        pct : float
            In ``[0, 100]``.

        Returns
        -------
        pixel_passes : int
            Spent so far, ``round(pct / 100 * K * N)`` unless a budget stopped it.
        """
        pct = float(pct)
        if not 0.0 <= pct <= 100.0:
            raise SamplerError(f"uniform-spp: share must be a percentage in [0, 100], got {pct:g}")
        target = int(round(pct / 100.0 * self.n_full * self._n))
        while not self.finished and self._spent < target:
            before = self._spent
            self.step(target - self._spent)
            if self._spent == before:
                break  # the oracle's sample budget is spent
        return self._spent

    def _samples_per_pass(self):
        return samples_per_pass(self.oracle)

    def _step(self, max_evals):
        allowance = min(int(max_evals), self.n_full * self._n - self._spent)
        left = self.oracle.samples_remaining
        if left is not None:
            allowance = min(allowance, left // self._samples_per_pass())
        W = self.shape[1]
        while allowance > 0:
            k, r = divmod(self._spent, self._n)
            take = min(allowance, self._n - r)
            rows, cols = np.divmod(self._order[r:r + take], W)
            # Pass k (0-based) of these pixels: the mean of passes 0..k, always the same passes.
            self.oracle.evaluate(rows, cols, confidence=k + 1)
            self._spent += take
            allowance -= take
            if self._spent >= self._n and "one_pass_everywhere" not in self.stage_marks:
                self.stage_marks["one_pass_everywhere"] = int(self.oracle.n_evaluated)

    def _reconstruct(self):
        return pass_image(self.oracle, self._order, self._spent, self.shape)
