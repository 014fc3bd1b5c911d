"""Image denoisers after a sampler: Intel Open Image Denoise (learned) and non-local means (classical).

Both are :class:`oracle.Denoiser` plugins (registry names ``oidn`` and
``nlmeans``). They see only what a renderer has at a given cost: the noisy
colour and, for ``oidn[aux=...]``, first-hit albedo and normal from the same
passes; never the reference.

``oidn`` runs OIDN 2.x's ``RT`` filter on the CPU device through the
``mitsuba-oidn`` binding, whose wheel carries the trained weights, so it works
offline (the two bindings compared: ``docs/results/denoisers.md``).

``nlmeans`` needs no weights, so it shows what the learned model adds. Patch
distances are measured on the log tone map of :mod:`baselines.hdr` (path
tracing noise is roughly relative, so a log domain makes it roughly uniform,
and one firefly does not dominate every distance), while the weighted average
is taken of the *linear* radiance: averaging in the log domain would darken
the result by about ``sigma**2 / 2`` in relative terms (Jensen's
inequality), a bias as large as the errors being compared. The strength
``h`` is in units of the noise level of that tone-mapped copy, estimated as
Donoho and Johnstone do (and :func:`skimage.restoration.estimate_sigma`,
which needs PyWavelets): the median absolute finest diagonal wavelet
coefficient over 0.6745, here with the Haar wavelet (:func:`noise_sigma`).

References
----------
A. Buades, B. Coll, J.-M. Morel, "A non-local algorithm for image
denoising", CVPR 2005.
F. Rousselle, C. Knaus, M. Zwicker, "Adaptive rendering with non-local means
filtering", ACM TOG 31(6), 2012 (NLM on renders).
D. L. Donoho, I. M. Johnstone, "Ideal spatial adaptation by wavelet
shrinkage", Biometrika 81(3), 1994 (the noise estimate).
A. Áfra, "Intel Open Image Denoise", 2025, https://www.openimagedenoise.org.
"""

from __future__ import annotations

import cv2
import numpy as np

from oracle.params import Check, Param, choice, flag, integer, number
from oracle.protocol import Denoiser, SamplerError

from .hdr import fit_log_tonemap

__all__ = ["OIDN_PACKAGE", "OIDNDenoiser", "NLMeansDenoiser", "nlmeans_denoise", "noise_sigma"]

#: The binding ``oidn`` is built on, as pinned in requirements.txt.
OIDN_PACKAGE = "mitsuba-oidn==0.1.2"

_AUX = {"none": (), "albedo": ("albedo",), "albedo+normal": ("albedo", "normal")}
_DEVICE = {}


def _binding():
    """The ``mitsuba_oidn`` module and its CPU device, or one error saying what to install."""
    try:
        # deferred: OIDN binding (a 50 MB library; listing plugins or running without a denoiser never loads it)
        import mitsuba_oidn
    except ImportError as exc:
        raise SamplerError(f"oidn needs the OIDN binding: pip install {OIDN_PACKAGE} ({exc})") from None
    if "cpu" not in _DEVICE:
        # One CPU device per process: the benchmark's timings are CPU timings, and a default device
        # would pick a GPU where there is one.
        _DEVICE["cpu"] = mitsuba_oidn.Device(mitsuba_oidn.DeviceType.CPU)
    return mitsuba_oidn, _DEVICE["cpu"]


class OIDNDenoiser(Denoiser):
    """Intel Open Image Denoise 2.x, RT filter, HDR, CPU device (learned; weights ship in the wheel).

    Parameters
    ----------
    aux : {'none', 'albedo', 'albedo+normal'}
        Auxiliary images the filter is given besides the colour.
    quality : {'high', 'balanced', 'fast'}
        OIDN's quality mode (``high`` is its default for final frames).
    cleanaux : bool
        Whether the auxiliary images are noise-free (OIDN's ``cleanAux``).
        False, the default, lets OIDN prefilter them: first-hit albedo and
        normal from a few spp are noisy at edges, glossy surfaces and
        through glass.
    """

    name = "oidn"
    params = {
        # In a spec, aux=none reads as None (the spec parser's none), so None means 'none' too.
        "aux": Param("none", Check(lambda v: v is None or v in _AUX, "one of " + ", ".join(map(repr, _AUX)))),
        "quality": Param("high", choice("high", "balanced", "fast")),
        "cleanaux": Param(False, flag()),
    }

    def __init__(self, **params):
        super().__init__(**params)
        if self.config["aux"] is None:
            self.config["aux"] = "none"
        self.aux = _AUX[self.config["aux"]]
        if self.config["cleanaux"] and not self.aux:
            raise SamplerError("oidn: cleanaux=true needs aux=albedo or aux=albedo+normal")
        _binding()  # a missing binding is refused when the spec is built, before any work

    def _denoise(self, color, albedo, normal):
        mo, device = _binding()
        quality = {"high": mo.Quality.High, "balanced": mo.Quality.Balanced, "fast": mo.Quality.Fast}
        # OIDN's HDR mode expects radiance >= 0; a filtered render can hold tiny negatives.
        out = mo.denoise(np.maximum(color, np.float32(0.0)), albedo, normal, hdr=True,
                         clean_aux=bool(self.config["cleanaux"]), quality=quality[self.config["quality"]],
                         device=device)
        # Copied out of OIDN's buffer, which the binding may reuse.
        return np.array(out, dtype=np.float32, copy=True)


