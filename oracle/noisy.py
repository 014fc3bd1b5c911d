"""Noisy radiance as a stack of independent render passes, its EXR file and its sample-counting oracle.

A :class:`NoisyStack` holds K independent renders of n samples per pixel
(different seeds) and one converged render used only for scoring. The
:class:`NoisyStackOracle` answers ``evaluate(rows, cols, confidence=c)`` with
the mean of the first c passes and charges c*n samples, which is what
confidence relocation (Guo 1998, Sections 5 and 6.2) spends its budget on.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import OpenEXR

from .core import BudgetExceeded, InvalidReference, OracleError, PixelOracle, Reference
from .io.exr import write_exr_atomic
from .stats import LUMA_709_F64, ci_half_width, doubling_levels

__all__ = [
    "NoisyStack",
    "NoisyStackOracle",
    "write_stack",
    "read_stack",
    "ci_passes",
    "STACK_VERSION",
]

# Version 2: passes carry first-hit albedo and shading normal. Part of the stack cache key
# (bench.run.stacks.stack_key), so a cached version-1 stack is rendered again, not read as one
# without them; read_stack still reads version-1 files (colour only).
STACK_VERSION = 2
_FORMAT = f"dcm-bench noisy stack {STACK_VERSION}"
_AUX = ("albedo", "normal")
_AUX_CHANNELS = {"albedo": "RGB", "normal": "XYZ"}


def _average(passes, c):
    """Mean of the first ``c`` entries of ``passes`` along axis 0, summed in float64 in pass order."""
    acc = np.zeros(passes.shape[1:], dtype=np.float64)
    for k in range(c):
        acc += passes[k]
    return (acc / c).astype(np.float32)


@dataclasses.dataclass
class NoisyStack:
    """K independent noisy renders of one view plus its converged render.

    Parameters
    ----------
    passes : (K, H, W, 3) float32 ndarray
        Independent renders (different seeds) of ``spp_per_pass`` samples each.
    spp_per_pass : int
        Samples per pixel of every pass (n).
    reference : (H, W, 3) float32 ndarray
        Converged render at high spp; used only for scoring, never by samplers.
    ids : (H, W) uint32 ndarray, optional
        Object id of the primary hit at each pixel centre (0 = background).
    lines : (H, W) bool ndarray, optional
        Visible-line buffer.
    meta : dict
        Scene, seeds, reference spp, renderer, timings, ...
    albedo, normal : (K, H, W, 3) float32 ndarray, optional
        First-hit albedo (diffuse reflectance) and world-space shading
        normal of each pass, the mean over the same samples as its colour
        (0 where the samples miss), as Mitsuba gives them. Both or neither;
        a scene whose integrator gives no AOVs has neither. Mitsuba's albedo
        of a glossy conductor is its lobe's peak, far above 1 (69 on
        ``tori``'s rough aluminium at ``ci``); it is kept here as recorded,
        and :meth:`aux_of` and :meth:`NoisyStackOracle.aux` clip it to
        [0, 1], the range a denoiser such as OIDN takes.
    """

    passes: np.ndarray
    spp_per_pass: int
    reference: np.ndarray
    ids: np.ndarray | None = None
    lines: np.ndarray | None = None
    meta: dict = dataclasses.field(default_factory=dict)
    albedo: np.ndarray | None = None
    normal: np.ndarray | None = None

    def __post_init__(self):
        passes = np.asarray(self.passes)
        if passes.ndim != 4 or passes.shape[3] != 3 or passes.shape[0] < 1:
            raise InvalidReference(f"passes must be (K, H, W, 3) with K >= 1, got shape {passes.shape}")
        self.passes = np.ascontiguousarray(passes, dtype=np.float32)
        hw = self.passes.shape[1:3]
        ref = np.asarray(self.reference)
        if ref.shape != hw + (3,):
            raise InvalidReference(f"reference must have shape {hw + (3,)}, got {ref.shape}")
        self.reference = np.ascontiguousarray(ref, dtype=np.float32)
        self.spp_per_pass = int(self.spp_per_pass)
        if self.spp_per_pass < 1:
            raise InvalidReference(f"spp_per_pass must be >= 1, got {self.spp_per_pass}")
        for k in range(self.passes.shape[0]):
            bad = int(np.count_nonzero(~np.isfinite(self.passes[k])))
            if bad:
                raise InvalidReference(f"pass {k} has {bad} non-finite values")
        bad = int(np.count_nonzero(~np.isfinite(self.reference)))
        if bad:
            raise InvalidReference(f"reference has {bad} non-finite values")
        if self.ids is not None:
            ids = np.asarray(self.ids)
            if ids.shape != hw:
                raise InvalidReference(f"ids must have shape {hw}, got {ids.shape}")
            self.ids = np.ascontiguousarray(ids, dtype=np.uint32)
        if self.lines is not None:
            lines = np.asarray(self.lines)
            if lines.shape != hw:
                raise InvalidReference(f"lines must have shape {hw}, got {lines.shape}")
            self.lines = np.ascontiguousarray(lines.astype(np.float32) > 0.5)
        if (self.albedo is None) != (self.normal is None):
            raise InvalidReference("albedo and normal go together: give both or neither")
        for name in _AUX:
            arr = getattr(self, name)
            if arr is None:
                continue
            arr = np.asarray(arr)
            if arr.shape != self.passes.shape:
                raise InvalidReference(f"{name} must have the passes' shape {self.passes.shape}, got {arr.shape}")
            arr = np.ascontiguousarray(arr, dtype=np.float32)
            bad = int(np.count_nonzero(~np.isfinite(arr)))
            if bad:
                raise InvalidReference(f"{name} has {bad} non-finite values")
            setattr(self, name, arr)
        self.meta = dict(self.meta)

    @property
    def has_aux(self):
        """Whether the passes carry albedo and normal."""
        return self.albedo is not None

    @property
    def n_passes(self):
        """K, the number of passes."""
        return int(self.passes.shape[0])

    @property
    def shape(self):
        """``(rows, cols)`` of the work image."""
        return self.passes.shape[1:3]

    def mean_of(self, c):
        """The all-pixel image at ``c * spp_per_pass`` spp: mean of the first ``c`` passes.

        This is the renderer's uniform-confidence image of an equal-cost
        comparison; it equals, pixel for pixel, what
        :meth:`NoisyStackOracle.evaluate` returns at confidence ``c``.

        Returns
        -------
        image : (H, W, 3) float32 ndarray
        """
        c = _check_confidence(c, self.n_passes)
        return _average(self.passes, c)

    def aux_of(self, c):
        """Albedo and normal of the first ``c`` passes, the ones :meth:`mean_of` averages.

        Returns
        -------
        albedo, normal : (H, W, 3) float32 ndarray
            Means over passes ``0..c-1``; the albedo clipped to [0, 1].

        Raises
        ------
        InvalidReference
            The stack has no albedo and normal.
        """
        c = _check_confidence(c, self.n_passes)
        if not self.has_aux:
            raise InvalidReference(_no_aux_message(self.meta))
        return _clip_albedo(_average(self.albedo, c)), _average(self.normal, c)

    def as_reference(self):
        """The converged render as a :class:`~oracle.core.Reference` (for scoring)."""
        meta = dict(self.meta)
        meta.setdefault("spp", meta.get("reference_spp", 1))
        meta["stack_passes"] = self.n_passes
        meta["stack_spp"] = self.spp_per_pass
        return Reference(self.reference, ids=self.ids, lines=self.lines, meta=meta)


def _clip_albedo(albedo):
    # Mitsuba's diffuse reflectance of a glossy conductor is its lobe's peak (up to ~70 here); a denoiser takes
    # albedo in [0, 1], and near 1 is what OIDN advises for a bright metal (its reflectivity at normal incidence).
    return np.clip(albedo, 0.0, 1.0, out=albedo)


def _no_aux_message(meta):
    why = (meta or {}).get("aux", "")
    why = f" ({why})" if why and why != "albedo,normal" else ""
    return f"this noisy stack has no albedo and normal{why}; denoisers get its colour only"


def _check_confidence(c, K):
    if isinstance(c, np.ndarray) and c.ndim == 0 and c.dtype.kind in "iu":
        c = c.item()
    if isinstance(c, (bool, np.bool_)) or not isinstance(c, (int, np.integer)):
        raise OracleError(f"confidence must be an integer number of passes, got {c!r}")
    c = int(c)
    if not 1 <= c <= K:
        raise OracleError(f"confidence must be between 1 and the stack's K={K} passes, got {c}")
    return c


# -- the stack file ----------------------------------------------------------------------
def _pass_name(k, K):
    return f"pass{k:0{max(2, len(str(K - 1)))}d}"


def _aux_layer(aux, k, K):
    return f"{aux}{k:0{max(2, len(str(K - 1)))}d}"


def write_stack(path, stack):
    """Write ``stack`` to one multi-layer EXR file, atomically.

    Layers: ``ref.R, ref.G, ref.B`` (converged reference), ``passNN.R,
    passNN.G, passNN.B`` for each pass (float32, exact), with
    ``albedoNN.R/G/B`` and ``normalNN.X/Y/Z`` when the stack has them, ``id``
    (uint32) and ``line`` (float32 0/1) when known. Header attributes:
    ``dcm.stack_passes`` (K), ``dcm.stack_spp`` (n), ``dcm.stack_aux``
    (``"albedo,normal"`` or empty), ``dcm.format`` and ``dcm.meta`` (JSON).

    Parameters
    ----------
    path : str or Path
    stack : NoisyStack
    """
    if not isinstance(stack, NoisyStack):
        raise TypeError(f"stack must be a NoisyStack, got {type(stack).__name__}")
    path = Path(path)
    K = stack.n_passes
    channels = {}
    for j, ch in enumerate("RGB"):
        channels[f"ref.{ch}"] = np.ascontiguousarray(stack.reference[..., j])
    for k in range(K):
        name = _pass_name(k, K)
        for j, ch in enumerate("RGB"):
            channels[f"{name}.{ch}"] = np.ascontiguousarray(stack.passes[k, ..., j])
        if stack.has_aux:
            for aux in _AUX:
                layer = _aux_layer(aux, k, K)
                for j, ch in enumerate(_AUX_CHANNELS[aux]):
                    channels[f"{layer}.{ch}"] = np.ascontiguousarray(getattr(stack, aux)[k, ..., j])
    if stack.ids is not None:
        channels["id"] = np.ascontiguousarray(stack.ids, dtype=np.uint32)
    if stack.lines is not None:
        channels["line"] = stack.lines.astype(np.float32)
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "dcm.format": _FORMAT,
        "dcm.stack_passes": K,
        "dcm.stack_spp": stack.spp_per_pass,
        "dcm.stack_aux": ",".join(_AUX) if stack.has_aux else "",
        "dcm.meta": json.dumps(stack.meta, default=str, sort_keys=True),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    write_exr_atomic(path, header, channels)


_PASS_RE = re.compile(r"^pass(\d+)\.(.+)$")


def read_stack(path):
    """Read a stack written by :func:`write_stack` and check it.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    stack : NoisyStack

    Raises
    ------
    FileNotFoundError
        No such file.
    InvalidReference
        Not a stack file, missing or extra pass channels, passes whose size
        or channel type disagree with the reference, or non-finite values;
        the message names the file and the pass.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"noisy stack file not found: {path}")
    try:
        f = OpenEXR.File(str(path), separate_channels=True)
    except Exception as e:  # OpenEXR raises RuntimeError for unreadable files
        raise InvalidReference(f"{path}: not a readable EXR file ({e})") from None
    channels = {}
    for part in f.parts:
        for name, ch in part.channels.items():
            channels[name] = ch.pixels
    header = f.parts[0].header
    if "dcm.stack_passes" not in header or "dcm.stack_spp" not in header:
        raise InvalidReference(f"{path}: not a noisy stack (no dcm.stack_passes / dcm.stack_spp attributes)")
    K = int(header["dcm.stack_passes"])
    spp = int(header["dcm.stack_spp"])
    meta = {}
    if "dcm.meta" in header:
        try:
            meta = json.loads(header["dcm.meta"])
        except (TypeError, ValueError):
            raise InvalidReference(f"{path}: dcm.meta attribute is not JSON") from None

    missing = [f"ref.{c}" for c in "RGB" if f"ref.{c}" not in channels]
    if missing:
        raise InvalidReference(f"{path}: converged reference channels missing: {', '.join(missing)}")
    hw = channels["ref.R"].shape
    for c in "GB":
        if channels[f"ref.{c}"].shape != hw:
            raise InvalidReference(f"{path}: reference channel ref.{c} is {channels[f'ref.{c}'].shape}, ref.R is {hw}")

    groups: dict[int, dict[str, np.ndarray]] = {}
    for name, arr in channels.items():
        m = _PASS_RE.match(name)
        if m:
            groups.setdefault(int(m.group(1)), {})[m.group(2)] = arr
    if sorted(groups) != list(range(K)):
        raise InvalidReference(
            f"{path}: header declares {K} passes but the file holds passes {sorted(groups)}"
        )
    dtype0 = None
    passes = np.empty((K,) + hw + (3,), np.float32)
    for k in range(K):
        name = _pass_name(k, K)
        chans = groups[k]
        if set(chans) != set("RGB"):
            raise InvalidReference(
                f"{path}: {name} has channels {sorted(chans)}, expected exactly ['B', 'G', 'R']"
            )
        for j, c in enumerate("RGB"):
            arr = chans[c]
            if arr.shape != hw:
                raise InvalidReference(
                    f"{path}: {name}.{c} is {arr.shape[0]}x{arr.shape[1]} but the reference is {hw[0]}x{hw[1]}"
                )
            if dtype0 is None:
                dtype0 = arr.dtype
            elif arr.dtype != dtype0:
                raise InvalidReference(
                    f"{path}: {name}.{c} is {arr.dtype} but earlier pass channels are {dtype0}"
                )
            passes[k, ..., j] = arr
        bad = int(np.count_nonzero(~np.isfinite(passes[k])))
        if bad:
            raise InvalidReference(f"{path}: {name} has {bad} non-finite values")
    reference = np.stack([channels[f"ref.{c}"] for c in "RGB"], axis=-1).astype(np.float32)
    bad = int(np.count_nonzero(~np.isfinite(reference)))
    if bad:
        raise InvalidReference(f"{path}: reference (ref.*) has {bad} non-finite values")
    ids = channels.get("id")
    if ids is not None:
        if ids.shape != hw:
            raise InvalidReference(f"{path}: id channel is {ids.shape}, the reference is {hw}")
        ids = ids.astype(np.uint32)
    lines = channels.get("line")
    if lines is not None and lines.shape != hw:
        raise InvalidReference(f"{path}: line channel is {lines.shape}, the reference is {hw}")
    aux = _read_aux(path, channels, header, K, hw)
    meta["stack_file"] = str(path)
    return NoisyStack(passes, spp, reference, ids=ids, lines=lines, meta=meta, **aux)


