"""Oriented finite elements on edge blocks, bilinear patches on smooth blocks, and level painting (Section 3.3).

The element of an edge block, for a pixel ``x`` inside it: the line through
``x`` along the least-discrepancy direction meets the contour at ``p`` and
``q``; ``f(p)`` and ``f(q)`` are interpolated along the contour, and ``f(x)``
is the linear interpolation between them by distance. This is the paper's
quadrilateral elements with scanlines rotated to the LDD, written per pixel.
"""

from __future__ import annotations

import numpy as np

from . import _kernels as K

__all__ = ["SMOOTH", "EDGE", "LAZY", "element_image", "bilinear_image", "coons_image"]

#: block kinds stored in the level tables
SMOOTH, EDGE, LAZY = 0, 1, 2


def _block_arrays(shape, r0, r1, c0, c1):
    H, W = shape
    if not (0 <= r0 < r1 < H and 0 <= c0 < c1 < W):
        raise ValueError(f"block {(r0, r1, c0, c1)} must satisfy 0 <= r0 < r1 < {H} and 0 <= c0 < c1 < {W}")
    a = lambda v: np.array([v], np.int32)  # noqa: E731
    return a(r0), a(r1), a(c0), a(c1)


def element_image(values, mask, r0, r1, c0, c1, *, ldd=None, h=8):
    """The oriented element of one block painted over a copy of ``values``.

    Parameters
    ----------
    values : (H, W, 3) float32 ndarray
        Evaluated radiance (other entries ignored).
    mask : (H, W) bool ndarray
        Evaluated pixels; the block's four corners must be among them.
    r0, r1, c0, c1 : int
        Closed pixel bounds of the block.
    ldd : int, optional
        Direction index; default: the least-discrepancy direction of the boundary.
    h : int, optional
        Number of directions.

    Returns
    -------
    image : (H, W, 3) float32 ndarray
    """
    values = np.ascontiguousarray(values, np.float32)
    mask = np.ascontiguousarray(mask, np.bool_)
    arr = _block_arrays(values.shape[:2], r0, r1, c0, c1)
    img = values.copy()
    P = 2 * ((r1 - r0) + (c1 - c0))
    K.paint_level(img, *arr, np.array([EDGE], np.int8), np.array([-1 if ldd is None else ldd], np.int8),
                  np.array([-1], np.int32), np.zeros((1, 3), np.float32), values, mask, int(h), P,
                  np.zeros(1, np.bool_))
    return img


def bilinear_image(values, mask, r0, r1, c0, c1, *, coons=False):
    """Bilinear patch of one smooth block from its corners, painted over a copy of ``values``.

    With ``coons=True`` the block gets the Coons patch of its boundary
    instead: the linear interpolants between opposite sides, less the
    bilinear patch of the corners, from the evaluated boundary pixels and
    linear interpolation between them along the contour. It is the bilinear
    patch when only the corners are evaluated, and reproduces any function
    linear along rows or along columns from its boundary.
    """
    values = np.ascontiguousarray(values, np.float32)
    arr = _block_arrays(values.shape[:2], r0, r1, c0, c1)
    img = values.copy()
    P = 2 * ((r1 - r0) + (c1 - c0))
    K.paint_level(img, *arr, np.array([SMOOTH], np.int8), np.array([-1], np.int8), np.array([-1], np.int32),
                  np.zeros((1, 3), np.float32), values, np.ascontiguousarray(mask, np.bool_), 8, P,
                  np.zeros(1, np.bool_), bool(coons))
    return img


def coons_image(values, mask, r0, r1, c0, c1):
    """The Coons patch of one smooth block's boundary; see :func:`bilinear_image`."""
    return bilinear_image(values, mask, r0, r1, c0, c1, coons=True)
