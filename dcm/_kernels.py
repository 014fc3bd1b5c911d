"""All numba kernels of the DCM sampler, in one module.

numba's on-disk cache (``cache=True``) is keyed on the source file of each
function and does not notice changes in the files its callees live in, so
kernels that call each other must share one file: editing any of them then
recompiles all of them.

Blocks are closed pixel rectangles ``[r0, r1] x [c0, c1]``; contours run
clockwise from the top-left corner (see :mod:`dcm.contour`); direction ``i``
of ``h`` is ``theta_i = i pi / h`` with unit step ``(-sin theta, cos theta)``
in (row, column) (see :mod:`dcm.ldd`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from oracle.stats import REC709_WEIGHTS

_LR, _LG, _LB = REC709_WEIGHTS
_EPS = 1e-9


@njit(cache=True)
def perimeter(r0, r1, c0, c1):
    return 2 * ((r1 - r0) + (c1 - c0))


@njit(cache=True)
def pixel_at(r0, r1, c0, c1, k):
    """Row and column of boundary pixel ``k``."""
    h = r1 - r0
    w = c1 - c0
    if k < w:
        return r0, c0 + k
    k -= w
    if k < h:
        return r0 + k, c1
    k -= h
    if k < w:
        return r1, c1 - k
    k -= w
    return r1 - k, c0


@njit(cache=True)
def param_of_point(r0, r1, c0, c1, pr, pc):
    """Contour parameter of a point lying (up to rounding) on the contour."""
    h = r1 - r0
    w = c1 - c0
    dt = abs(pr - r0)
    dri = abs(pc - c1)
    db = abs(pr - r1)
    dl = abs(pc - c0)
    m = min(min(dt, dri), min(db, dl))
    if m == dt:
        return min(max(pc - c0, 0.0), float(w))
    if m == dri:
        return w + min(max(pr - r0, 0.0), float(h))
    if m == db:
        return w + h + min(max(c1 - pc, 0.0), float(w))
    t = 2 * w + h + min(max(r1 - pr, 0.0), float(h))
    P = 2 * (h + w)
    if t >= P:
        t -= P
    return t


@njit(cache=True)
def sample_seq(seq, P, t, ch):
    """Linear interpolation of channel ``ch`` of the cyclic sequence at parameter ``t``."""
    k0 = int(np.floor(t))
    a = t - k0
    k0 = k0 % P
    k1 = (k0 + 1) % P
    return (1.0 - a) * seq[k0, ch] + a * seq[k1, ch]


@njit(cache=True)
def gather_boundary(r0, r1, c0, c1, values, mask, prior, poff, out, known):
    """Fill ``out[:P]`` with the block's boundary RGB; return the number of evaluated pixels.

    Evaluated pixels keep their values. The others are linearly interpolated
    along the contour between the nearest evaluated pixels (Section 5, Fig. 9).
    With a prior (lazy blocks, ``poff >= 0``: the parent's element on this
    contour, Section 4.1) the residual ``evaluated - prior`` is interpolated
    instead and added to the prior, so the boundary follows the parent's
    element and still passes through every evaluated pixel.
    """
    P = perimeter(r0, r1, c0, c1)
    nk = 0
    for k in range(P):
        r, c = pixel_at(r0, r1, c0, c1, k)
        if mask[r, c]:
            known[k] = True
            for ch in range(3):
                out[k, ch] = values[r, c, ch]
            nk += 1
        else:
            known[k] = False
    if nk == P:
        return nk
    if nk == 0:
        for k in range(P):
            for ch in range(3):
                out[k, ch] = prior[poff + k, ch] if poff >= 0 else 0.0
        return nk
    first = 0
    while not known[first]:
        first += 1
    last = first
    for step in range(1, P + 1):
        k = (first + step) % P
        if known[k]:
            gap = (k - last) % P
            if gap == 0:
                gap = P
            for g in range(1, gap):
                j = (last + g) % P
                a = g / gap
                for ch in range(3):
                    if poff >= 0:
                        ra = out[last, ch] - prior[poff + last, ch]
                        rb = out[k, ch] - prior[poff + k, ch]
                        out[j, ch] = prior[poff + j, ch] + (1.0 - a) * ra + a * rb
                    else:
                        out[j, ch] = (1.0 - a) * out[last, ch] + a * out[k, ch]
            last = k
    return nk


@njit(cache=True)
def luminance_seq(seq, P, out_y):
    for k in range(P):
        out_y[k] = _LR * seq[k, 0] + _LG * seq[k, 1] + _LB * seq[k, 2]


@njit(cache=True)
def boundary_coords_batch(r0s, r1s, c0s, c1s, idx, out_r, out_c):
    """Boundary pixels of blocks ``idx`` in contour order, block after block; returns the count."""
    n = 0
    for i in range(idx.size):
        b = idx[i]
        P = perimeter(r0s[b], r1s[b], c0s[b], c1s[b])
        for k in range(P):
            r, c = pixel_at(r0s[b], r1s[b], c0s[b], c1s[b], k)
            out_r[n] = r
            out_c[n] = c
            n += 1
    return n


@njit(cache=True)
def _boundary_extremes(r0, r1, c0, c1, values, mask):
    """Largest and smallest luminance of the evaluated boundary pixels of one block (-inf, inf if none)."""
    mx = -np.inf
    mn = np.inf
    for k in range(perimeter(r0, r1, c0, c1)):
        r, c = pixel_at(r0, r1, c0, c1, k)
        if mask[r, c]:
            y = _LR * values[r, c, 0] + _LG * values[r, c, 1] + _LB * values[r, c, 2]
            mx = max(mx, y)
            mn = min(mn, y)
    return mx, mn


@njit(cache=True)
def boundary_range(r0s, r1s, c0s, c1s, idx, values, mask, out):
    """Luminance range ``max - min`` of the evaluated boundary pixels of blocks ``idx``."""
    for i in range(idx.size):
        b = idx[i]
        mx, mn = _boundary_extremes(r0s[b], r1s[b], c0s[b], c1s[b], values, mask)
        out[i] = mx - mn if mx >= mn else 0.0


@njit(cache=True)
def boundary_tone_range(r0s, r1s, c0s, c1s, idx, values, mask, floor, out):
    """``(max - min) / (max + floor)`` of the evaluated boundary luminances of blocks ``idx`` (0 if none)."""
    for i in range(idx.size):
        b = idx[i]
        mx, mn = _boundary_extremes(r0s[b], r1s[b], c0s[b], c1s[b], values, mask)
        d = mx + floor
        out[i] = (mx - mn) / d if mx >= mn and d > 0 else 0.0


@njit(cache=True)
def spacing_pixels(r0s, r1s, c0s, c1s, idx, sp, W, out):
    """Flat indices of the boundary pixels of blocks ``idx`` at spacing ``sp`` (Fig. 9), corners included."""
    n = 0
    for i in range(idx.size):
        b = idx[i]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        P = perimeter(r0, r1, c0, c1)
        for k in range(P):
            r, c = pixel_at(r0, r1, c0, c1, k)
            corner = (r == r0 or r == r1) and (c == c0 or c == c1)
            horiz = r == r0 or r == r1
            if corner or (horiz and c % sp == 0) or ((not horiz) and r % sp == 0):
                out[n] = r * W + c
                n += 1
    return n


@njit(cache=True)
def overlay(img, values, mask):
    """Evaluated pixels keep their evaluated values (Section 4.4)."""
    H, W = mask.shape
    for r in range(H):
        for c in range(W):
            if mask[r, c]:
                for ch in range(3):
                    img[r, c, ch] = values[r, c, ch]


@njit(cache=True)
def pixels_at_batch(r0s, r1s, c0s, c1s, blk, ks, out_r, out_c):
    """Boundary pixel ``ks[i]`` of block ``blk[i]``."""
    for i in range(blk.size):
        b = blk[i]
        out_r[i], out_c[i] = pixel_at(r0s[b], r1s[b], c0s[b], c1s[b], ks[i])


@njit(cache=True)
def direction(i, h):
    th = np.pi * i / h
    dr = -np.sin(th)
    dc = np.cos(th)
    # exact zeros keep axis-aligned lines exactly on rows / columns
    if abs(dr) < 1e-12:
        dr = 0.0
    if abs(dc) < 1e-12:
        dc = 0.0
    return dr, dc


@njit(cache=True)
def chord(r0, r1, c0, c1, pr, pc, dr, dc):
    """Parameters ``tmin <= tmax`` where the line ``x + t (dr, dc)`` meets the block rectangle."""
    lo = -np.inf
    hi = np.inf
    if dr != 0.0:
        a = (r0 - pr) / dr
        b = (r1 - pr) / dr
        lo = max(lo, min(a, b))
        hi = min(hi, max(a, b))
    if dc != 0.0:
        a = (c0 - pc) / dc
        b = (c1 - pc) / dc
        lo = max(lo, min(a, b))
        hi = min(hi, max(a, b))
    return lo, hi


@njit(cache=True)
def disc_entry(bh, bw, dr, dc, k):
    """How boundary pixel ``k`` of a ``bh x bw`` block enters the discrepancy of direction ``(dr, dc)``.

    Returns ``(kind, qa, qb, a)``: kind 0, the pixel pairs with nothing; 1,
    it is compared with the boundary at contour parameter ``qa``; 2 (the
    line runs along its own side), with ``(1 - a)`` times the boundary at
    ``qa`` plus ``a`` times the boundary at ``qb``. Block-relative
    coordinates, so every block of a size has the same entries.
    """
    pr, pc = pixel_at(0, bh, 0, bw, k)
    lo, hi = chord(0, bh, 0, bw, float(pr), float(pc), dr, dc)
    # Open point decided. The pixel is normally one end of its chord.
    # A line that only touches the block at a corner (lo = hi = 0)
    # has no second intersection: excluded. A line running along the
    # pixel's own side is taken as the limit of lines just inside the
    # block: those join points next to the side's two end corners, so
    # a pixel inside the side is compared with the linear
    # interpolation between those corners and a corner with the other
    # corner. (Excluding these pixels would make the direction
    # parallel to a side blind to everything on that side, e.g. a thin
    # line entering through it.)
    if lo < -_EPS and hi > _EPS:
        # (a corner whose line runs along a side gets t = the side's length:
        # it is compared with the other corner, the same limit)
        qa = param_of_point(0, bh, 0, bw, pr + lo * dr, pc + lo * dc)
        qb = param_of_point(0, bh, 0, bw, pr + hi * dr, pc + hi * dc)
        return 2, qa, qb, -lo / (hi - lo)
    if abs(lo) <= _EPS and hi > _EPS:
        t = hi
    elif abs(hi) <= _EPS and lo < -_EPS:
        t = lo
    else:
        return 0, 0.0, 0.0, 0.0
    return 1, param_of_point(0, bh, 0, bw, pr + t * dr, pc + t * dc), 0.0, 0.0


@njit(cache=True)
def _seq_point(P, t, out, o):
    """``out[o:o + 3] = (k0, k1, a)``: :func:`sample_seq` at ``t`` is ``(1 - a) seq[k0] + a seq[k1]``."""
    k0 = int(np.floor(t))
    a = t - k0
    k0 = k0 % P
    out[o] = k0
    out[o + 1] = (k0 + 1) % P
    out[o + 2] = a


@njit(cache=True)
def disc_resolved(bh, bw, dr, dc, k, e):
    """:func:`disc_entry` into ``e[:8]`` as ``(kind, k0, k1, a0, k0', k1', a1, a)``, the contour
    parameters resolved by :func:`_seq_point`."""
    kind, qa, qb, a = disc_entry(bh, bw, dr, dc, k)
    e[0] = kind
    if kind != 0:
        P = 2 * (bh + bw)
        _seq_point(P, qa, e, 1)
        _seq_point(P, qb, e, 4)
        e[7] = a


@njit(cache=True)
def disc_term(seq_y, k, e):
    """``|f(x) - f(x')|`` of boundary pixel ``k`` for a resolved entry ``e`` whose kind is not 0."""
    fa = (1.0 - e[3]) * seq_y[int(e[1])] + e[3] * seq_y[int(e[2])]
    if int(e[0]) == 2:
        fb = (1.0 - e[6]) * seq_y[int(e[4])] + e[6] * seq_y[int(e[5])]
        return abs(seq_y[k] - ((1.0 - e[7]) * fa + e[7] * fb))
    return abs(seq_y[k] - fa)


@njit(cache=True)
def discrepancies_from(seq_y, P, h, dtab, out):
    """``out[i] = d_i`` from resolved entries ``dtab[i, k]`` (``inf`` where no pixel pairs)."""
    for i in range(h):
        s = 0.0
        n = 0
        for k in range(P):
            if dtab[i, k, 0] != 0:
                s += disc_term(seq_y, k, dtab[i, k])
                n += 1
        out[i] = s / n if n > 0 else np.inf


@njit(cache=True)
def disc_table(bh, bw, h):
    """``(h, P, 8)`` resolved discrepancy entries of every direction of a ``bh x bw`` block."""
    P = 2 * (bh + bw)
    dtab = np.zeros((h, P, 8))
    for i in range(h):
        dr, dc = direction(i, h)
        for k in range(P):
            disc_resolved(bh, bw, dr, dc, k, dtab[i, k])
    return dtab


@njit(cache=True)
def discrepancy_kernel(r0, r1, c0, c1, seq_y, h, out):
    """``out[i] = d_i``, the mean ``|f(x) - f(x')|`` over boundary pixels (``inf`` if none pairs)."""
    bh = r1 - r0
    bw = c1 - c0
    P = perimeter(r0, r1, c0, c1)
    e = np.zeros(8)
    for i in range(h):
        dr, dc = direction(i, h)
        s = 0.0
        n = 0
        for k in range(P):
            disc_resolved(bh, bw, dr, dc, k, e)
            if e[0] != 0:
                s += disc_term(seq_y, k, e)
                n += 1
        out[i] = s / n if n > 0 else np.inf


@njit(cache=True)
def least_index(d, h):
    """Open point decided: ties go to the lowest index, the direction closest
    to horizontal (for a constant boundary every direction gives the same
    element). A relative slack of 1e-6 keeps float noise from deciding ties.
    """
    best = 0
    for i in range(1, h):
        if d[i] < d[best] * (1.0 - 1e-6) - 1e-12:
            best = i
    return best


@njit(cache=True)
def ldd_index(r0, r1, c0, c1, seq_y, h, scratch):
    """Index of the least-discrepancy direction (ties: :func:`least_index`)."""
    discrepancy_kernel(r0, r1, c0, c1, seq_y, h, scratch)
    return least_index(scratch, h)


@njit(cache=True)
def element_entry(bh, bw, dr, dc, rr, cc):
    """``(tp, tq, a)``: interior pixel ``(rr, cc)`` of a ``bh x bw`` block (block-relative) is
    ``(1 - a)`` times the boundary at contour parameter ``tp`` plus ``a`` times it at ``tq``."""
    lo, hi = chord(0, bh, 0, bw, float(rr), float(cc), dr, dc)
    tp = param_of_point(0, bh, 0, bw, rr + lo * dr, cc + lo * dc)
    tq = param_of_point(0, bh, 0, bw, rr + hi * dr, cc + hi * dc)
    return tp, tq, -lo / (hi - lo)


@njit(cache=True)
def element_resolved(bh, bw, dr, dc, rr, cc, e):
    """:func:`element_entry` into ``e[:7]`` as ``(k0, k1, ap, k0', k1', aq, a)`` (:func:`_seq_point`)."""
    tp, tq, a = element_entry(bh, bw, dr, dc, rr, cc)
    P = 2 * (bh + bw)
    _seq_point(P, tp, e, 0)
    _seq_point(P, tq, e, 3)
    e[6] = a


@njit(cache=True)
def element_value(seq, e, ch):
    """Channel ``ch`` of the element at the pixel of a resolved entry ``e``."""
    fp = (1.0 - e[2]) * seq[int(e[0]), ch] + e[2] * seq[int(e[1]), ch]
    fq = (1.0 - e[5]) * seq[int(e[3]), ch] + e[5] * seq[int(e[4]), ch]
    return (1.0 - e[6]) * fp + e[6] * fq


@njit(cache=True)
def element_at(r0, r1, c0, c1, seq, P, dr, dc, pr, pc, out):
    """Element value at pixel ``(pr, pc)`` of the block into ``out[:3]``."""
    if pr == r0 or pr == r1 or pc == c0 or pc == c1:
        t = param_of_point(r0, r1, c0, c1, float(pr), float(pc))
        for ch in range(3):
            out[ch] = sample_seq(seq, P, t, ch)
        return
    e = np.empty(7)
    element_resolved(r1 - r0, c1 - c0, dr, dc, pr - r0, pc - c0, e)
    for ch in range(3):
        out[ch] = element_value(seq, e, ch)


@njit(cache=True)
def paint_boundary(img, r0, r1, c0, c1, seq, P):
    for k in range(P):
        r, c = pixel_at(r0, r1, c0, c1, k)
        for ch in range(3):
            img[r, c, ch] = seq[k, ch]


@njit(cache=True)
def paint_element(img, r0, r1, c0, c1, seq, P, dr, dc):
    paint_boundary(img, r0, r1, c0, c1, seq, P)
    e = np.empty(7)
    for r in range(r0 + 1, r1):
        for c in range(c0 + 1, c1):
            element_resolved(r1 - r0, c1 - c0, dr, dc, r - r0, c - c0, e)
            for ch in range(3):
                img[r, c, ch] = element_value(seq, e, ch)


# Blocks of one size share their element geometry (block-relative
# coordinates), so the painters tabulate it once per call for the level's
# regular size (its first block's; the quads' for complex blocks), with the
# same resolved entries each block would compute. Coarse levels have few
# blocks and large tables: not tabulated.
_TAB_MAX_AREA = 33 * 33


@njit(cache=True)
def geometry_tables(bh, bw, h):
    """Discrepancy and element entries of every direction of a ``bh x bw`` block.

    Returns ``(dtab, etab)``: ``dtab`` is :func:`disc_table`, ``etab[i, m]``
    the :func:`element_resolved` entry of interior pixel ``m`` (raster
    order) for direction ``i``. Both are empty when the block is larger
    than ``_TAB_MAX_AREA`` pixels.
    """
    if (bh + 1) * (bw + 1) > _TAB_MAX_AREA or bh < 1 or bw < 1:
        return np.empty((0, 0, 8)), np.empty((0, 0, 7))
    etab = np.empty((h, (bh - 1) * (bw - 1), 7))
    for i in range(h):
        dr, dc = direction(i, h)
        m = 0
        for rr in range(1, bh):
            for cc in range(1, bw):
                element_resolved(bh, bw, dr, dc, rr, cc, etab[i, m])
                m += 1
    return disc_table(bh, bw, h), etab


@njit(cache=True)
def paint_oriented(img, r0, r1, c0, c1, seq, P, sy, h, scratch, j, tbh, tbw, dtab, etab):
    """Paint the oriented element of a block from its gathered boundary; return the LDD used.

    ``j < 0``: the LDD of the boundary is found first. Blocks of the
    tabulated size ``tbh x tbw`` read the tables (:func:`geometry_tables`).
    """
    tab = r1 - r0 == tbh and c1 - c0 == tbw and etab.shape[0] > 0
    if j < 0:
        luminance_seq(seq, P, sy)
        if tab:
            discrepancies_from(sy, P, h, dtab, scratch)
            j = least_index(scratch, h)
        else:
            j = ldd_index(r0, r1, c0, c1, sy[:P], h, scratch)
    if not tab:
        dr, dc = direction(j, h)
        paint_element(img, r0, r1, c0, c1, seq, P, dr, dc)
        return j
    paint_boundary(img, r0, r1, c0, c1, seq, P)
    m = 0
    for r in range(r0 + 1, r1):
        for c in range(c0 + 1, c1):
            for ch in range(3):
                img[r, c, ch] = element_value(seq, etab[j, m], ch)
            m += 1
    return j


@njit(cache=True)
def paint_bilinear(img, r0, r1, c0, c1, values):
    ih = 1.0 / (r1 - r0)
    iw = 1.0 / (c1 - c0)
    for ch in range(3):
        v00 = values[r0, c0, ch]
        v01 = values[r0, c1, ch]
        v10 = values[r1, c0, ch]
        v11 = values[r1, c1, ch]
        for r in range(r0, r1 + 1):
            a = (r - r0) * ih
            left = v00 + a * (v10 - v00)
            right = v01 + a * (v11 - v01)
            d = (right - left) * iw
            for c in range(c0, c1 + 1):
                img[r, c, ch] = left + (c - c0) * d


@njit(cache=True)
def paint_coons(img, r0, r1, c0, c1, seq):
    """Coons patch of the block's boundary sequence: bilinear in the corners when only they are known.

    The sum of the linear interpolants between opposite sides less the
    bilinear patch of the corners; it equals the boundary on the boundary.
    """
    h = r1 - r0
    w = c1 - c0
    P = 2 * (h + w)
    for r in range(r0 + 1, r1):
        a = (r - r0) / h
        kl = (2 * w + h + (r1 - r)) % P
        kr = w + (r - r0)
        for c in range(c0 + 1, c1):
            b = (c - c0) / w
            kt = c - c0
            kb = w + h + (c1 - c)
            for ch in range(3):
                corners = ((1.0 - a) * ((1.0 - b) * seq[0, ch] + b * seq[w, ch])
                           + a * ((1.0 - b) * seq[2 * w + h, ch] + b * seq[w + h, ch]))
                img[r, c, ch] = ((1.0 - a) * seq[kt, ch] + a * seq[kb, ch]
                                 + (1.0 - b) * seq[kl, ch] + b * seq[kr, ch] - corners)
    paint_boundary(img, r0, r1, c0, c1, seq, P)


@njit(cache=True)
def side_pixels_known(mask, r0, r1, c0, c1):
    """Whether any boundary pixel of the block other than its corners is evaluated."""
    for c in range(c0 + 1, c1):
        if mask[r0, c] or mask[r1, c]:
            return True
    for r in range(r0 + 1, r1):
        if mask[r, c0] or mask[r, c1]:
            return True
    return False


@njit(cache=True)
def corners_known(mask, r0, r1, c0, c1):
    return mask[r0, c0] and mask[r0, c1] and mask[r1, c0] and mask[r1, c1]


@njit(cache=True)
def quad_corners_known(mask, r0, rm, r1, c0, cm, c1):
    """Every corner of the four quads of a block split at ``rm``, ``cm``: its corners, the cross's ends, its centre."""
    return (corners_known(mask, r0, rm, c0, cm) and corners_known(mask, rm, r1, cm, c1)
            and mask[r0, c1] and mask[rm, c1] and mask[r1, c0] and mask[r1, cm])


@njit(cache=True)
def weakly_oriented(r0s, r1s, c0s, c1s, idx, values, mask, prior, poffs, h, max_p, ratio, out):
    """``out[n]``: block ``idx[n]``'s least directional discrepancy is at least ``ratio`` times the mean one.

    The discrepancies are those of its current boundary (evaluated pixels,
    linear interpolation between them), as :func:`paint_oriented` finds its
    LDD. A boundary that is the same in every direction (texture, noise) has
    no direction for an element to follow; a constant one (mean 0) is not flagged.
    """
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    sy = np.empty(max_p)
    d = np.empty(h)
    tbh = r1s[0] - r0s[0] if r0s.size else 0
    tbw = c1s[0] - c0s[0] if r0s.size else 0
    dtab = disc_table(tbh, tbw, h) if idx.size and (tbh + 1) * (tbw + 1) <= _TAB_MAX_AREA else np.empty((0, 0, 8))
    for n in range(idx.size):
        b = idx[n]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        P = perimeter(r0, r1, c0, c1)
        gather_boundary(r0, r1, c0, c1, values, mask, prior, poffs[b], seq, known)
        luminance_seq(seq, P, sy)
        if r1 - r0 == tbh and c1 - c0 == tbw and dtab.shape[0] > 0:
            discrepancies_from(sy, P, h, dtab, d)
        else:
            discrepancy_kernel(r0, r1, c0, c1, sy[:P], h, d)
        lo = np.inf
        tot = 0.0
        k = 0
        for i in range(h):
            if np.isfinite(d[i]):
                lo = min(lo, d[i])
                tot += d[i]
                k += 1
        out[n] = k > 0 and tot > 0 and lo * k >= ratio * tot


@njit(cache=True)
def paint_level(img, r0s, r1s, c0s, c1s, kinds, ldds, poffs, prior, values, mask, h, max_p, skip, coons=False):
    """Paint every block of a level whose four corners are evaluated.

    Smooth blocks are bilinear in their corners (``coons``: the Coons patch
    of their boundary, evaluated pixels and linear interpolation between
    them along the contour, which is bilinear when only the corners are
    known); edge and lazy blocks get the
    oriented element of their current boundary (lazy blocks keep the LDD
    stored in ``ldds``; edge blocks use the LDD of their current boundary).
    Blocks with ``skip`` set are covered by a finer level and not painted.
    Returns the number of blocks painted.
    """
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    sy = np.empty(max_p)
    scratch = np.empty(h)
    tbh = r1s[0] - r0s[0] if r0s.size else 0
    tbw = c1s[0] - c0s[0] if r0s.size else 0
    dtab, etab = geometry_tables(tbh, tbw, h)
    n = 0
    for b in range(r0s.size):
        if skip[b]:
            continue
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        if not corners_known(mask, r0, r1, c0, c1):
            continue
        n += 1
        if kinds[b] == 0:
            # the Coons patch of a boundary known only at its corners is the bilinear patch: count first
            if not coons or r1 - r0 < 2 or c1 - c0 < 2 or not side_pixels_known(mask, r0, r1, c0, c1):
                paint_bilinear(img, r0, r1, c0, c1, values)
            else:
                gather_boundary(r0, r1, c0, c1, values, mask, prior, poffs[b], seq, known)
                paint_coons(img, r0, r1, c0, c1, seq)
            continue
        P = perimeter(r0, r1, c0, c1)
        nk = gather_boundary(r0, r1, c0, c1, values, mask, prior, poffs[b], seq, known)
        j = paint_oriented(img, r0, r1, c0, c1, seq, P, sy, h, scratch, ldds[b], tbh, tbw, dtab, etab)
        if nk == P:
            ldds[b] = j  # a fully evaluated boundary never changes: cache its LDD
    return n


@njit(cache=True)
def covered(r0s, r1s, c0s, c1s, parent, mask, nchild, out):
    """``out[p]``: every child of parent block ``p`` has its corners evaluated (it is painted over ``p``)."""
    cnt = np.zeros(nchild.size, np.int64)
    for b in range(r0s.size):
        if corners_known(mask, r0s[b], r1s[b], c0s[b], c1s[b]):
            cnt[parent[b]] += 1
    for p in range(nchild.size):
        out[p] = cnt[p] == nchild[p]


@njit(cache=True)
def predict_points(r0s, r1s, c0s, c1s, ldds, poffs, prior, values, mask, h, max_p, blk, prs, pcs, out, out_ldd):
    """Element prediction of block ``blk[i]`` at pixel ``(prs[i], pcs[i])``; the LDD used goes to ``out_ldd[i]``."""
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    sy = np.empty(max_p)
    scratch = np.empty(h)
    tmp = np.empty(3)
    last = -1
    dr = 1.0
    dc = 0.0
    P = 0
    j = 0
    for i in range(blk.size):
        b = blk[i]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        if b != last:
            P = perimeter(r0, r1, c0, c1)
            gather_boundary(r0, r1, c0, c1, values, mask, prior, poffs[b], seq, known)
            j = ldds[b]
            if j < 0:
                luminance_seq(seq, P, sy)
                j = ldd_index(r0, r1, c0, c1, sy[:P], h, scratch)
            dr, dc = direction(j, h)
            last = b
        element_at(r0, r1, c0, c1, seq, P, dr, dc, prs[i], pcs[i], tmp)
        for ch in range(3):
            out[i, ch] = tmp[ch]
        out_ldd[i] = j


@njit(cache=True)
def zero_order_kernel(y, P, tc, binary, min_range=0.0):
    """Transitions of the boundary luminance ``y[:P]``.

    A filtered range ``max - min`` not above ``min_range`` (the noise level,
    see ``DCMSampler``'s ``noise_k``) also means no transitions.

    Returns ``(n_changes, k0, k1, tb)``: the number of 0/1 changes around the
    cyclic binarized boundary, the first and last pixel of the 1-span when
    there is exactly one span (two transition points), and the threshold.
    """
    mx = -np.inf
    mn = np.inf
    for k in range(P):
        f = 0.25 * y[(k - 1) % P] + 0.5 * y[k] + 0.25 * y[(k + 1) % P]
        binary[k] = f  # filtered values, used only by this test (Section 4.3)
        mx = max(mx, f)
        mn = min(mn, f)
    tb = 0.5 * (mx + mn)
    # Open point decided: a boundary whose filtered contrast does not exceed tc
    # carries no edge, only noise or shading; it has no transitions.
    if mx + mn <= 0.0 or (mx - mn) / (mx + mn) <= tc or (mx - mn) <= min_range:
        return 0, -1, -1, tb
    # Ties with tb go to the majority class. An isolated one-pixel span that
    # sets the extreme puts both its filtered neighbours exactly on tb
    # (0.25 a + 0.75 b either way); float rounding must not decide whether
    # the median filter sees one pixel or three.
    eps = 1e-6 * (abs(mx) + abs(mn))
    above = 0
    below = 0
    for k in range(P):
        if binary[k] > tb + eps:
            above += 1
        elif binary[k] < tb - eps:
            below += 1
    tie = above > below
    bits = np.empty(P, np.bool_)
    for k in range(P):
        f = binary[k]
        bits[k] = f > tb + eps or (abs(f - tb) <= eps and tie)
    # length-3 median of a binary sequence = majority vote; removes 1-pixel spans
    med = np.empty(P, np.bool_)
    for k in range(P):
        s = int(bits[(k - 1) % P]) + int(bits[k]) + int(bits[(k + 1) % P])
        med[k] = s >= 2
    changes = 0
    k0 = -1
    k1 = -1
    for k in range(P):
        a = med[k]
        b = med[(k + 1) % P]
        if a != b:
            changes += 1
            if b:
                k0 = (k + 1) % P
            else:
                k1 = k
    if changes != 2:
        k0 = -1
        k1 = -1
    return changes, k0, k1, tb


@njit(cache=True)
def crossing(y0, y1, tb):
    """Fraction in ``[0, 1]`` from a 0-pixel (``y0``) to a 1-pixel (``y1``) where luminance crosses ``tb``."""
    d = y1 - y0
    if d <= 0.0:
        return 0.5
    return min(max((tb - y0) / d, 0.0), 1.0)


@njit(cache=True)
def object_kernel(r0, r1, c0, c1, ids, mask):
    """True when the evaluated boundary pixels show at most two ids in at most two spans."""
    P = perimeter(r0, r1, c0, c1)
    first_id = np.uint32(0)
    prev = np.uint32(0)
    have = False
    a = np.uint32(0)
    b = np.uint32(0)
    nd = 0
    changes = 0
    for k in range(P):
        r, c = pixel_at(r0, r1, c0, c1, k)
        if not mask[r, c]:
            continue
        v = ids[r, c]
        if not have:
            first_id = v
            have = True
        elif v != prev:
            changes += 1
        prev = v
        if nd == 0:
            a = v
            nd = 1
        elif nd == 1 and v != a:
            b = v
            nd = 2
        elif nd == 2 and v != a and v != b:
            return False
    if have and prev != first_id:
        changes += 1  # cyclic wrap
    return changes <= 2


@njit(cache=True)
def simplicity_batch(r0s, r1s, c0s, c1s, idx, values, mask, ids, use_ids, zero_on, tc, max_p,
                     fail_zero, fail_obj, nchg, x0r, x0c, x1r, x1c, t0s, t1s, tbs, sig, noise_k):
    """Zero-order and object tests of blocks ``idx``; transition points for the first-order test.

    The zero-order test runs on the evaluated boundary pixels in contour
    order (decision: at spacing 2, interpolated pixels would widen a
    one-sample noise span to three pixels and defeat the median filter; on
    a fully evaluated boundary this is the paper's test exactly).
    ``x0*, x1*`` are the end pixels of the 1-span and ``t0s, t1s`` the contour
    parameters midway to their evaluated 0-neighbours. ``sig`` is the
    luminance standard error per pixel (0 = exact); the pooled boundary noise
    sets the test's minimum range ``noise_k * sqrt(2 mean sig^2)``.
    """
    pos = np.empty(max_p, np.int64)
    sy = np.empty(max_p)
    work = np.empty(max_p)
    for i in range(idx.size):
        b = idx[i]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        P = perimeter(r0, r1, c0, c1)
        m = 0
        s2 = 0.0
        for k in range(P):
            r, c = pixel_at(r0, r1, c0, c1, k)
            if mask[r, c]:
                pos[m] = k
                sy[m] = _LR * values[r, c, 0] + _LG * values[r, c, 1] + _LB * values[r, c, 2]
                s2 += sig[r, c] * sig[r, c]
                m += 1
        min_range = noise_k * np.sqrt(2.0 * s2 / max(m, 1))
        n, k0, k1, tb = zero_order_kernel(sy, m, tc, work, min_range)
        nchg[i] = n
        tbs[i] = tb
        fail_zero[i] = zero_on and n > 2
        if n == 2:
            a = pos[(k0 - 1) % m]
            bb = pos[k0]
            t0s[i] = (0.5 * (a + bb + (P if bb < a else 0))) % P
            a = pos[k1]
            bb = pos[(k1 + 1) % m]
            t1s[i] = (0.5 * (a + bb + (P if bb < a else 0))) % P
            x0r[i], x0c[i] = pixel_at(r0, r1, c0, c1, pos[k0])
            x1r[i], x1c[i] = pixel_at(r0, r1, c0, c1, pos[k1])
        else:
            x0r[i] = x0c[i] = x1r[i] = x1c[i] = -1
            t0s[i] = t1s[i] = -1.0
        fail_obj[i] = use_ids and not object_kernel(r0, r1, c0, c1, ids, mask)


@njit(cache=True)
def boundary_crossings(r0s, r1s, c0s, c1s, blk, center, tb, values, mask, max_p, fr, fc):
    """Sub-pixel transition points on the boundary, near contour parameter ``center[e]``.

    Where the raw luminance crosses ``tb`` between two neighbouring boundary
    pixels, linearly interpolated; the crossing nearest to ``center`` within
    two pixels wins, else ``center`` itself.
    """
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    sy = np.empty(max_p)
    prior = np.zeros((1, 3))
    for e in range(blk.size):
        b = blk[e]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        P = perimeter(r0, r1, c0, c1)
        gather_boundary(r0, r1, c0, c1, values, mask, prior, -1, seq, known)
        luminance_seq(seq, P, sy)
        best = center[e]
        bestd = np.inf
        k_lo = int(np.floor(center[e])) - 2
        for k in range(k_lo, k_lo + 5):
            ya = sy[k % P]
            yb = sy[(k + 1) % P]
            if ya == yb or (ya - tb[e]) * (yb - tb[e]) > 0:
                continue
            t = k + (tb[e] - ya) / (yb - ya)
            d = abs(t - center[e])
            if d < bestd:
                bestd = d
                best = t
        k = int(np.floor(best))
        a = best - k
        ar, ac = pixel_at(r0, r1, c0, c1, k % P)
        br, bc = pixel_at(r0, r1, c0, c1, (k + 1) % P)
        fr[e] = ar + a * (br - ar)
        fc[e] = ac + a * (bc - ac)


@njit(cache=True)
def inner_start(r0, r1, c0, c1, pr, pc):
    """Index, on the inner layer of the block, of the inner pixel next to boundary pixel ``(pr, pc)``."""
    ir0, ir1, ic0, ic1 = r0 + 1, r1 - 1, c0 + 1, c1 - 1
    qr = min(max(pr, ir0), ir1)
    qc = min(max(pc, ic0), ic1)
    return int(np.rint(param_of_point(ir0, ir1, ic0, ic1, float(qr), float(qc)))) % perimeter(ir0, ir1, ic0, ic1)


@njit(cache=True)
def segment_pixels(r0s, r1s, c0s, c1s, blk, start, j, W, out):
    """Flat indices of the inner-layer segment ``start - j .. start + j`` of every end; returns the count."""
    n = 0
    for e in range(blk.size):
        b = blk[e]
        ir0, ir1, ic0, ic1 = r0s[b] + 1, r1s[b] - 1, c0s[b] + 1, c1s[b] - 1
        Pi = perimeter(ir0, ir1, ic0, ic1)
        for d in range(-j, j + 1):
            r, c = pixel_at(ir0, ir1, ic0, ic1, (start[e] + d) % Pi)
            out[n] = r * W + c
            n += 1
    return n


@njit(cache=True)
def segment_transition(r0s, r1s, c0s, c1s, blk, start, j, tb, values, found, fr, fc):
    """Look for the transition nearest to ``start`` on each end's segment of half-length ``j``.

    The segment is binarized with the block's ``tb`` and median-filtered
    (length 3, ends replicated) as in the zero-order test. ``found[e]`` is
    set with the sub-pixel transition point (where the luminance crosses
    ``tb`` between the transition's 1-pixel and 0-pixel) in ``(fr[e], fc[e])``.
    """
    L = 2 * j + 1
    bits = np.empty(L, np.bool_)
    med = np.empty(L, np.bool_)
    rr = np.empty(L, np.int64)
    cc = np.empty(L, np.int64)
    for e in range(blk.size):
        if found[e]:
            continue
        b = blk[e]
        ir0, ir1, ic0, ic1 = r0s[b] + 1, r1s[b] - 1, c0s[b] + 1, c1s[b] - 1
        Pi = perimeter(ir0, ir1, ic0, ic1)
        for d in range(L):
            r, c = pixel_at(ir0, ir1, ic0, ic1, (start[e] + d - j) % Pi)
            rr[d] = r
            cc[d] = c
            y = _LR * values[r, c, 0] + _LG * values[r, c, 1] + _LB * values[r, c, 2]
            bits[d] = y > tb[e]
        for d in range(L):
            s = int(bits[max(d - 1, 0)]) + int(bits[d]) + int(bits[min(d + 1, L - 1)])
            med[d] = s >= 2
        best = -1
        zero = -1
        bestdist = L + 1
        for d in range(L - 1):
            if med[d] != med[d + 1]:
                one = d if med[d] else d + 1
                dist = abs(one - j)
                if dist < bestdist:
                    bestdist = dist
                    best = one
                    zero = d + 1 if med[d] else d
        if best >= 0:
            found[e] = True
            y1 = _LR * values[rr[best], cc[best], 0] + _LG * values[rr[best], cc[best], 1] + _LB * values[rr[best], cc[best], 2]
            y0 = _LR * values[rr[zero], cc[zero], 0] + _LG * values[rr[zero], cc[zero], 1] + _LB * values[rr[zero], cc[zero], 2]
            a = crossing(y0, y1, tb[e])
            fr[e] = rr[zero] + a * (rr[best] - rr[zero])
            fc[e] = cc[zero] + a * (cc[best] - cc[zero])


@njit(cache=True)
def inner_start_batch(r0s, r1s, c0s, c1s, blk, xr, xc, out):
    for e in range(blk.size):
        b = blk[e]
        out[e] = inner_start(r0s[b], r1s[b], c0s[b], c1s[b], xr[e], xc[e])


@njit(cache=True)
def new_pixels(flat, mask_flat, seen):
    """Distinct entries of ``flat`` not set in ``mask_flat``, in first-seen order (``seen`` is scratch, left clear)."""
    out = np.empty(flat.size, np.int64)
    n = 0
    for i in range(flat.size):
        f = flat[i]
        if not mask_flat[f] and not seen[f]:
            seen[f] = True
            out[n] = f
            n += 1
    for i in range(n):
        seen[out[i]] = False
    return out[:n]


@njit(cache=True)
def paint_split(img, r0s, r1s, c0s, c1s, kinds, cplx, skip, half, values, mask, h, max_p):
    """Paint complex edge blocks as their quads once the quads' corners are evaluated.

    Fig. 9 (e)-(h) spreads a complex block's evaluations over the boundaries
    of its quads (the inner cross). "We always incorporate the newly
    evaluated pixels into the DCM" (Section 4.4): each quad gets the
    oriented element of its own boundary, its unevaluated pixels linearly
    interpolated along it from the evaluated ones (Section 5). Decision: no
    prior from the block's element here; with the cross at the boundary's
    spacing the evaluated pixels alone pin every quad side (measured on the
    built-in scenes the prior form is within 1 % either way). Quads split at
    ``r0 + half`` and ``c0 + half`` like :func:`dcm.blocks.quad_level`.
    Returns the number of blocks painted this way.
    """
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    sy = np.empty(max_p)
    scratch = np.empty(h)
    noprior = np.zeros((1, 3))
    dtab, etab = geometry_tables(half, half, h)
    n = 0
    for b in range(r0s.size):
        if skip[b] or kinds[b] == 0 or not cplx[b]:
            continue
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        rm = r0 + half if r0 + half < r1 else r1
        cm = c0 + half if c0 + half < c1 else c1
        if rm == r1 and cm == c1:
            continue
        if not quad_corners_known(mask, r0, rm, r1, c0, cm, c1):
            continue
        n += 1
        for qi in range(2):
            qa = r0 if qi == 0 else rm
            qb = rm if qi == 0 else r1
            if qa == qb:
                continue
            for qj in range(2):
                qc = c0 if qj == 0 else cm
                qd = cm if qj == 0 else c1
                if qc == qd:
                    continue
                P = perimeter(qa, qb, qc, qd)
                gather_boundary(qa, qb, qc, qd, values, mask, noprior, -1, seq, known)
                paint_oriented(img, qa, qb, qc, qd, seq, P, sy, h, scratch, -1, half, half, dtab, etab)
    return n


@njit(cache=True)
def paint_smooth_quads(img, r0s, r1s, c0s, c1s, idx, half, values, mask, max_p):
    """Paint smooth blocks ``idx`` as their quads once the quads' corners are evaluated (``early_smooth``).

    Each quad is the Coons patch of its own boundary (bilinear in its
    corners when nothing else on it is evaluated), as the next iteration
    paints the quads of a smooth block. Quads split at ``r0 + half`` and
    ``c0 + half`` like :func:`dcm.blocks.quad_level`. Returns the number of
    blocks painted this way.
    """
    seq = np.empty((max_p, 3))
    known = np.empty(max_p, np.bool_)
    noprior = np.zeros((1, 3))
    n = 0
    for i in range(idx.size):
        b = idx[i]
        r0, r1, c0, c1 = r0s[b], r1s[b], c0s[b], c1s[b]
        rm = r0 + half if r0 + half < r1 else r1
        cm = c0 + half if c0 + half < c1 else c1
        if rm == r1 and cm == c1:
            continue
        if not quad_corners_known(mask, r0, rm, r1, c0, cm, c1):
            continue
        n += 1
        for qi in range(2):
            qa = r0 if qi == 0 else rm
            qb = rm if qi == 0 else r1
            if qa == qb:
                continue
            for qj in range(2):
                qc = c0 if qj == 0 else cm
                qd = cm if qj == 0 else c1
                if qc == qd:
                    continue
                if qb - qa < 2 or qd - qc < 2 or not side_pixels_known(mask, qa, qb, qc, qd):
                    paint_bilinear(img, qa, qb, qc, qd, values)
                else:
                    gather_boundary(qa, qb, qc, qd, values, mask, noprior, -1, seq, known)
                    paint_coons(img, qa, qb, qc, qd, seq)
    return n
