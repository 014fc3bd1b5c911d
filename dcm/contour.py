"""Block contours: boundary pixel order and boundary values with interpolation along the contour.

A block is the closed pixel rectangle ``[r0, r1] x [c0, c1]`` (``r1 > r0``,
``c1 > c0``). Its contour runs clockwise from the top-left corner: top row
left to right, right column downwards, bottom row right to left, left column
upwards; boundary pixel ``k`` sits at contour parameter ``t = k``, so the
perimeter holds ``P = 2 (h + w)`` pixels with ``h = r1 - r0``, ``w = c1 - c0``.
"""

from __future__ import annotations

import numpy as np

from oracle.stats import LUMA_709

from . import _kernels as K

__all__ = ["LUMA", "boundary_pixels", "boundary_values"]

#: Rec. 709 luminance weights used by every DCM test.
LUMA = LUMA_709


def boundary_pixels(r0, r1, c0, c1):
    """Rows and columns of a block's boundary pixels in contour order.

    Parameters
    ----------
    r0, r1, c0, c1 : int
        Closed pixel bounds of the block, ``r1 > r0`` and ``c1 > c0``.

    Returns
    -------
    rows, cols : (P,) int ndarray
    """
    if r1 <= r0 or c1 <= c0:
        raise ValueError(f"block bounds must satisfy r1 > r0 and c1 > c0, got {(r0, r1, c0, c1)}")
    P = 2 * ((r1 - r0) + (c1 - c0))
    rc = np.array([K.pixel_at(r0, r1, c0, c1, k) for k in range(P)], dtype=np.intp)
    return rc[:, 0], rc[:, 1]


def boundary_values(values, mask, r0, r1, c0, c1):
    """Boundary RGB of a block: evaluated pixels kept, the rest interpolated along the contour.

    Parameters
    ----------
    values : (H, W, 3) float32 ndarray
    mask : (H, W) bool ndarray
        Which pixels of ``values`` are evaluated.
    r0, r1, c0, c1 : int

    Returns
    -------
    seq : (P, 3) float32 ndarray
    """
    P = 2 * ((r1 - r0) + (c1 - c0))
    out = np.zeros((P, 3), np.float32)
    known = np.zeros(P, np.bool_)
    K.gather_boundary(r0, r1, c0, c1, np.ascontiguousarray(values, np.float32),
                      np.ascontiguousarray(mask, np.bool_), np.zeros((1, 3), np.float32), -1, out, known)
    return out
