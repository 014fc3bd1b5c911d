"""Runs and reference renders on a real ``distributed.LocalCluster`` of two worker processes (loopback only).

A test plugin distribution (written to a temporary folder, put on
``PYTHONPATH`` before the workers start) adds two samplers: ``sleepy`` is
``random`` whose first attempt at a run can be held on its worker while a
``hold`` file exists (so a test can kill that worker or the client while the
run is in flight), and ``broken`` fails at 10% of the pixels. Every attempt
leaves a file ``attempt-PID-NS`` in the control folder.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from test_runner import REPO, tiny_reference, write_exr

from bench import cli

from bench.run import cluster, registry, runner, single, sources

from bench.store import results
from bench.store.layout import RunLayout
from bench.measure.metrics import rel_l1
from oracle.errors import ConfigError, SceneError

distributed = pytest.importorskip("distributed")

PLUGIN = '''
import os, time
from pathlib import Path
from oracle.random_sampler import RandomSampler


class SleepySampler(RandomSampler):
    """random; the first attempt at a run waits while CONTROL/hold exists (tests only)."""

    name = "sleepy"

    def _step(self, max_evals):
        if self.oracle.n_evaluated == 0:
            control = Path(os.environ["SLEEPY_CONTROL"])
            (control / f"attempt-{os.getpid()}-{time.time_ns()}").touch()
            first = len(list(control.glob("attempt-*"))) == 1
            t0 = time.monotonic()
            while first and (control / "hold").exists() and time.monotonic() - t0 < 60:
                time.sleep(0.05)
        super()._step(max_evals)


class BrokenSampler(RandomSampler):
    """random that fails past 10% of the pixels (tests only)."""

    name = "broken"

    def _step(self, max_evals):
        if self.oracle.n_evaluated >= 0.1 * self.oracle.n_pixels:
            raise RuntimeError("broken on purpose")
        super()._step(max_evals)
'''

METRICS = ("rel_l1", "rel_l2", "psnr", "ssim", "flip", "rel_l1_work", "rel_l2_work", "n_evaluated", "evaluated_pct")


@pytest.fixture(scope="module")
def control(tmp_path_factory):
    """The plugin on sys.path and PYTHONPATH (inherited by the worker processes), and its control folder."""
    root = tmp_path_factory.mktemp("plugin")
    (root / "cluster_plugin.py").write_text(PLUGIN)
    dist = root / "cluster_plugin-0.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: cluster-plugin\nVersion: 0.0\n")
    (dist / "entry_points.txt").write_text(
        "[dcm_bench.samplers]\nsleepy = cluster_plugin:SleepySampler\nbroken = cluster_plugin:BrokenSampler\n")
    ctl = tmp_path_factory.mktemp("control")
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "SLEEPY_CONTROL")}
    os.environ["PYTHONPATH"] = os.pathsep.join([str(root), str(REPO)] + ([saved["PYTHONPATH"]] if saved["PYTHONPATH"] else []))
    os.environ["SLEEPY_CONTROL"] = str(ctl)
    sys.path.insert(0, str(root))
    registry._entry_points.cache_clear()
    yield ctl
    sys.path.remove(str(root))
    registry._entry_points.cache_clear()
    registry._load.cache_clear()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def local_cluster(control):
    """Two worker processes (under nannies, which restart a killed one), one thread each."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=50) as lc:
        yield lc


@pytest.fixture
def client(local_cluster, control):
    for f in control.iterdir():
        f.unlink()
    with distributed.Client(local_cluster.scheduler_address, set_as_default=False) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


@pytest.fixture(scope="module")
def tiny_exr(tmp_path_factory):
    return write_exr(tmp_path_factory.mktemp("scene") / "tiny.exr", tiny_reference())


def keyed(path):
    return {(r["sampler"], r["seed"], r["checkpoint_pct"]): r for r in results._raw_rows(Path(path) / "results.csv")}


def attempts(control):
    """The attempt files, oldest first."""
    return sorted(control.glob("attempt-*"), key=lambda f: int(f.name.split("-")[2]))


