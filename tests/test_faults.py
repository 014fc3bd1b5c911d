"""Fault injection: each fault is made for real, and no row may be lost, doubled or misread.

The matrix is tiny (a 24x36 EXR written here, ``random`` and ``dcm``, three
seeds, three checkpoints: 18 rows) and is run once uninterrupted as the
baseline. Each fault is then injected into a real run:

- read-only outputs: ``chattr +i`` (it binds root too), else a read-only bind
  mount, else ``chmod`` when not root;
- a disk that fills mid-run: a small tmpfs, and ``RLIMIT_FSIZE`` in the child;
- SIGKILL and SIGINT at random moments (a property over seeds), then
  ``--resume``;
- cache entries truncated, emptied, swapped for another key's file, with a
  garbage key file, or stamped for another spp, size, quality or renderer;
- concurrent writers into one run directory;
- hostile file names, in headless Chromium (the viewer must start);
- images too small, too large (a patched header), NaN and Inf radiance.

Killed and limited runs are children of a ``forkserver`` that imported the
toolkit once, so each costs a fork, not an interpreter start. After each
fault the run's rows are compared with the baseline's, all columns but the
four timings, and the battery's figures (faults tried, rows lost, rows
doubled) are printed at the end of the module and written as JSON to
``$DCM_BENCH_FAULTS_FIGURES`` if it is set (``docs/reliability.md``).
"""

from __future__ import annotations

import collections
import contextlib
import csv
import json
import multiprocessing
import os
import random
import resource
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as bench.measure.metrics.flip sets it

from test_runner import tiny_reference, write_exr  # noqa: E402

from test_report import _open, browser  # noqa: E402,F401 (browser is a fixture)

from bench import cli  # noqa: E402
from bench.measure import metrics  # noqa: E402
from bench.show.report import embedded_json  # noqa: E402
from bench.store import results  # noqa: E402
from oracle.core import Reference  # noqa: E402
from oracle.io.cache import cache_paths, cached_reference  # noqa: E402
from oracle.io.exr import write_reference  # noqa: E402

SAMPLERS = ("random", "dcm")
CHECKPOINTS = "5,20,50"
SEEDS = "3"
N_ROWS = len(SAMPLERS) * 3 * 3
TIMINGS = ("sampler_s", "reconstruct_s", "oracle_s", "wall_s")
KEY = ("scene", "sampler", "seed", "checkpoint_pct")

BATTERY = {"faults": collections.Counter(), "rows_lost": 0, "rows_doubled": 0, "kills_at_rows": []}


# -- the baseline and how rows are compared ------------------------------------------------------------------------
def run_args(exr, out, *extra):
    args = ["run", "--scene", str(exr), "--checkpoints", CHECKPOINTS, "--seeds", SEEDS, "--jobs", "1",
            "--no-report", "-o", str(out)]
    for s in SAMPLERS:
        args += ["--sampler", s]
    return args + list(extra)


def raw_rows(path):
    """The complete rows of a results.csv (or of a kept-rows file) as dicts of strings."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="", encoding="utf-8") as fh:
        return [r for r in csv.DictReader(fh) if r.get("status") in ("ok", "error") and None not in r]


def comparable(rows):
    """``{key: [values...]}`` of ok rows, timings left out; a key seen twice has two entries."""
    out = collections.defaultdict(list)
    for r in rows:
        if r["status"] == "ok":
            out[tuple(r[c] for c in KEY)].append(tuple(r[c] for c in results.COLUMNS if c not in TIMINGS))
    return out


def account(fault, baseline, rows):
    """Count one fault and compare the rows that survived it with the baseline's; return (lost, doubled)."""
    got = comparable(rows)
    lost = sum(1 for k in baseline if k not in got)
    doubled = sum(len(v) - 1 for v in got.values())
    wrong = [k for k, v in got.items() if k not in baseline or any(x != baseline[k][0] for x in v)]
    assert not wrong, f"{fault}: rows differ from the uninterrupted run's: {wrong[:3]}"
    BATTERY["faults"][fault] += 1
    BATTERY["rows_lost"] += lost
    BATTERY["rows_doubled"] += doubled
    return lost, doubled


