"""The reference cache: one EXR per hash of everything that affects the pixels, under a user cache directory.

A key is a JSON-serialisable dict (scene, resolution, spp, seed, renderer
version, ...). Its canonical JSON (sorted keys, no spaces) is hashed with
SHA-256; the reference lives in ``<dir>/<scene>-<hash16>.exr`` with the key
beside it as ``<scene>-<hash16>.json``. A second request for the same key
reads the file and renders nothing. Two processes asking at once are safe:
an exclusive lock file serialises the producers, and files are moved into
place with ``os.replace``, so a reader never sees a partial file.

Every load checks what it reads: a file that cannot be read (truncated,
emptied), or whose header stamps (scene, quality, spp, seed, size, renderer
and scene versions) disagree with the key (another key's file copied into
this slot), is reported in one line on stderr and produced again. A key file
(``.json``) that is not the key's is rewritten.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from pathlib import Path

from ..core import Reference
from .exr import ExrError, read_reference, write_reference
from .files import atomic_write_text, file_lock, json_default

__all__ = ["cache_dir", "key_digest", "cache_paths", "cached_reference", "stamp_mismatch"]


def cache_dir():
    """The cache directory: ``$DCM_BENCH_CACHE``, else ``$XDG_CACHE_HOME/dcm-bench``, else ``~/.cache/dcm-bench``."""
    env = os.environ.get("DCM_BENCH_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "dcm-bench"


_default_cache_dir = cache_dir  # the keyword argument of the same name shadows it below


def _canonical(key):
    if not isinstance(key, dict):
        raise ValueError(f"key must be a dict, got {type(key).__name__}")
    try:
        return json.dumps(key, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                          allow_nan=False, default=json_default)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"key: {exc}") from None


def key_digest(key):
    """SHA-256 hex digest of the canonical JSON of ``key``."""
    return hashlib.sha256(_canonical(key).encode("ascii")).hexdigest()


def cache_paths(key, *, cache_dir=None):
    """``(exr_path, json_path)`` where ``key``'s reference is cached."""
    root = Path(cache_dir) if cache_dir is not None else _default_cache_dir()
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", str(key.get("scene", "ref"))).strip("._") or "ref"
    name = f"{stem[:64]}-{key_digest(key)[:16]}"
    return root / f"{name}.exr", root / f"{name}.json"


def _notice(text):
    # One line of the tool's own on stderr: a damaged cache entry is not an error, and a Python warning
    # would print a source line with it.
    print(f"dcm-bench: {text}", file=sys.stderr, flush=True)


def _stamp(value):
    """A key or header value as comparable text: ``[9, 12]`` and ``"9x12"`` are the same size."""
    if isinstance(value, (list, tuple)):
        return "x".join(str(v) for v in value)
    return str(value)


# Header stamps compared with the key when both have them. ``quality`` carries " (custom)" in the header
# when spp or size were given beside the preset.
_STAMPS = ("scene", "quality", "spp", "seed", "work_shape", "tiles", "renderer", "scene_version")


def stamp_mismatch(key, ref):
    """What in ``ref``'s header disagrees with ``key``, as text (``None`` when it agrees).

    Parameters
    ----------
    key : dict
        A cache key.
    ref : Reference
        A reference read from the cache, its header in ``ref.meta``.

    Returns
    -------
    problem : str or None
        E.g. ``"scene is 'office', the key says 'cornell'"``.
    """
    meta = ref.meta or {}
    shape = key.get("work_shape")
    if shape is not None and _stamp(shape) != _stamp(ref.shape):
        return f"size is {_stamp(ref.shape)}, the key says {_stamp(shape)}"
    for name in _STAMPS:
        if name not in key or name not in meta:
            continue
        have, want = _stamp(meta[name]), _stamp(key[name])
        if name == "quality" and have.endswith(" (custom)"):
            have = have[: -len(" (custom)")]
        if have != want:
            return f"{name} is {have!r}, the key says {want!r}"
    return None


def _try_read(path, key, *, quiet=False):
    if not path.exists():
        return None
    try:
        # Non-finite radiance is kept as produced; the oracle refuses it with a count.
        ref = read_reference(path, allow_nonfinite=True)
    except ExrError as exc:
        if not quiet:
            _notice(f"ignoring unreadable cache entry ({exc}); producing it again")
        return None
    problem = stamp_mismatch(key, ref)
    if problem is not None:
        if not quiet:
            _notice(f"ignoring cache entry {path} made for another key ({problem}); producing it again")
        return None
    return ref


def _repair_key_file(json_path, key):
    """Rewrite the key file beside a good entry when it is missing, garbage or another key's."""
    want = json.loads(_canonical(key))
    missing = not json_path.is_file()
    if not missing:
        try:
            if json.loads(json_path.read_text(encoding="utf-8")) == want:
                return
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            pass
    try:
        atomic_write_text(json_path, json.dumps(want, indent=2, sort_keys=True) + "\n")
    except OSError:
        return  # a read-only shared cache: the EXR is still good, the key file is only for people
    what = "was missing" if missing else "did not hold this entry's key"
    _notice(f"rewrote the cache key file {json_path}, which {what}")


def cached_reference(key, produce, *, cache_dir=None):
    """Return the reference for ``key``, producing and caching it only if it is not cached yet.

    Parameters
    ----------
    key : dict
        Everything that affects the pixels; JSON-serialisable. ``key["scene"]``
        (default ``"ref"``) names the file.
    produce : callable
        ``produce() -> Reference``; called only on a miss, or when the cached
        file is unreadable or its header disagrees with ``key`` (reported in
        one line on stderr).
    cache_dir : str or Path, optional
        Default :func:`cache_dir`.

    Returns
    -------
    reference : Reference
        Always the one read back from the cache file, so a hit and a miss
        give bit-identical arrays.
    path : Path
        The cache file.
    """
    if not callable(produce):
        raise TypeError(f"produce must be callable, got {type(produce).__name__}")
    exr_path, json_path = cache_paths(key, cache_dir=cache_dir)
    ref = _try_read(exr_path, key)
    if ref is not None:
        _repair_key_file(json_path, key)
        return ref, exr_path
    exr_path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(exr_path.with_name(exr_path.name + ".lock")):
        # Another process may have produced it while we waited for the lock (what was wrong is said already).
        ref = _try_read(exr_path, key, quiet=True)
        if ref is not None:
            _repair_key_file(json_path, key)
            return ref, exr_path
        produced = produce()
        if not isinstance(produced, Reference):
            raise TypeError(f"produce() must return a Reference, got {type(produced).__name__}")
        atomic_write_text(json_path, json.dumps(json.loads(_canonical(key)), indent=2, sort_keys=True) + "\n")
        write_reference(exr_path, produced)
        return read_reference(exr_path, allow_nonfinite=True), exr_path