def wait_for(predicate, what, *, timeout=120, proc=None):
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended while waiting for {what}: {proc.stderr.read().decode()}")
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


# -- runs --------------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cluster_rows_and_artifacts_equal_the_local_run_to_the_last_digit(tmp_path, client, tiny_exr, capfd):
    kw = dict(scenes=[str(tiny_exr)], samplers=["random", "random+linear", "stratified"], checkpoints=(5, 30, 100),
              seeds=2)
    runner.run_matrix(tmp_path / "local", progress=False, **kw)
    summary = runner.run_matrix(tmp_path / "cluster", scheduler=client.scheduler.address, progress=True, **kw)
    assert (summary.n_runs, summary.n_failed) == (6, 0)
    assert "2 workers" in capfd.readouterr().err  # one bar for all tasks, with the number of workers
    a, b = keyed(tmp_path / "local"), keyed(tmp_path / "cluster")
    assert a.keys() == b.keys() and len(a) == 3 * 2 * 3
    for k in a:
        for m in METRICS:
            assert a[k][m] == b[k][m], (k, m)  # the CSV text: every digit
        assert b[k]["status"] == "ok"
    la, lb = RunLayout(tmp_path / "local"), RunLayout(tmp_path / "cluster")
    for spec in ("random", "random+linear", "stratified"):
        for seed in (0, 1):
            assert lb.stages_json("tiny", spec, seed).read_text() == la.stages_json("tiny", spec, seed).read_text()
            for pct in (5, 30, 100):
                with np.load(la.checkpoint_npz("tiny", spec, seed, pct)) as x, \
                        np.load(lb.checkpoint_npz("tiny", spec, seed, pct)) as y:
                    assert set(x.files) == set(y.files)
                    for name in x.files:
                        np.testing.assert_array_equal(x[name], y[name])
    man = json.loads((tmp_path / "cluster" / "manifest.json").read_text())
    assert man["scheduler"] == client.scheduler.address and man["status"] == "complete"
    assert "scheduler" not in json.loads((tmp_path / "local" / "manifest.json").read_text())
    # The reference travelled to the workers once and they kept it: each one that ran a task holds it.
    digest = tiny_reference().digest()
    held = client.run(lambda: list(__import__("bench.run.cluster").run.cluster._FILTERED))
    assert held and all(v in ([], [digest]) for v in held.values()) and [digest] in held.values()


@pytest.mark.slow
def test_real_reference_same_rel_l1_as_local(tmp_path, client):
    from oracle.rendering.render import render_reference

    ref = render_reference("cornell", quality="ci", spp=4, seed=1, progress=False)
    kw = dict(scenes=[("cbox", ref)], samplers=["dcm", "stratified+fsr"], checkpoints=(2, 10), seeds=1)
    runner.run_matrix(tmp_path / "local", progress=False, **kw)
    runner.run_matrix(tmp_path / "cluster", scheduler=client, progress=False, **kw)
    a, b = keyed(tmp_path / "local"), keyed(tmp_path / "cluster")
    assert a.keys() == b.keys() and len(a) == 4
    for k in a:
        assert b[k]["status"] == "ok" and float(b[k]["rel_l1"]) > 0
        for m in METRICS:
            assert a[k][m] == b[k][m], (k, m)


