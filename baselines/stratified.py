"""``stratified``: progressive jittered sampling whose every prefix stays stratified, with Delaunay-linear reconstruction.

Stratified (jittered) sampling, the DCM paper's reference [19], puts one
uniformly random sample in each cell of a grid of strata. A fixed grid only
fits one budget; to make it progressive the pixel order is *hierarchically*
stratified, as in progressive multi-jittered sequences (Christensen, Kensler and Kilpatrick, "Progressive multi-jittered
sample sequences", EGSR 2018):

- Level ``k`` cuts the image into square strata of side ``S / 2**k`` pixels,
  ``S`` the power of two that covers the longer image side (strata are
  clipped at the image border; empty ones do not exist). The last level has
  one pixel per stratum, so the order ends at 100 %.
- Each stratum of level ``k`` holds exactly one sample of the levels before,
  in one of its four children. Level ``k + 1`` adds one jittered sample
  (uniform over the child's pixels) to each child that is empty: first the
  child diagonally opposite the existing sample in every parent (one phase
  over all parents), then the other two children in two more phases, which
  of them first chosen at random per parent, as in Christensen et al. When
  the last phase of a level ends, each of its strata holds exactly one
  sample; after the first phase each parent holds two, diagonally apart.
- Within a phase the parents are visited in a scrambled two-dimensional
  radical-inverse order (base-4 digit reversal of the parent's Morton code
  with a random XOR per digit), so even a part of a phase spreads its samples
  over the coarser strata instead of clumping like a random subset.

Reconstruction is :func:`oracle.reconstruct.linear_fill` (Delaunay-linear,
nearest-neighbour fill outside the convex hull, never NaN).
"""

from __future__ import annotations

import numpy as np

from oracle.params import Param, confidence
from oracle.protocol import Sampler
from oracle.reconstruct import linear_fill

__all__ = ["stratified_order", "StratifiedSampler"]

# Digit rank of the children (0,0), (0,1), (1,0), (1,1) in a Morton digit:
# the diagonal pair first, so a quarter of a level already doubles the density evenly.
_DIAG_FIRST = np.array([0, 2, 3, 1], dtype=np.int64)


def _radical_inverse_key(pr, pc, nbits, rng):
    """Scrambled base-4 digit-reversal key of parent cells (pr, pc) on a 2**nbits grid."""
    key = np.zeros(pr.shape, np.int64)
    flips = rng.integers(0, 4, size=max(nbits, 1))
    for j in range(nbits):  # j = 0 is the finest digit and becomes the most significant
        digit = (((pr >> j) & 1) << 1 | ((pc >> j) & 1)) ^ flips[j]
        key = key * 4 + _DIAG_FIRST[digit]
    return key


def stratified_order(shape, rng):
    """Hierarchically stratified order of every pixel of an image.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    rng : numpy.random.Generator
        Source of the jitter and the scrambles.

    Returns
    -------
    order : (H * W,) intp ndarray
        Flat pixel indices ``row * W + col``, each exactly once. For every
        level ``k`` (strata of side ``S / 2**k``) the prefix that ends with
        the level holds exactly one pixel in each stratum of that level.
    level_ends : list of int
        Length of the prefix that completes each level; ``level_ends[k]`` is
        the number of non-empty strata of side ``S / 2**k``.
    """
    H, W = (int(s) for s in shape)
    side = 1
    while side < max(H, W):
        side *= 2
    # Level 0: one stratum, the whole image.
    sr = rng.integers(0, H, size=(1, 1))
    sc = rng.integers(0, W, size=(1, 1))
    chunks = [(sr.ravel() * W + sc.ravel()).astype(np.intp)]
    level_ends = [1]
    nbits = 0
    while side > 1:
        half = side // 2
        nr, nc = -(-H // half), -(-W // half)  # child strata that hold pixels
        # Sample of the parent of every child stratum, and which child holds it.
        cr, cc = np.mgrid[0:nr, 0:nc]
        par_r, par_c = sr[cr >> 1, cc >> 1], sc[cr >> 1, cc >> 1]
        has = ((par_r // half) == cr) & ((par_c // half) == cc)
        # Jittered candidate inside each (clipped) child.
        r0, c0 = cr * half, cc * half
        hr = np.minimum(half, H - r0)
        hc = np.minimum(half, W - c0)
        jr = r0 + (rng.random((nr, nc)) * hr).astype(np.int64)
        jc = c0 + (rng.random((nr, nc)) * hc).astype(np.int64)
        new_r = np.where(has, par_r, jr)
        new_c = np.where(has, par_c, jc)
        # Phase of each new sample: 0 = diagonal to the parent's sample, 1 or 2 = the others.
        own_r, own_c = par_r // half & 1, par_c // half & 1
        diag = ((cr & 1) != own_r) & ((cc & 1) != own_c)
        # Which of a parent's two remaining children comes first (one coin per parent).
        coin = rng.integers(0, 2, size=sr.shape)[cr >> 1, cc >> 1]
        phase = np.where(diag, 0, 1 + (((cr & 1) != own_r).astype(np.int64) ^ coin))
        key = _radical_inverse_key(cr >> 1, cc >> 1, nbits, rng)
        sel = ~has
        flat = (new_r * W + new_c)[sel]
        order = np.lexsort((key[sel], phase[sel]))
        chunks.append(flat[order].astype(np.intp))
        level_ends.append(level_ends[-1] + flat.size)
        sr, sc = new_r, new_c
        side = half
        nbits += 1
    return np.concatenate(chunks), level_ends


class StratifiedSampler(Sampler):
    """Progressive hierarchically jittered sampling, Delaunay-linear reconstruction.

    See the module docstring for the order. Every budget is a prefix of one
    order drawn at bind time, so counts are monotone and any step schedule
    gives the same mask.

    Parameters
    ----------
    confidence : int or 'auto'
        Confidence relocation (Guo 1998, Section 5), as DCM's setting of the
        same name: an integer c asks a noisy oracle for c passes per evaluated
        pixel; ``'auto'`` lets its ``evaluate_adaptive`` stopping rule choose
        the passes per pixel.
    """

    name = "stratified"
    params = {"confidence": Param(1, confidence())}

    def _setup(self):
        self._check_confidence()
        self._order, self.level_ends = stratified_order(self.shape, self.rng)
        self._pos = 0
        self._vals = np.empty((self._order.size, 3), np.float32)

    def _step(self, max_evals):
        rows, cols = self._next_in_order(self._order, self._pos, max_evals)
        if rows.size:
            self._vals[self._pos : self._pos + rows.size] = self._evaluate(rows, cols)
            self._pos += rows.size
        self.finished = self._pos >= self._order.size

    def _evaluate(self, rows, cols):
        """Radiance from the oracle at the ``confidence`` setting (see the class docstring)."""
        return self.oracle.evaluate_relocated(rows, cols, self.config["confidence"])[0]

    def sample_set(self):
        return np.divmod(self._order[: self._pos], self.shape[1])

    def _reconstruct(self):
        if self._pos == 0:
            return np.zeros(self.shape + (3,), np.float32)
        rows, cols = np.divmod(self._order[: self._pos], self.shape[1])
        vals = self._vals[: self._pos]
        if self._pos == self._order.size:
            out = np.empty(self.shape + (3,), np.float32)
            out[rows, cols] = vals
            return out
        return linear_fill(rows, cols, vals, self.shape)
