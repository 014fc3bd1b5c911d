"""Find denoisers by name and build them: the ``dcm_bench.denoisers`` entry-point group.

A third-party distribution adds one by declaring, in its own ``pyproject.toml``::

    [project.entry-points."dcm_bench.denoisers"]
    mydenoiser = "mypkg.module:MyDenoiser"

where ``MyDenoiser`` subclasses :class:`oracle.protocol.Denoiser`. Kept apart
from :mod:`bench.run.registry` (samplers and reconstructors), which the spec
parser that composes ``SOURCE+denoiser`` builds on.
"""

from __future__ import annotations

import functools
from importlib import metadata

from oracle.protocol import Denoiser, SamplerError

__all__ = ["DENOISER_GROUP", "denoiser_names", "denoiser_class", "make_denoiser", "describe_denoisers"]

DENOISER_GROUP = "dcm_bench.denoisers"


@functools.lru_cache(maxsize=None)
def _entry_points():
    return {ep.name: ep for ep in metadata.entry_points(group=DENOISER_GROUP)}


def denoiser_names():
    """Registered denoiser names, sorted."""
    return sorted(_entry_points())


@functools.lru_cache(maxsize=None)
def denoiser_class(name):
    """The :class:`oracle.protocol.Denoiser` subclass registered as ``name``.

    Raises
    ------
    SamplerError
        An unknown name (the message lists the valid ones), or a plugin that
        cannot be imported or is not a ``Denoiser``.
    """
    if name not in _entry_points():
        raise SamplerError(f"unknown denoiser {name!r}; valid denoisers: {', '.join(denoiser_names()) or '(none)'}")
    try:
        cls = _entry_points()[name].load()
    except ImportError as exc:
        raise SamplerError(f"denoiser {name!r} could not be imported: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, Denoiser)):
        raise SamplerError(f"entry point {name!r} in {DENOISER_GROUP} is not a Denoiser subclass")
    return cls


def make_denoiser(name, **params):
    """Build a registered denoiser; its parameters are checked, and a missing library is refused, here."""
    den = denoiser_class(name)(**params)
    if not den.name:
        den.name = name
    return den


def describe_denoisers():
    """Lines for ``dcm-bench samplers``: each denoiser, its summary and its parameters with their defaults."""
    out = ["Denoisers (run after an image source; see each one's parameters):"]
    for name in denoiser_names():
        try:
            den = make_denoiser(name)
            doc = (type(den).__doc__ or "").strip().splitlines()
            summary = doc[0] if doc else ""
            params = ", ".join(f"{k}={v!r}" for k, v in den.config.items()) or "(no parameters)"
        except Exception as exc:  # a denoiser whose library is missing is listed as such, not fatal
            summary, params = f"unavailable: {exc}", ""
        out.append(f"  {name:<14} {summary}")
        if params:
            out.append(f"  {'':<14} {params}")
    return out