@pytest.fixture(scope="module", autouse=True)
def battery_figures(request):
    yield BATTERY
    faults = BATTERY["faults"]
    kills = BATTERY["kills_at_rows"]
    line = (f"fault battery: {sum(faults.values())} faults tried ({len(faults)} kinds), "
            f"{BATTERY['rows_lost']} rows lost, {BATTERY['rows_doubled']} rows doubled; "
            f"{sum(k is not None for k in kills)} of {len(kills)} signals landed mid-run")
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capman = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None:
        # Teardown output is captured; the figures are for the terminal.
        with capman.global_and_fixture_disabled() if capman is not None else contextlib.nullcontext():
            reporter.write_line("")
            reporter.write_line(line)
    target = os.environ.get("DCM_BENCH_FAULTS_FIGURES")
    if target:
        Path(target).write_text(json.dumps({**BATTERY, "faults": dict(faults), "line": line}, indent=1) + "\n")


@pytest.fixture(scope="module")
def tiny_exr(tmp_path_factory):
    return write_exr(tmp_path_factory.mktemp("scene") / "tiny.exr", tiny_reference())


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, tiny_exr):
    """The uninterrupted run's comparable rows, and how long it takes in a child (for the kill moments)."""
    root = tmp_path_factory.mktemp("baseline")
    assert cli.main(run_args(tiny_exr, root / "a")) == 0
    assert cli.main(run_args(tiny_exr, root / "b")) == 0
    # And once in a child, as the killed runs are: its time is the span the kill moments are drawn from.
    t0 = time.perf_counter()
    code, err = finish(start(run_args(tiny_exr, root / "c"), root))
    seconds = time.perf_counter() - t0
    assert code == 0, err
    a, b, c = (comparable(raw_rows(root / x / "results.csv")) for x in "abc")
    assert len(a) == N_ROWS and a == b == c  # uninterrupted runs agree: the comparison is sound
    return a, seconds


# -- children forked from a warm server ----------------------------------------------------------------------------
_CTX = multiprocessing.get_context("forkserver")
_CTX.set_forkserver_preload(["test_faults", "bench.cli.run", "bench.run.runner", "flip_evaluator", "colour",
                             "skimage.metrics", "OpenEXR", "tqdm"])


def _child(argv, fsize, err_path, started):
    """A ``dcm-bench`` process: ``argv`` through the CLI, with stderr to a file and an optional file-size limit."""
    fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    sys.stderr = open(2, "w", closefd=False)
    os.close(fd)
    if fsize is not None:
        # Python ignores SIGXFSZ, so a write past the limit fails with EFBIG, as on a full disk.
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))
    started.set()
    try:
        code = cli.main(argv)
    except KeyboardInterrupt:  # a SIGINT in argument parsing, before main's own handler is in place
        print("dcm-bench: interrupted", file=sys.stderr)
        code = 130
    sys.stderr.flush()
    os._exit(code)


def start(argv, tmp_path, *, fsize=None, name="child"):
    """Start a child and return once it is about to run ``dcm-bench`` (so a signal lands on the tool)."""
    err = tmp_path / f"{name}.stderr"
    started = _CTX.Event()
    proc = _CTX.Process(target=_child, args=(list(argv), fsize, str(err), started))
    proc.start()
    assert started.wait(120), "child did not start"
    proc.err_path = err
    return proc


def finish(proc, timeout=120):
    proc.join(timeout)
    assert proc.exitcode is not None, "child did not finish"
    return proc.exitcode, proc.err_path.read_text()


def one_line(err):
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("dcm-bench: "), lines
    assert "Traceback" not in err and "bug" not in err
    return lines[0]


