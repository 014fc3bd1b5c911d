"""Luminance/chroma (Y, RY, BY) OpenEXR images to RGB, as OpenEXR's ``RgbaInputFile`` does it (``ImfRgbaYca``).

Such a file stores luminance ``Y = yw . (R, G, B)`` at every pixel and the
chroma ``RY = (R - Y) / Y`` and ``BY = (B - Y) / Y`` at every second pixel of
every second row (pixels whose absolute column and row are even). Neither
the OpenEXR Python bindings (they return the raw channels) nor OpenImageIO
(it refuses subsampled channels) convert them, so this module follows the
library's C++ reader:

1. chroma is filtered back up, columns then rows, with OpenEXR's fixed
   27-tap windowed-sinc interpolation filter (stored samples are kept, the
   missing ones are interpolated; past the image edge the nearest stored
   sample is repeated);
2. ``R = (RY + 1) Y``, ``B = (BY + 1) Y``, ``G = (Y - yw_R R - yw_B B) / yw_G``,
   and ``R = G = B = Y`` where both chroma values are 0 (grey stays exact);
3. a pixel far more saturated than its four diagonal neighbours is
   desaturated, keeping its luminance (``fixSaturation``), which removes the
   coloured fringes that chroma interpolation leaves at sharp edges.

The weights ``yw`` are the luminance row of the RGB-to-XYZ matrix of the
file's ``chromaticities`` attribute, Rec. 709 primaries and D65 white when it
has none. The result is RGB in those primaries, as the C++ reader returns it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["REC709_CHROMATICITIES", "luminance_weights", "upsample_chroma", "fix_saturation", "yca_to_rgb"]

#: Red, green, blue and white (x, y) of Rec. ITU-R BT.709, OpenEXR's default chromaticities.
REC709_CHROMATICITIES = (0.64, 0.33, 0.30, 0.60, 0.15, 0.06, 0.3127, 0.3290)

# OpenEXR's chroma reconstruction filter: the weights of the stored samples 1, 3, ..., 13 pixels away
# on either side of a missing one (ImfRgbaYca.cpp, reconstructChromaHoriz / reconstructChromaVert).
_TAPS = np.array([0.627123, -0.186077, 0.087929, -0.043159, 0.019597, -0.007540, 0.002128])


def luminance_weights(chromaticities=None):
    """The RGB-to-Y weights of a set of chromaticities (OpenEXR's ``computeYw``), summing to 1.

    Parameters
    ----------
    chromaticities : sequence of 8 float, optional
        ``(red x, red y, green x, green y, blue x, blue y, white x, white y)``;
        default :data:`REC709_CHROMATICITIES`.

    Returns
    -------
    yw : (3,) float64 ndarray
    """
    c = np.asarray(REC709_CHROMATICITIES if chromaticities is None else chromaticities, dtype=np.float64)
    if c.shape != (8,) or not np.isfinite(c).all() or not c[7] > 0:
        raise ValueError(f"chromaticities must be 8 finite numbers with a positive white y, got {chromaticities!r}")
    # Columns: the primaries' XYZ up to a scale each, (x, y, 1 - x - y); the scales make R = G = B = 1 white.
    xyz = np.stack([c[0:6:2], c[1:6:2], 1 - c[0:6:2] - c[1:6:2]])
    white = np.array([c[6] / c[7], 1.0, (1 - c[6] - c[7]) / c[7]])
    try:
        scale = np.linalg.solve(xyz, white)
    except np.linalg.LinAlgError:
        raise ValueError(f"chromaticities: the primaries are collinear, got {chromaticities!r}") from None
    y_row = xyz[1] * scale
    return y_row / y_row.sum()


def _upsample_axis(sub, n, offset, axis):
    """Stored samples at positions ``offset, offset + 2, ...`` of ``n``; the others interpolated."""
    sub = np.moveaxis(np.asarray(sub, dtype=np.float32), axis, 0)
    m = sub.shape[0]
    out = np.empty((n,) + sub.shape[1:], dtype=np.float32)
    out[offset::2] = sub[: len(range(offset, n, 2))]
    # Missing position p lies between stored samples k = (p - offset - 1) // 2 and k + 1.
    missing = np.arange(1 - offset, n, 2)
    if missing.size:
        k = (missing - offset - 1) // 2
        acc = np.zeros((missing.size,) + sub.shape[1:], dtype=np.float64)
        for j, w in enumerate(_TAPS):
            left = np.clip(k - j, 0, m - 1)
            right = np.clip(k + 1 + j, 0, m - 1)
            acc += w * (sub[left].astype(np.float64) + sub[right].astype(np.float64))
        out[missing] = acc.astype(np.float32)
    return np.moveaxis(out, 0, axis)


def upsample_chroma(sub, shape, *, origin=(0, 0)):
    """A 2x2-subsampled chroma channel filtered back up to full resolution.

    Parameters
    ----------
    sub : (m, n) ndarray
        The stored samples, at the pixels whose absolute row and column are even.
    shape : (int, int)
        Full ``(rows, cols)``.
    origin : (int, int), optional
        Absolute ``(row, col)`` of the first pixel (the data window's minimum).

    Returns
    -------
    full : (rows, cols) float32 ndarray
    """
    rows, cols = shape
    r0, c0 = origin[0] % 2, origin[1] % 2
    expected = (len(range(r0, rows, 2)), len(range(c0, cols, 2)))
    sub = np.asarray(sub)
    if sub.shape != expected:
        raise ValueError(f"sub must have shape {expected} for a {rows}x{cols} image, got {sub.shape}")
    return _upsample_axis(_upsample_axis(sub, cols, c0, axis=1), rows, r0, axis=0)


def _saturation(rgb):
    hi = rgb.max(axis=-1)
    lo = rgb.min(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(hi > 0, 1 - lo / np.where(hi > 0, hi, 1), 0.0)


def fix_saturation(rgb, yw):
    """Desaturate pixels much more saturated than their diagonal neighbours, keeping luminance (``fixSaturation``).

    Parameters
    ----------
    rgb : (M, N, 3) ndarray
    yw : (3,) ndarray
        Luminance weights.

    Returns
    -------
    fixed : (M, N, 3) float32 ndarray
    """
    rgb = np.asarray(rgb, dtype=np.float32)
    s = _saturation(rgb.astype(np.float64))
    p = np.pad(s, 1, mode="edge")
    s_mean = np.minimum(1.0, 0.25 * (p[:-2, :-2] + p[:-2, 2:] + p[2:, :-2] + p[2:, 2:]))
    s_max = np.minimum(1.0, 1 - (1 - s_mean) * 0.25)
    fix = (s > s_mean) & (s > s_max)
    out = rgb.copy()
    if fix.any():
        px = rgb[fix].astype(np.float64)
        f = (s_max[fix] / s[fix])[:, None]
        hi = px.max(axis=-1, keepdims=True)
        new = np.maximum(hi - (hi - px) * f, 0.0)
        y_in, y_out = px @ yw, new @ yw
        ratio = np.where(y_out > 0, y_in / np.where(y_out > 0, y_out, 1), 1.0)
        out[fix] = (new * ratio[:, None]).astype(np.float32)
    return out


def yca_to_rgb(y, ry, by, *, chromaticities=None, origin=(0, 0)):
    """RGB from a luminance/chroma image (module docstring).

    Parameters
    ----------
    y : (M, N) ndarray
        Luminance.
    ry, by : (m, n) ndarray
        Chroma, subsampled 2x2 (``m = ceil(M / 2)`` for an even origin), or
        (M, N) when stored at full resolution (then used as they are).
    chromaticities : sequence of 8 float, optional
        The file's ``chromaticities`` attribute; default Rec. 709.
    origin : (int, int), optional
        Absolute ``(row, col)`` of the first pixel (the data window's minimum).

    Returns
    -------
    rgb : (M, N, 3) float32 ndarray
        In the primaries of ``chromaticities``.
    """
    y = np.asarray(y)
    if y.ndim != 2:
        raise ValueError(f"y must be an (M, N) image, got shape {y.shape}")
    yw = luminance_weights(chromaticities)
    lum = y.astype(np.float32)
    full = np.shape(ry) == y.shape and np.shape(by) == y.shape
    cr = np.asarray(ry, np.float32) if full else upsample_chroma(ry, y.shape, origin=origin)
    cb = np.asarray(by, np.float32) if full else upsample_chroma(by, y.shape, origin=origin)
    r = (cr + 1) * lum
    b = (cb + 1) * lum
    g = (lum - r * np.float32(yw[0]) - b * np.float32(yw[2])) / np.float32(yw[1])
    grey = (cr == 0) & (cb == 0)
    rgb = np.stack([np.where(grey, lum, r), np.where(grey, lum, g), np.where(grey, lum, b)], axis=-1)
    return fix_saturation(rgb, yw)