@pytest.mark.slow
def test_worker_killed_mid_run_is_retried_elsewhere_without_a_doubled_row(tmp_path, client, control, tiny_exr):
    kw = dict(scenes=[str(tiny_exr)], samplers=["random", "sleepy"], checkpoints=(5, 20), seeds=2)
    runner.run_matrix(tmp_path / "local", progress=False, **kw)
    for f in attempts(control):
        f.unlink()
    (control / "hold").touch()
    out = {}
    th = threading.Thread(target=lambda: out.setdefault(
        "summary", runner.run_matrix(tmp_path / "cluster", scheduler=client, progress=False, **kw)))
    th.start()
    try:
        wait_for(lambda: attempts(control), "the held attempt")
        pid = int(attempts(control)[0].name.split("-")[1])
        os.kill(pid, signal.SIGKILL)
        # The held task runs again, on a worker process that is not the dead one.
        wait_for(lambda: len(attempts(control)) >= 3, "the retry")
    finally:
        (control / "hold").unlink()
        th.join(timeout=180)
    assert not th.is_alive()
    assert out["summary"].n_failed == 0
    assert pid not in {int(f.name.split("-")[1]) for f in attempts(control)[1:]}
    rows = results._raw_rows(tmp_path / "cluster" / "results.csv")
    keys = [(r["sampler"], r["seed"], r["checkpoint_pct"]) for r in rows]
    assert len(keys) == len(set(keys)) == 2 * 2 * 2
    a, b = keyed(tmp_path / "local"), keyed(tmp_path / "cluster")
    for k in a:
        assert b[k]["status"] == "ok"
        for m in METRICS:
            assert a[k][m] == b[k][m], (k, m)


@pytest.mark.slow
def test_failing_run_gets_error_rows(tmp_path, client, tiny_exr):
    summary = runner.run_matrix(tmp_path, scenes=[str(tiny_exr)], samplers=["random", "broken"],
                                checkpoints=(5, 20, 100), scheduler=client, progress=False)
    assert summary.n_failed == 1 and summary.failures[0][1] == "broken"
    rows = keyed(tmp_path)
    assert rows[("broken", "0", "5.0")]["status"] == "ok"
    assert rows[("broken", "0", "100.0")]["status"] == "error"
    assert rows[("broken", "0", "100.0")]["error"] == "RuntimeError: broken on purpose"
    assert {rows[("random", "0", p)]["status"] for p in ("5.0", "20.0", "100.0")} == {"ok"}


