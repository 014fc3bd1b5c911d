"""The reference image record and the counting pixel oracle.

A :class:`Reference` holds everything a renderer produced once. A
:class:`PixelOracle` is the only door through which a sampler sees radiance:
it returns the values of requested work-image pixels, counts distinct
evaluated pixels (the x-axis of every benchmark) and keeps their mask.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import time

import numpy as np

from .errors import BudgetExceeded, InvalidReference, OracleError
from .stats import LUMA_709

__all__ = ["Reference", "PixelOracle", "OracleError", "BudgetExceeded", "InvalidReference"]


@dataclasses.dataclass
class Reference:
    """A rendered (or user-supplied) reference at work-image resolution.

    Parameters
    ----------
    radiance : (H, W, 3) float32 ndarray
        Linear RGB radiance; the image every sampler approximates.
    ids : (H, W) uint32 ndarray, optional
        Object id of the primary hit at each pixel centre (0 = background).
    lines : (H, W) bool ndarray, optional
        Visible-line buffer.
    depth : (H, W) float32 ndarray, optional
    normal : (H, W, 3) float32 ndarray, optional
        Shading normal.
    halves : (2, H, W, 3) float32 ndarray, optional
        Two independent renders (different seeds) at half the spp each, whose
        mean is ``radiance``; they measure the reference's own noise.
    meta : dict
        Header metadata (scene, spp, seed, renderer, scale, ...).
    """

    radiance: np.ndarray
    ids: np.ndarray | None = None
    lines: np.ndarray | None = None
    depth: np.ndarray | None = None
    normal: np.ndarray | None = None
    halves: np.ndarray | None = None
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        rad = np.asarray(self.radiance)
        if rad.ndim != 3 or rad.shape[2] != 3:
            raise InvalidReference(f"radiance must be (H, W, 3), got shape {rad.shape}")
        self.radiance = np.ascontiguousarray(rad, dtype=np.float32)
        hw = rad.shape[:2]

        def check(name, arr, shape, dtype):
            if arr is None:
                return None
            arr = np.asarray(arr)
            if arr.shape != shape:
                raise InvalidReference(f"{name} must have shape {shape}, got {arr.shape}")
            return np.ascontiguousarray(arr, dtype=dtype)

        self.ids = check("ids", self.ids, hw, np.uint32)
        if self.lines is not None:
            self.lines = check("lines", self.lines, hw, np.float32) > 0.5
        self.depth = check("depth", self.depth, hw, np.float32)
        self.normal = check("normal", self.normal, hw + (3,), np.float32)
        self.halves = check("halves", self.halves, (2,) + hw + (3,), np.float32)
        self.meta = dict(self.meta)

    @property
    def shape(self):
        """``(rows, cols)`` of the work image."""
        return self.radiance.shape[:2]

    def nonfinite_count(self):
        """Number of radiance values that are NaN or +-Inf."""
        return int(np.count_nonzero(~np.isfinite(self.radiance)))

    def require_finite(self, what="reference"):
        """Raise :class:`InvalidReference` with a count if radiance is not finite."""
        bad = ~np.isfinite(self.radiance)
        if bad.any():
            n_nan = int(np.isnan(self.radiance).sum())
            n_inf = int(np.isinf(self.radiance).sum())
            n_px = int(bad.any(axis=2).sum())
            raise InvalidReference(
                f"{what}: radiance has non-finite values ({n_nan} NaN, {n_inf} Inf, "
                f"in {n_px} pixels); samplers cannot use it"
            )

    def digest(self):
        """SHA-256 of the radiance, ids and lines (identifies the reference in a manifest)."""
        h = hashlib.sha256()
        h.update(np.asarray(self.radiance.shape, np.int64).tobytes())
        h.update(self.radiance.tobytes())
        for arr in (self.ids, self.lines):
            h.update(b"-" if arr is None else arr.tobytes())
        return h.hexdigest()


class PixelOracle:
    """Counting access to a reference's radiance.

    Parameters
    ----------
    reference : Reference
        Must have finite radiance.
    budget : int, optional
        Total number of distinct pixels that may ever be evaluated.

    Notes
    -----
    Repeated requests for a pixel are free: they are counted in
    ``n_requests`` but not in ``n_evaluated``. The line buffer is exposed as
    :attr:`lines` because it is rasterized and costs nothing. The radiance
    array itself is never exposed.
    """

    # Total radiance samples allowed (noisy and live oracles set it); None = unlimited.
    sample_budget = None

    def __init__(self, reference, *, budget=None):
        if not isinstance(reference, Reference):
            raise TypeError(f"reference must be a Reference, got {type(reference).__name__}")
        reference.require_finite()
        self._ref = reference
        self.shape = reference.shape
        self.n_pixels = int(self.shape[0] * self.shape[1])
        self._mask = np.zeros(self.shape, dtype=bool)
        self._mask_view = self._mask.view()
        self._mask_view.flags.writeable = False
        # What each evaluated pixel returned, so a sampler (or a +reconstructor
        # composition) can re-read paid-for values at no cost with recall().
        self._values = np.zeros(self.shape + (3,), dtype=np.float32)
        self.n_evaluated = 0
        self.n_requests = 0
        self.n_calls = 0
        self.time_s = 0.0
        self.budget = None if budget is None else int(budget)
        self._limit_stack: list[int] = []
        self._frozen = 0

    # -- what a sampler may know for free ---------------------------------------------
    @property
    def lines(self):
        """(H, W) bool visible-line buffer, or None."""
        return self._ref.lines

    @property
    def has_ids(self):
        """Whether :meth:`evaluate` returns object ids."""
        return self._ref.ids is not None

    @property
    def mask(self):
        """(H, W) bool read-only mask of evaluated pixels."""
        return self._mask_view

    @property
    def evaluated_fraction(self):
        return self.n_evaluated / self.n_pixels

    @property
    def n_samples(self):
        """Radiance samples spent: evaluated pixels times the reference's spp."""
        return self.n_evaluated * int(self._ref.meta.get("spp", 1) or 1)

    @property
    def samples_remaining(self):
        """Samples still allowed by ``sample_budget`` (None if unlimited)."""
        if self.sample_budget is None:
            return None
        return max(0, self.sample_budget - self.n_samples)

    @property
    def remaining(self):
        """New evaluations still allowed by the budget and any active :meth:`limit`."""
        caps = [self.n_pixels - self.n_evaluated]
        if self.budget is not None:
            caps.append(self.budget - self.n_evaluated)
        caps.extend(lim - self.n_evaluated for lim in self._limit_stack)
        return max(0, min(caps))

    # -- evaluation -------------------------------------------------------------------
    def _validate(self, rows, cols):
        rows = np.asarray(rows)
        cols = np.asarray(cols)
        for name, a in (("rows", rows), ("cols", cols)):
            if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
                if a.size == 0:
                    continue
                raise OracleError(f"{name} must be integers, got dtype {a.dtype}")
        if rows.shape != cols.shape:
            raise OracleError(f"rows and cols must have the same shape, got {rows.shape} and {cols.shape}")
        rows = rows.astype(np.intp, copy=False).ravel()
        cols = cols.astype(np.intp, copy=False).ravel()
        H, W = self.shape
        if rows.size and (rows.min() < 0 or rows.max() >= H):
            raise OracleError(f"rows out of range [0, {H}): min {rows.min()}, max {rows.max()}")
        if cols.size and (cols.min() < 0 or cols.max() >= W):
            raise OracleError(f"cols out of range [0, {W}): min {cols.min()}, max {cols.max()}")
        return rows, cols

    def count_new(self, rows, cols):
        """How many distinct pixels of the request are not yet evaluated (costs nothing)."""
        rows, cols = self._validate(rows, cols)
        if rows.size == 0:
            return 0
        flat = np.unique(rows * self.shape[1] + cols)
        return int(np.count_nonzero(~self._mask.ravel()[flat]))

    def evaluate(self, rows, cols, *, confidence=None):
        """Radiance and object ids of the given work-image pixels.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
            Pixel indices (row, column); any integer dtype, same shape.
        confidence : int, optional
            Number of independent passes to average (confidence relocation).
            Only noisy oracles accept values other than 1; a converged
            reference has nothing to average.

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
            None when the reference has no ids.

        Raises
        ------
        OracleError
            Non-integer or out-of-range coordinates, or a call from inside
            ``reconstruct()``.
        BudgetExceeded
            The request holds more new pixels than :attr:`remaining`; nothing
            is evaluated then.
        """
        if self._frozen:
            raise OracleError("evaluate() called during reconstruct(); reconstruction must not evaluate")
        t0 = time.perf_counter()
        rows, cols = self._validate(rows, cols)
        flat = rows * self.shape[1] + cols
        new = np.unique(flat[~self._mask.ravel()[flat]])
        if new.size > self.remaining:
            raise BudgetExceeded(
                f"request holds {new.size} new pixels but only {self.remaining} may be evaluated"
            )
        rgb, ids = self._fetch(rows, cols, new, confidence)
        self._mask.ravel()[new] = True
        self._values.reshape(-1, 3)[flat] = rgb
        self.n_evaluated += int(new.size)
        self.n_requests += int(flat.size)
        self.n_calls += 1
        self.time_s += time.perf_counter() - t0
        return rgb, ids

    def evaluate_relocated(self, rows, cols, confidence):
        """:meth:`evaluate` at a confidence-relocation setting shared by samplers.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
        confidence : int or "auto"
            1 for a plain evaluation, c to average c passes, or "auto" for the
            oracle's per-pixel stopping rule (``evaluate_adaptive``).

        Returns
        -------
        radiance : (n, 3) float32 ndarray
        ids : (n,) uint32 ndarray or None
        """
        if confidence == "auto":
            adaptive = getattr(self, "evaluate_adaptive", None)
            if adaptive is None:
                raise OracleError(
                    "confidence='auto' needs an oracle with a stopping rule (NoisyStackOracle or LiveMitsubaOracle)"
                )
            rgb, ids, _ = adaptive(rows, cols)
            return rgb, ids
        c = int(confidence)
        return self.evaluate(rows, cols) if c == 1 else self.evaluate(rows, cols, confidence=c)

    def recall(self, rows, cols):
        """Values already returned for evaluated pixels; free, and allowed during ``reconstruct()``.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
            Pixels that must all have been evaluated.

        Returns
        -------
        radiance : (n, 3) float32 ndarray
            The latest value :meth:`evaluate` returned for each pixel.
        """
        rows, cols = self._evaluated(rows, cols, "recall")
        return self._values[rows, cols]

    def _evaluated(self, rows, cols, what):
        """Validated ``rows, cols`` that must all have been evaluated (for the free read-backs)."""
        rows, cols = self._validate(rows, cols)
        if not self._mask[rows, cols].all():
            n = int(np.count_nonzero(~self._mask[rows, cols]))
            raise OracleError(f"{what}() of {n} pixels that were never evaluated; use evaluate()")
        return rows, cols

    def noise(self, rows, cols):
        """Standard error of the luminance of evaluated pixels' values; free, like :meth:`recall`.

        A renderer that averages samples per pixel knows their spread at no
        extra cost. Here it comes from the reference's two independent halves:
        ``|Y(h0) - Y(h1)| / 2`` (Rec. 709 luminance) has the variance of the
        reference's own Monte Carlo error (see ``bench.measure.metrics.noise_floor``),
        a one-degree-of-freedom estimate, so callers should pool it over
        several pixels.

        Parameters
        ----------
        rows, cols : (n,) int ndarray
            Pixels that must all have been evaluated.

        Returns
        -------
        sigma : (n,) float32 ndarray or None
            >= 0; NaN where unknown. None when the oracle has no
            estimate at all (a reference without halves, e.g. an HDR photograph).
        """
        return self._noise(*self._evaluated(rows, cols, "noise"))

    @property
    def has_aux(self):
        """Whether :meth:`aux` answers: only oracles over a renderer's passes (noisy stack, live) can."""
        return False

    def aux(self, rows, cols):
        """First-hit albedo and shading normal of evaluated pixels, from the samples they paid for; free.

        A converged reference (an HDR photograph, a user's EXR) has no
        renderer's passes, so it has none: see
        :meth:`oracle.noisy.NoisyStackOracle.aux` and
        :meth:`oracle.rendering.live.LiveMitsubaOracle.aux`.

        Returns
        -------
        albedo, normal : (n, 3) float32 ndarray

        Raises
        ------
        OracleError
            Always, here.
        """
        raise OracleError(f"{type(self).__name__} has no albedo or normal: they come from a renderer's passes "
                          "(a noisy stack or the live oracle), not from a converged image")

    def _noise(self, rows, cols):
        h = self._ref.halves
        if h is None:
            return None
        d = (h[0, rows, cols] - h[1, rows, cols]) @ LUMA_709
        return (0.5 * np.abs(d)).astype(np.float32)

    def _fetch(self, rows, cols, new_flat, confidence):
        """Return radiance (and ids) for the request; subclasses render or average here."""
        if confidence not in (None, 1):
            raise OracleError(
                f"confidence={confidence!r} needs a noisy oracle (NoisyStackOracle or LiveMitsubaOracle); "
                "a converged reference has one value per pixel"
            )
        rgb = self._ref.radiance[rows, cols]
        ids = None if self._ref.ids is None else self._ref.ids[rows, cols]
        return rgb, ids

    # -- guards used by the Sampler base class -----------------------------------------
    @contextlib.contextmanager
    def limit(self, n_new):
        """Allow at most ``n_new`` new evaluations inside the block."""
        self._limit_stack.append(self.n_evaluated + int(n_new))
        try:
            yield
        finally:
            self._limit_stack.pop()

    @contextlib.contextmanager
    def frozen(self):
        """Refuse every evaluation inside the block."""
        self._frozen += 1
        try:
            yield
        finally:
            self._frozen -= 1
