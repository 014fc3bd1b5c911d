"""Declared plugin parameters: a default and a check each, validated once when a plugin is built.

A sampler or reconstructor declares ``params = {name: Param(default, check)}``;
the base class validates keywords and values at construction, and the
registry builds nothing to reject a bad spec (``dcm[tc=abc]``) before any
work. A plain value instead of a :class:`Param` is a default with no check.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .errors import SamplerError

__all__ = ["Param", "number", "integer", "power_of_two", "choice", "flag", "optional_flag", "confidence",
           "share_or_auto", "defaults", "validate"]


@dataclasses.dataclass(frozen=True)
class Check:
    """A predicate on a value and the words for what it accepts (``"a number >= 0"``)."""

    accepts: Callable[[object], bool]
    expected: str
    #: A value of the right kind that the check refuses, for conformance tests; None when every one is valid.
    refused: object = None


@dataclasses.dataclass(frozen=True)
class Param:
    """One declared parameter: its default and its :class:`Check` (None: anything goes)."""

    default: object
    check: Check | None = None


def _is_number(v):
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)


def _is_integer(v):
    return not isinstance(v, bool) and isinstance(v, (int, np.integer))


def _bounds_text(lo, hi):
    if lo is not None and hi is not None:
        return f" in [{lo:g}, {hi:g}]"
    if lo is not None:
        return f" >= {lo:g}"
    if hi is not None:
        return f" <= {hi:g}"
    return ""


def _in(v, lo, hi):
    return (lo is None or v >= lo) and (hi is None or v <= hi)


def number(*, min=None, max=None, positive=False):
    """A finite real number in ``[min, max]`` (``positive``: strictly above 0)."""
    if positive:
        if min is not None or max is not None:
            raise ValueError("number(): give positive=True or bounds, not both")
        return Check(lambda v: _is_number(v) and v > 0, "a positive number", refused=0)
    return Check(lambda v: _is_number(v) and _in(v, min, max), "a finite number" + _bounds_text(min, max),
                 refused=None if min is None else min - 1)


def integer(*, min=None, max=None, optional=False):
    """An integer in ``[min, max]`` (``optional``: or None, meaning "decide from the data")."""
    text = ("none or an integer" if optional else "an integer") + _bounds_text(min, max)
    return Check(lambda v: (optional and v is None) or (_is_integer(v) and _in(v, min, max)), text,
                 refused=None if min is None else min - 1)


def power_of_two():
    """A power of two >= 1."""
    return Check(lambda v: _is_integer(v) and v >= 1 and not (v & (v - 1)), "a power of two >= 1", refused=3)


def choice(*values):
    """One of ``values``."""
    return Check(lambda v: any(v == c and type(v) is type(c) for c in values),
                 "one of " + ", ".join(repr(c) for c in values))


def flag():
    """True or False."""
    return Check(lambda v: v is True or v is False, "true or false")


def optional_flag():
    """None (decide from the data), True or False."""
    return Check(lambda v: v is None or v is True or v is False, "none, true or false")


def confidence():
    """An integer number of passes >= 1, or ``'auto'`` (confidence relocation, Guo 98 sec. 5)."""
    return Check(lambda v: v == "auto" or (_is_integer(v) and v >= 1), "an integer >= 1 or 'auto'", refused=0)


def share_or_auto(*, min=0.0):
    """A share in ``[min, 1]``, or ``'auto'`` (the plugin decides as it goes)."""
    return Check(lambda v: v == "auto" or (_is_number(v) and _in(v, min, 1)),
                 f"a number in [{min:g}, 1] or 'auto'", refused=min - 1)


def defaults(declared):
    """``{name: default}`` of a ``params`` declaration."""
    return {k: (p.default if isinstance(p, Param) else p) for k, p in declared.items()}


def validate(who, declared, given):
    """The full configuration of a plugin: ``given`` over the declared defaults, every value checked.

    Parameters
    ----------
    who : str
        The plugin's name, for messages.
    declared : dict
        Its ``params`` declaration.
    given : dict
        The keywords a user gave.

    Returns
    -------
    config : dict

    Raises
    ------
    SamplerError
        An unknown keyword (the message lists the valid ones) or a value its check refuses.
    """
    unknown = sorted(set(given) - set(declared))
    if unknown:
        valid = ", ".join(sorted(declared)) or "(none)"
        raise SamplerError(f"{who}: unknown parameter(s) {', '.join(unknown)}; valid parameters: {valid}")
    for key, value in given.items():
        p = declared[key]
        check = p.check if isinstance(p, Param) else None
        if check is not None and not check.accepts(value):
            raise SamplerError(f"{who}: parameter {key} must be {check.expected}, got {value!r}")
    return {**defaults(declared), **given}
