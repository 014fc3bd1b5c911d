"""The ``results.csv`` contract: its columns, typed reading, appending under the lock, completeness for resume.

Columns (:data:`COLUMNS`, a stable contract):

=================  ===========================================================
scene              scene label (built-in name, or the file's stem)
sampler            canonical spec text (``str(SamplerSpec)``), e.g. ``dcm[tc=0.1]``
params             JSON of the spec's parameters; reconstructor and denoiser ones under
                   ``"+NAME"``
seed               sampler seed
checkpoint_pct     requested percentage of work pixels (of the reference's
                   samples, for a spp peer: ``uniform-spp``, ``adaptive-spp+DENOISER``)
evaluated_pct      share of a full render's samples actually spent, in % (the
                   x-axis): the pixels evaluated for a pixel sampler, each at
                   the reference's spp; the samples of its independent passes
                   over the reference's for a spp peer
n_evaluated        distinct pixels evaluated; n_requests: pixels requested
                   including repeats; n_samples: n_evaluated x reference spp
                   (for a spp peer, the samples of its passes)
rel_l1 ... de2000  :data:`bench.measure.metrics.METRICS` on the output image (the work
                   image after ``oracle.filter.filter_down``)
rel_l1_work,       the relative norms on the work image itself
rel_l2_work
sampler_s          sampler time from bind to this checkpoint, oracle time
                   excluded (cumulative)
reconstruct_s      time of this checkpoint's ``reconstruct()`` alone; for a
                   ``+denoiser`` spec the denoising included (the notes give
                   its share)
oracle_s           time inside ``oracle.evaluate`` (cumulative)
wall_s             wall time of the run up to this row, scoring included
stage              the sampler's ``stage`` attribute, if it has one
quality            reference quality preset (``file`` for a user EXR)
work_height/width  work-image shape
notes              the sampler's notes, joined with ``"; "``
status             ``ok`` or ``error``
error              ``Type: message`` for error rows
=================  ===========================================================
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from oracle.errors import ConfigError, DcmBenchError
from oracle.io.files import atomic_write_text, file_lock, json_default

from bench.store.layout import RunLayout, slug
from bench.measure.metrics import METRIC_COLUMNS

__all__ = ["COLUMNS", "NUMERIC_COLUMNS", "LOCK_NAME", "RowsNotWritten", "read_results", "ok_rows", "run_key",
           "append_rows", "keep_rows", "check_outputs", "completed_runs", "locked", "update_json"]

COLUMNS = (
    "scene", "sampler", "params", "seed", "checkpoint_pct", "evaluated_pct", "n_evaluated", "n_requests",
    "n_samples", *METRIC_COLUMNS, "sampler_s", "reconstruct_s", "oracle_s", "wall_s", "stage", "quality", "work_height", "work_width", "notes", "status", "error",
)
#: Read as float (a blank cell is NaN); ``seed`` is read as int.
NUMERIC_COLUMNS = (
    "checkpoint_pct", "evaluated_pct", "n_evaluated", "n_requests", "n_samples", *METRIC_COLUMNS, "sampler_s", "reconstruct_s", "oracle_s", "wall_s", "work_height", "work_width",
)
_REQUIRED = ("scene", "sampler", "seed", "checkpoint_pct", "status")
# Serialises writers of one run directory (two ``dcm-bench run -o DIR`` at once).
LOCK_NAME = ".lock"


class RowsNotWritten(DcmBenchError):
    """``results.csv`` could not take a run's rows (read-only, disk full); the message says where they are kept.

    ``kept`` is the file holding them (``None`` when they went to stderr).
    """

    def __init__(self, message, kept=None):
        super().__init__(message)
        self.kept = kept


def locked(root):
    """The exclusive lock of run directory ``root`` (created if missing), as a context manager."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    return file_lock(root / LOCK_NAME)


def _format(value):
    if value is None:
        return ""
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)