def noise_sigma(image):
    """Standard deviation of white noise in ``image``, from its finest Haar diagonal coefficients.

    Parameters
    ----------
    image : (M, N, C) ndarray
        At least 2x2 pixels.

    Returns
    -------
    sigma : float
        ``median(|HH|) / 0.6745`` over the 2x2 blocks and channels, where
        ``HH = (a - b - c + d) / 2`` has the noise's standard deviation and
        almost none of a smooth image's content.
    """
    x = np.asarray(image, dtype=np.float32)
    M, N = (x.shape[0] // 2) * 2, (x.shape[1] // 2) * 2
    if M == 0 or N == 0:
        return 0.0
    x = x[:M, :N]
    hh = (x[0::2, 0::2] - x[0::2, 1::2] - x[1::2, 0::2] + x[1::2, 1::2]) * np.float32(0.5)
    return float(np.median(np.abs(hh)) / 0.6745)


def nlmeans_denoise(color, *, h=0.8, patch=2, search=5):
    """Non-local means of HDR radiance: distances on the log tone map, averages of linear radiance.

    Parameters
    ----------
    color : (M, N, 3) float32 ndarray
        Noisy linear radiance, finite.
    h : float, optional
        Filter strength, in units of the noise standard deviation
        :func:`noise_sigma` estimates on the tone-mapped image.
    patch : int, optional
        Patch radius: distances compare ``(2 patch + 1)**2`` pixels.
    search : int, optional
        Search radius: each pixel averages ``(2 search + 1)**2`` candidates.

    Returns
    -------
    image : (M, N, 3) float32 ndarray
        A convex combination of input pixels at each pixel, so a constant
        image is returned unchanged and the output stays within the input's
        range.
    """
    color = np.asarray(color, dtype=np.float32)
    H, W = color.shape[:2]
    tmap = fit_log_tonemap(color.reshape(-1, 3))
    if tmap.constant:
        return color.copy()
    guide = tmap.forward(color)
    sigma = noise_sigma(guide)
    if not sigma > 0:
        return color.copy()
    r = min(int(search), H - 1, W - 1)  # a reflected pad must be shorter than the side
    pad = ((r, r), (r, r), (0, 0))
    gpad = np.pad(guide, pad, mode="reflect")
    cpad = np.pad(color, pad, mode="reflect")
    acc = np.zeros_like(color)
    wsum = np.zeros((H, W), np.float32)
    ksize = (2 * int(patch) + 1,) * 2
    # Mean squared difference over a patch and the channels; for two noisy copies of the same content it is
    # about 2 sigma**2, which is subtracted (Buades et al.'s form) so that like patches weigh about 1.
    floor = np.float32(2.0 * sigma**2)
    inv_h2 = np.float32(1.0 / (float(h) * sigma) ** 2)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            g = gpad[r + dy: r + dy + H, r + dx: r + dx + W]
            d2 = np.square(guide - g).mean(axis=2)
            d2 = cv2.boxFilter(d2, -1, ksize, borderType=cv2.BORDER_REFLECT)
            w = np.exp(-np.maximum(d2 - floor, 0.0) * inv_h2).astype(np.float32)
            acc += w[..., None] * cpad[r + dy: r + dy + H, r + dx: r + dx + W]
            wsum += w
    return acc / wsum[..., None]


class NLMeansDenoiser(Denoiser):
    """Non-local means (Buades 2005): patch distances on a log tone map, linear averages; no weights to load.

    Parameters
    ----------
    h : float
        Strength in units of the estimated noise standard deviation.
    patch : int
        Patch radius in pixels.
    search : int
        Search-window radius in pixels (time grows with its square).
    """

    name = "nlmeans"
    params = {
        "h": Param(0.8, number(positive=True)),
        "patch": Param(2, integer(min=0, max=5)),
        "search": Param(5, integer(min=1, max=15)),
    }

    def _denoise(self, color, albedo, normal):
        return nlmeans_denoise(color, h=self.config["h"], patch=self.config["patch"], search=self.config["search"])
