"""``dcm-bench run`` and ``dcm-bench samplers`` through the CLI: config files, overrides, and one-line errors."""

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from test_runner import tiny_reference, write_exr

from bench import cli

from bench.run import config

from bench.store import results


@pytest.fixture(scope="module")
def tiny_exr(tmp_path_factory):
    return write_exr(tmp_path_factory.mktemp("scene") / "tiny.exr", tiny_reference())


def one_line_error(capsys, argv):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dcm-bench: error: "), err
    return err[0]


@pytest.mark.parametrize("extra, message", [
    (["--scene", "atlantis"], "unknown scene 'atlantis'; valid scenes: cornell, office"),
    (["--sampler", "dcmm"], "unknown sampler 'dcmm'; valid samplers: "),
    (["--sampler", "random[foo=1]"], "random: unknown parameter(s) foo"),
    (["--checkpoints", "0,5"], "'0' is outside (0, 100]"),
    (["--checkpoints", "5,101"], "'101' is outside (0, 100]"),
    (["--checkpoints", "five"], "'five' is not a number"),
    (["--seeds", "0"], "--seeds: expected a positive integer, got 0"),
    (["--jobs", "many"], "--jobs: expected a positive integer"),
    (["--quality", "ultra"], "quality: expected one of ci, default, paper"),
    (["--matrix", "nope"], "has no matrix 'nope'; matrices: default"),
    (["--config", "missing.toml"], "config file 'missing.toml' does not exist"),
    (["--scene", "missing.exr"], "scene file 'missing.exr' does not exist"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, tiny_exr, extra, message):
    argv = ["run", "--scene", str(tiny_exr), "--sampler", "random", "--checkpoints", "5", "-o", str(tmp_path / "o"),
            "--no-report"]
    line = one_line_error(capsys, argv + extra)
    assert message in line
    assert not (tmp_path / "o" / "results.csv").exists()


def test_unwritable_output_directory(tmp_path, capsys, tiny_exr):
    (tmp_path / "afile").write_text("")
    line = one_line_error(capsys, ["run", "--scene", str(tiny_exr), "--sampler", "random", "--checkpoints", "5",
                                   "-o", str(tmp_path / "afile" / "run"), "--no-report"])
    assert "is not writable" in line


def test_reference_with_nan_is_refused_with_the_readers_message(tmp_path, capsys):
    from oracle.core import Reference
    from oracle.io.exr import write_reference

    ref = tiny_reference()
    rad = ref.radiance.copy()
    rad[2, 3] = np.inf
    rad[5, 6, 0] = np.nan
    write_reference(tmp_path / "bad.exr", Reference(rad, meta={"scale": 3}))
    line = one_line_error(capsys, ["run", "--scene", str(tmp_path / "bad.exr"), "--sampler", "random",
                                   "--checkpoints", "5", "-o", str(tmp_path / "o"), "--no-report"])
    assert "NaN" in line and "Inf" in line


def test_config_matrix_with_overrides(tmp_path, capsys, tiny_exr):
    cfg = tmp_path / "bench.toml"
    cfg.write_text(f'[matrix.small]\nscenes = ["{tiny_exr}"]\nsamplers = ["random", "random+linear"]\n'
                   'checkpoints = [5, 50]\nseeds = 2\nquality = "ci"\n')
    out = tmp_path / "run"
    code = cli.main(["run", "--config", str(cfg), "--matrix", "small", "--checkpoints", "10,30",
                     "--sampler", "random", "-o", str(out), "--no-report"])
    assert code == 0, capsys.readouterr().err
    assert "2 run(s) done, 0 already complete, 0 failed" in capsys.readouterr().out
    rows = results.read_results(out / "results.csv")
    assert sorted({float(r["checkpoint_pct"]) for r in rows}) == [10.0, 30.0]
    assert {r["sampler"] for r in rows} == {"random"} and {r["seed"] for r in rows} == {0, 1}
    man = json.loads((out / "manifest.json").read_text())
    assert man["matrix"] == "small" and man["config"] == str(cfg) and man["command"].startswith("dcm-bench")
    # Resume with the same flags has nothing left to do.
    assert cli.main(["run", "--config", str(cfg), "--matrix", "small", "--checkpoints", "10,30",
                     "--sampler", "random", "-o", str(out), "--no-report", "--resume"]) == 0
    assert "0 run(s) done, 2 already complete" in capsys.readouterr().out


def test_relative_scene_paths_resolve_against_the_config_file(tmp_path, tiny_exr):
    (tmp_path / "tiny.exr").write_bytes(tiny_exr.read_bytes())
    cfg = tmp_path / "c.toml"
    cfg.write_text('[matrix.only]\nscenes = ["tiny.exr"]\nsamplers = ["random"]\ncheckpoints = [5]\n')
    m = config.get_matrix(path=cfg)
    assert m.name == "only" and m.scenes == (str(tmp_path / "tiny.exr"),) and m.seeds == (0,)


def test_embedded_default_matrix():
    m = config.get_matrix()
    assert m.name == "default" and m.quality == "default"
    assert {str(s) for s in m.samplers} == {"dcm", "painter", "adaptive", "stratified", "random"}
    assert 6.0 in m.checkpoints and all(0 < c <= 100 for c in m.checkpoints)
    ci = config.get_matrix("ci", path=resources.files("bench").joinpath("configs/ci.toml"))
    assert ci.quality == "ci" and ci.checkpoints == (2.0, 6.0, 10.0)
    assert "uniform-spp+oidn" in {str(s) for s in ci.samplers}  # the equal-samples peer (issue 23)


def test_config_rejects_unknown_keys(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[matrix.x]\nscenes = ["office"]\nsamplers = ["random"]\ncheckpoints = [5]\nseed = 3\n')
    with pytest.raises(ValueError, match="unknown key.*seed; valid keys: scenes"):
        config.get_matrix(path=cfg)


def test_samplers_command_lists_registry(capsys):
    assert cli.main(["samplers"]) == 0
    out = capsys.readouterr().out
    for word in ("random", "stratified", "linear", "nearest", "NAME[key=value", "+RECONSTRUCTOR"):
        assert word in out


def test_run_writes_plots_and_report(tmp_path, capsys, tiny_exr):
    out = tmp_path / "run"
    code = cli.main(["run", "--scene", str(tiny_exr), "--sampler", "random", "--sampler", "random+linear",
                     "--checkpoints", "5,20", "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    assert any(p.suffix == ".png" for p in (out / "plots").iterdir())
    assert (out / "report.html").stat().st_size > 0
    assert "report: " in capsys.readouterr().out


SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
CBOX = SHARED / "mitsuba-data" / "scenes" / "cbox" / "cbox.xml"
NAN_EXR = SHARED / "openexr-images" / "TestImages" / "BrightRingsNanInf.exr"


@pytest.mark.slow
@pytest.mark.skipif(not CBOX.is_file(), reason="third-party test data (../shared/data) is not present")
def test_user_mitsuba_scene(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DCM_BENCH_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "run"
    assert cli.main(["run", "--scene", str(CBOX), "--sampler", "random", "--quality", "ci", "--checkpoints", "5",
                     "-o", str(out), "--no-report"]) == 0, capsys.readouterr().err
    refs = json.loads((out / "references.json").read_text())
    # The 256x256 film keeps its square aspect at about the ci preset's 96 x 144 pixels.
    assert refs["cbox"]["kind"] == "xml" and refs["cbox"]["work_shape"] == [117, 117]
    assert refs["cbox"]["floor"]["rel_l1"] > 0
    assert [r["scene"] for r in results.read_results(out / "results.csv")] == ["cbox"]


@pytest.mark.skipif(not NAN_EXR.is_file(), reason="third-party test data (../shared/data) is not present")
def test_third_party_exr_with_nan_and_inf(tmp_path, capsys):
    line = one_line_error(capsys, ["run", "--scene", str(NAN_EXR), "--sampler", "random", "--checkpoints", "5",
                                   "-o", str(tmp_path / "o"), "--no-report"])
    assert "BrightRingsNanInf.exr" in line and "non-finite" in line
