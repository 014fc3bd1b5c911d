"""Find samplers and reconstructors by name, parse specs like ``dcm[tc=0.1]+fsr``, and build them.

Plugins are discovered through the entry-point groups ``dcm_bench.samplers``
and ``dcm_bench.reconstructors``, so a third-party distribution adds a
sampler by declaring one in its own ``pyproject.toml``::

    [project.entry-points."dcm_bench.samplers"]
    mysampler = "mypkg.module:MySampler"
"""

from __future__ import annotations

import dataclasses
import functools
import re
from importlib import metadata

from oracle.params import validate
from oracle.protocol import Reconstructor, Sampler, SamplerError

__all__ = [
    "SAMPLER_GROUP",
    "RECONSTRUCTOR_GROUP",
    "PAPER_SAMPLERS",
    "Spec",
    "sampler_names",
    "reconstructor_names",
    "list_specs",
    "parse_spec",
    "make_sampler",
    "make_reconstructor",
    "ComposedSampler",
]

SAMPLER_GROUP = "dcm_bench.samplers"
RECONSTRUCTOR_GROUP = "dcm_bench.reconstructors"
# The DCM paper's own comparison (Section 3.3) plus the random floor.
PAPER_SAMPLERS = ("dcm", "painter", "adaptive", "stratified", "random")

_PART = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_\-]*)\s*(?:\[(.*)\])?\s*$")


@functools.lru_cache(maxsize=None)
def _entry_points(group):
    return {ep.name: ep for ep in metadata.entry_points(group=group)}


def sampler_names():
    """Registered sampler names, sorted."""
    return sorted(_entry_points(SAMPLER_GROUP))


def reconstructor_names():
    """Registered reconstructor names, sorted."""
    return sorted(_entry_points(RECONSTRUCTOR_GROUP))


def list_specs():
    """Every sampler name and every ``sampler+reconstructor`` combination."""
    out = list(sampler_names())
    out += [f"{s}+{r}" for s in sampler_names() for r in reconstructor_names()]
    return out


def _parse_value(text):
    t = text.strip()
    low = t.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    return t


def _format_value(v):
    return repr(v) if isinstance(v, float) else str(v)


def _parse_part(text, spec):
    m = _PART.match(text)
    if not m:
        raise SamplerError(f"cannot parse sampler spec {spec!r}: expected NAME or NAME[key=value,...]")
    name, body = m.group(1), m.group(2)
    params = {}
    if body is not None and body.strip():
        for item in body.split(","):
            if "=" not in item:
                raise SamplerError(f"cannot parse parameter {item.strip()!r} in {spec!r}: expected key=value")
            k, v = item.split("=", 1)
            params[k.strip()] = _parse_value(v)
    return name, params


@dataclasses.dataclass(frozen=True)
class Spec:
    """A parsed sampler spec: ``sampler[params]`` optionally ``+reconstructor[params]``."""

    sampler: str
    params: tuple = ()
    reconstructor: str | None = None
    recon_params: tuple = ()

    @property
    def text(self):
        """Canonical spelling, used as the ``sampler`` column of results."""

        def fmt(name, params):
            if not params:
                return name
            return name + "[" + ",".join(f"{k}={_format_value(v)}" for k, v in params) + "]"

        s = fmt(self.sampler, self.params)
        if self.reconstructor:
            s += "+" + fmt(self.reconstructor, self.recon_params)
        return s

    def __str__(self):
        return self.text


def parse_spec(spec):
    """Parse and validate a sampler spec.

    Parameters
    ----------
    spec : str or Spec
        For example ``"dcm"``, ``"dcm[tc=0.1,lazy=false]"``, ``"stratified+fsr"``.

    Returns
    -------
    Spec

    Raises
    ------
    SamplerError
        Unknown sampler, reconstructor or parameter; the message lists the valid ones.
    """
    if isinstance(spec, Spec):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise SamplerError(f"sampler spec must be a non-empty string, got {spec!r}")
    parts = spec.split("+")
    if len(parts) > 2:
        raise SamplerError(f"sampler spec {spec!r} has more than one '+reconstructor'")
    name, params = _parse_part(parts[0], spec)
    if name not in _entry_points(SAMPLER_GROUP):
        raise SamplerError(f"unknown sampler {name!r}; valid samplers: {', '.join(sampler_names())}")
    cls = _load(SAMPLER_GROUP, name)
    _check_params(cls, name, params)
    rname, rparams = None, {}
    if len(parts) == 2:
        rname, rparams = _parse_part(parts[1], spec)
        if rname not in _entry_points(RECONSTRUCTOR_GROUP):
            raise SamplerError(
                f"unknown reconstructor {rname!r}; valid reconstructors: {', '.join(reconstructor_names())}"
            )
        _check_params(_load(RECONSTRUCTOR_GROUP, rname), rname, rparams)
    return Spec(name, tuple(params.items()), rname, tuple(rparams.items()))