def _read_aux(path, channels, header, K, hw):
    """The albedo and normal layers ``dcm.stack_aux`` declares (none in a version-1 file), checked."""
    declared = str(header.get("dcm.stack_aux", "") or "")
    if not declared:
        return {}
    if declared != ",".join(_AUX):
        raise InvalidReference(f"{path}: dcm.stack_aux is {declared!r}, expected {','.join(_AUX)!r} or empty")
    out = {}
    for aux in _AUX:
        arr = np.empty((K,) + hw + (3,), np.float32)
        for k in range(K):
            layer = _aux_layer(aux, k, K)
            for j, ch in enumerate(_AUX_CHANNELS[aux]):
                name = f"{layer}.{ch}"
                if name not in channels:
                    raise InvalidReference(f"{path}: the header declares {declared} but channel {name} is missing")
                if channels[name].shape != hw:
                    raise InvalidReference(f"{path}: {name} is {channels[name].shape}, the reference is {hw}")
                arr[k, ..., j] = channels[name]
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        if bad:
            raise InvalidReference(f"{path}: {aux} layers have {bad} non-finite values")
        out[aux] = arr
    return out


# -- the confidence-interval stopping rule ------------------------------------------------
def ci_passes(luminance, *, c_min=2, c_max=None, rel_ci=0.05, eps=1e-4, level=0.95):
    """Per-pixel number of passes chosen by hierarchical confidence-interval stopping.

    The test at ``c`` passes (Student t, following Painter & Sloan 1989 as
    Guo 1998, Section 5 does): with ``m`` and ``s`` the mean and sample
    standard deviation (ddof 1) of the first ``c`` pass luminances, ::

        t_{(1+level)/2, c-1} * s / sqrt(c) <= rel_ci * |m| + eps.

    Levels double (c_min, 2 c_min, 4 c_min, ..., capped at c_max) like the
    levels of hierarchical integration; a pixel stops at the first level that
    passes, else at ``c_max``. The decision at level ``c`` reads only the
    first ``c`` passes, which are exactly the ones a pixel pays for.

    Parameters
    ----------
    luminance : (C, n) ndarray
        Luminance of passes 0..C-1 at ``n`` pixels, ``C >= c_max``.
    c_min, c_max : int
        First and last level; ``2 <= c_min <= c_max`` (a variance needs two
        passes). ``c_max`` defaults to ``C``.
    rel_ci : float
        Allowed half-width relative to the mean.
    eps : float
        Absolute half-width floor, so dark pixels stop.
    level : float
        Two-sided confidence level.

    Returns
    -------
    c : (n,) int ndarray
    """
    Y = np.asarray(luminance, dtype=np.float64)
    if Y.ndim != 2:
        raise OracleError(f"luminance must be (C, n), got shape {Y.shape}")
    C = Y.shape[0]
    c_max = C if c_max is None else int(c_max)
    c_min = int(c_min)
    if not 2 <= c_min <= c_max <= C:
        raise OracleError(f"need 2 <= c_min <= c_max <= {C}, got c_min={c_min}, c_max={c_max}")

    def mean_and_half(c, idx):
        y = Y[:c, idx]
        return y.mean(axis=0), ci_half_width(y.std(axis=0, ddof=1), c, level=level)

    return doubling_levels(Y.shape[1], c_min, c_max, mean_and_half, rel_ci=rel_ci, eps=eps, level=level)


