"""The sampler, reconstructor and denoiser contracts every plugin implements.

This module is the bottom of the toolkit's dependency graph: ``dcm`` and
``baselines`` import it, ``bench`` drives it, and it imports none of them.
"""

from __future__ import annotations

import abc
import time

import numpy as np

from .errors import SamplerError
from .params import validate

__all__ = ["Sampler", "Reconstructor", "Denoiser", "SamplerError"]


class Sampler(abc.ABC):
    """Base class of every progressive image-space sampler.

    Life cycle: ``sampler = Cls(**params)`` -> ``sampler.bind(oracle, seed=s)`` ->
    repeated ``sampler.step(n)`` with ``sampler.reconstruct()`` at any moment.

    A plugin **must** implement

    ``_setup(self)``
        Called by :meth:`bind` once the oracle, shape, line buffer and RNG are
        set. Evaluate nothing here unless it is counted (all evaluation goes
        through ``self.oracle.evaluate``).
    ``_step(self, max_evals) -> None``
        Spend at most ``max_evals`` *new* pixel evaluations (distinct pixels
        not evaluated before, as counted by the oracle), then return. Set
        ``self.finished = True`` when the sampler has nothing left to
        evaluate. Spending zero without finishing is allowed only if the next
        call will make progress (the driver stops after a few idle steps).
    ``_reconstruct(self) -> (H, W, 3) float32 ndarray``
        The current approximate work image. It must not call the oracle.
        Evaluated pixels must hold their evaluated values.

    A plugin **may** implement or set

    ``name`` (class attribute)
        Registry name; defaults to the entry-point name.
    ``params`` (class attribute, dict name -> :class:`oracle.params.Param`)
        Every accepted keyword with its default and its check (a plain value
        is a default with no check). :meth:`__init__` rejects unknown keywords
        with the list of valid ones and values their check refuses, naming
        the parameter and what it expected; ``self.config`` holds the result.
    ``needs_ids`` / ``needs_lines`` (class attributes)
        ``True`` if the sampler cannot run without object ids / a line
        buffer. Samplers that merely *use* them when present leave these
        ``False`` and record what they fell back to in ``self.notes``.
    ``needs_renderer`` (class attribute)
        ``True`` if the sampler spends samples, not pixels, and so needs a
        renderer's independent passes (a noisy stack or the live oracle:
        an oracle with ``evaluate_adaptive``). :meth:`bind` refuses a
        converged image (an HDR photograph, a user's EXR) in one line.
    ``stage_marks`` (instance attribute, dict str -> int)
        Named points in the run, as the evaluated-pixel count at which each
        was reached (for example DCM's ``end_subdivision``). The benchmark
        draws them on plots.
    ``sample_set(self) -> (rows, cols)``
        The pixels whose values the sampler's reconstruction rests on. The
        default is every evaluated pixel (the oracle's mask); it lets a
        ``+reconstructor`` composition rebuild the image from the same set.

    The attributes below are set by :meth:`bind`.

    Attributes
    ----------
    oracle : PixelOracle
        The only source of radiance. Free to call: ``recall`` (values already
        paid for), ``noise`` (their luminance standard error, or None),
        ``mask``, ``remaining`` and the counters.
    shape : tuple of int
        ``(rows, cols)`` of the work image.
    lines : (H, W) bool ndarray or None
        Visible-line buffer (rasterized, costs no evaluations).
    has_ids : bool
        Whether the oracle returns object ids.
    rng : numpy.random.Generator
        Seeded local generator; never use the global one.
    """

    name: str = ""
    params: dict = {}
    needs_ids: bool = False
    needs_lines: bool = False
    needs_renderer: bool = False

    def __init__(self, **params):
        self.config = validate(self.name or type(self).__name__, self.params, params)
        self.oracle = None
        self.finished = False
        self.notes: list[str] = []
        self.stage_marks: dict[str, int] = {}

    # -- binding -----------------------------------------------------------------
    def bind(self, oracle, *, seed=0):
        """Attach the sampler to ``oracle`` and prepare it to run.

        Parameters
        ----------
        oracle : PixelOracle
            Counting oracle; also supplies the shape, the line buffer and
            whether ids exist.
        seed : int, optional
            Seed of the sampler's local RNG.

        Returns
        -------
        self : Sampler
        """
        if self.oracle is not None:
            raise SamplerError(f"{type(self).__name__} is already bound; create a new one")
        self.oracle = oracle
        self.shape = tuple(int(s) for s in oracle.shape)
        self.lines = oracle.lines
        self.has_ids = oracle.has_ids
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        if self.needs_ids and not self.has_ids:
            raise SamplerError(
                f"{type(self).__name__} needs object ids, but the reference has no 'id' channel"
            )
        if self.needs_lines and self.lines is None:
            raise SamplerError(
                f"{type(self).__name__} needs a line buffer, but the reference has no 'line' channel"
            )
        if self.needs_renderer and not callable(getattr(oracle, "evaluate_adaptive", None)):
            raise SamplerError(
                f"{self.name or type(self).__name__} needs a renderer: it spends samples of independent passes "
                "(a noisy stack or the live oracle), and a converged image such as a photograph or a user's EXR "
                "has one value per pixel"
            )
        self._setup()
        return self

    # -- running -----------------------------------------------------------------
    def step(self, max_evals):
        """Advance by at most ``max_evals`` new pixel evaluations.

        Returns
        -------
        spent : int
            New distinct pixels evaluated during this call.
        """
        if self.oracle is None:
            raise SamplerError(f"{type(self).__name__}.step() called before bind()")
        max_evals = int(max_evals)
        if max_evals < 0:
            raise SamplerError(f"max_evals must be >= 0, got {max_evals}")
        before = self.oracle.n_evaluated
        if not self.finished and max_evals > 0:
            with self.oracle.limit(max_evals):
                self._step(max_evals)
        spent = self.oracle.n_evaluated - before
        if self.oracle.n_evaluated >= self.oracle.n_pixels:
            self.finished = True
        return spent

    def run_to(self, n_evaluated, *, max_idle=8):
        """Step until the oracle has counted ``n_evaluated`` pixels or the sampler finishes."""
        idle = 0
        while not self.finished and self.oracle.n_evaluated < n_evaluated:
            if self.step(n_evaluated - self.oracle.n_evaluated) == 0:
                idle += 1
                if idle >= max_idle:
                    break
            else:
                idle = 0
        return self.oracle.n_evaluated

    def reconstruct(self):
        """Current approximate work image; evaluates nothing.

        Returns
        -------
        image : (H, W, 3) float32 ndarray
        """
        if self.oracle is None:
            raise SamplerError(f"{type(self).__name__}.reconstruct() called before bind()")
        with self.oracle.frozen():
            img = self._reconstruct()
        return np.ascontiguousarray(img, dtype=np.float32)

    def sample_set(self):
        """Rows and columns of the pixels the reconstruction rests on."""
        return np.nonzero(self.oracle.mask)

    def _next_in_order(self, order, pos, max_evals):
        """Rows and columns of the next pixels of a fixed visiting ``order`` (flat indices) from ``pos``.

        At most ``max_evals`` and what the oracle's limit allows, for samplers
        whose order is fixed at setup (random, stratified).
        """
        take = max(0, min(int(max_evals), self.oracle.remaining, order.size - pos))
        return np.divmod(order[pos : pos + take], self.shape[1])

    def _check_confidence(self):
        """Check ``self.config['confidence']`` against the bound oracle: ``'auto'`` needs ``evaluate_adaptive``.

        For samplers with a ``confidence`` parameter (confidence relocation,
        Guo 98 sec. 5); its value was checked at construction.
        """
        c = self.config["confidence"]
        who = self.name or type(self).__name__
        if c == "auto" and not callable(getattr(self.oracle, "evaluate_adaptive", None)):
            raise SamplerError(
                f"{who}: confidence=auto needs an oracle with evaluate_adaptive (NoisyStackOracle or "
                f"LiveMitsubaOracle), got {type(self.oracle).__name__}"
            )

    # -- the plugin's part (see the class docstring) ---------------------------------
    @abc.abstractmethod
    def _setup(self):
        """Prepare state after binding."""

    @abc.abstractmethod
    def _step(self, max_evals):
        """Spend at most ``max_evals`` new evaluations."""

    @abc.abstractmethod
    def _reconstruct(self):
        """Return the current (H, W, 3) approximation without evaluating."""


