"""A benchmark matrix's runs on a Dask ``distributed`` cluster: connection, task submission, row collection.

The client (``dcm-bench run --scheduler ADDRESS``) does everything that
touches the run directory; workers need no shared filesystem. Each
reference is scattered once to the workers: a worker that runs a task of
that scene fetches it (from the client or from a peer) and keeps it for the
scene's other tasks. A task runs :func:`bench.run.single.run_one` on the worker,
writes its artifacts to a temporary directory there, and returns its rows
and the artifact files' bytes; the client writes the files, then appends the
rows to ``results.csv`` as each run finishes. So a killed client loses no
finished run, and ``--resume`` works as locally.

A worker that dies mid-task: the scheduler runs the task again elsewhere
(up to ``distributed.scheduler.allowed-failures`` times, then the run gets
``status=error`` rows). Its rows are written once, when the one result comes
back. If the dead worker held the only copy of a reference, the reference is
scattered again and the runs that needed it are resubmitted, including runs
that had finished there but whose result had not yet reached the client.
"""

from __future__ import annotations

import os
import tempfile
import uuid
from concurrent.futures import CancelledError
from pathlib import Path

from oracle.errors import ConfigError
from oracle.io.files import atomic_path

from bench.run.single import run_one
from bench.run.sources import output_image, scale_of
from bench.store.layout import RunLayout

__all__ = ["ENV_ADDRESS", "scheduler_from_env", "connect", "worker_count", "run_remote", "run_on_cluster"]

#: Dask's own variable for the scheduler address (``dask.config`` key ``scheduler-address``).
ENV_ADDRESS = "DASK_SCHEDULER_ADDRESS"

# Resubmissions of one run after its reference was lost with a worker.
_MAX_RESUBMITS = 3
# Retries of one scatter whose chosen worker died before it arrived.
_SCATTER_RETRIES = 3


def scheduler_from_env(scheduler=None, scheduler_file=None, *, environ=None):
    """The scheduler a command line asks for: ``--scheduler``, else ``--scheduler-file``, else ``$DASK_SCHEDULER_ADDRESS``.

    Returns
    -------
    scheduler : str or None
    scheduler_file : str or None
        Both None: run locally.
    """
    if scheduler and scheduler_file:
        raise ConfigError("give --scheduler ADDRESS or --scheduler-file FILE, not both")
    if scheduler or scheduler_file:
        return scheduler or None, scheduler_file or None
    env = (os.environ if environ is None else environ).get(ENV_ADDRESS, "").strip()
    return (env or None), None


def _timeout():
    import dask.config  # deferred: distributed, only cluster runs need it
    from dask.utils import parse_timedelta

    return parse_timedelta(dask.config.get("distributed.comm.timeouts.connect", "30s"), default="seconds")


def connect(scheduler=None, *, scheduler_file=None, timeout=None):
    """A ``distributed.Client`` connected to a running scheduler.

    Parameters
    ----------
    scheduler : str, optional
        Address such as ``tcp://10.0.0.5:8786``.
    scheduler_file : str or Path, optional
        JSON file written by ``dask scheduler --scheduler-file FILE``.
    timeout : float, optional
        Seconds to wait for the scheduler; default Dask's
        ``distributed.comm.timeouts.connect`` (30 s, or
        ``$DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``).

    Returns
    -------
    distributed.Client

    Raises
    ------
    ConfigError
        No scheduler answered within the timeout, or the file is missing.
    """
    if not scheduler and not scheduler_file:
        raise ConfigError("connect: expected a scheduler address or a scheduler file")
    try:
        from distributed import Client  # deferred: distributed, only cluster runs need it
    except ImportError:
        raise ConfigError("--scheduler needs the 'distributed' package: pip install distributed") from None
    timeout = _timeout() if timeout is None else float(timeout)
    if scheduler_file is not None:
        path = Path(scheduler_file).expanduser()
        if not path.is_file():
            raise ConfigError(f"scheduler file {str(path)!r} does not exist (write it with "
                              f"'dask scheduler --scheduler-file {path}')")
        where, kw = f"the scheduler of {path}", {"scheduler_file": str(path)}
    else:
        where, kw = f"the Dask scheduler at {scheduler}", {"address": str(scheduler)}
    try:
        return Client(timeout=timeout, set_as_default=False, **kw)
    except (OSError, TimeoutError, ValueError) as exc:
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"cannot reach {where} within {timeout:g} s ({detail})") from None


def worker_count(client):
    """Workers connected now (the scheduler's count, without listing them)."""
    try:
        return int(client.scheduler_info(n_workers=0).get("n_workers", 0))
    except Exception:  # display only: a count that cannot be read is not worth failing a run
        return -1


def workers_text(client):
    n = worker_count(client)
    return "" if n < 0 else f"{n} worker{'s' if n != 1 else ''}"


# -- on the worker -----------------------------------------------------------------------------------------------

_FILTERED: dict = {}


