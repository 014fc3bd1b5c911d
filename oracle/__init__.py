"""oracle: the base layer. Reference images, the counting pixel oracle, and the sampler contract.

Subpackages: :mod:`oracle.io` (EXR files, the reference cache, atomic writes) and
:mod:`oracle.rendering` (Mitsuba 3 and pyrender). Nothing here imports ``dcm``,
``baselines`` or ``bench``, and the modules imported here import neither subpackage.
"""

from .core import PixelOracle, Reference
from .errors import (
                     BudgetExceeded,
                     ConfigError,
                     DcmBenchError,
                     InvalidReference,
                     OracleError,
                     ReferenceFileError,
                     SamplerError,
                     SceneError,
)
from .protocol import Denoiser, Reconstructor, Sampler

__all__ = [
    "BudgetExceeded",
    "ConfigError",
    "DcmBenchError",
    "Denoiser",
    "InvalidReference",
    "OracleError",
    "PixelOracle",
    "Reference",
    "ReferenceFileError",
    "Reconstructor",
    "Sampler",
    "SamplerError",
    "SceneError",
]
