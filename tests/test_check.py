"""Accuracy checks: bounds, orderings, never-measured names, --update with a margin, the CLI's exit codes."""

import json
import math
from pathlib import Path

import pytest

from bench import cli

from bench.score import check
from bench.store.results import COLUMNS, append_rows
from oracle.errors import ConfigError

# Hand-made rows with known means: two seeds per (sampler, checkpoint).
VALUES = {  # sampler -> checkpoint -> (rel_l1 of seed 0, seed 1), psnr of both
    "dcm": {6: ((0.010, 0.012), 40.0), 10: ((0.008, 0.008), 42.0)},
    "stratified": {6: ((0.020, 0.022), 35.0), 10: ((0.015, 0.017), 37.0)},
    "random": {6: ((0.030, 0.034), 30.0), 10: ((0.025, 0.025), 31.0)},
}


def make_run(root, *, error_sampler=None, matrix=None):
    root = Path(root)
    for sampler, cps in VALUES.items():
        for seed in (0, 1):
            rows = []
            for cp, (l1s, psnr) in cps.items():
                row = {c: "" for c in COLUMNS}
                row.update(scene="office", sampler=sampler, params="{}", seed=seed, checkpoint_pct=float(cp),
                           evaluated_pct=float(cp), rel_l1=l1s[seed], rel_l2=2 * l1s[seed], psnr=psnr,
                           ssim=1 - l1s[seed], status="ok")
                if sampler == error_sampler:
                    row.update(rel_l1="", rel_l2="", psnr="", ssim="", status="error", error="RuntimeError: boom")
                rows.append(row)
            append_rows(root, rows)
    if matrix:
        (root / "manifest.json").write_text(json.dumps({"matrix": matrix}))
    return root


def write(path, text):
    path.write_text(text)
    return path


def threshold(sampler, cp, metric, **bound):
    lines = [f'[[threshold]]\nscene = "office"\nsampler = "{sampler}"\ncheckpoint = {cp}\nmetric = "{metric}"']
    lines += [f"{k} = {v!r}" for k, v in bound.items()]
    return "\n".join(lines) + "\n\n"


def order(cp, metric, samplers, direction=None):
    text = f'[[order]]\nscene = "office"\ncheckpoint = {cp}\nmetric = "{metric}"\nsamplers = {json.dumps(samplers)}\n'
    if direction:
        text += f'direction = "{direction}"\n'
    return text + "\n"


def test_bounds_use_the_mean_over_seeds(tmp_path):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", threshold("dcm", 6, "rel_l1", max=0.0115) + threshold("dcm", 6, "rel_l1", max=0.010)
               + threshold("random", 10, "psnr", min=30.0) + threshold("random", 10, "psnr", min=32.5))
    results = check.check_run(run, th)
    assert [r.passed for r in results] == [True, False, True, False]
    assert results[1].measured == pytest.approx(0.011)
    assert results[1].detail == "by +0.001 (+10.0%)"
    assert results[3].detail == "by -1.5 (-4.6%)"
    table = check.format_results(results)
    assert "FAIL" in table and "2 of 4 checks passed, 2 failed" in table
    assert len([line for line in table.splitlines() if line.startswith("FAIL")]) == 2


def test_orders_ascending_and_descending(tmp_path):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", order(6, "rel_l1", ["dcm", "stratified", "random"])
               + order(6, "rel_l1", ["stratified", "dcm"])
               + order(10, "psnr", ["dcm", "stratified", "random"], "descending"))
    results = check.check_run(run, th)
    assert [r.passed for r in results] == [True, False, True]
    assert results[1].sampler == "stratified < dcm"
    assert "stratified=0.021 not < dcm=0.011" in results[1].detail


def test_specs_are_parsed_once_when_the_file_is_read_and_match_the_runs_canonical_text(tmp_path):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", threshold(" dcm[] ", 6, "rel_l1", max=0.0115)
               + order(6, "rel_l1", ["dcm[ ]", "stratified", " random"]))
    loaded = check.load_thresholds(th)
    assert str(loaded.thresholds[0]["spec"]) == "dcm" and [str(s) for s in loaded.orders[0]["specs"]] == [
        "dcm", "stratified", "random"]
    results = check.check_run(run, loaded)
    assert [r.passed for r in results] == [True, True]
    assert results[0].measured == pytest.approx(0.011)
    # --update keeps the spelling of the file.
    check.update_thresholds(run, th, margin=0.1)
    assert 'sampler = " dcm[] "' in th.read_text() and '"dcm[ ]", "stratified", " random"' in th.read_text()


@pytest.mark.parametrize("entry, message", [
    (threshold("painter", 6, "rel_l1", max=1.0), "samplers measured on office: dcm, random, stratified"),
    (threshold("dcm", 7, "rel_l1", max=1.0), "checkpoints measured: 6, 10"),
    (threshold("dcm", 6, "flip", max=1.0), "metric 'flip' has no value"),
    (threshold("dcm", 6, "rel_l1", max=1.0).replace('"office"', '"museum"'), "measured scenes: office"),
    (order(6, "rel_l1", ["dcm", "painter"]), "never measured"),
])
def test_never_measured_is_an_error(tmp_path, entry, message):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", entry)
    with pytest.raises(ValueError, match=message):
        check.check_run(run, th)


