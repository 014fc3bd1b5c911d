"""Atomic file writes, a file lock, JSON defaults and version stamps for every file the toolkit writes."""

from __future__ import annotations

import contextlib
import datetime
import os
import platform
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["atomic_path", "atomic_write_text", "atomic_save_npz", "file_lock", "json_default", "versions",
           "now_iso"]


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; move it into place when the block ends without error.

    The temporary file gets the permissions a plain create would give. On an
    error (Ctrl-C included) it is removed and ``path`` is left as it was, so a
    reader never sees a partial file.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text):
    """Write ``text`` (UTF-8) to ``path`` atomically, creating its directory; fsync before the move."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def atomic_save_npz(path, **arrays):
    """Write a compressed ``.npz`` to ``path`` atomically, creating its directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


@contextlib.contextmanager
def file_lock(path):
    """Hold an exclusive ``flock`` on ``path`` (created if missing) inside the block."""
    if fcntl is None:  # pragma: no cover
        yield
        return
    with open(path, "a+b") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def json_default(obj):
    """``json.dumps(default=...)`` for NumPy scalars and arrays, tuples, sets and paths; else TypeError."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"value {obj!r} of type {type(obj).__name__} is not JSON-serialisable")


_STAMPED = ("mitsuba", "drjit", "scikit-image", "flip-evaluator", "colour-science")


def versions(dists=_STAMPED):
    """Toolkit, Python, NumPy, OS and the named distributions' versions (None when not installed)."""
    try:
        toolkit = metadata.version("dcm-bench")
    except metadata.PackageNotFoundError:
        toolkit = None
    out = {"toolkit": toolkit, "python": platform.python_version(), "numpy": np.__version__,
           "os": platform.platform()}
    for dist in dists:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def now_iso():
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
