"""``adaptive``: Whitted's adaptive supersampling with Mitchell's contrast test, refined highest contrast first.

Method (Whitted, "An improved illumination model for shaded display",
CACM 23(6), 1980, the DCM paper's reference [35]; contrast after Mitchell, "Generating antialiased
images at low sampling densities", SIGGRAPH 87):

- Evaluate the corners of a coarse grid of cells, ``spacing`` pixels apart
  (the last row and column of the image are always corners). The default 8
  spends 1.6 % of the pixels, DCM's own starting density. Corners are
  evaluated coarse lattice first, so a budget smaller than the grid is still
  spread over the image.
- A cell is subdivided into four (two if it is one pixel thin) when its four
  corners differ too much: Mitchell's per-channel contrast
  ``(max - min) / (max + min)`` against R 0.4, G 0.3, B 0.6
  (``contrast='mitchell'``), or one luminance contrast against ``ty``
  (``contrast='luminance'``). Contrast is a ratio, so it is the same on
  linear radiance in any units. Subdividing evaluates the edge midpoints and
  the centre; pixels shared with a neighbour are evaluated once.
- Base grid: Whitted traces every pixel corner and Mitchell a base pattern
  of about one sample per pixel before either tests anything, so a cell
  wider than ``base`` work pixels (default 4, the power of two nearest one
  output pixel of 3) is subdivided whatever its contrast, largest first
  and ahead of any cell that fails the test. Below the base grid a cell
  whose four corners agree is not subdivided by the test: a feature
  smaller than a base cell that no corner hits is missed, by design
  (Whitted's remedy, bounding spheres around small objects, needs the scene
  geometry). ``base=0`` is the test alone on the ``spacing`` grid.
- Progressive order (``order='contrast'``): the cell with the highest contrast (the largest ratio
  to its threshold) is subdivided first; ties go to the larger cell, then a
  seeded random draw. Cells are taken from the priority queue 64 at a time so
  evaluation is batched (a batch never mixes cells that fail the test with
  cells that pass it); a batch cut short by the budget is finished first on
  the next step, so any step schedule gives the same pixel order.
- ``order='size'``: larger cells first, by contrast within a size (failing
  cells still before passing ones), a breadth-first Whitted; neither is
  Whitted's own scanline recursion, which is not progressive.
- Whitted stops when every cell passes the test or reaches pixel size
  (recorded as ``stage_marks['contrast_done']``). To reach 100 % the sampler
  then keeps subdividing the remaining cells in the same contrast order down
  to pixel size, which evaluates every pixel.
- Reconstruction: each cell that is not subdivided is bilinear between its
  four corners; where cells of different sizes share an edge the smaller
  cell's interpolant wins, and evaluated pixels keep their values. Before the
  grid is complete, Delaunay-linear over what is evaluated.
"""

from __future__ import annotations

import heapq

import numpy as np

from oracle.params import Param, choice, integer, number
from oracle.protocol import Sampler
from oracle.reconstruct import linear_fill
from oracle.stats import LUMA_709

__all__ = ["corner_contrast", "AdaptiveSampler"]

_BATCH = 64


def corner_contrast(corners, *, contrast="mitchell", thresholds=(0.4, 0.3, 0.6), ty=0.3):
    """Mitchell contrast of cell corners, as a ratio to the threshold.

    Parameters
    ----------
    corners : (n, 4, 3) ndarray
        Radiance at the four corners of ``n`` cells.
    contrast : {'mitchell', 'luminance'}, optional
        Per-channel contrast against ``thresholds``, or contrast of the
        luminance against ``ty``.
    thresholds : (3,) sequence of float, optional
        Per-channel thresholds (Mitchell 1987: R 0.4, G 0.3, B 0.6).
    ty : float, optional
        Luminance threshold.

    Returns
    -------
    score : (n,) float32 ndarray
        ``max_c contrast_c / threshold_c``; a cell fails the test (is
        subdivided) when its score exceeds 1.
    """
    v = np.asarray(corners, dtype=np.float32)
    if contrast == "luminance":
        v = (v @ LUMA_709)[..., None]
        thr = np.array([ty], np.float32)
    else:
        thr = np.asarray(thresholds, np.float32)
    mx = v.max(axis=1)
    mn = v.min(axis=1)
    # |max| + |min| equals max + min for radiance >= 0 and stays positive for stray negatives.
    den = np.abs(mx) + np.abs(mn)
    c = np.where(den > 0, (mx - mn) / np.where(den > 0, den, 1), 0)
    return (c / thr).max(axis=1).astype(np.float32)


def _grid_lines(n, spacing):
    lines = list(range(0, n, spacing))
    if lines[-1] != n - 1:
        lines.append(n - 1)
    return np.array(lines, np.int64)


def _trailing_zeros(i):
    out = np.zeros(i.shape, np.int64)
    x = i.copy()
    nz = x > 0
    out[~nz] = 64
    while nz.any():
        even = nz & (x % 2 == 0)
        out[even] += 1
        x[even] //= 2
        nz = even
    return out


