"""The one tone map: linear radiance to display sRGB, for the metrics, the figures, the report and ``inspect``.

1. Exposure (:func:`exposure_scale`): one multiplier per scene, ``1 / Y99``,
   where ``Y99`` is the 99th percentile of the **reference's** Rec. 709
   luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` (:func:`luminance`). About
   1% of the reference's pixels are brighter than white, and a bright lamp
   cannot darken the whole picture the way a max or mean normalization would.
   Pass the same exposure to every image that is compared with the reference.
2. Encoding (:func:`tonemap`): clip the exposed radiance to [0, 1], then the
   sRGB OETF of IEC 61966-2-1 (:func:`srgb_encode`). PSNR and SSIM are
   computed on exactly this float image; :func:`srgb8` rounds it to 8 bits
   for PNGs.

NaN shows black, +Inf white, negative values black. The maths is float64
throughout and the result float32, so the metrics see the same bits they
always have.
"""

from __future__ import annotations

import numpy as np

from oracle.stats import REC709_WEIGHTS

__all__ = ["luminance", "exposure_scale", "srgb_encode", "tonemap", "srgb8"]


def _check_rgb(image, name):
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{name} must be an (M, N, 3) RGB image, got shape {arr.shape}")
    return arr


def _check_exposure(exposure):
    k = float(exposure)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"exposure must be a positive finite number, got {exposure!r}")
    return k


def luminance(image):
    """Rec. 709 relative luminance of linear sRGB.

    Parameters
    ----------
    image : (M, N, 3) ndarray

    Returns
    -------
    y : (M, N) ndarray
        In the dtype arithmetic of ``image`` and the float weights.
    """
    arr = np.asarray(image)
    wr, wg, wb = REC709_WEIGHTS
    return arr[..., 0] * wr + arr[..., 1] * wg + arr[..., 2] * wb


def exposure_scale(reference, *, percentile=99.0):
    """The factor mapping the reference's ``percentile`` luminance to 1.

    Non-finite pixels are left out; when the percentile is not positive the
    maximum luminance is used instead.

    Parameters
    ----------
    reference : (M, N, 3) ndarray
        Linear radiance.
    percentile : float, optional
        Luminance percentile that becomes white.

    Returns
    -------
    scale : float
        1.0 for a reference with no positive finite luminance.
    """
    y = luminance(np.asarray(reference, dtype=np.float64))
    finite = np.isfinite(y)
    if not finite.all():  # only ``inspect`` shows such files; the metrics refuse them
        y = y[finite]
        if y.size == 0:
            return 1.0
    p = float(np.percentile(y, percentile))
    if not p > 0:
        p = float(y.max())
    return 1.0 / p if p > 0 else 1.0


def srgb_encode(linear):
    """The sRGB OETF (IEC 61966-2-1) of linear values in [0, 1].

    Parameters
    ----------
    linear : ndarray
        Values in [0, 1]; computed in the input's float dtype.

    Returns
    -------
    encoded : ndarray
        Same shape, values in [0, 1].
    """
    linear = np.asarray(linear)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)


def tonemap(image, *, exposure):
    """Display encoding ``srgb_encode(clip(exposure * image, 0, 1))``, the image PSNR and SSIM compare.

    Parameters
    ----------
    image : (M, N, 3) ndarray
        Linear radiance; NaN shows black, +Inf white.
    exposure : float
        Positive multiplier applied before clipping (see :func:`exposure_scale`).

    Returns
    -------
    encoded : (M, N, 3) float32 ndarray
        Values in [0, 1].
    """
    arr = _check_rgb(image, "image")
    k = _check_exposure(exposure)
    lin = np.asarray(arr, dtype=np.float64) * k
    if not np.isfinite(lin).all():
        lin = np.nan_to_num(lin, nan=0.0, posinf=1.0, neginf=0.0)
    return srgb_encode(np.clip(lin, 0.0, 1.0)).astype(np.float32)


def srgb8(image, *, exposure=None):
    """:func:`tonemap` rounded to 8 bits, for PNG files.

    Parameters
    ----------
    image : (M, N, 3) ndarray
        Linear radiance.
    exposure : float, optional
        Multiplier; default :func:`exposure_scale` of ``image`` itself. Pass
        the reference's exposure to show an approximation beside it.

    Returns
    -------
    display : (M, N, 3) uint8 ndarray
    """
    if exposure is None:
        exposure = exposure_scale(_check_rgb(image, "image"))
    return (tonemap(image, exposure=exposure) * 255 + 0.5).astype(np.uint8)
