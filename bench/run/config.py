"""Benchmark matrices: read named ``[matrix.NAME]`` tables from TOML, validate them, apply command-line overrides.

A config file holds one or more matrices::

    [matrix.default]
    scenes = ["office", "photos/", "renders/*.xml"]   # names, files, directories, globs
    samplers = ["dcm", "stratified+fsr", "dcm[tc=0.1]"]
    checkpoints = [1, 2, 6, 10]         # percent of work pixels, in (0, 100]
    seeds = 1                           # N repetitions (seeds 0..N-1) or a list of seeds
    quality = "default"                 # ci | default | paper
    jobs = 1                            # optional: worker processes

Sampler entries become :class:`~bench.run.registry.SamplerSpec` objects
here, and checkpoints a tuple of floats: the runner takes them as they are.
Scene entries are resolved by :func:`bench.run.suites.resolve_scenes` (built-in
names, ``.xml``/``.exr`` files, directories, globs), relative to the config
file's folder, and labelled from their relative paths. The
embedded default (``bench/default.toml``) is what ``dcm-bench run`` runs with
no arguments.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path

from oracle.errors import ConfigError
from oracle.rendering.scenes import QUALITY

from bench.run.registry import SamplerSpec, parse_specs
from bench.run.suites import resolve_scenes

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    try:
        import tomli as tomllib
    except ModuleNotFoundError:  # pragma: no cover
        tomllib = None

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_MATRIX",
    "MATRIX_KEYS",
    "Matrix",
    "parse_checkpoints",
    "parse_seeds",
    "positive_int",
    "nonnegative_int",
    "load_config",
    "get_matrix",
]

DEFAULT_CONFIG = "<embedded default.toml>"
DEFAULT_MATRIX = "default"
MATRIX_KEYS = ("scenes", "samplers", "checkpoints", "seeds", "quality", "jobs")


@dataclasses.dataclass(frozen=True)
class Matrix:
    """One benchmark matrix: every scene x sampler spec x seed, scored at every checkpoint.

    ``samplers`` is a tuple of :class:`~bench.run.registry.SamplerSpec`,
    ``checkpoints`` a sorted tuple of floats and ``seeds`` a tuple of ints,
    each parsed once when the matrix is built.
    """

    name: str
    scenes: tuple
    samplers: tuple
    checkpoints: tuple
    seeds: tuple
    quality: str = "default"
    jobs: int = 1
    source: str = DEFAULT_CONFIG
    #: Per scene: its label (from the relative path) and the ``scenes`` entry that named it.
    scene_labels: tuple = ()
    scene_entries: tuple = ()

    def replace(self, **overrides):
        """A copy with the given fields replaced, validated; ``None`` values are ignored.

        Values may be text, as on the command line (``checkpoints="1,2,6"``,
        ``samplers=["dcm[tc=0.1]"]``): they are parsed here.
        """
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = sorted(set(given) - set(MATRIX_KEYS))
        if unknown:
            raise ConfigError(f"unknown matrix field(s) {', '.join(unknown)}; valid fields: {', '.join(MATRIX_KEYS)}")
        # Not dataclasses.asdict: it would turn the SamplerSpec objects into dicts.
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if "scenes" in given:  # new entries (``--scene``) are resolved from the current directory
            fields.update(scene_labels=(), scene_entries=(), base=None)
        fields.update(given)
        return _validated(fields)


def parse_checkpoints(value):
    """Checkpoints as sorted unique floats in (0, 100].

    Parameters
    ----------
    value : str or sequence of float
        ``"1,2,6,10"`` or ``[1, 2, 6, 10]``.

    Returns
    -------
    checkpoints : tuple of float
    """
    if isinstance(value, str):
        items = [v for v in (s.strip() for s in value.split(",")) if v]
    elif isinstance(value, (int, float)):
        items = [value]
    else:
        items = list(value)
    if not items:
        raise ConfigError("checkpoints: expected at least one percentage in (0, 100]")
    out = []
    for item in items:
        try:
            pct = float(item)
        except (TypeError, ValueError):
            raise ConfigError(f"checkpoints: {item!r} is not a number; expected percentages in (0, 100]") from None
        if isinstance(item, bool) or not math.isfinite(pct) or not 0 < pct <= 100:
            raise ConfigError(f"checkpoints: {item!r} is outside (0, 100]; checkpoints are percentages of pixels")
        out.append(pct)
    return tuple(sorted(set(out)))


def parse_seeds(value):
    """Seeds: an int ``N >= 1`` means ``0 .. N-1``; a list gives them explicitly (non-negative, unique).

    Returns
    -------
    seeds : tuple of int
    """
    if isinstance(value, bool):
        raise ConfigError(f"seeds: expected a count or a list of seeds, got {value!r}")
    if isinstance(value, int):
        if value < 1:
            raise ConfigError(f"seeds: the number of seeds must be >= 1, got {value}")
        return tuple(range(value))
    if isinstance(value, str):
        try:
            return parse_seeds(int(value))
        except ValueError:
            raise ConfigError(f"seeds: expected a positive integer, got {value!r}") from None
    seeds = list(value)
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError(f"seeds: expected a non-empty list of non-negative integers, got {value!r}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: repeated seed in {seeds}")
    return tuple(seeds)


def _str_list(name, value):
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) and v.strip() for v in value):
        raise ConfigError(f"{name}: expected a non-empty list of strings, got {value!r}")
    return tuple(dict.fromkeys(v.strip() for v in value))


def _spec_list(value):
    if isinstance(value, (str, SamplerSpec)):
        value = [value]
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(v, SamplerSpec) or (isinstance(v, str) and v.strip()) for v in value)):
        raise ConfigError(f"samplers: expected a non-empty list of strings, got {value!r}")
    return parse_specs(value)


def _validated(fields):
    quality = fields.get("quality", "default")
    if quality not in QUALITY:
        raise ConfigError(f"quality: expected one of {', '.join(QUALITY)}, got {quality!r}")
    jobs = fields.get("jobs", 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs: expected a positive integer, got {jobs!r}")
    scenes = _str_list("scenes", fields["scenes"])
    labels, entries = tuple(fields.get("scene_labels") or ()), tuple(fields.get("scene_entries") or ())
    if len(labels) != len(scenes) or len(entries) != len(scenes):
        resolved = resolve_scenes(scenes, base=fields.get("base"))
        scenes = tuple(r.scene for r in resolved)
        labels = tuple(r.label for r in resolved)
        entries = tuple(r.entry for r in resolved)
    return Matrix(
        name=str(fields["name"]),
        scenes=scenes,
        samplers=_spec_list(fields["samplers"]),
        checkpoints=parse_checkpoints(fields["checkpoints"]),
        seeds=parse_seeds(fields["seeds"]),
        quality=quality,
        jobs=jobs,
        source=str(fields.get("source", DEFAULT_CONFIG)),
        scene_labels=labels,
        scene_entries=entries,
    )


def load_config(path=None):
    """The raw matrices of a config file (default: the embedded one).

    Parameters
    ----------
    path : str or Path, optional

    Returns
    -------
    matrices : dict of str to dict
    """
    if tomllib is None:  # pragma: no cover
        raise ConfigError("reading TOML needs Python >= 3.11 or the 'tomli' package")
    if path is None:
        text = resources.files("bench").joinpath("default.toml").read_text(encoding="utf-8")
        where = DEFAULT_CONFIG
    else:
        p = Path(path)
        if p.is_dir():
            raise ConfigError(f"config file {str(p)!r} is a directory, not a .toml file")
        if not p.is_file():
            raise ConfigError(f"config file {str(p)!r} does not exist")
        text = p.read_text(encoding="utf-8")
        where = str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {where}: not valid TOML: {exc}") from None
    matrices = data.get("matrix")
    if not isinstance(matrices, dict) or not matrices:
        raise ConfigError(f"config {where}: no [matrix.NAME] table")
    for name, table in matrices.items():
        if not isinstance(table, dict):
            raise ConfigError(f"config {where}: matrix.{name} must be a table")
        unknown = sorted(set(table) - set(MATRIX_KEYS))
        if unknown:
            raise ConfigError(
                f"config {where}: matrix.{name} has unknown key(s) {', '.join(unknown)}; "
                f"valid keys: {', '.join(MATRIX_KEYS)}"
            )
        missing = [k for k in ("scenes", "samplers", "checkpoints") if k not in table]
        if missing:
            raise ConfigError(f"config {where}: matrix.{name} lacks {', '.join(missing)}")
    return matrices


def get_matrix(name=None, *, path=None):
    """A validated :class:`Matrix` from a config file.

    Parameters
    ----------
    name : str, optional
        Matrix name; default ``"default"``, or the only matrix of the file.
    path : str or Path, optional
        Config file; default the embedded ``bench/default.toml``.

    Returns
    -------
    Matrix
    """
    matrices = load_config(path)
    if name is None:
        name = DEFAULT_MATRIX if (DEFAULT_MATRIX in matrices or len(matrices) != 1) else next(iter(matrices))
    if name not in matrices:
        where = DEFAULT_CONFIG if path is None else str(path)
        raise ConfigError(f"config {where} has no matrix {name!r}; matrices: {', '.join(matrices)}")
    table = dict(matrices[name])
    table["scenes"] = _str_list(f"matrix.{name}.scenes", table["scenes"])
    table.setdefault("seeds", 1)
    table.update(name=name, source=DEFAULT_CONFIG if path is None else str(path),
                 base=None if path is None else Path(path).resolve().parent)
    return _validated(table)


def positive_int(text, flag):
    """Parse a command-line count, naming ``flag`` in the error."""
    return _int_at_least(text, flag, 1, "a positive integer")


def nonnegative_int(text, flag):
    """Parse a command-line integer >= 0 (a seed), naming ``flag`` in the error."""
    return _int_at_least(text, flag, 0, "an integer >= 0")


def _int_at_least(text, flag, low, expected):
    try:
        value = int(str(text).strip())
    except ValueError:
        raise ConfigError(f"{flag}: expected {expected}, got {text!r}") from None
    if value < low:
        raise ConfigError(f"{flag}: expected {expected}, got {value}")
    return value
