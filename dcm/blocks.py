"""Block geometry: the regular-subdivision quadtree and the per-iteration block tables (Section 2).

Blocks are closed pixel rectangles ``[r0, r1] x [c0, c1]`` whose corners are
pixel centres; neighbours share their boundary pixels. At block size ``s``
the corner lattice along a side of ``n`` pixels is every multiple of ``s``
below ``n - 1`` plus ``n - 1``, so blocks at the right and bottom border are
clipped (possibly down to one pixel step).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["lattice", "Level", "elementary_level", "quad_level", "subdivision_levels", "corner_flat", "tile_index"]


def lattice(n, s):
    """Corner positions along a side of ``n >= 2`` pixels at block size ``s``."""
    pos = np.arange(0, n - 1, s, dtype=np.int32)
    return np.append(pos, np.int32(n - 1))


@dataclasses.dataclass
class Level:
    """A partition of the work image into blocks, with the DCM state of each block.

    Attributes
    ----------
    size : int
        Nominal block size ``s`` (0 for regular-subdivision levels).
    r0, r1, c0, c1 : (n,) int32 ndarray
    parent : (n,) int32 ndarray
        Index of the containing block in the previous level (-1 if none).
    kind : (n,) int8 ndarray
        ``SMOOTH``, ``EDGE`` or ``LAZY`` (:mod:`dcm.elements`).
    complex : (n,) bool ndarray
        Failed a simplicity test.
    tested : (n,) bool ndarray
        Went through the simplicity tests.
    ldd : (n,) int8 ndarray
        Fixed direction index (lazy blocks), -1 = from the current boundary.
    poff : (n,) int32 ndarray
        Offset of the block's boundary prior in ``prior`` (-1 = none).
    prior : (m, 3) float32 ndarray
    """

    size: int
    r0: np.ndarray
    r1: np.ndarray
    c0: np.ndarray
    c1: np.ndarray
    parent: np.ndarray

    def __post_init__(self):
        n = self.r0.size
        self.kind = np.zeros(n, np.int8)
        self.complex = np.zeros(n, np.bool_)
        self.tested = np.zeros(n, np.bool_)
        self.ldd = np.full(n, -1, np.int8)
        self.poff = np.full(n, -1, np.int32)
        self.prior = np.zeros((1, 3), np.float32)

    @property
    def n(self):
        return self.r0.size

    @property
    def perimeters(self):
        return 2 * ((self.r1 - self.r0) + (self.c1 - self.c0))

    @property
    def max_perimeter(self):
        return int(self.perimeters.max()) if self.n else 4


def _cells(rows, cols):
    r0, c0 = np.meshgrid(rows[:-1], cols[:-1], indexing="ij")
    r1, c1 = np.meshgrid(rows[1:], cols[1:], indexing="ij")
    return [np.ascontiguousarray(a.ravel(), np.int32) for a in (r0, r1, c0, c1)]


def elementary_level(shape, s):
    """All elementary ``s x s`` blocks in raster order."""
    r0, r1, c0, c1 = _cells(lattice(shape[0], s), lattice(shape[1], s))
    return Level(s, r0, r1, c0, c1, np.full(r0.size, -1, np.int32))


def _split(a0, a1, half):
    """Split intervals at ``a0 + half`` where that lies strictly inside."""
    m = a0 + half
    cut = m < a1
    n = 1 + cut.astype(np.int64)
    rep = np.repeat(np.arange(a0.size), n)
    first = np.zeros(rep.size, bool)
    first[np.concatenate(([0], np.cumsum(n)[:-1]))] = True
    lo = np.where(first, a0[rep], m[rep])
    hi = np.where(first & cut[rep], m[rep], a1[rep])
    return rep, lo.astype(np.int32), hi.astype(np.int32)


def quad_level(level, s):
    """The quads (at block size ``s``) of every block of ``level``, grouped by parent in raster order."""
    rep_r, r0, r1 = _split(level.r0, level.r1, s)
    rep_c, c0, c1 = _split(level.c0, level.c1, s)
    nr = np.bincount(rep_r, minlength=level.n)
    nc = np.bincount(rep_c, minlength=level.n)
    sr = np.concatenate(([0], np.cumsum(nr)[:-1]))
    sc = np.concatenate(([0], np.cumsum(nc)[:-1]))
    nchild = nr * nc
    start = np.concatenate(([0], np.cumsum(nchild)[:-1]))
    total = int(nchild.sum())
    ir = np.empty(total, np.int64)
    ic = np.empty(total, np.int64)
    parent = np.empty(total, np.int32)
    for a in range(2):
        for b in range(2):
            p = np.nonzero((nr > a) & (nc > b))[0]
            at = start[p] + a * nc[p] + b
            ir[at] = sr[p] + a
            ic[at] = sc[p] + b
            parent[at] = p
    return Level(s, r0[ir], r1[ir], c0[ic], c1[ic], parent)


def subdivision_levels(shape, s):
    """Levels of the regular subdivision, root first, ending with the elementary blocks.

    The quadtree is built on the elementary corner lattice: a block spanning
    ``n`` lattice cells along a side splits at cell ``n // 2``. Blocks that are
    already elementary along both sides are carried unchanged to the next
    level, so every level is a full partition of the image.
    """
    rows = lattice(shape[0], s)
    cols = lattice(shape[1], s)
    i0 = np.array([0]); i1 = np.array([rows.size - 1])  # noqa: E702
    j0 = np.array([0]); j1 = np.array([cols.size - 1])  # noqa: E702
    par = np.array([-1])
    levels = []
    while True:
        levels.append(Level(0, rows[i0].astype(np.int32), rows[i1].astype(np.int32),
                            cols[j0].astype(np.int32), cols[j1].astype(np.int32), par.astype(np.int32)))
        if np.all(i1 - i0 == 1) and np.all(j1 - j0 == 1):
            break
        im = np.where(i1 - i0 > 1, (i0 + i1) // 2, i1)
        jm = np.where(j1 - j0 > 1, (j0 + j1) // 2, j1)
        ci0, ci1, cj0, cj1, cp = [], [], [], [], []
        for lo_i, hi_i in ((i0, im), (im, i1)):
            for lo_j, hi_j in ((j0, jm), (jm, j1)):
                ok = (hi_i > lo_i) & (hi_j > lo_j)
                ci0.append(lo_i[ok]); ci1.append(hi_i[ok])  # noqa: E702
                cj0.append(lo_j[ok]); cj1.append(hi_j[ok])  # noqa: E702
                cp.append(np.nonzero(ok)[0])
        cp = np.concatenate(cp)
        order = np.argsort(cp, kind="stable")
        i0, i1, j0, j1 = (np.concatenate(a)[order] for a in (ci0, ci1, cj0, cj1))
        par = cp[order]
    return levels


def corner_flat(level, idx, width):
    """Flat pixel indices of the four corners of blocks ``idx``, block by block."""
    r0, r1, c0, c1 = level.r0[idx], level.r1[idx], level.c0[idx], level.c1[idx]
    return np.stack([r0 * width + c0, r0 * width + c1, r1 * width + c0, r1 * width + c1], axis=1).ravel()


def tile_index(shape, tile):
    """(M, N) int64 ndarray: the raster index of each pixel's ``tile x tile`` tile, tiles from the top left corner."""
    H, W = shape
    tw = -(-W // tile)
    return (np.arange(H)[:, None] // tile) * tw + (np.arange(W)[None, :] // tile)