def _to_float(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def _csv_path(path):
    path = Path(path)
    return path if path.suffix == ".csv" else RunLayout(path).results


def _raw_rows(path):
    """Complete rows as strings; a last line cut short by a killed writer is dropped."""
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in _REQUIRED if c not in (reader.fieldnames or ())]
        if missing:
            raise ConfigError(f"{path} lacks column(s) {', '.join(missing)} (expected a dcm-bench results.csv)")
        return [r for r in reader if r.get("status") in ("ok", "error") and None not in r]


def read_results(path, *, missing_ok=False):
    """The rows of a ``results.csv``, numeric columns as floats (blank -> NaN) and seeds as ints.

    Parameters
    ----------
    path : str or Path
        A run directory or its ``results.csv``.
    missing_ok : bool
        Return no rows for an absent file instead of raising.

    Returns
    -------
    rows : list of dict
        ``ok`` and ``error`` rows; a last line cut short by a killed writer is dropped.
    """
    csv_path = _csv_path(path)
    if not csv_path.is_file():
        if missing_ok:
            return []
        where = csv_path.parent
        what = "is not a directory" if not where.is_dir() else "has no results.csv"
        raise ConfigError(f"run_dir: {str(where)!r} {what} (expected a dcm-bench run directory)")
    rows = []
    for raw in _raw_rows(csv_path):
        row = dict(raw)
        for col in NUMERIC_COLUMNS:
            if col in row:
                row[col] = _to_float(row[col])
        seed = _to_float(row.get("seed"))
        row["seed"] = int(seed) if math.isfinite(seed) else -1
        rows.append(row)
    return rows


def ok_rows(rows):
    """Rows whose status is ``ok`` (failed runs carry no results)."""
    return [r for r in rows if r.get("status", "ok") == "ok"]


def run_key(row):
    """``(scene, sampler, seed)``: what identifies one run's rows."""
    return (str(row["scene"]), str(row["sampler"]), int(float(row["seed"])))


def check_header(path, text=None):
    """Refuse a ``results.csv`` written with other columns than :data:`COLUMNS`."""
    path = Path(path)
    if text is None:
        if not path.is_file():
            return
        with open(path, encoding="utf-8") as fh:
            text = fh.readline()
    if text:
        header = next(csv.reader(io.StringIO(text.splitlines()[0])))
        if tuple(header) != COLUMNS:
            raise ConfigError(f"{path} has other columns than this version writes; use a new output directory")


def append_rows(run_dir, rows):
    """Append one run's rows to ``DIR/results.csv``, replacing older rows of the same runs.

    Holds an exclusive lock on ``DIR/.lock`` while writing and fsyncs before
    returning, so concurrent writers never interleave and a killed process
    loses nothing already returned from here.

    Parameters
    ----------
    run_dir : str or Path
    rows : list of dict
        Keyed by :data:`COLUMNS`.

    Raises
    ------
    RowsNotWritten
        The file could not be written (read-only, disk full): ``results.csv``
        is left as it was and the rows are kept in another file
        (:func:`keep_rows`), which the message names.
    """
    layout = RunLayout(run_dir)
    keys = {run_key(r) for r in rows}
    try:
        with locked(layout.root):
            _append_locked(layout.results, rows, keys)
    except OSError as exc:
        kept = keep_rows(rows, layout.root)
        where = f"kept in {kept}" if kept is not None else "printed above"
        raise RowsNotWritten(f"could not write {layout.results} ({exc.strerror or exc}); the {len(rows)} rows "
                             f"of this run are {where}; the runs before it are in results.csv", kept) from None


