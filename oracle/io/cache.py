"""The reference cache: one EXR per hash of everything that affects the pixels, under a user cache directory.

A key is a JSON-serialisable dict (scene, resolution, spp, seed, renderer
version, ...). Its canonical JSON (sorted keys, no spaces) is hashed with
SHA-256; the reference lives in ``<dir>/<scene>-<hash16>.exr`` with the key
beside it as ``<scene>-<hash16>.json``. A second request for the same key
reads the file and renders nothing. Two processes asking at once are safe:
an exclusive lock file serialises the producers, and files are moved into
place with ``os.replace``, so a reader never sees a partial file.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
from pathlib import Path

from ..core import Reference
from .exr import ExrError, read_reference, write_reference
from .files import atomic_write_text, file_lock, json_default

__all__ = ["cache_dir", "key_digest", "cache_paths", "cached_reference"]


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


def _try_read(path):
    if not path.exists():
        return None
    try:
        # Non-finite radiance is kept as produced; the oracle refuses it with a count.
        return read_reference(path, allow_nonfinite=True)
    except ExrError as exc:
        warnings.warn(f"ignoring unreadable cache entry ({exc}); producing it again", stacklevel=3)
        return None


def cached_reference(key, produce, *, cache_dir=None):
    """Return the reference for ``key``, producing and caching it only if it is not cached yet.

    Parameters
    ----------
    key : dict
        Everything that affects the pixels; JSON-serialisable. ``key["scene"]``
        (default ``"ref"``) names the file.
    produce : callable
        ``produce() -> Reference``; called only on a miss (or when the cached
        file is unreadable, which is reported with a warning).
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
    ref = _try_read(exr_path)
    if ref is not None:
        return ref, exr_path
    exr_path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(exr_path.with_name(exr_path.name + ".lock")):
        # Another process may have produced it while we waited for the lock.
        ref = _try_read(exr_path)
        if ref is not None:
            return ref, exr_path
        produced = produce()
        if not isinstance(produced, Reference):
            raise TypeError(f"produce() must return a Reference, got {type(produced).__name__}")
        atomic_write_text(json_path, json.dumps(json.loads(_canonical(key)), indent=2, sort_keys=True) + "\n")
        write_reference(exr_path, produced)
        return read_reference(exr_path, allow_nonfinite=True), exr_path
