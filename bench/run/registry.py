"""Find samplers, reconstructors and denoisers by name, parse specs like ``dcm[tc=0.1]+fsr+oidn`` into :class:`SamplerSpec`, build them.

Plugins are discovered through the entry-point groups ``dcm_bench.samplers``,
``dcm_bench.reconstructors`` and ``dcm_bench.denoisers``
(:mod:`bench.run.denoisers`), so a third-party distribution adds a sampler by
declaring one in its own ``pyproject.toml``::

    [project.entry-points."dcm_bench.samplers"]
    mysampler = "mypkg.module:MySampler"

The grammar of a spec::

    SPEC  := SAMPLER [ "+" RECONSTRUCTOR ] [ "+" DENOISER ]
    PART  := NAME [ "[" key=value { "," key=value } "]" ]

A ``+`` inside brackets belongs to a value (``oidn[aux=albedo+normal]``), so
stages are split only at top-level ``+``. A name after the sampler is looked
up in the reconstructor group, then in the denoiser group; at most one of
each, the reconstructor first (``stratified+fsr+nlmeans``, ``dcm+oidn``). The
canonical text (``str(spec)``) joins the stages in that order.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from importlib import metadata

import numpy as np

from oracle.errors import ConfigError
from oracle.params import validate
from oracle.protocol import Reconstructor, Sampler, SamplerError
from oracle.reconstruct import linear_fill

# Defined beside the run-directory reader, which orders every table and figure by it.
from bench.store.rundir import PAPER_SAMPLERS
from bench.run.denoisers import DENOISER_GROUP, denoiser_class, denoiser_names, make_denoiser

__all__ = [
    "SAMPLER_GROUP",
    "RECONSTRUCTOR_GROUP",
    "PAPER_SAMPLERS",
    "SamplerSpec",
    "sampler_names",
    "reconstructor_names",
    "list_specs",
    "parse_spec",
    "parse_specs",
    "parse_denoiser",
    "with_denoiser",
    "make_sampler",
    "make_reconstructor",
    "ComposedSampler",
    "DenoisedSampler",
    "base_sampler",
]

SAMPLER_GROUP = "dcm_bench.samplers"
RECONSTRUCTOR_GROUP = "dcm_bench.reconstructors"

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
        raise SamplerError(f"cannot parse sampler spec {spec!r}: expected NAME, NAME[key=value,...] or "
                           f"NAME[...]+RECONSTRUCTOR[...]; valid samplers: {', '.join(sampler_names())}")
    name, body = m.group(1), m.group(2)
    params = {}
    if body is not None and body.strip():
        for item in body.split(","):
            if "=" not in item:
                raise SamplerError(f"cannot parse parameter {item.strip()!r} in {spec!r}: expected key=value")
            k, v = item.split("=", 1)
            params[k.strip()] = _parse_value(v)
    return name, params


def _format_part(name, params):
    if not params:
        return name
    return name + "[" + ",".join(f"{k}={_format_value(v)}" for k, v in params) + "]"


def _pairs(what, params):
    """``params`` (a dict or ``(key, value)`` pairs) as a tuple of pairs, in the order given."""
    items = params.items() if isinstance(params, dict) else params
    try:
        pairs = tuple((k, v) for k, v in items)
    except (TypeError, ValueError):
        raise SamplerError(f"{what}: parameters must be a dict or (key, value) pairs, got {params!r}") from None
    if not all(isinstance(k, str) for k, _ in pairs):
        raise SamplerError(f"{what}: parameter names must be strings, got {params!r}")
    if len({k for k, _ in pairs}) != len(pairs):
        raise SamplerError(f"{what}: a parameter is given twice in {params!r}")
    return pairs


#: The stages a ``+NAME`` after the sampler may name, in text order: entry-point group and the
#: SamplerSpec fields of its name and params. A name is looked up in these groups in this order.
_FOLLOWING = ((RECONSTRUCTOR_GROUP, "reconstructor", "recon_params"),
              (DENOISER_GROUP, "denoiser", "denoise_params"))
_KIND = {SAMPLER_GROUP: "sampler", RECONSTRUCTOR_GROUP: "reconstructor", DENOISER_GROUP: "denoiser"}


def _split_stages(spec):
    """``spec`` cut at every ``+`` outside brackets (``oidn[aux=albedo+normal]`` stays whole)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(spec):
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth = max(0, depth - 1)
        elif ch == "+" and depth == 0:
            parts.append(spec[start:i])
            start = i + 1
    parts.append(spec[start:])
    return parts


