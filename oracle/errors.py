"""The toolkit's own error types: one base, one subclass per kind of bad input.

The command line prints these as one line and exits 2; anything else is a bug
and keeps its traceback. Each also derives from ``ValueError``, so callers
that catch ``ValueError`` keep working.
"""

from __future__ import annotations

__all__ = [
    "DcmBenchError",
    "ConfigError",
    "SceneError",
    "ReferenceFileError",
    "InvalidReference",
    "SamplerError",
    "OracleError",
    "BudgetExceeded",
]


class DcmBenchError(ValueError):
    """Base of every error caused by the user's input rather than by the toolkit."""


class ConfigError(DcmBenchError):
    """A bad command-line value, matrix file, checkpoint list, thresholds file or run directory."""


class SceneError(DcmBenchError):
    """A scene that cannot be resolved, loaded or rendered: unknown name, bad XML, missing mesh."""


class ReferenceFileError(DcmBenchError):
    """A reference or stack file that cannot be read; the message names the file."""


class InvalidReference(ReferenceFileError):
    """A reference image that cannot be used (wrong shapes, non-finite radiance)."""


class SamplerError(DcmBenchError):
    """A sampler, reconstructor or denoiser configured, bound or called with input it cannot use."""


class OracleError(DcmBenchError):
    """A request the oracle refuses (bad coordinates, evaluation while frozen)."""


class BudgetExceeded(OracleError):
    """A request would evaluate more new pixels than the current limit allows."""