def cli_error(capsys, argv):
    code = cli.main(argv)
    captured = capsys.readouterr()
    assert code == 2, captured
    return one_line(captured.err)


# -- read-only outputs ---------------------------------------------------------------------------------------------
@contextlib.contextmanager
def read_only(path):
    """Make ``path`` refuse writes, even root's; skip when nothing here can."""
    path = Path(path)
    if os.geteuid() != 0:
        mode = path.stat().st_mode
        path.chmod(mode & ~0o222)
        try:
            yield "chmod"
        finally:
            path.chmod(mode)
        return
    if shutil.which("chattr") and subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0:
        try:
            yield "chattr +i"
        finally:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        return
    if subprocess.run(["mount", "--bind", str(path), str(path)], capture_output=True).returncode == 0:
        try:
            if subprocess.run(["mount", "-o", "remount,bind,ro", str(path)], capture_output=True).returncode == 0:
                yield "read-only bind mount"
                return
        finally:
            subprocess.run(["umount", str(path)], check=True)
    pytest.skip("root here cannot make a path read-only (no chattr +i, no bind mount): nothing to inject with")


@pytest.mark.parametrize("target", ["results.csv", "manifest.json", ".lock", "run directory", "artifacts"])
def test_read_only_output_is_refused_before_any_work(tmp_path, capsys, tiny_exr, baseline, target):
    out = tmp_path / "run"
    args = run_args(tiny_exr, out)
    # A finished run with one seed; the resume over three seeds would append to it.
    assert cli.main([*args[:-2], "--seeds", "1", "-o", str(out)]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    path = {"run directory": out, "artifacts": out / "artifacts"}.get(target, out / target)
    with read_only(path):
        line = cli_error(capsys, [*args, "--resume"])
    assert "not writable" in line and repr(str(path)) in line
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # nothing ran, nothing changed
    account(f"read-only {target}", {}, [])


def test_output_that_is_a_file_says_so(tmp_path, capsys, tiny_exr):
    (tmp_path / "afile").write_text("")
    line = cli_error(capsys, run_args(tiny_exr, tmp_path / "afile"))
    assert "is a file, not a directory" in line
    line = cli_error(capsys, run_args(tiny_exr, tmp_path / "afile" / "run"))
    assert "is not writable" in line and "is a file, not a directory" in line


def test_config_and_thresholds_that_are_directories_say_so(tmp_path, capsys, tiny_exr):
    line = cli_error(capsys, [*run_args(tiny_exr, tmp_path / "o"), "--config", str(tmp_path)])
    assert "is a directory" in line and "does not exist" not in line
    assert cli.main(run_args(tiny_exr, tmp_path / "r")) == 0
    capsys.readouterr()
    line = cli_error(capsys, ["check", str(tmp_path / "r"), "--thresholds", str(tmp_path)])
    assert "is a directory" in line and "does not exist" not in line


# -- late write errors: the disk fills -----------------------------------------------------------------------------
def kept_file(line):
    assert "kept in " in line, line
    return Path(line.split("kept in ", 1)[1].split(";", 1)[0])


@pytest.mark.slow
def test_file_size_limit_mid_run_keeps_the_rows(tmp_path, tiny_exr, baseline):
    base, _ = baseline
    out = tmp_path / "run"
    # 4 KiB: the manifest, references and artifacts fit, results.csv (about 7 KiB at the end) does not.
    code, err = finish(start(run_args(tiny_exr, out), tmp_path, fsize=4096))
    line = one_line(err)
    assert code == 2 and "could not write" in line and "File too large" in line, err
    kept = kept_file(line)
    on_disk, saved = raw_rows(out / "results.csv"), raw_rows(kept)
    assert on_disk and len(saved) == 3 and {r["status"] for r in saved} == {"ok"}
    # Nothing is both in results.csv and in the kept file, nothing finished is missing from both.
    assert not set(comparable(on_disk)) & set(comparable(saved))
    assert len(comparable(on_disk)) + len(saved) >= 6
    # --resume with the limit gone finishes the matrix.
    assert cli.main(run_args(tiny_exr, out, "--resume")) == 0
    lost, doubled = account("file-size limit mid-run", base, raw_rows(out / "results.csv"))
    assert (lost, doubled) == (0, 0)
    kept.unlink()


@pytest.fixture
def small_tmpfs(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40k,nr_inodes=200", "tmpfs", str(mnt)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({res.stderr.strip()}); the RLIMIT_FSIZE test fills the disk")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=True)