@dataclasses.dataclass(frozen=True, eq=False)
class SamplerSpec:
    """A validated sampler spec: ``sampler[params]``, optionally ``+reconstructor[params]``, then ``+denoiser[params]``.

    Text becomes a spec once, at a boundary (the command line, a TOML
    matrix or thresholds file), through :func:`parse_spec`; the runner, the
    cluster, ``check`` and ``timing`` pass the object on, and its text is
    written back only into rows, manifests and messages.
    Building one checks the names against the registry and the parameters
    against the plugin's declared ``params``, so a spec that exists is valid.
    It is hashable and picklable (it crosses to process pools and Dask
    workers); two specs are equal when their canonical texts are, as their
    ``results.csv`` rows are the same rows.

    Parameters
    ----------
    sampler : str
        Registered sampler name.
    params : tuple of (str, object) pairs or dict, optional
        Its parameters, in the order written (the order is kept in the text).
    reconstructor : str, optional
        Registered reconstructor name (``+fsr``).
    recon_params : tuple of (str, object) pairs or dict, optional
    denoiser : str, optional
        Registered denoiser name (``+oidn``), applied to the image the
        sampler (or its reconstructor) gives; built here once, so a denoiser
        whose library is missing is refused with the spec.
    denoise_params : tuple of (str, object) pairs or dict, optional

    Notes
    -----
    The stages of a spec are :meth:`parts`, in the order the text writes
    them. A later stage (a ``+denoiser``) is one more optional name/params
    pair of fields here and one more row of ``_FOLLOWING``, which
    :meth:`parts`, the validation and :func:`parse_spec` all follow.
    """

    sampler: str
    params: tuple = ()
    reconstructor: str | None = None
    recon_params: tuple = ()
    denoiser: str | None = None
    denoise_params: tuple = ()

    def __post_init__(self):
        if not isinstance(self.sampler, str) or not self.sampler:
            raise SamplerError(f"sampler spec: expected a sampler name, got {self.sampler!r}")
        object.__setattr__(self, "params", _pairs(self.sampler, self.params))
        for _, name_field, params_field in _FOLLOWING:
            name = getattr(self, name_field)
            object.__setattr__(self, params_field, _pairs(name or self.sampler, getattr(self, params_field)))
            if name is None and getattr(self, params_field):
                raise SamplerError(f"{self.sampler}: {params_field} given without a {name_field}")
        for group, name, params in self.parts():
            _check_params(_registered(group, name), name, dict(params))
        if self.denoiser is not None:
            # Options that only clash together (oidn's cleanaux without aux) and a missing library, refused here.
            make_denoiser(self.denoiser, **dict(self.denoise_params))

    def parts(self):
        """``(entry-point group, name, params)`` of each stage, in the order the text writes them."""
        out = [(SAMPLER_GROUP, self.sampler, self.params)]
        for group, name_field, params_field in _FOLLOWING:
            if getattr(self, name_field) is not None:
                out.append((group, getattr(self, name_field), getattr(self, params_field)))
        return tuple(out)

    @functools.cached_property
    def text(self):
        """Canonical spelling, the ``sampler`` column of ``results.csv`` (also ``str(spec)``)."""
        return "+".join(_format_part(name, params) for _, name, params in self.parts())

    def __str__(self):
        return self.text

    def __eq__(self, other):
        if not isinstance(other, SamplerSpec):
            return NotImplemented
        return self.text == other.text

    def __hash__(self):
        return hash(self.text)


