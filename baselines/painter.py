"""``painter``: Painter and Sloan's adaptive progressive refinement by hierarchical integration on a k-d tree.

Method (J. Painter, K. Sloan, "Antialiased ray tracing by adaptive
progressive refinement", SIGGRAPH 89, the DCM paper's reference [23]; built
on the hierarchical integration of Kajiya, "The rendering equation",
SIGGRAPH 86, its reference [16]), at work-pixel granularity: one evaluation is one work pixel, and an evaluated pixel is final.

- The image plane is a k-d tree of pixel rectangles; every leaf holds exactly
  one evaluated sample. Refining a leaf halves it across its longer side; the
  half that holds the sample keeps it and the empty half gets one new sample,
  placed uniformly at random among its pixels (stochastic placement inside
  the chosen stratum). The strata therefore adjust to the samples as they
  arrive, and a leaf of one pixel is finished. Each refinement costs exactly
  one new pixel, and refining down to one-pixel leaves evaluates every pixel.
- Refinement is prioritized by estimated error, ``area * (sigma + coverage *
  level)``: ``sigma`` is the standard deviation (mean over channels) of the
  samples in the leaf's ancestor ``context`` levels up (the leaf alone holds
  one sample, so the estimate is hierarchical, as in hierarchical
  integration), ``level`` the mean absolute radiance of all samples. The
  ``sigma`` term locates features; the ``coverage`` term keeps refining
  large flat strata. Painter and Sloan's coverage goal comes first: strata
  larger than ``min_density`` pixels (256, one sample per 16x16 block;
  0 turns it off) outrank all others, so no region is left unsampled while
  features are chased. Standard deviation
  rather than variance makes the priority an estimate of each leaf's L1
  error; ``error='var'`` uses ``area * variance`` (the L2 form) instead.
- The pixel-confidence goal (supersample a pixel until a confidence-interval
  test passes) has nothing left to do when one evaluation of a work pixel is
  exact; what remains is the test at the stratum level: a leaf passes when
  ``sigma <= tol * level`` (a context of fewer than three samples, or a
  leaf above ``min_density``, is untested and fails).
  ``stage_marks['confident']`` records when every leaf larger than a pixel
  passes; refinement then continues in the same
  priority order so that 100 % is reached.
- Leaves are refined in batches of the highest-priority ones (1/32 of the
  leaves, at least 32), priorities recomputed between batches; a batch cut
  short by the budget is finished first on the next step, so any step
  schedule gives the same pixel order.
- Reconstruction is available at any time. Painter and Sloan describe three
  stages: interpolation, filtering, and resampling to the pixel grid (which
  at work-pixel granularity is the identity). The default
  ``recon='linear'`` interpolates the samples Delaunay-linearly
  (:func:`oracle.reconstruct.linear_fill`, the toolkit's scattered-data
  reconstruction, so ``painter`` and ``painter+linear`` are the same image
  and the placement can be compared with any sampler under one
  reconstructor). ``recon='filtered'`` is the k-d tree's own function: each
  leaf takes its sample's value (piecewise constant), then a Gaussian pixel
  filter of ``filter_sigma`` pixels (0.5, about one pixel wide);
  ``recon='leaf'`` skips the filter. Evaluated pixels always keep their
  values.
- The defaults were chosen by measurement (docs/results/painter-settings.md
  gives the command and the figures): linear interpolation beats
  the filtered leaf image on rendered scenes, where it also averages the
  reference's Monte Carlo noise, and ties it on noise-free images; a lower
  ``coverage`` helps below 6 % and costs above 10 %, so 0.02 is the
  compromise; ``min_density=64`` wastes the first 1.6 % on flat regions.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from oracle.params import Param, choice, integer, number
from oracle.protocol import Sampler
from oracle.reconstruct import linear_fill

__all__ = ["PainterSampler"]

_MIN_BATCH = 32
_BATCH_DIV = 32


class PainterSampler(Sampler):
    """Painter and Sloan adaptive progressive refinement on a k-d tree (see the module docstring)."""

    name = "painter"
    params = {
        "recon": Param("linear", choice("filtered", "leaf", "linear")),
        "filter_sigma": Param(0.5, number(min=0)),
        "context": Param(3, integer(min=1)),
        "coverage": Param(0.02, number(min=0)),
        "error": Param("std", choice("std", "var")),
        "tol": Param(0.02, number(min=0)),
        "min_density": Param(256, number(min=0)),
    }

    # -- the tree ---------------------------------------------------------------------
    def _setup(self):
        H, W = self.shape
        self._cap = 0
        self._grow(min(2 * H * W, 4096))
        self._n_nodes = 1
        self._r1[0], self._c1[0] = H, W
        self._leaves = np.empty(0, np.int64)  # no leaf holds a sample until the root is evaluated
        self._pending = np.empty(0, np.int64)
        # Ties between equal priorities are broken by a hash of the node id and the seed,
        # which no step schedule can change.
        self._salt = np.uint64(self.rng.integers(0, 2**63))

    def _grow(self, cap):
        # Node arrays grow with the tree, so memory follows the budget spent.
        def grown(a, fill=0):
            b = np.full((cap,) + a.shape[1:], fill, a.dtype)
            b[: a.shape[0]] = a
            return b

        if self._cap == 0:
            self._r0, self._r1, self._c0, self._c1, self._samp, self._count = (
                np.zeros(0, np.int32) for _ in range(6)
            )
            self._parent = np.zeros(0, np.int32)
            self._sum = np.zeros((0, 3), np.float64)
            self._sumsq = np.zeros((0, 3), np.float64)
        for name in ("_r0", "_r1", "_c0", "_c1", "_samp", "_count", "_sum", "_sumsq"):
            setattr(self, name, grown(getattr(self, name)))
        self._parent = grown(self._parent, -1)
        self._cap = cap

    def _tie(self, nodes):
        # SplitMix64 finalizer: ties look independent across nodes, even neighbouring ids.
        z = nodes.astype(np.uint64) + self._salt
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
        return (z >> np.uint64(11)).astype(np.float64) / float(2**53)

    def _new_samples(self, nodes):
        """Flat pixels drawn uniformly inside each node."""
        r0 = self._r0[nodes].astype(np.int64)
        c0 = self._c0[nodes].astype(np.int64)
        h = self._r1[nodes] - r0
        w = self._c1[nodes] - c0
        # One (row, col) pair per node, so a batch split across steps draws the same stream.
        u = self.rng.random((nodes.size, 2))
        r = r0 + (u[:, 0] * h).astype(np.int64)
        c = c0 + (u[:, 1] * w).astype(np.int64)
        return r * self.shape[1] + c

    def _add_stats(self, nodes, vals):
        v = vals.astype(np.float64)
        while nodes.size:
            np.add.at(self._count, nodes, 1)
            np.add.at(self._sum, nodes, v)
            np.add.at(self._sumsq, nodes, v * v)
            up = self._parent[nodes]
            keep = up >= 0
            nodes, v = up[keep], v[keep]

    def _start(self):
        flat = self._new_samples(np.array([0]))
        rgb, _ = self.oracle.evaluate(*np.divmod(flat, self.shape[1]))
        self._samp[0] = flat[0]
        self._add_stats(np.array([0]), rgb)
        self._leaves = np.array([0], np.int64)

    def _split(self, leaves):
        """Halve ``leaves`` and evaluate one new sample in each empty half."""
        W = self.shape[1]
        n = leaves.size
        if self._n_nodes + 2 * n > self._cap:
            self._grow(min(2 * self.shape[0] * W, max(2 * self._cap, self._n_nodes + 2 * n)))
        r0, r1, c0, c1 = (a[leaves].astype(np.int64) for a in (self._r0, self._r1, self._c0, self._c1))
        h, w = r1 - r0, c1 - c0
        by_row = h >= w
        cut = np.where(by_row, r0 + h // 2, c0 + w // 2)
        sr, sc = np.divmod(self._samp[leaves], W)
        first_has = np.where(by_row, sr < cut, sc < cut)  # the sample lies in the first half
        # Halves get ids in batch order, so ids (and their tie-breaks) do not
        # depend on how a batch was cut across steps.
        a = self._n_nodes + 2 * np.arange(n)  # first halves
        b = a + 1  # second halves
        self._n_nodes += 2 * n
        self._r0[a], self._c0[a] = r0, c0
        self._r1[a] = np.where(by_row, cut, r1)
        self._c1[a] = np.where(by_row, c1, cut)
        self._r0[b] = np.where(by_row, cut, r0)
        self._c0[b] = np.where(by_row, c0, cut)
        self._r1[b], self._c1[b] = r1, c1
        self._parent[a] = leaves
        self._parent[b] = leaves
        keeper = np.where(first_has, a, b)
        empty = np.where(first_has, b, a)
        flat = self._new_samples(empty)
        rgb, _ = self.oracle.evaluate(*np.divmod(flat, W))
        kept = self.oracle.recall(sr, sc).astype(np.float64)
        self._samp[keeper] = self._samp[leaves]
        self._count[keeper] = 1
        self._sum[keeper] = kept
        self._sumsq[keeper] = kept**2
        self._samp[empty] = flat
        self._add_stats(empty, rgb)
        # The leaves become inner nodes; their halves take their place.
        is_split = np.zeros(self._n_nodes, bool)
        is_split[leaves] = True
        self._leaves = np.concatenate([self._leaves[~is_split[self._leaves]], a, b])

    def _priorities(self, leaves):
        ctx = leaves.copy()
        for _ in range(int(self.config["context"])):
            up = self._parent[ctx]
            ctx = np.where(up >= 0, up, ctx)
        n = self._count[ctx].astype(np.float64)
        mean = self._sum[ctx] / n[:, None]
        var = np.maximum(self._sumsq[ctx] / n[:, None] - mean**2, 0) * (n / np.maximum(n - 1, 1))[:, None]
        sigma = np.sqrt(var).mean(axis=1)
        level = np.abs(self._sum[0]).mean() / self._count[0]
        area = ((self._r1[leaves] - self._r0[leaves]) * (self._c1[leaves] - self._c0[leaves])).astype(np.float64)
        if self.config["error"] == "var":
            est = var.mean(axis=1) + (self.config["coverage"] * level) ** 2
        else:
            est = sigma + self.config["coverage"] * level
        prio = area * est
        md = self.config["min_density"]
        big = area > md if md > 0 else np.zeros(area.shape, bool)
        if big.any():
            # Coverage first: strata above the minimum density outrank every feature stratum.
            prio = np.where(big, prio + prio.max() + 1.0, prio)
        return prio, sigma, n, level, area

    def _choose(self):
        leaves = self._leaves
        prio, sigma, n_ctx, level, area = self._priorities(leaves)
        open_ = area > 1
        # A context with fewer than three samples has not been tested yet.
        failing = open_ & (
            (sigma > self.config["tol"] * level) | (n_ctx < 3) | (area > (self.config["min_density"] or np.inf))
        )
        if "confident" not in self.stage_marks and not failing.any():
            self.stage_marks["confident"] = self.oracle.n_evaluated
        cand = leaves[open_]
        if cand.size == 0:
            return cand
        key = prio[open_] * (1 + 1e-9 * self._tie(cand))
        k = min(cand.size, max(_MIN_BATCH, leaves.size // _BATCH_DIV))
        top = np.argpartition(-key, k - 1)[:k] if k < cand.size else np.arange(cand.size)
        top = top[np.argsort(-key[top], kind="stable")]
        return cand[top]

    # -- the contract -----------------------------------------------------------------------
    def _step(self, max_evals):
        while self.oracle.remaining > 0 and not self.finished:
            if self._leaves.size == 0:
                self._start()
                continue
            if self._pending.size == 0:
                self._pending = self._choose()
                if self._pending.size == 0:
                    self.finished = True
                    break
            n = min(self.oracle.remaining, self._pending.size)
            self._split(self._pending[:n])
            self._pending = self._pending[n:]

    def _leaf_image(self, vals):
        H, W = self.shape
        lv = self._leaves
        r0, c0 = self._r0[lv].astype(np.int64), self._c0[lv].astype(np.int64)
        h, w = self._r1[lv] - r0, self._c1[lv] - c0
        counts = h * w
        idx = np.repeat(np.arange(lv.size), counts)
        off = np.arange(idx.size) - np.repeat(np.cumsum(counts) - counts, counts)
        lr, lc = np.divmod(off, w[idx])
        out = np.empty((H, W, 3), np.float32)
        out[r0[idx] + lr, c0[idx] + lc] = vals[idx]
        return out

    def _reconstruct(self):
        H, W = self.shape
        if self._leaves.size == 0:
            return np.zeros((H, W, 3), np.float32)
        lv = self._leaves
        rows, cols = np.divmod(self._samp[lv].astype(np.int64), W)
        vals = self.oracle.recall(rows, cols)
        recon = self.config["recon"]
        if recon == "linear" and lv.size < H * W:
            # Raster order: Delaunay and nearest ties then do not depend on the step schedule.
            order = np.argsort(self._samp[lv])
            return linear_fill(rows[order], cols[order], vals[order], self.shape)
        out = self._leaf_image(vals)
        if recon == "filtered" and lv.size < H * W and self.config["filter_sigma"] > 0:
            sg = float(self.config["filter_sigma"])
            for k in range(3):
                out[..., k] = ndimage.gaussian_filter(out[..., k], sg, mode="nearest")
        out[rows, cols] = vals
        return out