@pytest.mark.slow
def test_disk_that_fills_mid_run_loses_no_row(small_tmpfs, capsys, tiny_exr, baseline):
    base, _ = baseline
    out = small_tmpfs / "run"
    code = cli.main(run_args(tiny_exr, out))
    err = capsys.readouterr().err
    assert code in (1, 2), err
    assert "Traceback" not in err and "bug" not in err
    lines = [x for x in err.splitlines() if x.strip()]
    assert all(x.startswith("dcm-bench: ") for x in lines), lines
    kept = [kept_file(x) for x in lines if "kept in " in x]
    on_disk = raw_rows(out / "results.csv")
    saved = [r for k in kept for r in raw_rows(k)]
    # The disk filled mid-run: some runs are in, some are not.
    assert 0 < len(comparable(on_disk + saved)) < N_ROWS
    assert not set(comparable(on_disk)) & set(comparable(saved))
    subprocess.run(["mount", "-o", "remount,size=8m", str(small_tmpfs)], check=True)
    assert cli.main(run_args(tiny_exr, out, "--resume")) == 0, capsys.readouterr().err
    lost, doubled = account("disk full mid-run (tmpfs)", base, raw_rows(out / "results.csv"))
    assert (lost, doubled) == (0, 0)
    for k in kept:
        k.unlink()


# -- SIGKILL and SIGINT at random moments --------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
@pytest.mark.parametrize("seed", range(4))
def test_signal_at_a_random_moment_then_resume(tmp_path, capsys, tiny_exr, baseline, sig, seed):
    base, seconds = baseline
    rng = random.Random(f"{sig.name}-{seed}")
    out = tmp_path / "run"
    proc = start(run_args(tiny_exr, out), tmp_path)
    # A random moment: after a random number of finished runs (0 to 5 of 6), 0 to 0.12 s into the next one.
    after_rows, jitter = 3 * rng.randrange(6), rng.uniform(0.0, 0.12)
    deadline = time.monotonic() + 4 * seconds + 30
    while proc.exitcode is None and len(raw_rows(out / "results.csv")) < after_rows and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(jitter)
    if proc.exitcode is None:
        os.kill(proc.pid, sig)
    code, err = finish(proc)
    at = len(raw_rows(out / "results.csv"))
    BATTERY["kills_at_rows"].append(at if code != 0 else None)  # None: the run had ended before the signal
    BATTERY.setdefault("child_run_s", round(seconds, 2))
    if sig == signal.SIGINT:
        assert code in (0, 130), err  # Ctrl-C is an exit, not a crash
        if code == 130:
            assert one_line(err) == "dcm-bench: interrupted"
    else:
        assert code in (0, -signal.SIGKILL), err
    # Whatever was on disk at the kill is a prefix of complete rows; --resume adds exactly the rest.
    before = comparable(raw_rows(out / "results.csv"))
    assert all(len(v) == 1 and v[0] == base[k][0] for k, v in before.items())
    assert cli.main(run_args(tiny_exr, out, "--resume")) == 0, capsys.readouterr().err
    lost, doubled = account(f"{sig.name} at a random moment", base, raw_rows(out / "results.csv"))
    assert (lost, doubled) == (0, 0)