class Reconstructor(abc.ABC):
    """Base class of scattered-data reconstructors (``+name`` in a sampler spec).

    A reconstructor is a stateless map from known pixels to a full image.

    A plugin **must** implement

    ``__call__(self, rows, cols, values, shape) -> (H, W, 3) float32``
        ``rows``, ``cols`` : (n,) int arrays of known pixels; ``values`` :
        (n, 3) float32 linear radiance; ``shape`` : (H, W). Known pixels keep
        their values exactly in the output. Never returns NaN.

    A plugin **may** declare ``params`` (dict name -> :class:`oracle.params.Param`) like a sampler.
    """

    name: str = ""
    params: dict = {}

    def __init__(self, **params):
        self.config = validate(self.name or type(self).__name__, self.params, params)

    @abc.abstractmethod
    def __call__(self, rows, cols, values, shape):
        """Return the (H, W, 3) float32 image through the known pixels."""


def _check_image(name, image, shape=None):
    """``image`` as a C-contiguous (M, N, 3) float32 array, or one error naming ``name``."""
    if not isinstance(image, np.ndarray):
        raise SamplerError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.float32:
        # Refused, not converted: the toolkit keeps float32 and never changes a caller's precision silently.
        raise SamplerError(f"{name} must be float32, got {image.dtype} (convert with .astype(np.float32))")
    want = "(M, N, 3)" if shape is None else f"{tuple(shape)}, the shape of color,"
    if image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 1 or (
            shape is not None and image.shape != tuple(shape)):
        raise SamplerError(f"{name} must have shape {want} got {image.shape}")
    if not np.isfinite(image).all():
        raise SamplerError(f"{name} must be finite (it holds NaN or infinity)")
    return np.ascontiguousarray(image)