def run_remote(reference, digest, spec, seed, checkpoints, scene, quality):
    """One run on a worker: its rows and its artifact files.

    Parameters
    ----------
    reference : Reference
        The scattered reference (deserialized once per worker).
    digest : str
        ``reference.digest()``, computed by the client: the key of the
        worker's filtered-reference cache.
    spec, seed, checkpoints, scene, quality
        As in :func:`bench.run.single.run_one`.

    Returns
    -------
    rows : list of dict
    files : dict of str to bytes
        Artifact files by path relative to the run directory.
    """
    if digest not in _FILTERED:
        scale = scale_of(reference)
        _FILTERED.clear()  # one scene at a time keeps a worker's memory flat
        _FILTERED[digest] = (output_image(reference.radiance, scale=scale), scale)
    ref_out, scale = _FILTERED[digest]
    with tempfile.TemporaryDirectory(prefix="dcm-bench-run-") as tmp:
        rows = run_one(reference, spec, seed, checkpoints, scene=scene, quality=quality, layout=RunLayout(tmp),
                       reference_out=ref_out, scale=scale)
        files = {p.relative_to(tmp).as_posix(): p.read_bytes() for p in sorted(Path(tmp).rglob("*")) if p.is_file()}
    return rows, files


# -- on the client -----------------------------------------------------------------------------------------------


def write_files(root, files):
    """Write a task's artifact files under run directory ``root``, each atomically."""
    root = Path(root).resolve()
    for rel, data in files.items():
        path = (root / rel).resolve()
        if root not in path.parents:
            raise ValueError(f"artifact path {rel!r} leaves the run directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(data)


def run_on_cluster(client, tasks, references, checkpoints, *, record, error_rows, bar=None):
    """Run ``tasks`` on the cluster and ``record`` each run's rows as it finishes.

    Parameters
    ----------
    client : distributed.Client
    tasks : list of (label, SamplerSpec, seed)
        The specs are pickled to the workers as they are (text is parsed there).
    references : dict of str to (Reference, quality)
        By scene label.
    checkpoints : tuple of float
    record : callable
        ``record(label, spec, seed, rows, files)``, called in this thread once per task.
    error_rows : callable
        ``error_rows(label, spec, seed, exc) -> rows`` for a task the cluster could not run.
    bar : tqdm, optional
        Advanced by ``record``; its postfix shows the number of workers.

    Returns
    -------
    resubmitted : int
        Runs submitted again because their reference was lost with a worker.
    """
    from distributed import as_completed  # deferred: distributed, only cluster runs need it

    scattered = {}

    def reference_future(label):
        fut = scattered.get(label)
        if fut is None or fut.status != "finished":
            for tries in range(_SCATTER_RETRIES, -1, -1):
                try:
                    # Direct to a worker, not through the scheduler; other workers fetch it from there once.
                    fut = client.scatter(references[label][0], hash=False, direct=None)
                    break
                except OSError:  # the worker chosen died since the scheduler last listed it
                    if not tries:
                        raise
                    client.wait_for_workers(1, timeout=_timeout())
            scattered[label] = fut
        return fut

    digests = {label: ref.digest() for label, (ref, _) in references.items()}
    run = uuid.uuid4().hex[:8]
    pending = {}
    resubmitted = 0
    ac = as_completed(loop=client.loop)

    def submit(task, attempt):
        label, spec, seed = task
        fut = client.submit(run_remote, reference_future(label), digests[label], spec, seed, tuple(checkpoints),
                            label, references[label][1], pure=False,
                            key=f"dcm-bench-run-{label}-{spec}-s{seed}-{run}-{attempt}")
        pending[fut] = (task, attempt)
        ac.add(fut)

    if bar is not None:
        bar.set_postfix_str(workers_text(client))
    try:
        for task in tasks:
            submit(task, 0)
        for fut in ac:
            task, attempt = pending.pop(fut)
            label, spec, seed = task
            result, exc = None, None
            try:
                # Also waits out the scheduler's rerun of a run whose result was lost with a worker.
                result = fut.result()
            except CancelledError:
                pass  # its reference was lost with a worker, and scattered data is not recomputed
            except Exception as e:  # the run itself failed, on every worker the scheduler allowed
                exc = e
            if result is not None:
                rows, files = result
            elif exc is None and attempt < _MAX_RESUBMITS:
                submit(task, attempt + 1)  # scattering its reference again
                resubmitted += 1
                continue
            else:
                exc = exc or RuntimeError(f"run cancelled {attempt + 1} times: its reference was lost with a worker")
                rows, files = error_rows(label, spec, seed, exc), {}
            if bar is not None:
                bar.set_postfix_str(workers_text(client))
            record(label, spec, seed, rows, files)
        return resubmitted
    except BaseException:
        # Ctrl-C, kill or a failure here: nothing more will be recorded, so stop the cluster's work on it.
        client.cancel(list(pending) + list(scattered.values()), force=True)
        raise
    finally:
        client.cancel(list(scattered.values()))