def _check_params(cls, name, params):
    validate(name, cls.params, params)


@functools.lru_cache(maxsize=None)
def _load(group, name):
    try:
        cls = _entry_points(group)[name].load()
    except ImportError as exc:
        raise SamplerError(f"plugin {name!r} in {group} could not be imported: {exc}") from exc
    base = Sampler if group == SAMPLER_GROUP else Reconstructor
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise SamplerError(f"entry point {name!r} in {group} is not a {base.__name__} subclass")
    return cls


def make_reconstructor(name, **params):
    """Build a registered reconstructor."""
    if name not in _entry_points(RECONSTRUCTOR_GROUP):
        raise SamplerError(f"unknown reconstructor {name!r}; valid reconstructors: {', '.join(reconstructor_names())}")
    return _load(RECONSTRUCTOR_GROUP, name)(**params)


def make_sampler(spec):
    """Build an unbound sampler from a spec string (see :func:`parse_spec`)."""
    spec = parse_spec(spec)
    sampler = _load(SAMPLER_GROUP, spec.sampler)(**dict(spec.params))
    sampler.spec = spec.text
    if spec.reconstructor is None:
        return sampler
    recon = make_reconstructor(spec.reconstructor, **dict(spec.recon_params))
    composed = ComposedSampler(sampler, recon)
    composed.spec = spec.text
    return composed


class ComposedSampler(Sampler):
    """``sampler+reconstructor``: the inner sampler chooses pixels, the reconstructor rebuilds the image.

    The inner sampler's :meth:`Sampler.sample_set` gives the pixels, and
    their values come from :meth:`PixelOracle.recall`, so reconstruction
    evaluates nothing.
    """

    params: dict = {}

    def __init__(self, inner, reconstructor):
        super().__init__()
        self.inner = inner
        self.reconstructor = reconstructor
        self.name = f"{inner.name}+{reconstructor.name}"
        self.needs_ids = inner.needs_ids
        self.needs_lines = inner.needs_lines

    def _setup(self):
        self.inner.bind(self.oracle, seed=self.seed)
        self.notes = self.inner.notes
        self.stage_marks = self.inner.stage_marks

    def _step(self, max_evals):
        self.inner.step(max_evals)
        self.finished = self.inner.finished

    def _reconstruct(self):
        rows, cols = self.inner.sample_set()
        if len(rows) == 0:
            return self.inner._reconstruct()
        values = self.oracle.recall(rows, cols)
        return self.reconstructor(rows, cols, values, self.shape)

    def sample_set(self):
        return self.inner.sample_set()


def _summary(obj):
    doc = (type(obj).__doc__ or "").strip().splitlines()
    params = ", ".join(f"{k}={v!r}" for k, v in obj.config.items()) or "(no parameters)"
    return (doc[0] if doc else ""), params


def describe_registry():
    """What ``dcm-bench samplers`` prints: every sampler and reconstructor, its summary and parameters."""
    out = ["Samplers (paper comparison: " + ", ".join(PAPER_SAMPLERS) + "):"]
    for kind, names, make in (("sampler", sampler_names(), make_sampler),
                              ("reconstructor", reconstructor_names(), make_reconstructor)):
        if kind == "reconstructor":
            out.append("Reconstructors (combine as SAMPLER+RECONSTRUCTOR):")
        for name in names:
            try:
                summary, params = _summary(make(name))
            except Exception as exc:  # a plugin that fails to import is listed, not fatal
                summary, params = f"unavailable: {type(exc).__name__}: {exc}", ""
            out.append(f"  {name:<14} {summary}")
            if params:
                out.append(f"  {'':<14} {params}")
    out.append("Spec syntax: NAME, NAME[key=value,...], NAME[...]+RECONSTRUCTOR[key=value,...]")
    out.append("  e.g. dcm   dcm[tc=0.1]   stratified+fsr   random+linear")
    return out