class Denoiser(abc.ABC):
    """Base class of image denoisers (``SOURCE+name`` after an image source).

    A denoiser maps the noisy linear-radiance image a renderer has at some
    cost, and optionally the first-hit albedo and shading normal from the
    same passes, to a denoised image. It never sees the reference.

    A plugin **must** implement

    ``_denoise(self, color, albedo, normal) -> (M, N, 3) float32``
        ``color`` : (M, N, 3) float32, finite, C-contiguous; ``albedo`` and
        ``normal`` : the same, or None. :meth:`denoise` has checked them, and
        passes only the auxiliary images named in ``self.aux`` (others are
        None). It must not modify its inputs, must return a finite image of
        ``color``'s shape, and must give the same output for the same input.

    A plugin **may** implement or set

    ``name`` (class attribute)
        Registry name; defaults to the entry-point name.
    ``params`` (class attribute, dict name -> :class:`oracle.params.Param`)
        Accepted keywords, validated at construction as for a sampler;
        ``self.config`` holds the result.
    ``aux`` (class or instance attribute, tuple of str)
        The auxiliary images this configured denoiser uses, a subset of
        ``('albedo', 'normal')`` in that order; ``()`` (the default) for
        colour only. :meth:`denoise` refuses a call that lacks one of them,
        and a driver reads it to know what to pass.

    Attributes
    ----------
    last_s : float or None
        Wall time of the last :meth:`denoise` call in seconds (validation
        included), for the cost of denoising wherever time is reported.
    """

    name: str = ""
    params: dict = {}
    aux: tuple = ()

    def __init__(self, **params):
        self.config = validate(self.name or type(self).__name__, self.params, params)
        self.last_s = None

    def denoise(self, color, *, albedo=None, normal=None):
        """Denoise ``color``, guided by ``albedo`` and ``normal`` where the denoiser uses them.

        Parameters
        ----------
        color : (M, N, 3) float32 ndarray
            Noisy linear radiance.
        albedo : (M, N, 3) float32 ndarray, optional
            First-hit albedo from the same passes, in [0, 1].
        normal : (M, N, 3) float32 ndarray, optional
            First-hit shading normal from the same passes, in [-1, 1].
            Images the denoiser does not use (see ``aux``) are checked,
            then ignored, so a driver may pass every image it has.

        Returns
        -------
        image : (M, N, 3) float32 ndarray

        Raises
        ------
        SamplerError
            An image of the wrong type, dtype or shape, or holding NaN (the
            message names it), or an auxiliary image the denoiser needs is
            missing.
        """
        t0 = time.perf_counter()
        who = self.name or type(self).__name__
        color = _check_image("color", color)
        given = {"albedo": albedo, "normal": normal}
        for key in ("albedo", "normal"):
            if given[key] is not None:
                given[key] = _check_image(key, given[key], color.shape)
        missing = [k for k in self.aux if given[k] is None]
        if missing:
            raise SamplerError(f"{who} uses {' and '.join(self.aux)} images; {', '.join(missing)} not given")
        use = {k: (given[k] if k in self.aux else None) for k in given}
        out = self._denoise(color, use["albedo"], use["normal"])
        out = np.ascontiguousarray(out, dtype=np.float32)
        if out.shape != color.shape:
            raise RuntimeError(f"{who} returned shape {out.shape} for an input of shape {color.shape}")
        self.last_s = time.perf_counter() - t0
        return out

    @abc.abstractmethod
    def _denoise(self, color, albedo, normal):
        """Return the denoised (M, N, 3) image of checked inputs."""