# -- concurrent writers --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_three_concurrent_writers_into_one_directory(tmp_path, tiny_exr, baseline):
    base, _ = baseline
    out = tmp_path / "run"
    procs = [start(run_args(tiny_exr, out), tmp_path, name=f"w{k}") for k in range(3)]
    for p in procs:
        code, err = finish(p)
        assert code == 0, err
    lines = (out / "results.csv").read_text().splitlines()
    assert sum(line.startswith("scene,") for line in lines) == 1
    rows = raw_rows(out / "results.csv")
    assert len(rows) == len(lines) - 1  # every line is a complete row
    lost, doubled = account("three concurrent writers", base, rows)
    assert (lost, doubled) == (0, 0)
    man = json.loads((out / "manifest.json").read_text())
    assert [man["status"], *(h["status"] for h in man["history"])] == ["complete"] * 3


# -- the reference cache -------------------------------------------------------------------------------------------
CACHE_KEY = {"scene": "cornell", "work_shape": [9, 12], "spp": 4, "seed": 0, "quality": "ci",
             "renderer": "mitsuba 3.9.1", "scene_version": 1}


def stamped(key, *, seed=0, shape=None):
    shape = tuple(key["work_shape"]) if shape is None else shape
    rad = np.random.default_rng(seed).random((*shape, 3), dtype=np.float32)
    meta = {k: (f"{v[0]}x{v[1]}" if k == "work_shape" else v) for k, v in key.items()}
    return Reference(rad, meta=meta)


class Producer:
    def __init__(self, key, seed=0):
        self.key, self.seed, self.calls = key, seed, 0

    def __call__(self):
        self.calls += 1
        return stamped(self.key, seed=self.seed)


def _damage(kind, exr, sidecar, tmp_path):
    if kind == "truncated":
        exr.write_bytes(exr.read_bytes()[: exr.stat().st_size // 2])
    elif kind == "emptied":
        exr.write_bytes(b"")
    elif kind == "garbage key file":
        sidecar.write_text("{not json")
    elif kind == "deleted key file":
        sidecar.unlink()
    elif kind.startswith("swapped"):
        what = kind.split(" ", 1)[1]
        other = {"scene": {"scene": "office"}, "spp": {"spp": 64}, "quality": {"quality": "default"},
                 "size": {"work_shape": [12, 9]}, "renderer": {"renderer": "mitsuba 3.0.0"}}[what]
        other_key = {**CACHE_KEY, **other}
        other_exr, _ = cache_paths(other_key, cache_dir=tmp_path)
        cached_reference(other_key, Producer(other_key, seed=7), cache_dir=tmp_path)
        shutil.copyfile(other_exr, exr)  # another key's file under this key's name


@pytest.mark.parametrize("kind", ["truncated", "emptied", "swapped scene", "swapped spp", "swapped quality",
                                  "swapped size", "swapped renderer", "garbage key file", "deleted key file"])
def test_damaged_cache_entry_is_noticed_in_one_line(tmp_path, capsys, kind):
    produce = Producer(CACHE_KEY)
    ref, exr = cached_reference(CACHE_KEY, produce, cache_dir=tmp_path)
    sidecar = exr.with_suffix(".json")
    good = sidecar.read_text()
    _damage(kind, exr, sidecar, tmp_path)
    capsys.readouterr()
    again, path = cached_reference(CACHE_KEY, produce, cache_dir=tmp_path)
    line = one_line(capsys.readouterr().err)
    if kind.endswith("key file"):
        assert produce.calls == 1 and "rewrote the cache key file" in line  # the EXR is good: served
    else:
        assert produce.calls == 2 and "producing it again" in line
        if kind.startswith("swapped"):
            assert "made for another key" in line
    assert path == exr and sidecar.read_text() == good
    np.testing.assert_array_equal(again.radiance, ref.radiance)
    assert again.meta["scene"] == "cornell"
    # The mended entry is served silently next time.
    cached_reference(CACHE_KEY, produce, cache_dir=tmp_path)
    assert capsys.readouterr().err == "" and produce.calls == (1 if kind.endswith("key file") else 2)
    account(f"cache entry {kind}", {}, [])


@pytest.mark.slow
def test_office_in_cornells_slot_is_rendered_again(tmp_path, capsys, monkeypatch):
    from oracle.rendering.render import get_reference

    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "cache"))
    _, cornell = get_reference("cornell", quality="ci", progress=False)
    _, office = get_reference("office", quality="ci", progress=False)
    shutil.copyfile(office, cornell)
    capsys.readouterr()
    out = tmp_path / "run"
    assert cli.main(["run", "--scene", "cornell", "--quality", "ci", "--sampler", "random", "--checkpoints", "5",
                     "--no-report", "-o", str(out)]) == 0
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert len(err) == 1 and "made for another key (scene is 'office', the key says 'cornell')" in err[0], err
    refs = json.loads((out / "references.json").read_text())
    assert refs["cornell"]["meta"]["scene"] == "cornell"
    # The mended entry is a plain hit: the stamps of a real render agree with its key.
    mtime = cornell.stat().st_mtime_ns
    assert cli.main(["run", "--scene", "cornell", "--quality", "ci", "--sampler", "random", "--checkpoints", "5",
                     "--no-report", "-o", str(tmp_path / "again")]) == 0
    assert capsys.readouterr().err.strip() == "" and cornell.stat().st_mtime_ns == mtime
    account("cache: another scene's file in the slot (Mitsuba)", {}, [])