def parse_spec(spec):
    """Parse and validate a sampler spec: the one place where spec text becomes a :class:`SamplerSpec`.

    Parameters
    ----------
    spec : str or SamplerSpec
        For example ``"dcm"``, ``"dcm[tc=0.1,lazy=false]"``, ``"stratified+fsr"``.
        A :class:`SamplerSpec` is returned as it is.

    Returns
    -------
    SamplerSpec

    Raises
    ------
    SamplerError
        Unparsable text, or an unknown sampler, reconstructor or parameter;
        the one-line message lists the valid ones.
    """
    if isinstance(spec, SamplerSpec):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise SamplerError(f"sampler spec must be a non-empty string, got {spec!r}; "
                           f"valid samplers: {', '.join(sampler_names())}")
    first, *rest = _split_stages(spec)
    name, params = _parse_part(first, spec)
    _registered(SAMPLER_GROUP, name)
    stages, last = {}, -1
    for text in rest:
        sname, sparams = _parse_part(text, spec)
        at = _stage_index(sname, spec)
        group, name_field, params_field = _FOLLOWING[at]
        if at <= last:
            kind = _KIND[group]
            what = (f"more than one '+{kind}'" if at == last
                    else f"a {kind} after its {_KIND[_FOLLOWING[last][0]]}")
            raise SamplerError(f"sampler spec {spec!r} has {what} (grammar: SAMPLER[+RECONSTRUCTOR][+DENOISER]); "
                               f"valid {kind}s: {', '.join(_names(group))}")
        _registered(group, sname)
        stages[name_field], stages[params_field] = sname, tuple(sparams.items())
        last = at
    return SamplerSpec(name, tuple(params.items()), **stages)


def _names(group):
    return {SAMPLER_GROUP: sampler_names, RECONSTRUCTOR_GROUP: reconstructor_names,
            DENOISER_GROUP: denoiser_names}[group]()


def _stage_index(name, spec):
    """Which row of ``_FOLLOWING`` a name after the sampler belongs to: the first group that registers it."""
    for i, (group, _, _) in enumerate(_FOLLOWING):
        if name in _names(group):
            return i
    raise SamplerError(f"unknown reconstructor or denoiser {name!r} in {spec!r}; "
                       f"valid denoisers: {', '.join(denoiser_names()) or '(none)'}; "
                       f"valid reconstructors: {', '.join(reconstructor_names())}")


def parse_specs(samplers):
    """Sampler specs, each parsed by :func:`parse_spec`, in order, without repeats.

    Parameters
    ----------
    samplers : str, SamplerSpec or sequence of them

    Returns
    -------
    specs : tuple of SamplerSpec

    Raises
    ------
    ConfigError
        No spec at all.
    SamplerError
        A spec :func:`parse_spec` refuses.
    """
    if isinstance(samplers, (str, SamplerSpec)):
        samplers = [samplers]
    specs = tuple(dict.fromkeys(parse_spec(s) for s in samplers))
    if not specs:
        raise ConfigError("samplers: expected at least one sampler spec")
    return specs


def parse_denoiser(text):
    """Parse and check one denoiser stage on its own, ``NAME[key=value,...]`` (``--denoise oidn[aux=albedo]``).

    Parameters
    ----------
    text : str

    Returns
    -------
    name : str
    params : tuple of (str, object) pairs
        In the order written; checked, and the denoiser built once (a
        missing library is refused here).
    text : str
        Canonical spelling, as it follows ``+`` in a spec.

    Raises
    ------
    SamplerError
        Unparsable text, an unknown or uninstalled denoiser (the message
        lists the valid ones), or a parameter it refuses.
    """
    if not isinstance(text, str) or not text.strip():
        raise SamplerError(f"denoiser must be a non-empty NAME[key=value,...], got {text!r}; "
                           f"valid denoisers: {', '.join(denoiser_names()) or '(none)'}")
    m = _PART.match(text)
    if not m:
        raise SamplerError(f"cannot parse denoiser {text!r}: expected NAME or NAME[key=value,...]; "
                           f"valid denoisers: {', '.join(denoiser_names()) or '(none)'}")
    name, params = _parse_part(text, text)
    params = _pairs(name, params)
    _check_params(denoiser_class(name), name, dict(params))
    make_denoiser(name, **dict(params))
    return name, params, _format_part(name, params)