def test_bad_threshold_files(tmp_path):
    with pytest.raises(ValueError, match="unknown metric 'rel_l3'; valid metrics: rel_l1"):
        check.load_thresholds(write(tmp_path / "a.toml", threshold("dcm", 6, "rel_l3", max=1.0)))
    with pytest.raises(ValueError, match="needs max and/or min"):
        check.load_thresholds(write(tmp_path / "b.toml", threshold("dcm", 6, "rel_l1")))
    with pytest.raises(ValueError, match="at least two"):
        check.load_thresholds(write(tmp_path / "c.toml", order(6, "rel_l1", ["dcm"])))
    with pytest.raises(ValueError, match="not valid TOML"):
        check.load_thresholds(write(tmp_path / "d.toml", "[[threshold]\n"))
    with pytest.raises(ConfigError, match="does not exist"):
        check.load_thresholds(tmp_path / "missing.toml")


def test_failed_runs_fail_their_checks(tmp_path):
    run = make_run(tmp_path / "run", error_sampler="random")
    th = write(tmp_path / "t.toml", threshold("random", 6, "rel_l1", max=1.0) + order(6, "rel_l1", ["dcm", "random"]))
    results = check.check_run(run, th)
    assert [r.kind for r in results] == ["error", "error"]
    assert not any(r.passed for r in results)
    assert "run failed: RuntimeError: boom" in results[0].detail


def test_update_rewrites_bounds_with_the_margin_and_keeps_orders(tmp_path):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", "# office accuracy\n\n" + threshold("dcm", 6, "rel_l1", max=0.001)
               + threshold("stratified", 10, "psnr", min=99.0) + threshold("dcm", 10, "ssim", min=0.5)
               + order(6, "rel_l1", ["random", "dcm"]))
    changes = check.update_thresholds(run, th, margin=0.1)
    assert any("dcm 6% rel_l1: max 0.001 -> 0.0121" in c for c in changes)
    assert any("order kept but does not hold" in c for c in changes)
    new = check.load_thresholds(th)
    assert new.thresholds[0]["max"] == pytest.approx(0.0121)  # 0.011 * 1.1
    assert new.thresholds[1]["min"] == pytest.approx(math.floor((37.0 - 20 * math.log10(1.1)) * 100) / 100)
    assert new.thresholds[2]["min"] == pytest.approx(1 - 0.008 * 1.1, abs=1e-4)
    assert new.thresholds[2]["min"] <= 1 - 0.008 * 1.1
    assert new.orders[0]["samplers"] == ["random", "dcm"]
    assert new.header.startswith("# office accuracy") and "margin 0.1" in new.header
    results = check.check_run(run, th)
    assert [r.passed for r in results] == [True, True, True, False]


def test_update_creates_a_file_from_the_run(tmp_path):
    run = make_run(tmp_path / "run")
    th = tmp_path / "new.toml"
    changes = check.update_thresholds(run, th, margin=0.05)
    assert len(changes) == 3 * 2 * 2  # samplers x checkpoints x (rel_l1, rel_l2)
    results = check.check_run(run, th)
    assert len(results) == 12 and all(r.passed for r in results)
    th2 = tmp_path / "psnr.toml"
    check.update_thresholds(run, th2, margin=0.1, metrics=["psnr"])
    assert all("min" in t and "max" not in t for t in check.load_thresholds(th2).thresholds)


def test_cli_exit_codes(tmp_path, capsys):
    run = make_run(tmp_path / "run")
    good = write(tmp_path / "good.toml", threshold("dcm", 6, "rel_l1", max=0.02))
    bad = write(tmp_path / "bad.toml", threshold("dcm", 6, "rel_l1", max=0.005))
    unknown = write(tmp_path / "unknown.toml", threshold("adaptive", 6, "rel_l1", max=0.005))
    assert cli.main(["check", str(run), "--thresholds", str(good)]) == 0
    assert "1 of 1 checks passed" in capsys.readouterr().out
    assert cli.main(["check", str(run), "--thresholds", str(bad)]) == 1
    out = capsys.readouterr()
    assert "FAIL" in out.out and "+120.0%" in out.out and "check failed" in out.err
    assert cli.main(["check", str(run), "--thresholds", str(unknown)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dcm-bench: error:") and "never measured" in err[0]
    assert cli.main(["check", str(run), "--thresholds", str(bad), "--update", "--margin", "0.2"]) == 0
    assert "max 0.005 -> 0.0132" in capsys.readouterr().out
    assert cli.main(["check", str(run), "--thresholds", str(bad)]) == 0
    assert cli.main(["check", str(tmp_path / "nowhere")]) == 2


def test_packaged_thresholds_follow_the_run_matrix(tmp_path, capsys):
    run = make_run(tmp_path / "run", matrix="no-such-matrix")
    assert cli.main(["check", str(run)]) == 2
    assert "no packaged thresholds (packaged: " in capsys.readouterr().err
    for name in ("default", "ci"):
        (run / "manifest.json").write_text(json.dumps({"matrix": name}))
        path = check.packaged_thresholds(run)
        assert path.name == f"{name}.toml" and path.is_file()
        assert check.load_thresholds(path).thresholds


def test_cli_bad_margin_is_one_line_and_exit_2(tmp_path, capsys):
    run = make_run(tmp_path / "run")
    th = write(tmp_path / "t.toml", threshold("dcm", 6, "rel_l1", max=1.0))
    assert cli.main(["check", str(run), "--thresholds", str(th), "--update", "--margin", "lots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--margin: expected a number, got 'lots'" in err[0]