def _append_locked(path, rows, keys):
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    check_header(path, text)
    old = _raw_rows(path) if text else []
    if any(run_key(r) in keys for r in old) or (text and not text.endswith("\n")):
        keep = [r for r in old if run_key(r) not in keys]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(keep)
        atomic_write_text(path, buf.getvalue())
        text = buf.getvalue()
    size = len(text.encode("utf-8"))
    try:
        with open(path, "a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            if not text:
                writer.writerow(COLUMNS)
            for r in rows:
                writer.writerow([_format(r.get(c)) for c in COLUMNS])
            fh.flush()
            os.fsync(fh.fileno())
    except OSError:
        # A disk that filled half-way: cut the file back, so no row is both here and in the kept file.
        try:
            if path.is_file() and path.stat().st_size > size:
                os.truncate(path, size)
        except OSError:
            pass
        raise


def _rows_text(rows):
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow([_format(r.get(c)) for c in COLUMNS])
    return buf.getvalue()


def keep_rows(rows, run_dir):
    """Save rows that ``results.csv`` refused in a CSV of the same columns elsewhere; return its path.

    Tried in order: the system's temporary directory, then the home directory
    (another file system than a full disk, most often); if neither can be
    written, the CSV goes to stderr and ``None`` is returned.
    """
    text = _rows_text(rows)
    name = f"dcm-bench-unsaved-{slug(Path(run_dir).resolve().name)}-"
    for where in (tempfile.gettempdir(), Path.home()):
        try:
            fd, path = tempfile.mkstemp(prefix=name, suffix=".csv", dir=where)
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            return Path(path)
        except OSError:
            continue
    sys.stderr.write(text)
    sys.stderr.flush()
    return None


def _probe_dir(path):
    """Why a file cannot be created in existing directory ``path`` (None when it can)."""
    try:
        fd, probe = tempfile.mkstemp(dir=path, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def check_outputs(run_dir, scenes=()):
    """Refuse a run directory the run could not write to the end, before any work starts.

    Checks that ``run_dir`` (created if missing) and the ``artifacts/``,
    ``artifacts/SCENE/`` and ``plots/`` folders in it take new files, and that
    every file a run rewrites or appends to (``results.csv``, the lock,
    ``manifest.json``, ``references.json``, ``report.html``) can be opened for
    writing where it exists already. Nothing in the directory is changed.

    Parameters
    ----------
    run_dir : str or Path
    scenes : sequence of str, optional
        Labels of the run's scenes.

    Raises
    ------
    ConfigError
        Naming the first path that cannot be written and why.
    """
    layout = RunLayout(run_dir)
    dirs = [layout.root, layout.root / "artifacts", *(layout.scene_dir(s) for s in scenes), layout.plots]
    for d in dirs:
        if d.exists() and not d.is_dir():
            raise ConfigError(f"output path {str(d)!r} is a file, not a directory")
        if d.is_dir():
            why = _probe_dir(d)
            if why is not None:
                raise ConfigError(f"output directory {str(d)!r} is not writable: {why}")
    for f in (layout.results, layout.root / LOCK_NAME, layout.manifest, layout.references, layout.report):
        if f.is_dir():
            raise ConfigError(f"output file {str(f)!r} is a directory")
        if f.exists():
            try:
                with open(f, "ab"):
                    pass
            except OSError as exc:
                raise ConfigError(f"output file {str(f)!r} is not writable: {exc.strerror or exc}") from None


def completed_runs(run_dir, checkpoints):
    """The (scene, sampler, seed) runs whose rows are ``ok`` at every one of ``checkpoints``.

    Returns
    -------
    done : set of (str, str, int)
    """
    want = {float(p) for p in checkpoints}
    ok = {}
    for r in read_results(run_dir, missing_ok=True):
        try:
            key, pct = run_key(r), float(r["checkpoint_pct"])
        except (TypeError, ValueError, KeyError):
            continue
        if r["status"] == "ok":
            ok.setdefault(key, set()).add(pct)
    return {k for k, pcts in ok.items() if want <= pcts}


def update_json(path, update):
    """Read-modify-write a run directory's JSON file (manifest, references) under the run's lock.

    ``update(current) -> new``; an absent or unreadable file reads as ``{}``.
    """
    path = Path(path)
    with locked(path.parent):
        try:
            current = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
        except json.JSONDecodeError:
            current = {}
        new = update(current)
        atomic_write_text(path, json.dumps(new, indent=1, sort_keys=False, default=json_default))
    return new