def with_denoiser(spec, name, params=()):
    """``spec`` followed by the denoiser ``name[params]`` (``dcm[confidence=8]`` -> ``dcm[confidence=8]+oidn``).

    Raises
    ------
    SamplerError
        ``spec`` has a denoiser already.
    """
    spec = parse_spec(spec)
    if spec.denoiser is not None:
        raise SamplerError(f"sampler spec {spec.text!r} has a denoiser already; one denoiser per spec")
    return SamplerSpec(spec.sampler, spec.params, spec.reconstructor, spec.recon_params, denoiser=name,
                       denoise_params=params)


def _check_params(cls, name, params):
    validate(name, cls.params, params)


def _registered(group, name):
    """The plugin class registered as ``name`` in ``group``; an unknown name lists the valid ones."""
    if group == DENOISER_GROUP:
        return denoiser_class(name)  # an unknown name lists the valid ones there
    if name not in _entry_points(group):
        kind = _KIND[group]
        raise SamplerError(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(_names(group))}")
    return _load(group, name)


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
    return _registered(RECONSTRUCTOR_GROUP, name)(**params)


def make_sampler(spec):
    """Build an unbound sampler (composed with its reconstructor, if the spec has one).

    Parameters
    ----------
    spec : SamplerSpec or str
        The spec; text is parsed by :func:`parse_spec` here, for scripts and
        tests (the runner passes specs it parsed at its boundary).

    Returns
    -------
    Sampler
        With ``sampler.spec`` set to the :class:`SamplerSpec`.
    """
    spec = parse_spec(spec)
    sampler = _load(SAMPLER_GROUP, spec.sampler)(**dict(spec.params))
    sampler.spec = spec
    if spec.reconstructor is not None:
        recon = make_reconstructor(spec.reconstructor, **dict(spec.recon_params))
        sampler = ComposedSampler(sampler, recon)
        sampler.spec = spec
    if spec.denoiser is not None:
        sampler = DenoisedSampler(sampler, make_denoiser(spec.denoiser, **dict(spec.denoise_params)))
        sampler.spec = spec
    return sampler


def base_sampler(sampler):
    """The sampler that chooses the pixels, under any ``+reconstructor`` and ``+denoiser`` wrappers."""
    while isinstance(sampler, _Stage):
        sampler = sampler.inner
    return sampler


class _Stage(Sampler):
    """A stage after a sampler (``+reconstructor``, ``+denoiser``): the inner sampler is bound, stepped and asked.

    Subclasses give the stage's own ``_reconstruct`` (and may check the
    oracle in ``_check_oracle`` before the inner sampler is bound).
    """

    params: dict = {}

    def __init__(self, inner, stage_name):
        super().__init__()
        self.inner = inner
        self.name = f"{inner.name}+{stage_name}"
        self.needs_ids = inner.needs_ids
        self.needs_lines = inner.needs_lines

    def _check_oracle(self):
        pass

    def _setup(self):
        self._check_oracle()
        self.inner.bind(self.oracle, seed=self.seed)
        self.notes = self.inner.notes
        self.stage_marks = self.inner.stage_marks

    def step(self, max_evals):
        # The inner sampler says when it is finished: uniform-spp and adaptive-spp go on spending passes after
        # every pixel has one, which the base class would call finished (a pixel sampler finishes the same way).
        spent = self.inner.step(max_evals)
        self.finished = self.inner.finished
        return spent

    def _step(self, max_evals):  # pragma: no cover - step() above drives the inner sampler
        self.inner.step(max_evals)
        self.finished = self.inner.finished

    def sample_set(self):
        return self.inner.sample_set()


