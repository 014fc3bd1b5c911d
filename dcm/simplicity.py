"""Block simplicity tests: zero-order, first-order and object test (Section 4.3).

Each test assumes a block is crossed by at most one edge and looks for a
contradiction on its boundary: the zero-order and object tests read the
evaluated boundary pixels in contour order, the first-order test the
transition points and inner-layer evaluations (the batched kernels are in
:mod:`dcm._kernels`; these are the same rules on plain sequences).
"""

from __future__ import annotations

import numpy as np

from . import _kernels as K

__all__ = ["zero_order", "object_test", "line_angle", "tangent_difference"]


def line_angle(dr, dc):
    """Angle in ``[0, pi)`` of the line with step ``(dr, dc)``, same convention as :mod:`dcm.ldd`."""
    return float(np.mod(np.arctan2(-dr, dc), np.pi))


def _angle_gap(a, b):
    d = np.mod(np.abs(a - b), np.pi)
    return np.minimum(d, np.pi - d)


def tangent_difference(x0, x0p, x1, x1p):
    """First-order tangent difference ``m01 = max(|a0 - a01|, |a1 - a01|)`` of lines, modulo pi.

    Parameters
    ----------
    x0, x1 : (2,) or (n, 2) array_like
        Boundary transition points (row, column).
    x0p, x1p : (2,) or (n, 2) array_like
        Matching inner-layer transition points; rows of NaN mark a tangent
        that was not found (that end then does not contribute).

    Returns
    -------
    m01 : float or (n,) ndarray
        Radians; 0 where neither tangent was found.
    """
    x0, x0p, x1, x1p = (np.asarray(v, np.float64) for v in (x0, x0p, x1, x1p))
    a01 = np.mod(np.arctan2(-(x1[..., 0] - x0[..., 0]), x1[..., 1] - x0[..., 1]), np.pi)
    a0 = np.mod(np.arctan2(-(x0p[..., 0] - x0[..., 0]), x0p[..., 1] - x0[..., 1]), np.pi)
    a1 = np.mod(np.arctan2(-(x1p[..., 0] - x1[..., 0]), x1p[..., 1] - x1[..., 1]), np.pi)
    g0 = np.where(np.isnan(a0), 0.0, _angle_gap(a0, a01))
    g1 = np.where(np.isnan(a1), 0.0, _angle_gap(a1, a01))
    return np.maximum(g0, g1)


def zero_order(boundary_y, *, tc=0.05, min_range=0.0):
    """Zero-order test on a cyclic boundary luminance sequence.

    Parameters
    ----------
    boundary_y : (P,) ndarray
        Boundary luminance in contour order.
    tc : float, optional
        Minimum filtered contrast ``(max - min) / (max + min)`` for the
        boundary to carry an edge at all.
    min_range : float, optional
        Minimum filtered range ``max - min`` (the noise level; 0 = the paper's test).

    Returns
    -------
    n_transitions : int
        Even; the block fails when it exceeds 2.
    span : tuple of int or None
        Contour indices of the first and last pixel of the 1-span when
        ``n_transitions == 2``.
    tb : float
        The binarization threshold ``(max + min) / 2`` of the filtered sequence.
    """
    y = np.ascontiguousarray(boundary_y, np.float64)
    if y.ndim != 1 or y.size < 3:
        raise ValueError(f"boundary_y must be a 1-D sequence of at least 3 values, got shape {y.shape}")
    n, k0, k1, tb = K.zero_order_kernel(y, y.size, float(tc), np.empty(y.size), float(min_range))
    return int(n), ((int(k0), int(k1)) if n == 2 else None), float(tb)


def object_test(ids):
    """Object test on the ids of a block's evaluated boundary pixels in contour order.

    Parameters
    ----------
    ids : (n,) integer ndarray

    Returns
    -------
    passed : bool
        At most two distinct ids forming at most two cyclic spans.
    """
    ids = np.asarray(ids)
    if ids.ndim != 1:
        raise ValueError(f"ids must be 1-D, got shape {ids.shape}")
    if ids.size == 0:
        return True
    changes = int(np.count_nonzero(ids != np.roll(ids, -1)))
    return np.unique(ids).size <= 2 and changes <= 2