# -- hostile file names in a real browser --------------------------------------------------------------------------
HOSTILE = ("<!--<script>", "<img src=x onerror=alert(1)>", "\"'><svg onload=alert(1)>")


def test_embedded_json_escapes_markup():
    text = embedded_json({"name": "</script><!--<b>&amp;"})
    assert not set("<>&") & set(text)
    assert json.loads(text) == {"name": "</script><!--<b>&amp;"}


@pytest.fixture(scope="module")
def hostile_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    args = ["run", "--sampler", "random", "--sampler", "dcm", "--checkpoints", "5,20", "-o", str(root / "run")]
    for k, name in enumerate(HOSTILE):
        args += ["--scene", str(write_exr(root / f"{name}.exr", tiny_reference(seed=k)))]
    assert cli.main(args) == 0
    return root / "run"


def _dialogs(dt):
    return [ev for ev in dt.events if ev.get("method") == "Page.javascriptDialogOpening"]


@pytest.mark.slow
def test_hostile_file_names_in_chromium(hostile_run, browser):
    dt = browser
    _open(dt, hostile_run / "report.html")  # waits for body.dataset.ready: report.js ran and drew the viewers
    shown = [dt.evaluate(f"document.getElementById('viewer-{k}').dataset.shownSampler") for k in range(3)]
    assert shown == ["dcm"] * 3
    names = dt.evaluate("[...document.querySelectorAll('nav a')].map((a) => a.textContent)")
    assert [n for n in names if n != "leaderboard"] == list(HOSTILE)  # shown as text, not parsed as markup
    assert dt.errors() == [] and _dialogs(dt) == []
    # The controls work: switching the sampler redraws the first viewer.
    dt.evaluate("""(() => { const s = document.querySelector('#viewer-0 .v-sampler'); s.value = 'random';
                  s.dispatchEvent(new Event('change')); })()""")
    dt.wait_for("document.getElementById('viewer-0').dataset.shownSampler === 'random'")
    account("hostile file names (Chromium)", {}, [])