# -- the oracle ---------------------------------------------------------------------------
class NoisyStackOracle(PixelOracle):
    """Counting oracle over a noisy stack: confidence c costs c passes of n spp.

    Parameters
    ----------
    stack : NoisyStack
    confidence : int, optional
        Default confidence of :meth:`evaluate` (passes averaged), 1..K.
    budget : int, optional
        Total distinct pixels that may be evaluated (as in the base class).
    sample_budget : int, optional
        Total radiance samples that may be spent (for equal-cost runs).

    Notes
    -----
    Cost model. Each pixel records how many passes it has paid for. A request
    at confidence ``c`` returns the mean of passes ``0..c-1`` (always the same
    passes: deterministic) and charges ``max(0, c - paid) * n`` samples; so
    re-reading at the same or a lower confidence is free, and raising a
    pixel's confidence later costs only the extra passes. Distinct pixels are
    counted as in :class:`~oracle.core.PixelOracle`.

    The base class is built from the converged reference so its finite check
    runs and ``ids``/``lines`` come from the stack; its radiance is never
    returned (scoring uses ``stack.reference``). The passes are reachable only
    through :meth:`evaluate` and :meth:`evaluate_adaptive`.

    Albedo and normal. A renderer writes them from the samples of a pass,
    beside its colour, so they cost nothing beyond the passes paid for.
    :meth:`aux` therefore returns, free of charge, the mean albedo and normal
    of exactly the passes each pixel has paid for (passes ``0..paid-1``, the
    ones its colour averages), and only for evaluated pixels: a denoiser run
    at a cost sees the auxiliary images of that cost, never those of passes
    not paid for, and never the reference.
    """

    def __init__(self, stack, *, confidence=1, budget=None, sample_budget=None):
        if not isinstance(stack, NoisyStack):
            raise TypeError(f"stack must be a NoisyStack, got {type(stack).__name__}")
        super().__init__(stack.as_reference(), budget=budget)
        self._passes = stack.passes
        self._albedo, self._normal = stack.albedo, stack.normal
        self._aux_note = _no_aux_message(stack.meta)
        self._n = stack.spp_per_pass
        self._K = stack.n_passes
        self.confidence = _check_confidence(confidence, self._K)
        self.sample_budget = None if sample_budget is None else int(sample_budget)
        self._paid = np.zeros(self.shape, dtype=np.int32)
        # Per pixel, the float64 sum of its paid passes in pass order: _average's own sum, kept as a renderer
        # accumulates, so raising a pixel by one pass reads one pass, not all of them again (same bits).
        self._acc = np.zeros(self.shape + (3,), dtype=np.float64)

    @property
    def n_passes(self):
        """K, the highest confidence available."""
        return self._K

    @property
    def spp_per_pass(self):
        """n, the samples per pixel of one pass."""
        return self._n

    @property
    def n_samples(self):
        """Radiance samples spent: passes paid over all pixels times n."""
        return int(self._paid.sum(dtype=np.int64)) * self._n

    def samples_at(self, rows, cols):
        """Samples already paid at each requested pixel (costs nothing).

        Returns
        -------
        samples : (n,) int64 ndarray
        """
        rows, cols = self._validate(rows, cols)
        return self._paid[rows, cols].astype(np.int64) * self._n

    @property
    def has_aux(self):
        """Whether the stack carries albedo and normal (:meth:`aux` answers)."""
        return self._albedo is not None

    def aux(self, rows, cols):
        """Albedo and normal of the passes each evaluated pixel paid for; free, and allowed during ``reconstruct()``.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
            Pixels that must all have been evaluated.

        Returns
        -------
        albedo, normal : (n, 3) float32 ndarray
            Means over passes ``0..paid-1`` of each pixel (the passes its
            latest colour averages at its highest confidence); the albedo
            clipped to [0, 1] (see :class:`NoisyStack`).

        Raises
        ------
        OracleError
            A pixel never evaluated, or a stack without albedo and normal.
        """
        rows, cols = self._evaluated(rows, cols, "aux")
        if not self.has_aux:
            raise OracleError(self._aux_note)
        c = self._paid[rows, cols]
        albedo = np.empty((rows.size, 3), np.float32)
        normal = np.empty((rows.size, 3), np.float32)
        for cv in np.unique(c):
            sel = c == cv
            albedo[sel] = _average(self._albedo[:int(cv), rows[sel], cols[sel]], int(cv))
            normal[sel] = _average(self._normal[:int(cv), rows[sel], cols[sel]], int(cv))
        return _clip_albedo(albedo), normal

    def _confidences(self, confidence, n):
        if confidence is None:
            return np.full(n, self.confidence, dtype=np.int64)
        if np.ndim(confidence) == 0:
            return np.full(n, _check_confidence(confidence, self._K), dtype=np.int64)
        c = np.asarray(confidence).ravel()
        if c.shape != (n,):
            raise OracleError(f"confidence must be a scalar or have one entry per pixel ({n}), got shape {c.shape}")
        if c.dtype == bool or not np.issubdtype(c.dtype, np.integer):
            raise OracleError(f"confidence must be integers, got dtype {c.dtype}")
        if c.size and (c.min() < 1 or c.max() > self._K):
            raise OracleError(
                f"confidence must be between 1 and the stack's K={self._K} passes, "
                f"got values in [{c.min()}, {c.max()}]"
            )
        return c.astype(np.int64)

    def _fetch(self, rows, cols, new_flat, confidence):
        c = self._confidences(confidence, rows.size)
        flat = rows * self.shape[1] + cols
        uniq, inv = np.unique(flat, return_inverse=True)
        want = np.zeros(uniq.size, dtype=np.int64)
        np.maximum.at(want, inv, c)
        paid = self._paid.ravel()
        extra = np.maximum(0, want - paid[uniq])
        cost = int(extra.sum()) * self._n
        left = self.samples_remaining
        if left is not None and cost > left:
            raise BudgetExceeded(f"request costs {cost} samples but only {left} remain in the sample budget")
        before = paid[uniq].astype(np.int64)
        after = np.maximum(before, want)
        self._accumulate(uniq, before, after)
        paid[uniq] = after
        rgb = np.empty((rows.size, 3), dtype=np.float32)
        top = after[inv] == c  # asked at the pixel's paid count: its running sum is the mean's numerator
        acc = self._acc.reshape(-1, 3)
        rgb[top] = (acc[flat[top]] / c[top][:, None]).astype(np.float32)
        for cv in np.unique(c[~top]):  # a re-read below what the pixel has paid for
            sel = ~top & (c == cv)
            rgb[sel] = _average(self._passes[:int(cv), rows[sel], cols[sel]], int(cv))
        ids = None if self._ref.ids is None else self._ref.ids[rows, cols]
        return rgb, ids

    def _accumulate(self, flat, before, after):
        """Add passes ``before..after-1`` of pixels ``flat`` to their running sums, in pass order."""
        grow = after > before
        if not grow.any():
            return
        flat, lo, hi = flat[grow], before[grow], after[grow]
        r, q = np.divmod(flat, self.shape[1])
        acc = self._acc.reshape(-1, 3)
        for k in range(int(lo.min()), int(hi.max())):
            sel = (lo <= k) & (k < hi)
            acc[flat[sel]] += self._passes[k, r[sel], q[sel]]

    def _noise(self, rows, cols):
        # Standard error of the mean of the passes paid for (the value evaluate()
        # last returned at the highest confidence); NaN with one pass only.
        c = self._paid[rows, cols].astype(np.int64)
        out = np.full(rows.size, np.nan, np.float32)
        for cv in np.unique(c):
            if cv < 2:
                continue
            sel = c == cv
            y = self._passes[: int(cv), rows[sel], cols[sel]].astype(np.float64) @ LUMA_709_F64
            out[sel] = (y.std(axis=0, ddof=1) / np.sqrt(cv)).astype(np.float32)
        return out

    def evaluate_adaptive(self, rows, cols, *, c_min=2, c_max=None, rel_ci=0.05, eps=1e-4, level=0.95):
        """Evaluate with a per-pixel confidence chosen by :func:`ci_passes`.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
        c_min, c_max : int
            Levels of the stopping rule; ``c_max`` defaults to K.
        rel_ci, eps, level : float
            Tolerances and confidence level of the test (see :func:`ci_passes`).

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
        confidence : (n,) int64 ndarray
            Passes averaged at each pixel.
        """
        rows_v, cols_v = self._validate(rows, cols)
        c_max = self._K if c_max is None else c_max
        if not 2 <= int(c_min) <= int(c_max) <= self._K:
            raise OracleError(
                f"need 2 <= c_min <= c_max <= K={self._K}, got c_min={c_min}, c_max={c_max}"
            )
        if rows_v.size == 0:
            rgb, ids = self.evaluate(rows_v, cols_v)
            return rgb, ids, np.zeros(0, np.int64)
        flat = rows_v * self.shape[1] + cols_v
        uniq, inv = np.unique(flat, return_inverse=True)
        r, q = np.divmod(uniq, self.shape[1])
        Y = self._passes[: int(c_max), r, q] @ LUMA_709_F64
        conf = ci_passes(Y, c_min=c_min, c_max=c_max, rel_ci=rel_ci, eps=eps, level=level)[inv]
        rgb, ids = self.evaluate(rows_v, cols_v, confidence=conf)
        return rgb, ids, conf
