"""Today's sparse-reconstruction peers: OpenCV's FSR and scikit-image's biharmonic inpainting, made HDR-safe.

Both are :class:`oracle.Reconstructor` plugins (registry names ``fsr`` and
``biharmonic``), so the benchmark can pair them with any sampler's sample set
(``stratified+fsr``, ``dcm+biharmonic``).

HDR policy (both): reconstruct in the log domain of :mod:`baselines.hdr`
(``sign(x) log1p(|x|/s)``, ``s`` the mean absolute known value, stretched
onto [0, 1] over the known range), map back to radiance, then write the known
pixels back exactly. A log domain is what an 8-bit method needs (FSR accepts
only ``uint8``: 256 levels in log space are a bounded *relative* error, while
in linear space every value below 1/255 of the brightest highlight would be
black), and it keeps biharmonic overshoot at a bright edge from ringing into
negative radiance. Out-of-range interpolants are clipped to the known range
before the inverse map.

References
----------
J. Seiler, A. Kaup, "Complex-valued frequency selective extrapolation for
fast image and video signal extrapolation", IEEE Signal Processing Letters
17(11), 2010 (FSR; OpenCV ``cv2.xphoto.inpaint``, ``INPAINT_FSR_FAST`` and
``INPAINT_FSR_BEST``).
S. B. Damelin, N. S. Hoang, "On surface completion and image inpainting by
biharmonic functions", IJMMS 2018 (``skimage.restoration.inpaint_biharmonic``).
"""

from __future__ import annotations

import cv2
import numpy as np
from skimage.restoration import inpaint_biharmonic

from oracle.params import Param, choice
from oracle.protocol import Reconstructor, SamplerError
from oracle.reconstruct import validate_samples

from .hdr import fit_log_tonemap

__all__ = ["fsr_fill", "biharmonic_fill", "FSRReconstructor", "BiharmonicReconstructor"]

_FSR_MODES = {"fast": cv2.xphoto.INPAINT_FSR_FAST, "best": cv2.xphoto.INPAINT_FSR_BEST}
# OpenCV's FSR leaves the last partial 16-pixel block of each side unfilled
# (measured on 5.1.0: 37x53 returns zeros in its right and bottom strips), so
# the image is padded to a multiple of this with unknown pixels.
_FSR_BLOCK = 16


def _prepare(rows, cols, values, shape):
    rows, cols, values, shape = validate_samples(rows, cols, values, shape)
    if values.shape[1] != 3:
        raise SamplerError(f"values must be (n, 3) radiance, got shape {values.shape}")
    if not np.isfinite(values).all():
        raise SamplerError("values must be finite radiance")
    known = np.zeros(shape, dtype=bool)
    known[rows, cols] = True
    return rows, cols, values, shape, known


def _finish(t, tmap, rows, cols, values):
    out = tmap.inverse(np.clip(t, 0.0, 1.0))
    out[rows, cols] = values
    return np.ascontiguousarray(out, dtype=np.float32)


def _trivial(rows, cols, values, shape, known, tmap):
    # All pixels known, or a single level: the answer needs no inpainting.
    if known.all():
        out = np.empty(shape + (3,), np.float32)
        out[rows, cols] = values
        return out
    if tmap.constant:
        out = np.empty(shape + (3,), np.float32)
        out[...] = values[0]
        out[rows, cols] = values
        return out
    return None


def fsr_fill(rows, cols, values, shape, *, mode="fast"):
    """Frequency selective reconstruction of an HDR image from scattered pixels.

    Parameters
    ----------
    rows, cols : (n,) int ndarray
        Known pixels.
    values : (n, 3) ndarray
        Their linear radiance.
    shape : tuple of int
        ``(H, W)`` of the output.
    mode : {'fast', 'best'}, optional
        ``INPAINT_FSR_FAST`` or ``INPAINT_FSR_BEST`` (tens of times slower).

    Returns
    -------
    image : (H, W, 3) float32 ndarray
        Known pixels hold ``values`` exactly; the rest carry 8-bit
        quantization in the log domain: at most ``(hi - lo) / 510`` in
        ``log1p(x / s)``, a relative error of that size for radiance well
        above the scale ``s`` (see :mod:`baselines.hdr`).
    """
    if mode not in _FSR_MODES:
        raise SamplerError(f"mode must be one of {sorted(_FSR_MODES)}, got {mode!r}")
    rows, cols, values, shape, known = _prepare(rows, cols, values, shape)
    tmap = fit_log_tonemap(values)
    done = _trivial(rows, cols, values, shape, known, tmap)
    if done is not None:
        return done
    H, W = shape
    Hp = -(-H // _FSR_BLOCK) * _FSR_BLOCK
    Wp = -(-W // _FSR_BLOCK) * _FSR_BLOCK
    src = np.zeros((Hp, Wp, 3), np.uint8)
    src[rows, cols] = np.clip(np.rint(tmap.forward(values) * 255.0), 0, 255).astype(np.uint8)
    mask = np.zeros((Hp, Wp), np.uint8)
    mask[rows, cols] = 255
    dst = np.zeros_like(src)
    cv2.xphoto.inpaint(src, mask, dst, _FSR_MODES[mode])
    t = dst[:H, :W].astype(np.float32) / np.float32(255.0)
    return _finish(t, tmap, rows, cols, values)


def biharmonic_fill(rows, cols, values, shape):
    """Biharmonic inpainting of an HDR image from scattered pixels, in the log domain.

    Parameters
    ----------
    rows, cols : (n,) int ndarray
        Known pixels.
    values : (n, 3) ndarray
        Their linear radiance.
    shape : tuple of int
        ``(H, W)`` of the output.

    Returns
    -------
    image : (H, W, 3) float32 ndarray
        Known pixels hold ``values`` exactly.
    """
    rows, cols, values, shape, known = _prepare(rows, cols, values, shape)
    tmap = fit_log_tonemap(values)
    done = _trivial(rows, cols, values, shape, known, tmap)
    if done is not None:
        return done
    img = np.zeros(shape + (3,), np.float64)
    img[rows, cols] = tmap.forward(values)
    t = inpaint_biharmonic(img, ~known, channel_axis=-1)
    return _finish(t.astype(np.float32), tmap, rows, cols, values)


class FSRReconstructor(Reconstructor):
    """``fsr``: OpenCV frequency selective reconstruction in the log domain (``fsr[mode=best]`` for FSR_BEST)."""

    name = "fsr"
    params = {"mode": Param("fast", choice(*sorted(_FSR_MODES)))}

    def __call__(self, rows, cols, values, shape):
        return fsr_fill(rows, cols, values, shape, mode=self.config["mode"])


class BiharmonicReconstructor(Reconstructor):
    """``biharmonic``: scikit-image biharmonic inpainting in the log domain."""

    name = "biharmonic"
    params: dict = {}

    def __call__(self, rows, cols, values, shape):
        return biharmonic_fill(rows, cols, values, shape)