class ComposedSampler(_Stage):
    """``sampler+reconstructor``: the inner sampler chooses pixels, the reconstructor rebuilds the image.

    The inner sampler's :meth:`Sampler.sample_set` gives the pixels, and
    their values come from :meth:`PixelOracle.recall`, so reconstruction
    evaluates nothing.
    """

    def __init__(self, inner, reconstructor):
        super().__init__(inner, reconstructor.name)
        self.reconstructor = reconstructor

    def _reconstruct(self):
        rows, cols = self.inner.sample_set()
        if len(rows) == 0:
            return self.inner._reconstruct()
        values = self.oracle.recall(rows, cols)
        return self.reconstructor(rows, cols, values, self.shape)


class DenoisedSampler(_Stage):
    """``source+denoiser``: any sampler (or ``sampler+reconstructor``) whose image a denoiser cleans.

    The inner sampler chooses and evaluates the pixels; :meth:`reconstruct`
    is its image denoised. The denoiser sees only what a renderer has at
    that cost: the colour and, when its ``aux`` names them, the albedo and
    normal of the passes paid for (:meth:`PixelOracle.aux`, free). Where a
    sampler evaluated only some pixels, the albedo and normal of the others
    are the Delaunay-linear fill of the evaluated ones
    (:func:`oracle.reconstruct.linear_fill`), as the colour's would be.
    Binding refuses, before any evaluation, an oracle without them (a
    converged reference, a photograph) when ``aux`` asks for them.

    Attributes
    ----------
    denoise_s : float or None
        Wall time of the last denoising (the denoiser's ``last_s``); it is
        part of :meth:`reconstruct`'s time, which the drivers report as
        ``reconstruct_s``.
    """

    def __init__(self, inner, denoiser):
        super().__init__(inner, denoiser.name)
        self.denoiser = denoiser
        self.needs_renderer = base_sampler(inner).needs_renderer
        self.denoise_s = None

    @property
    def stage(self):
        """The stage of the sampler underneath (None if it reports none)."""
        for obj in (self.inner, getattr(self.inner, "inner", None)):
            stage = getattr(obj, "stage", None)
            if stage is not None:
                return stage
        return None

    def _check_oracle(self):
        if self.denoiser.aux and not getattr(self.oracle, "has_aux", False):
            raise SamplerError(
                f"{self.denoiser.name} uses {' and '.join(self.denoiser.aux)} images, which come from a renderer's "
                f"passes, and this {type(self.oracle).__name__} has none (a converged reference, a photograph or "
                "a stack rendered without them); use aux=none")

    def _aux_images(self):
        given = {}
        if not self.denoiser.aux:
            return given
        rows, cols = np.nonzero(self.oracle.mask)
        if rows.size == 0:
            return {k: np.zeros(self.shape + (3,), np.float32) for k in self.denoiser.aux}
        albedo, normal = self.oracle.aux(rows, cols)
        for key, values in (("albedo", albedo), ("normal", normal)):
            if key not in self.denoiser.aux:
                continue
            if rows.size == self.oracle.n_pixels:
                img = np.empty(self.shape + (3,), np.float32)
                img[rows, cols] = values
            else:
                img = linear_fill(rows, cols, values, self.shape)
            given[key] = np.ascontiguousarray(img, dtype=np.float32)
        return given

    def _reconstruct(self):
        color = self.inner.reconstruct()
        out = self.denoiser.denoise(color, **self._aux_images())
        self.denoise_s = self.denoiser.last_s
        return out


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
    out.append("Spec syntax: NAME, NAME[key=value,...], NAME[...]+RECONSTRUCTOR[key=value,...], and after either "
               "+DENOISER[key=value,...]")
    out.append("  e.g. dcm   dcm[tc=0.1]   stratified+fsr   random+linear   dcm+oidn   stratified+fsr+nlmeans")
    return out