@pytest.mark.slow
def test_killed_client_loses_no_row_and_resume_runs_only_what_is_missing(tmp_path, client, control, tiny_exr):
    (control / "hold").touch()
    out = tmp_path / "run"
    args = ["run", "--scene", str(tiny_exr), "--sampler", "random", "--sampler", "sleepy", "--checkpoints", "5,20",
            "--no-report", "--scheduler", client.scheduler.address, "-o", str(out)]
    proc = subprocess.Popen([sys.executable, "-m", "bench.cli", *args], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        wait_for(lambda: len(results.read_results(out / "results.csv", missing_ok=True)) >= 2 and attempts(control),
                 "the random run's rows and the held attempt", proc=proc)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
        (control / "hold").unlink()
    before = results._raw_rows(out / "results.csv")
    assert [(r["sampler"], r["status"]) for r in before] == [("random", "ok")] * 2
    summary = runner.run_matrix(out, scenes=[str(tiny_exr)], samplers=["random", "sleepy"], checkpoints=(5, 20),
                                resume=True, scheduler=client, progress=False)
    assert (summary.n_runs, summary.n_skipped, summary.n_failed) == (1, 1, 0)
    after = results._raw_rows(out / "results.csv")
    assert after[:2] == before
    assert [(r["sampler"], r["status"]) for r in after[2:]] == [("sleepy", "ok")] * 2


@pytest.mark.slow
def test_scheduler_file_and_dask_environment_variable(tmp_path, client, tiny_exr, monkeypatch, capsys):
    sched = tmp_path / "scheduler.json"
    sched.write_text(json.dumps({"address": client.scheduler.address}))
    base = ["run", "--scene", str(tiny_exr), "--sampler", "random", "--checkpoints", "10", "--no-report"]
    assert cli.main([*base, "--scheduler-file", str(sched), "-o", str(tmp_path / "a")]) == 0
    monkeypatch.setenv(cluster.ENV_ADDRESS, client.scheduler.address)
    assert cli.main([*base, "-o", str(tmp_path / "b")]) == 0
    for d in ("a", "b"):
        man = json.loads((tmp_path / d / "manifest.json").read_text())
        assert man["scheduler"] == client.scheduler.address
        assert [r["status"] for r in results.read_results(tmp_path / d)] == ["ok"]
    capsys.readouterr()
    assert cli.main([*base, "--jobs", "2", "-o", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("dcm-bench: error: --jobs runs on this machine, DASK_SCHEDULER_ADDRESS on a Dask cluster; "
                   "give one of them")


def test_unreachable_scheduler_is_a_one_line_error(tmp_path, capsys, tiny_exr):
    with pytest.raises(ConfigError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9 within 1 s"):
        cluster.connect("tcp://127.0.0.1:9", timeout=1)
    import dask.config

    base = ["run", "--scene", str(tiny_exr), "--sampler", "random", "--no-report", "-o", str(tmp_path)]
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert cli.main([*base, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "dcm-bench: error: cannot reach the Dask scheduler at tcp://127.0.0.1:9 within 1 s"), err
    assert cli.main([*base, "--scheduler-file", str(tmp_path / "none.json")]) == 2
    assert "none.json' does not exist" in capsys.readouterr().err
    assert not (tmp_path / "results.csv").exists()


# -- references in tiles -----------------------------------------------------------------------------------------


def test_tile_windows_cover_the_film_once():
    from oracle.rendering.tiles import assemble, parse_tile, tile_windows

    wins = tile_windows((100, 70), (48, 32))
    assert wins[0] == (0, 0, 48, 32) and wins[-1] == (96, 64, 4, 6) and len(wins) == 3 * 3
    tiles = [np.full((2, th, tw, 3), k, np.float32) for k, (_, _, th, tw) in enumerate(wins)]
    halves = assemble(tiles, wins, (100, 70))
    assert halves[1, 50, 40, 0] == 4 and halves[0, 99, 69, 2] == 8
    with pytest.raises(ValueError, match="exactly once"):
        assemble(tiles[:-1], wins[:-1], (100, 70))
    assert parse_tile("96x144") == (96, 144)
    with pytest.raises(SceneError, match="ROWSxCOLS"):
        parse_tile("big")


@pytest.fixture(scope="module")
def cornell_local():
    from oracle.rendering.render import render_reference

    return render_reference("cornell", quality="ci", seed=0, progress=False)


def _ratio(a, b):
    """rel L1 between two references over what their noise floors predict for independent renders (1)."""
    out = [sources.output_image(x.radiance, scale=3) for x in (a, b)]
    fa, fb = (sources.reference_floor(x, scale=3)["rel_l1"] for x in (a, b))
    return rel_l1(out[0], out[1]) / np.hypot(fa, fb)


@pytest.mark.slow
def test_tiled_reference_on_the_cluster(tmp_path, client, cornell_local):
    from oracle.core import Reference
    from oracle.io.exr import inspect_exr, read_reference, write_reference
    from oracle.rendering.tiles import render_reference_tiled

    tiled = render_reference_tiled("cornell", quality="ci", seed=0, tile=(48, 48), client=client, progress=False)
    # Deterministic for a seed and tile layout, wherever the tiles run.
    here = render_reference_tiled("cornell", quality="ci", seed=0, tile=(48, 48), progress=False)
    np.testing.assert_array_equal(tiled.halves, here.halves)
    np.testing.assert_array_equal(tiled.radiance, here.radiance)
    # Same layers and EXR layout as a local render.
    for name in ("ids", "lines", "depth", "normal"):
        np.testing.assert_array_equal(getattr(tiled, name), getattr(cornell_local, name))
    write_reference(tmp_path / "local.exr", cornell_local)
    write_reference(tmp_path / "tiled.exr", tiled)
    a, b = inspect_exr(tmp_path / "local.exr"), inspect_exr(tmp_path / "tiled.exr")
    assert [c["name"] for c in a["channels"]] == [c["name"] for c in b["channels"]]
    back = read_reference(tmp_path / "tiled.exr")
    assert isinstance(back, Reference) and back.halves.shape == (2, 96, 144, 3)
    assert back.meta["tiles"] == "48x48" and back.meta["spp"] == cornell_local.meta["spp"]
    assert not np.array_equal(tiled.halves[0], tiled.halves[1])
    # Statistically equivalent: the rel L1 between the two renders is what their floors predict for independent
    # renders, as for two local renders of different seeds; a one-pixel misplacement is far outside.
    from oracle.rendering.render import render_reference

    other = render_reference("cornell", quality="ci", seed=7, progress=False)
    assert 0.7 < _ratio(cornell_local, tiled) < 1.4
    assert 0.7 < _ratio(cornell_local, other) < 1.4
    shifted = Reference(np.roll(tiled.radiance, 1, axis=1), halves=np.roll(tiled.halves, 1, axis=2))
    assert _ratio(cornell_local, shifted) > 2


@pytest.mark.slow
def test_render_command_and_run_render_missing_references_on_the_cluster(tmp_path, client, monkeypatch, capsys):
    cache = tmp_path / "cache"
    argv = ["render", "cornell", "--quality", "ci", "--spp", "4", "--scheduler", client.scheduler.address,
            "--tile", "48x72", "--cache-dir", str(cache), "--no-progress"]
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "tiles 48x72" in text and "work 96x144, 4 spp" in text
    first = sorted(cache.glob("*.exr"))
    assert len(first) == 1
    assert cli.main(argv) == 0  # from the cache: renders nothing
    assert sorted(cache.glob("*.exr")) == first and capsys.readouterr().out == text
    assert cli.main(["render", "cornell", "--tile", "48x72", "--cache-dir", str(cache)]) == 2
    assert "--tile applies to a cluster render" in capsys.readouterr().err
    # A run renders the references it needs on the cluster (into the cache named by the environment).
    monkeypatch.setenv("DCM_BENCH_CACHE", str(cache))
    runner.run_matrix(tmp_path / "run", scenes=["cornell"], samplers=["random"], checkpoints=(10,), quality="ci",
                      scheduler=client, progress=False)
    refs = json.loads((tmp_path / "run" / "references.json").read_text())
    assert refs["cornell"]["meta"]["tiles"] == "192x256" and Path(refs["cornell"]["path"]).parent == cache
    # A reference rendered locally with the same settings is preferred: a cluster run scores against it.
    from oracle.rendering.render import get_reference
    from oracle.rendering.tiles import get_reference_tiled

    local, path = get_reference("cornell", quality="ci", spp=2, cache_dir=cache, progress=False)
    again, path2 = get_reference_tiled("cornell", quality="ci", spp=2, client=client, cache_dir=cache,
                                       progress=False)
    assert path2 == path and "tiles" not in again.meta
    np.testing.assert_array_equal(again.radiance, local.radiance)


@pytest.mark.slow
def test_a_cluster_run_takes_define_and_sensor_for_its_xml_scene(tmp_path, client, monkeypatch, capsys):
    film = '<film type="hdrfilm"><rfilter type="box"/><integer name="width" value="36"/><integer name="height" value="24"/></film>'
    sensors = "".join(f'<sensor type="perspective"><transform name="to_world"><lookat origin="0, 0, {z}" target="0, 0, 0" '
                      f'up="0, 1, 0"/></transform>{film}</sensor>' for z in (-6, -4))
    path = tmp_path / "two.xml"
    path.write_text("<scene version='3.0.0'><default name='r' value='0.5'/>" + sensors
                    + '<shape type="sphere"><float name="radius" value="$r"/></shape><emitter type="constant"/></scene>')
    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run"
    rc = cli.main(["run", "--scene", str(path), "--sampler", "random", "--checkpoints", "50", "--quality", "ci",
                   "--define", "r=1.5", "--sensor", "1", "--scheduler", client.scheduler.address, "--no-report",
                   "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    man = json.loads((out / "manifest.json").read_text())
    assert man["scene_sources"]["two"]["options"] == {"defines": {"r": "1.5"}, "sensor": 1}
    refs = json.loads((out / "references.json").read_text())
    meta = refs["two"]["meta"]
    assert json.loads(meta["defines"]) == {"r": "1.5"} and meta["tiles"]


@pytest.mark.slow
def test_reference_lost_with_its_only_worker_is_scattered_again(client, control, tiny_exr):
    from oracle.io.exr import read_reference

    ref = read_reference(tiny_exr)
    local = single.run_one(ref, "sleepy", 0, (5, 20), scene="tiny")
    for f in attempts(control):
        f.unlink()
    (control / "hold").touch()
    got, out = [], {}
    # One run: the scheduler places it on the worker that holds its reference, the only copy.
    th = threading.Thread(target=lambda: out.setdefault("resubmitted", cluster.run_on_cluster(
        client, [("tiny", "sleepy", 0)], {"tiny": (ref, "file")}, (5, 20),
        record=lambda *a: got.append(a), error_rows=lambda *a: pytest.fail(f"error rows for {a}"))))
    th.start()
    try:
        wait_for(lambda: attempts(control), "the held attempt")
        os.kill(int(attempts(control)[0].name.split("-")[1]), signal.SIGKILL)
        wait_for(lambda: len(attempts(control)) >= 2, "the second attempt")
    finally:
        (control / "hold").unlink()
        th.join(timeout=180)
    assert not th.is_alive() and out["resubmitted"] == 1
    assert len(got) == 1
    label, spec, seed, rows, files = got[0]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert {Path(f).name for f in files} == {"5.npz", "20.npz", "stages.json"}
    for a, b in zip(local, rows, strict=True):
        for m in METRICS:
            assert a[m] == b[m], m


@pytest.mark.slow
def test_finished_run_whose_result_is_lost_with_every_worker_is_run_again(client, control, tiny_exr):
    from oracle.io.exr import read_reference

    ref = read_reference(tiny_exr)
    local = {s: single.run_one(ref, "random", s, (5, 20), scene="tiny") for s in (0, 1)}
    got, out = [], {}

    def finished_on_scheduler(dask_scheduler):
        runs = {k: ts.state for k, ts in dask_scheduler.tasks.items() if str(k).startswith("dcm-bench-run-")}
        return len(runs) == 2 and all(v == "memory" for v in runs.values())

    def record(*a):
        got.append(a)
        if len(got) == 1:
            # The other run has finished but its result has not reached the client; it and the only copies of
            # the reference go with the workers.
            wait_for(lambda: client.run_on_scheduler(finished_on_scheduler), "both runs finished")
            for pid in client.run(os.getpid).values():
                os.kill(pid, signal.SIGKILL)

    out["resubmitted"] = cluster.run_on_cluster(
        client, [("tiny", "random", 0), ("tiny", "random", 1)], {"tiny": (ref, "file")}, (5, 20),
        record=record, error_rows=lambda *a: pytest.fail(f"error rows for {a}"))
    assert out["resubmitted"] >= 1
    assert sorted(a[2] for a in got) == [0, 1]
    for label, spec, seed, rows, files in got:
        assert [r["status"] for r in rows] == ["ok", "ok"]
        for a, b in zip(local[seed], rows, strict=True):
            for m in METRICS:
                assert a[m] == b[m], m


def test_scheduler_precedence():
    env = {cluster.ENV_ADDRESS: "tcp://127.0.0.1:8786"}
    assert cluster.scheduler_from_env(environ={}) == (None, None)
    assert cluster.scheduler_from_env(environ=env) == ("tcp://127.0.0.1:8786", None)
    assert cluster.scheduler_from_env("tcp://127.0.0.1:1", environ=env) == ("tcp://127.0.0.1:1", None)
    assert cluster.scheduler_from_env(None, "s.json", environ=env) == (None, "s.json")
    with pytest.raises(ConfigError, match="not both"):
        cluster.scheduler_from_env("tcp://127.0.0.1:1", "s.json", environ=env)
