"""The runner on a tiny synthetic reference: rows, artifacts, resume, failures, concurrency and the process pool.

A test plugin distribution (``flaky``, written to a temporary folder and put
on ``sys.path``) is discovered through the real entry-point mechanism. It is
the ``random`` sampler plus switches read from the environment, so that a
subprocess can be made slow (``FLAKY_SLEEP`` seconds per step), made to fail
past a percentage (``FLAKY_FAIL_AT``) or to stall without finishing
(``FLAKY_IDLE_AT``).
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bench.measure import metrics

from bench.run import registry, runner

from bench.store import results
from bench.store.layout import RunLayout
from oracle.core import InvalidReference, Reference
from oracle.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
SHAPE = (24, 36)

PLUGIN = '''
import os, time
from oracle.random_sampler import RandomSampler


class FlakySampler(RandomSampler):
    """random, with failures and delays switched on from the environment (tests only)."""

    name = "flaky"

    def _step(self, max_evals):
        pct = 100.0 * self.oracle.n_evaluated / self.oracle.n_pixels
        if "FLAKY_FAIL_AT" in os.environ and pct >= float(os.environ["FLAKY_FAIL_AT"]):
            raise RuntimeError("flaky failure at %.0f%%" % pct)
        if "FLAKY_IDLE_AT" in os.environ and pct >= float(os.environ["FLAKY_IDLE_AT"]):
            return
        time.sleep(float(os.environ.get("FLAKY_SLEEP", "0")))
        super()._step(max_evals)
'''


def tiny_reference(shape=SHAPE, *, seed=0):
    """A gradient with a bright disc and two independent noisy halves (scale 3: output 8x12)."""
    h, w = shape
    r, c = np.mgrid[0:h, 0:w]
    img = np.stack([0.2 + c / w, 0.3 + r / h, np.full((h, w), 0.5)], -1).astype(np.float32)
    img[(r - h / 2) ** 2 + (c - w / 2) ** 2 < (h / 4) ** 2] = (3.0, 2.5, 1.0)
    d = np.random.default_rng(seed).normal(0, 0.02, img.shape).astype(np.float32)
    return Reference(img, halves=np.stack([img + d, img - d]), meta={"scene": "tiny", "spp": 4, "scale": 3})


def write_exr(path, ref):
    from oracle.io.exr import write_reference

    write_reference(path, ref)
    return path


@pytest.fixture(scope="module")
def flaky_plugin(tmp_path_factory):
    """Put the ``flaky`` plugin distribution on sys.path (and PYTHONPATH for subprocesses)."""
    root = tmp_path_factory.mktemp("plugin")
    (root / "flaky_plugin.py").write_text(PLUGIN)
    dist = root / "flaky_plugin-0.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: flaky-plugin\nVersion: 0.0\n")
    (dist / "entry_points.txt").write_text("[dcm_bench.samplers]\nflaky = flaky_plugin:FlakySampler\n")
    sys.path.insert(0, str(root))
    registry._entry_points.cache_clear()
    old_pp = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(root)] + ([old_pp] if old_pp else []))
    yield root
    sys.path.remove(str(root))
    registry._entry_points.cache_clear()
    registry._load.cache_clear()
    if old_pp is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old_pp


def run_tiny(out, samplers, *, checkpoints=(5, 20, 100), seeds=1, **kw):
    return runner.run_matrix(out, scenes=[("tiny", tiny_reference())], samplers=samplers,
                             checkpoints=checkpoints, seeds=seeds, progress=False, **kw)


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def keyed(rows):
    return {(r["sampler"], r["seed"], float(r["checkpoint_pct"])): r for r in rows}


def test_rows_columns_and_monotone_counts(tmp_path):
    summary = run_tiny(tmp_path, ["random", "random+linear"], seeds=2)
    assert (summary.n_runs, summary.n_skipped, summary.n_failed) == (4, 0, 0)
    table = read_csv(tmp_path / "results.csv")
    assert tuple(table[0]) == results.COLUMNS
    rows = results.read_results(tmp_path / "results.csv")
    assert len(rows) == 2 * 2 * 3
    assert {r["status"] for r in rows} == {"ok"}
    n_pix = SHAPE[0] * SHAPE[1]
    for spec in ("random", "random+linear"):
        for seed in (0, 1):
            run = sorted((r for r in rows if r["sampler"] == spec and r["seed"] == seed),
                         key=lambda r: float(r["checkpoint_pct"]))
            pcts = [float(r["evaluated_pct"]) for r in run]
            assert pcts == sorted(pcts)
            for r in run:
                assert abs(int(r["n_evaluated"]) - float(r["checkpoint_pct"]) / 100 * n_pix) <= 1
                assert float(r["sampler_s"]) >= 0 and float(r["oracle_s"]) >= 0 and float(r["reconstruct_s"]) >= 0
            # Cumulative timings never decrease along a run.
            assert [float(r["wall_s"]) for r in run] == sorted(float(r["wall_s"]) for r in run)
            assert float(run[0]["rel_l1"]) > float(run[1]["rel_l1"]) > 0
            assert float(run[-1]["rel_l1"]) == 0.0 and float(run[-1]["rel_l1_work"]) == 0.0
            assert run[0]["n_samples"] == 4 * run[0]["n_evaluated"]
    assert {r["work_height"] for r in rows} == {24} and {r["params"] for r in rows} == {"{}"}


def test_artifacts_references_and_manifest(tmp_path):
    ref = tiny_reference()
    run_tiny(tmp_path, ["random"], checkpoints=(10, 50), command="dcm-bench run (test)")
    lay = RunLayout(tmp_path)
    with np.load(lay.reference_npz("tiny")) as z:
        assert z["out"].shape == (8, 12, 3) and z["out"].dtype == np.float32
        assert tuple(z["work_shape"]) == SHAPE
    rows = keyed(results.read_results(lay.results))
    for pct in (10, 50):
        with np.load(lay.checkpoint_npz("tiny", "random", 0, pct)) as z:
            mask = np.unpackbits(z["mask"])[: SHAPE[0] * SHAPE[1]].astype(bool)
            assert mask.sum() == int(rows[("random", 0, float(pct))]["n_evaluated"])
            assert z["out"].dtype == np.float32 and z["out"].shape == (8, 12, 3)
            with np.load(lay.reference_npz("tiny")) as r:
                assert metrics.rel_l1(r["out"], z["out"]) == pytest.approx(
                    float(rows[("random", 0, float(pct))]["rel_l1"]))
    assert json.loads(lay.stages_json("tiny", "random", 0).read_text()) == {}
    refs = json.loads(lay.references.read_text())
    assert refs["tiny"]["sha256"] == ref.digest()
    assert refs["tiny"]["work_shape"] == list(SHAPE)
    from oracle.filter import filter_down

    expected = metrics.noise_floor(filter_down(ref.radiance), np.stack([filter_down(h) for h in ref.halves]))
    for k in ("rel_l1", "rel_l2", "flip"):
        assert refs["tiny"]["floor"][k] == pytest.approx(expected[k])
    man = json.loads(lay.manifest.read_text())
    assert man["command"] == "dcm-bench run (test)"
    assert man["seeds"] == [0] and man["references"] == {"tiny": ref.digest()}
    assert man["status"] == "complete" and man["end_time"]
    assert man["versions"]["numpy"] == np.__version__


def test_parsed_specs_and_their_text_give_the_same_rows_manifest_and_resume(tmp_path):
    from bench.run.config import parse_checkpoints

    text = run_tiny(tmp_path / "text", ["random", " random + linear ", "random"], checkpoints="20,5")
    specs = registry.parse_specs(["random", "random+linear"])
    parsed = run_tiny(tmp_path / "specs", specs, checkpoints=parse_checkpoints("5,20"))
    assert (text.n_runs, parsed.n_runs) == (2, 2)
    same = ("scene", "sampler", "params", "seed", "checkpoint_pct", "n_evaluated", "rel_l1", "psnr", "status")
    rows = [[{k: r[k] for k in same} for r in results.read_results(d / "results.csv")]
            for d in (tmp_path / "text", tmp_path / "specs")]
    assert sorted(rows[0], key=str) == sorted(rows[1], key=str)
    assert {r["sampler"] for r in rows[1]} == {"random", "random+linear"}
    man = json.loads((tmp_path / "specs" / "manifest.json").read_text())
    assert man["samplers"] == ["random", "random+linear"] and man["checkpoints"] == [5.0, 20.0]
    # Rows on disk are text; a resumed run of specs finds them complete.
    again = run_tiny(tmp_path / "specs", specs, checkpoints=(5, 20), resume=True)
    assert (again.n_runs, again.n_skipped) == (0, 2)


def test_failed_run_gives_error_rows_and_is_rerun_on_resume(tmp_path, flaky_plugin, monkeypatch):
    monkeypatch.setenv("FLAKY_FAIL_AT", "3")
    summary = run_tiny(tmp_path, ["random", "flaky"])
    assert summary.n_failed == 1 and summary.failures[0][1] == "flaky"
    rows = keyed(results.read_results(tmp_path / "results.csv"))
    assert rows[("flaky", 0, 5.0)]["status"] == "ok"
    for pct in (20.0, 100.0):
        assert rows[("flaky", 0, pct)]["status"] == "error"
        assert "RuntimeError: flaky failure" in rows[("flaky", 0, pct)]["error"]
    assert results.completed_runs(tmp_path, (5, 20, 100)) == {("tiny", "random", 0)}
    random_before = {k: v for k, v in rows.items() if k[0] == "random"}

    monkeypatch.delenv("FLAKY_FAIL_AT")
    summary = run_tiny(tmp_path, ["random", "flaky"], resume=True)
    assert (summary.n_runs, summary.n_skipped, summary.n_failed) == (1, 1, 0)
    after = results.read_results(tmp_path / "results.csv")
    assert len(after) == 6 and {r["status"] for r in after} == {"ok"}
    assert {k: v for k, v in keyed(after).items() if k[0] == "random"} == random_before


def test_sampler_that_stalls_fails_the_100_percent_checkpoint(tmp_path, flaky_plugin, monkeypatch):
    monkeypatch.setenv("FLAKY_IDLE_AT", "10")
    run_tiny(tmp_path, ["flaky"], checkpoints=(20, 100))
    rows = keyed(results.read_results(tmp_path / "results.csv"))
    assert rows[("flaky", 0, 20.0)]["status"] == "ok"
    assert rows[("flaky", 0, 100.0)]["status"] == "error"
    assert "without finishing" in rows[("flaky", 0, 100.0)]["error"]


def cli(*args):
    return [sys.executable, "-m", "bench.cli", *args]


@pytest.mark.slow
@pytest.mark.parametrize("sig, jobs", [(signal.SIGKILL, "1"), (signal.SIGTERM, "1"), (signal.SIGTERM, "2")])
def test_resume_after_kill_runs_only_what_is_missing(tmp_path, flaky_plugin, sig, jobs):
    exr = write_exr(tmp_path / "tiny.exr", tiny_reference())
    out = tmp_path / "run"
    # The flaky run sleeps far longer than the test waits: only a kill that stops the workers ends it in time.
    env = dict(os.environ, FLAKY_SLEEP="600")
    proc = subprocess.Popen(cli("run", "--scene", str(exr), "--sampler", "random", "--sampler", "flaky",
                                "--checkpoints", "5,20", "--no-report", "--jobs", jobs, "-o", str(out)),
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(results.read_results(out / "results.csv", missing_ok=True)) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.2)
    finally:
        proc.send_signal(sig)
        proc.wait(timeout=120)
    before = results.read_results(out / "results.csv")
    assert [(r["sampler"], r["status"]) for r in before] == [("random", "ok")] * 2
    if sig == signal.SIGTERM:  # ended like Ctrl-C: exit 130 and the manifest says so
        assert proc.returncode == 130
        assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    summary = runner.run_matrix(out, scenes=[str(exr)], samplers=["random", "flaky"], checkpoints=(5, 20),
                                resume=True, progress=False)
    assert (summary.n_runs, summary.n_skipped) == (1, 1)
    after = results.read_results(out / "results.csv")
    assert [repr(r) for r in after[:2]] == [repr(r) for r in before]  # repr: NaN cells compare equal
    assert [(r["sampler"], r["status"]) for r in after[2:]] == [("flaky", "ok")] * 2


@pytest.mark.slow
def test_two_concurrent_runs_into_one_directory_keep_a_valid_csv(tmp_path):
    exr = write_exr(tmp_path / "tiny.exr", tiny_reference())
    out = tmp_path / "run"
    args = ("run", "--scene", str(exr), "--sampler", "random", "--sampler", "random+nearest",
            "--checkpoints", "2,10,40", "--seeds", "4", "--no-report", "-o", str(out))
    procs = [subprocess.Popen(cli(*args), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    table = read_csv(out / "results.csv")
    assert tuple(table[0]) == results.COLUMNS
    assert all(len(line) == len(results.COLUMNS) for line in table[1:])
    assert sum(tuple(line) == results.COLUMNS for line in table) == 1
    rows = results.read_results(out / "results.csv")
    keys = [(r["sampler"], r["seed"], r["checkpoint_pct"]) for r in rows]
    # Each run's rows appear once: a later writer replaced the earlier one's rows of the same run.
    assert len(keys) == len(set(keys)) == 2 * 4 * 3
    assert {r["status"] for r in rows} == {"ok"}
    man = json.loads((out / "manifest.json").read_text())
    # Both invocations are recorded as finished: the latest at the top, the other in the history.
    assert man["status"] == "complete" and [h["status"] for h in man["history"]] == ["complete"]


@pytest.mark.slow
def test_process_pool_matches_serial_run(tmp_path):
    exr = write_exr(tmp_path / "tiny.exr", tiny_reference())
    kw = dict(scenes=[str(exr)], samplers=["random", "random+linear"], checkpoints=(5, 30), seeds=2,
              progress=False)
    runner.run_matrix(tmp_path / "serial", jobs=1, **kw)
    summary = runner.run_matrix(tmp_path / "pool", jobs=2, **kw)
    assert summary.n_failed == 0
    a = keyed(results.read_results(tmp_path / "serial" / "results.csv"))
    b = keyed(results.read_results(tmp_path / "pool" / "results.csv"))
    assert a.keys() == b.keys() and len(a) == 8
    for k in a:
        for m in ("rel_l1", "rel_l2", "psnr", "flip", "n_evaluated"):
            assert a[k][m] == b[k][m]
        assert b[k]["quality"] == "file" and b[k]["scene"] == "tiny"


def test_bad_inputs_fail_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="valid samplers: .*random"):
        run_tiny(tmp_path / "a", ["nosuch"])
    with pytest.raises(ValueError, match=r"outside \(0, 100\]"):
        run_tiny(tmp_path / "b", ["random"], checkpoints=(0, 5))
    with pytest.raises(ValueError, match="valid scenes: cornell"):
        runner.run_matrix(tmp_path / "c", scenes=["atlantis"], samplers=["random"], checkpoints=(5,))
    bad = tiny_reference()
    bad.radiance[3, 4, 1] = np.nan
    with pytest.raises(InvalidReference, match="1 NaN"):
        runner.run_matrix(tmp_path / "d", scenes=[("tiny", bad)], samplers=["random"], checkpoints=(5,))
    assert not (tmp_path / "d" / "results.csv").exists()
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match="not writable"):
        run_tiny(tmp_path / "file" / "sub", ["random"])


def test_append_rows_repairs_a_cut_last_line(tmp_path):
    run_tiny(tmp_path, ["random"], checkpoints=(5,))
    with open(tmp_path / "results.csv", "a") as fh:
        fh.write("tiny,random+linear,{},0,5.0,4.9")  # a writer killed mid-row
    assert len(results.read_results(tmp_path / "results.csv")) == 1
    run_tiny(tmp_path, ["random+linear"], checkpoints=(5,))
    rows = results.read_results(tmp_path / "results.csv")
    assert [r["sampler"] for r in rows] == ["random", "random+linear"]
    assert all(len(line) == len(results.COLUMNS) for line in read_csv(tmp_path / "results.csv"))


def test_foreign_results_file_is_refused_before_any_work(tmp_path):
    (tmp_path / "results.csv").write_text("scene,sampler,value\noffice,dcm,1\n")
    with pytest.raises(ValueError, match="other columns"):
        run_tiny(tmp_path, ["random"], checkpoints=(5,))
    assert not (tmp_path / "artifacts").exists()