class AdaptiveSampler(Sampler):
    """Whitted adaptive supersampling, highest contrast first, bilinear cells (see the module docstring)."""

    name = "adaptive"
    params = {
        "spacing": Param(8, integer(min=1)),
        "contrast": Param("mitchell", choice("mitchell", "luminance")),
        "tr": Param(0.4, number(positive=True)),
        "tg": Param(0.3, number(positive=True)),
        "tb": Param(0.6, number(positive=True)),
        "ty": Param(0.3, number(positive=True)),
        "base": Param(4, integer(min=0)),
        "order": Param("contrast", choice("contrast", "size")),
    }

    # -- state ------------------------------------------------------------------------
    def _setup(self):
        H, W = self.shape
        g = int(self.config["spacing"])
        self._gr = _grid_lines(H, g)
        self._gc = _grid_lines(W, g)
        gi, gj = np.meshgrid(np.arange(self._gr.size), np.arange(self._gc.size), indexing="ij")
        # Coarse lattice first: corners whose grid indices share more factors of two come earlier.
        level = np.minimum(_trailing_zeros(gi), _trailing_zeros(gj)).ravel()
        flat = (self._gr[gi] * W + self._gc[gj]).ravel()
        tie = self.rng.random(flat.size)
        self._grid_order = flat[np.lexsort((tie, -level))]
        self._grid_pos = 0
        self._heap: list[tuple] = []
        self._pending_cells = np.empty((0, 4), np.int64)  # cells being subdivided
        self._pending_px = np.empty(0, np.intp)  # their pixels still to evaluate, in order
        self._grid_done = False

    def _scores(self, cells):
        r0, r1, c0, c1 = cells.T
        rows = np.stack([r0, r0, r1, r1], axis=1).ravel()
        cols = np.stack([c0, c1, c0, c1], axis=1).ravel()
        corners = self.oracle.recall(rows, cols).reshape(-1, 4, 3)
        cfg = self.config
        return corner_contrast(
            corners, contrast=cfg["contrast"], thresholds=(cfg["tr"], cfg["tg"], cfg["tb"]), ty=cfg["ty"]
        )

    def _push(self, cells):
        # Cells whose pixels are all corners are final; the rest enter the queue.
        split = ((cells[:, 1] - cells[:, 0]) >= 2) | ((cells[:, 3] - cells[:, 2]) >= 2)
        cells = cells[split]
        if cells.size == 0:
            return
        score = self._scores(cells)
        area = (cells[:, 1] - cells[:, 0] + 1) * (cells[:, 3] - cells[:, 2] + 1)
        tie = self.rng.random(cells.shape[0])
        base = int(self.config["base"])
        if base > 0:
            # Whitted samples every pixel corner before any test: a cell wider than the base grid is
            # split whatever its contrast (score 1 + its size), larger first, then by contrast; cells
            # that fail the test stay ahead of those that pass.
            big = np.maximum(cells[:, 1] - cells[:, 0], cells[:, 3] - cells[:, 2]) > base
            score = np.where(big, np.maximum(score, 1.0) + 1.0 + area, score)
        if self.config["order"] == "size":
            # Larger cells first, by contrast within a size: failing cells (key in (1, 2]) before
            # passing ones (key in [0, 1]), so the stage mark stays exact.
            amax = float((int(self.config["spacing"]) + 1) ** 2 + 2)
            fail = score > 1.0
            score = np.where(fail, 1.0 + (area + np.minimum(score, 4.0) / 4.0) / amax,
                             (area + np.minimum(score, 1.0)) / amax)
        for s, a, t, (r0, r1, c0, c1) in zip(score.tolist(), area.tolist(), tie.tolist(), cells.tolist()):
            heapq.heappush(self._heap, (-s, -a, t, r0, r1, c0, c1))

    def _finish_grid(self):
        rp = np.stack([self._gr[:-1], self._gr[1:]], axis=1) if self._gr.size > 1 else np.array([[0, 0]])
        cp = np.stack([self._gc[:-1], self._gc[1:]], axis=1) if self._gc.size > 1 else np.array([[0, 0]])
        cells = np.concatenate(
            [np.repeat(rp, cp.shape[0], axis=0), np.tile(cp, (rp.shape[0], 1))], axis=1
        ).astype(np.int64)
        self._grid_done = True
        self.stage_marks["grid"] = self.oracle.n_evaluated
        self._push(cells)
        self._mark_if_passed()

    @staticmethod
    def _children(cells):
        """Midpoint pixels and child cells of cells being subdivided."""
        r0, r1, c0, c1 = cells.T
        split_r = (r1 - r0) >= 2
        split_c = (c1 - c0) >= 2
        rm = np.where(split_r, (r0 + r1) // 2, r0)
        cm = np.where(split_c, (c0 + c1) // 2, c0)
        px_r = np.stack([r0, r1, rm, rm, rm], axis=1)
        px_c = np.stack([cm, cm, c0, c1, cm], axis=1)
        px_ok = np.stack([split_c, split_c, split_r, split_r, split_r & split_c], axis=1)
        kids = []
        for rs, rsel in (((r0, rm), split_r), ((rm, r1), np.ones_like(split_r))):
            for cs, csel in (((c0, cm), split_c), ((cm, c1), np.ones_like(split_c))):
                k = np.stack([rs[0], rs[1], cs[0], cs[1]], axis=1)
                kids.append(k[rsel & csel])
        return px_r[px_ok], px_c[px_ok], np.concatenate(kids)

    def _mark_if_passed(self):
        # Whitted's own stopping point: no cell is being subdivided and none left fails the test.
        if "contrast_done" in self.stage_marks or self._pending_cells.size:
            return
        if not self._heap or -self._heap[0][0] <= 1.0:
            self.stage_marks["contrast_done"] = self.oracle.n_evaluated

    def _next_batch(self):
        failing = -self._heap[0][0] > 1.0
        take = []
        while self._heap and len(take) < _BATCH:
            # A batch never mixes failing and passing cells, so the stage mark is exact.
            if failing and -self._heap[0][0] <= 1.0:
                break
            take.append(heapq.heappop(self._heap))
        cells = np.array([t[3:] for t in take], np.int64).reshape(-1, 4)
        pr, pc, _ = self._children(cells)
        flat = pr * self.shape[1] + pc
        _, first = np.unique(flat, return_index=True)
        flat = flat[np.sort(first)]
        flat = flat[~self.oracle.mask.ravel()[flat]]
        self._pending_cells = cells
        self._pending_px = flat.astype(np.intp)

    # -- the contract -----------------------------------------------------------------------
    def _step(self, max_evals):
        W = self.shape[1]
        while self.oracle.remaining > 0 and not self.finished:
            if not self._grid_done:
                n = min(self.oracle.remaining, self._grid_order.size - self._grid_pos)
                flat = self._grid_order[self._grid_pos : self._grid_pos + n]
                self.oracle.evaluate(*np.divmod(flat, W))
                self._grid_pos += n
                if self._grid_pos == self._grid_order.size:
                    self._finish_grid()
                continue
            if self._pending_px.size:
                n = min(self.oracle.remaining, self._pending_px.size)
                self.oracle.evaluate(*np.divmod(self._pending_px[:n], W))
                self._pending_px = self._pending_px[n:]
                if self._pending_px.size:
                    continue
            if self._pending_cells.size:
                _, _, kids = self._children(self._pending_cells)
                self._pending_cells = np.empty((0, 4), np.int64)
                self._push(kids)
                self._mark_if_passed()
                continue
            if not self._heap:
                # Every cell is down to pixel size, so every pixel is a corner;
                # sweep up anything left all the same so 100 % is always reached.
                left = np.flatnonzero(~self.oracle.mask.ravel())
                if left.size == 0:
                    self.finished = True
                    break
                self._pending_px = left.astype(np.intp)
                continue
            self._next_batch()

    def _leaves(self):
        cells = [np.array([t[3:] for t in self._heap], np.int64).reshape(-1, 4), self._pending_cells]
        return np.concatenate(cells)

    def _reconstruct(self):
        H, W = self.shape
        mask = self.oracle.mask
        out = np.zeros((H, W, 3), np.float32)
        if self.oracle.n_evaluated == 0:
            return out
        known_r, known_c = np.nonzero(mask)
        known_v = self.oracle.recall(known_r, known_c)
        if self.oracle.n_evaluated == self.oracle.n_pixels:
            out[known_r, known_c] = known_v
            return out
        if not self._grid_done:
            return linear_fill(known_r, known_c, known_v, self.shape)
        leaves = self._leaves()
        if leaves.size:
            r0, r1, c0, c1 = leaves.T
            h, w = r1 - r0, c1 - c0
            counts = (h + 1) * (w + 1)
            idx = np.repeat(np.arange(leaves.shape[0]), counts)
            off = np.arange(idx.size) - np.repeat(np.cumsum(counts) - counts, counts)
            lr, lc = np.divmod(off, (w + 1)[idx])
            fr = (lr / np.maximum(h, 1)[idx]).astype(np.float32)[:, None]
            fc = (lc / np.maximum(w, 1)[idx]).astype(np.float32)[:, None]
            cr = np.stack([r0, r0, r1, r1], axis=1).ravel()
            cc = np.stack([c0, c1, c0, c1], axis=1).ravel()
            cv = self.oracle.recall(cr, cc).reshape(-1, 4, 3)[idx]
            val = (1 - fr) * ((1 - fc) * cv[:, 0] + fc * cv[:, 1]) + fr * ((1 - fc) * cv[:, 2] + fc * cv[:, 3])
            pr, pc = r0[idx] + lr, c0[idx] + lc
            # Where leaves overlap on a shared edge the smallest one wins.
            flat = pr * W + pc
            order = np.lexsort((counts[idx], flat))
            flat_sorted = flat[order]
            first = np.ones(flat_sorted.size, bool)
            first[1:] = flat_sorted[1:] != flat_sorted[:-1]
            pick = order[first]
            out.reshape(-1, 3)[flat[pick]] = val[pick]
        out[known_r, known_c] = known_v
        return out