@pytest.mark.slow
def test_the_browser_check_catches_the_old_escaping(hostile_run, browser, tmp_path):
    # The same page with the embedded JSON escaped as before (only "</"): its viewer never starts.
    page = (hostile_run / "report.html").read_text()
    head, rest = page.split('<script type="application/json" id="report-data">', 1)
    payload, tail = rest.split("</script>", 1)
    old = json.dumps(json.loads(payload), allow_nan=False).replace("</", "<\\/")
    bad = tmp_path / "old.html"
    bad.write_text(f'{head}<script type="application/json" id="report-data">{old}</script>{tail}')
    dt = browser
    dt.call("Page.navigate", url=bad.resolve().as_uri())
    dt.wait_for("document.readyState === 'complete'")
    time.sleep(1.0)
    assert dt.evaluate("document.body.dataset.ready || ''") != "1"


# -- images too small, too large, not finite -----------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(1, 1), (3, 2), (2, 3), (1, 600), (5, 5)])
def test_image_too_small_is_refused_at_load(tmp_path, capsys, shape):
    exr = tmp_path / "small.exr"
    write_reference(exr, Reference(np.full((*shape, 3), 0.5, np.float32), meta={"scale": 3}))
    out = tmp_path / "new" / "run"
    line = cli_error(capsys, ["run", "--scene", str(exr), "--sampler", "random", "--checkpoints", "50",
                              "-o", str(out)])
    assert f"its {shape[0]}x{shape[1]} image is too small to score" in line
    assert not (tmp_path / "new").exists()  # no run directory left behind
    account(f"image {shape[0]}x{shape[1]}", {}, [])


def test_smallest_scorable_image_runs(tmp_path, capsys):
    exr = tmp_path / "nine.exr"
    write_reference(exr, Reference(np.full((9, 9, 3), 0.5, np.float32), meta={"scale": 3}))
    assert cli.main(["run", "--scene", str(exr), "--sampler", "random", "--checkpoints", "50", "--no-report",
                     "-o", str(tmp_path / "run")]) == 0
    assert [r["status"] for r in raw_rows(tmp_path / "run" / "results.csv")] == ["ok"]


def _patched(src, dst, rows, cols):
    """``src`` with its header's dataWindow claiming ``rows`` x ``cols`` pixels (the pixels are not there)."""
    data = bytearray(Path(src).read_bytes())
    at = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    data[at + 8:at + 16] = struct.pack("<2i", cols - 1, rows - 1)
    Path(dst).write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("rows, cols", [(100_000, 100_000), (1 << 20, 300), (24, 37)])
def test_patched_header_is_refused_and_leaves_no_folder(tmp_path, capsys, tiny_exr, rows, cols):
    exr = _patched(tiny_exr, tmp_path / "patched.exr", rows, cols)
    out = tmp_path / "new" / "run"
    line = cli_error(capsys, ["run", "--scene", str(exr), "--sampler", "random", "--checkpoints", "50",
                              "-o", str(out)])
    assert "patched.exr" in line
    assert not (tmp_path / "new").exists()
    account(f"header claiming {rows}x{cols}", {}, [])


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_radiance_is_refused_at_load(tmp_path, capsys, value):
    ref = tiny_reference()
    rad = ref.radiance.copy()
    rad[4, 5, 1] = value
    exr = tmp_path / "bad.exr"
    write_reference(exr, Reference(rad, meta={"scale": 3}))
    out = tmp_path / "new" / "run"
    line = cli_error(capsys, ["run", "--scene", str(exr), "--sampler", "random", "--checkpoints", "50",
                              "-o", str(out)])
    assert "1 " in line and ("NaN" in line or "Inf" in line)
    assert not (tmp_path / "new").exists()
    account(f"radiance {value}", {}, [])


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_metrics_refuse_non_finite_images(value):
    ref = tiny_reference().radiance
    approx = ref.copy()
    approx[1, 2, 0] = value
    for a, b in ((ref, approx), (approx, ref)):
        with pytest.raises(ValueError, match="has 1 non-finite values"):
            metrics.compute_metrics(a, b)
    # Finite but huge values are scored, not refused: the error is finite and large.
    approx[1, 2, 0] = 3e38
    assert np.isfinite(metrics.rel_l1(ref, approx)) and metrics.rel_l1(ref, approx) > 1e30
