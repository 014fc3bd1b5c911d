"""Display images: linear radiance to 8-bit sRGB, ids to random colours, line buffers to black and white.

Tone mapping (:func:`tonemap_srgb`)
-----------------------------------
1. Exposure: the radiance is multiplied by ``exposure``. By default
   :func:`auto_exposure` picks ``key / L_avg``, with ``L_avg`` the geometric
   mean of the finite Rec. 709 luminance (Reinhard et al. 2002, key 0.18).
   Pass the same ``exposure`` to every image that must be compared.
2. Reinhard's global operator on luminance, ``L / (1 + L)``; colours are
   scaled by the same factor, so hue is kept.
3. Clip to [0, 1], sRGB transfer function, round to uint8.

NaN and negative values show black; +Inf shows white.
"""

from __future__ import annotations

import numpy as np

from oracle.stats import LUMA_709

__all__ = ["auto_exposure", "tonemap_srgb", "id_colours", "lines_image"]



def _check_rgb(radiance, name="radiance"):
    radiance = np.asarray(radiance)
    if radiance.ndim != 3 or radiance.shape[2] != 3:
        raise ValueError(f"{name} must be an (M, N, 3) array, got shape {radiance.shape}")
    return radiance


def auto_exposure(radiance, *, key=0.18):
    """Exposure that maps the log-average luminance to ``key``.

    Parameters
    ----------
    radiance : (M, N, 3) ndarray
        Linear RGB.
    key : float, optional

    Returns
    -------
    exposure : float
        1.0 for an image with no positive finite luminance.
    """
    radiance = _check_rgb(radiance)
    lum = radiance.astype(np.float32, copy=False) @ LUMA_709
    lum = lum[np.isfinite(lum) & (lum > 0)]
    if lum.size == 0:
        return 1.0
    log_avg = float(np.exp(np.mean(np.log(lum.astype(np.float64) + 1e-6))))
    return key / log_avg


def _srgb_encode(x):
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def tonemap_srgb(radiance, *, exposure=None):
    """Tone-map linear radiance to an 8-bit sRGB image.

    Parameters
    ----------
    radiance : (M, N, 3) ndarray
        Linear RGB; NaN/Inf allowed (see the module docstring).
    exposure : float, optional
        Multiplier applied before the operator; default :func:`auto_exposure`.

    Returns
    -------
    image : (M, N, 3) uint8 ndarray
    """
    radiance = _check_rgb(radiance)
    if exposure is None:
        exposure = auto_exposure(radiance)
    elif not np.isfinite(exposure) or exposure <= 0:
        raise ValueError(f"exposure must be a positive finite number, got {exposure!r}")
    rgb = radiance.astype(np.float32) * np.float32(exposure)
    posinf = np.isposinf(rgb).any(axis=2)
    rgb = np.nan_to_num(rgb, nan=0.0, posinf=0.0, neginf=0.0)
    rgb = np.maximum(rgb, 0.0)
    lum = rgb @ LUMA_709
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(lum > 0, 1.0 / (1.0 + lum), 1.0).astype(np.float32)
    mapped = np.clip(rgb * scale[..., None], 0.0, 1.0)
    mapped[posinf] = 1.0
    return np.round(_srgb_encode(mapped) * 255.0).astype(np.uint8)


def id_colours(ids):
    """A random, stable colour per object id (the same id gets the same colour in every image).

    Parameters
    ----------
    ids : (M, N) integer ndarray

    Returns
    -------
    image : (M, N, 3) uint8 ndarray
        Channels in [48, 255], so no id is drawn black.
    """
    ids = np.asarray(ids)
    if ids.ndim != 2 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"ids must be an (M, N) integer array, got {ids.dtype} of shape {ids.shape}")
    # A 32-bit integer hash (lowbias32); stable across runs, unlike a seeded palette lookup.
    x = ids.astype(np.uint64) & np.uint64(0xFFFFFFFF)
    mask = np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x7FEB352D)) & mask
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x846CA68B)) & mask
    x ^= x >> np.uint64(16)
    rgb = np.stack([(x >> np.uint64(s)) & np.uint64(0xFF) for s in (0, 8, 16)], axis=-1)
    return (48 + rgb.astype(np.uint16) * 207 // 255).astype(np.uint8)


def lines_image(lines):
    """White lines on black.

    Parameters
    ----------
    lines : (M, N) bool ndarray

    Returns
    -------
    image : (M, N, 3) uint8 ndarray
    """
    lines = np.asarray(lines)
    if lines.ndim != 2:
        raise ValueError(f"lines must be an (M, N) array, got shape {lines.shape}")
    return np.repeat((lines.astype(bool) * np.uint8(255))[..., None], 3, axis=2)
