"""Image-error metrics between a reference and an approximation, plus the reference's own noise floor.

Every metric is a pure function ``metric(reference, approx, **options) -> float``
on linear-radiance RGB images of the same shape. The benchmark applies them to
the *output* image (the work image after the Gaussian filter-down, as the
paper scores it, Section 3.3) and keeps the two relative norms on the work
image as well.

Tone mapping used by the display-referred metrics (``psnr``, ``ssim``,
``de2000``) is :mod:`bench.measure.tonemap`'s, stated there and quoted in
docs/guide/metrics.md:

1. exposure: both images are multiplied by ``1 / Y99``
   (:func:`~bench.measure.tonemap.exposure_scale`), where ``Y99`` is the 99th
   percentile of the *reference's* Rec. 709 luminance;
2. ``psnr`` and ``ssim``: :func:`~bench.measure.tonemap.tonemap` (clip to
   [0, 1], then the sRGB OETF), then compare with ``data_range=1``;
3. ``de2000``: the exposed linear sRGB (negatives clipped to 0, no upper clip)
   goes to CIE XYZ, then to CIE L*a*b* with the D65 white of sRGB (white is
   ``Y = 1``, i.e. the reference's 99th percentile luminance), and the mean
   CIEDE2000 difference over pixels is returned.

``flip`` is HDR-FLIP on the linear images (its own exposure range, ACES tone
mapper, 67 pixels per degree, the package defaults).
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from bench.measure.tonemap import exposure_scale, luminance, tonemap

__all__ = [
    "RELMSE_EPS",
    "METRICS",
    "MetricInfo",
    "METRIC_INFO",
    "METRIC_COLUMNS",
    "HIGHER_IS_BETTER",
    "metric_label",
    "rel_l1",
    "rel_l2",
    "relmse",
    "psnr",
    "ssim",
    "flip",
    "de2000",
    "compute_metrics",
    "noise_floor",
]

# relMSE's epsilon, in squared radiance units, added to F^2 per channel; 1e-2
# is the convention of the adaptive-sampling literature (e.g. Rousselle et al.
# 2011) and keeps near-black pixels from dominating the mean.
RELMSE_EPS = 1e-2


def _check_image(name, image):
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{name} must be an (M, N, 3) RGB image, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        n = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name} has {n} non-finite values (NaN or Inf)")
    return arr


def _check_pair(reference, approx):
    ref = _check_image("reference", reference)
    app = _check_image("approx", approx)
    if ref.shape != app.shape:
        raise ValueError(f"reference and approx must have the same shape, got {ref.shape} and {app.shape}")
    return ref, app


def _ratio(num, den):
    if den > 0:
        return float(num / den)
    # A black reference: exact match is no error, anything else is unbounded.
    return 0.0 if num == 0 else float("inf")


def rel_l1(reference, approx):
    """Relative L1 error ``sum|F - A| / sum|F|`` over pixels and channels (the paper's Table 1 measure).

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
        Linear radiance ``F`` and approximation ``A``.

    Returns
    -------
    error : float
        0 for identical images; ``inf`` if the reference is black and the
        approximation is not.
    """
    ref, app = _check_pair(reference, approx)
    ref = ref.astype(np.float64)
    return _ratio(np.abs(ref - app).sum(), np.abs(ref).sum())


def rel_l2(reference, approx):
    """Relative L2 error ``||F - A||_2 / ||F||_2`` over pixels and channels.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray

    Returns
    -------
    error : float
    """
    ref, app = _check_pair(reference, approx)
    ref = ref.astype(np.float64)
    return _ratio(np.sqrt(((ref - app) ** 2).sum()), np.sqrt((ref**2).sum()))


def relmse(reference, approx, *, eps=RELMSE_EPS):
    """Relative mean squared error ``mean((F - A)^2 / (F^2 + eps))``, per channel then averaged.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
    eps : float, optional
        Added to ``F^2`` in every channel of every pixel (see ``RELMSE_EPS``).

    Returns
    -------
    error : float
    """
    ref, app = _check_pair(reference, approx)
    if not eps > 0:
        raise ValueError(f"eps must be positive, got {eps!r}")
    ref = ref.astype(np.float64)
    return float(np.mean((ref - app) ** 2 / (ref**2 + eps)))


def _display_pair(reference, approx, exposure):
    ref, app = _check_pair(reference, approx)
    k = exposure_scale(ref) if exposure is None else float(exposure)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"exposure must be a positive finite number, got {exposure!r}")
    return tonemap(ref, exposure=k), tonemap(app, exposure=k)


def psnr(reference, approx, *, exposure=None):
    """Peak signal-to-noise ratio in dB of the tone-mapped images (module docstring), ``data_range=1``.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
        Linear radiance.
    exposure : float, optional
        Multiplier before clipping; default :func:`exposure_scale` of the reference.

    Returns
    -------
    psnr : float
        ``inf`` when the tone-mapped images are identical.
    """
    from skimage.metrics import peak_signal_noise_ratio  # deferred: scikit-image metrics (0.3 s)

    ref, app = _display_pair(reference, approx, exposure)
    if np.array_equal(ref, app):
        return float("inf")
    return float(peak_signal_noise_ratio(ref, app, data_range=1.0))


def ssim(reference, approx, *, exposure=None):
    """Mean structural similarity of the tone-mapped images, ``data_range=1``, colour channels averaged.

    The window is skimage's 7x7 default, shrunk to the largest odd size that
    fits an image smaller than that.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
        At least 3 pixels on each side.
    exposure : float, optional
        As in :func:`psnr`.

    Returns
    -------
    ssim : float
        1 for identical images.
    """
    from skimage.metrics import structural_similarity  # deferred: scikit-image metrics (0.3 s)

    ref, app = _display_pair(reference, approx, exposure)
    side = min(ref.shape[:2])
    if side < 3:
        raise ValueError(f"ssim needs images of at least 3x3 pixels, got {ref.shape[:2]}")
    win = min(7, side if side % 2 else side - 1)
    return float(structural_similarity(ref, app, data_range=1.0, channel_axis=-1, win_size=win))


def flip(reference, approx):
    """Mean HDR-FLIP error (``flip_evaluator``, ``applyMagma=False``, package defaults).

    Inputs are validated here because the package answers bad input with
    ``sys.exit``. Negative values (a reconstructor's overshoot) are clipped to
    0, since HDR-FLIP takes non-negative radiance.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
        Linear radiance; the reference must not be black (FLIP's exposure
        range is undefined then).

    Returns
    -------
    error : float
        In [0, 1]; 0 for identical images.
    """
    # FLIP's OpenMP threads busy-wait by default; on a shared 2-core machine that made each call
    # 3-5x slower. Passive waiting costs nothing when idle; it only takes effect before libgomp loads.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import flip_evaluator  # deferred: after OMP_WAIT_POLICY is set (above)

    ref, app = _check_pair(reference, approx)
    ref = np.ascontiguousarray(np.clip(ref, 0, None), dtype=np.float32)
    app = np.ascontiguousarray(np.clip(app, 0, None), dtype=np.float32)
    if not luminance(ref).max() > 0:
        raise ValueError("flip: reference is black; HDR-FLIP's exposure range is undefined")
    _, mean, _ = flip_evaluator.evaluate(ref, app, "HDR", applyMagma=False)
    return float(mean)


def de2000(reference, approx, *, exposure=None):
    """Mean CIEDE2000 colour difference after the exposure of the module docstring, D65 white.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
        Linear sRGB radiance.
    exposure : float, optional
        Multiplier making white ``Y = 1``; default :func:`exposure_scale` of the reference.

    Returns
    -------
    delta_e : float
        Mean over pixels, in CIE Lab units (about 1 is just noticeable).
    """
    import colour  # deferred: colour-science (1.2 s), only de2000 needs it

    ref, app = _check_pair(reference, approx)
    k = exposure_scale(ref) if exposure is None else float(exposure)
    if not (np.isfinite(k) and k > 0):
        raise ValueError(f"exposure must be a positive finite number, got {exposure!r}")
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]

    def lab(img):
        lin = np.clip(np.asarray(img, dtype=np.float64) * k, 0.0, None)
        xyz = colour.RGB_to_XYZ(lin, "sRGB", apply_cctf_decoding=False)
        return colour.XYZ_to_Lab(xyz, white)

    return float(np.mean(colour.delta_E(lab(ref), lab(app), method="CIE 2000")))


METRICS = {
    "rel_l1": rel_l1,
    "rel_l2": rel_l2,
    "relmse": relmse,
    "psnr": psnr,
    "ssim": ssim,
    "flip": flip,
    "de2000": de2000,
}


@dataclasses.dataclass(frozen=True)
class MetricInfo:
    """What a reader of a metric column needs: its label, its direction and the image it is measured on."""

    name: str
    label: str
    higher_is_better: bool = False
    image: str = "output"  # "output": the filtered output image; "work": the work image itself


#: Every metric column of ``results.csv``, in column order.
METRIC_INFO = {m.name: m for m in (
    MetricInfo("rel_l1", "relative L1"),
    MetricInfo("rel_l2", "relative L2"),
    MetricInfo("relmse", "relMSE"),
    MetricInfo("psnr", "PSNR (dB)", higher_is_better=True),
    MetricInfo("ssim", "SSIM", higher_is_better=True),
    MetricInfo("flip", "mean FLIP (HDR)"),
    MetricInfo("de2000", "mean CIEDE2000"),
    MetricInfo("rel_l1_work", "relative L1 (work image)", image="work"),
    MetricInfo("rel_l2_work", "relative L2 (work image)", image="work"),
)}
METRIC_COLUMNS = tuple(METRIC_INFO)
HIGHER_IS_BETTER = frozenset(m for m, info in METRIC_INFO.items() if info.higher_is_better)


def metric_label(name):
    """The axis and table label of metric column ``name`` (the name itself when unknown)."""
    info = METRIC_INFO.get(name)
    return info.label if info is not None else name



def _resolve_names(names):
    if names is None:
        return list(METRICS)
    if isinstance(names, str):
        names = [names]
    names = list(names)
    unknown = [n for n in names if n not in METRICS]
    if unknown:
        raise ValueError(f"unknown metric(s) {', '.join(map(repr, unknown))}; valid metrics: {', '.join(METRICS)}")
    return names


def compute_metrics(reference, approx, *, names=None):
    """Several metrics at once.

    Parameters
    ----------
    reference, approx : (M, N, 3) ndarray
    names : sequence of str, optional
        Keys of :data:`METRICS`; default all of them, in registry order.

    Returns
    -------
    values : dict of str to float
    """
    names = _resolve_names(names)
    _check_pair(reference, approx)
    return {n: METRICS[n](reference, approx) for n in names}


def noise_floor(reference, halves, *, names=None):
    """The metrics between the reference and each of its two independent halves, averaged.

    The reference is the mean ``F = (h0 + h1) / 2`` of two independent renders
    of half the samples each. Then ``h_k - F = +-(h0 - h1) / 2``, whose
    per-pixel variance is ``(s^2 + s^2) / 4 = s^2 / 2`` for a half's variance
    ``s^2``; that is exactly the variance of ``F``'s own Monte Carlo error
    ``F - truth = ((h0 - truth) + (h1 - truth)) / 2``. So the error of a half
    against the reference has the distribution of the reference's error
    against the converged image: no approximation can be shown to beat it.

    Parameters
    ----------
    reference : (M, N, 3) ndarray
        The image the samplers are scored against (same filtering as theirs).
    halves : (2, M, N, 3) ndarray
        The two half renders, filtered the same way.
    names : sequence of str, optional
        As in :func:`compute_metrics`.

    Returns
    -------
    values : dict of str to float
    """
    names = _resolve_names(names)
    ref = _check_image("reference", reference)
    halves = np.asarray(halves)
    if halves.shape != (2,) + ref.shape:
        raise ValueError(f"halves must have shape {(2,) + ref.shape}, got {halves.shape}")
    per_half = [compute_metrics(ref, halves[k], names=names) for k in range(2)]
    return {n: float((per_half[0][n] + per_half[1][n]) / 2) for n in names}
