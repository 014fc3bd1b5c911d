"""Plot data from a run's CSV, the figures drawn from it, and the picture helpers (patterns, error maps, crops)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _fake_run import make_fake_run
from PIL import Image

from bench.show import plots

from bench.store import results, rundir
from bench.cli import main
from bench.measure.metrics import METRIC_COLUMNS


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_fake_run(tmp_path_factory.mktemp("run") / "r", error_rows=1)


def _rows(lay, **match):
    return [r for r in results.ok_rows(results.read_results(lay.root)) if all(r[k] == v for k, v in match.items())]


def test_read_results_parses_numbers_and_keeps_failed_rows_apart(run):
    rows = results.read_results(run.root)
    assert all(isinstance(r["rel_l1"], float) for r in rows)
    assert {r["status"] for r in rows} == {"ok", "error"}
    failed = [r for r in rows if r["status"] == "error"]
    assert math.isnan(failed[0]["rel_l1"])
    assert len(results.ok_rows(rows)) == len(rows) - 1


def test_curve_data_mean_and_spread_over_seeds(run):
    rows = results.read_results(run.root)
    curves = plots.curve_data(rows, metric="rel_l1", scene="tiny")
    assert list(curves) == ["dcm", "stratified", "random"]
    c = curves["dcm"]
    np.testing.assert_array_equal(c["checkpoint_pct"], [2, 6, 10, 50])
    at6 = [r["rel_l1"] for r in _rows(run, sampler="dcm", checkpoint_pct=6.0)]
    assert len(at6) == 2
    np.testing.assert_allclose(c["mean"][1], np.mean(at6))
    np.testing.assert_allclose([c["min"][1], c["max"][1]], [min(at6), max(at6)])
    np.testing.assert_allclose(c["std"][1], np.std(at6))
    np.testing.assert_array_equal(c["n"], 2)
    # The fake run gives random four times dcm's error scale.
    assert (curves["random"]["mean"] > 2 * c["mean"]).all()


def test_curve_data_other_axes_average_x_over_seeds(run):
    rows = results.read_results(run.root)
    c = plots.curve_data(rows, metric="rel_l2", scene="tiny", x="wall_s")["random"]
    walls = [r["wall_s"] for r in _rows(run, sampler="random", checkpoint_pct=10.0)]
    np.testing.assert_allclose(c["x"][2], np.mean(walls))
    s = plots.curve_data(rows, metric="rel_l2", scene="tiny", x="n_samples")["random"]
    np.testing.assert_allclose(s["x"], 4 * s["n_evaluated"])


def test_curve_data_rejects_unknown_metric_and_axis(run):
    rows = results.read_results(run.root)
    with pytest.raises(ValueError, match="valid metrics: rel_l1"):
        plots.curve_data(rows, metric="rmse", scene="tiny")
    with pytest.raises(ValueError, match="valid axes: evaluated_pct, n_samples, wall_s, oracle_s"):
        plots.curve_data(rows, metric="rel_l1", scene="tiny", x="pct")
    assert plots.curve_data(rows, metric="rel_l1", scene="nowhere") == {}


def test_stage_points_in_percent_and_samples(run):
    rows = results.read_results(run.root)
    curves = plots.curve_data(rows, metric="rel_l1", scene="tiny")
    stages = plots.stage_points(run.root, rows, curves, scene="tiny")
    assert list(stages) == ["dcm"]  # only DCM's stages by default
    other = plots.stage_points(run.root, rows, curves, scene="tiny", bases=("stratified",))
    assert [p[0] for p in other["stratified"]] == ["levels_done"]
    names = [p[0] for p in stages["dcm"]]
    assert names == ["end_subdivision", "end_8x8_boundaries", "end_4x4_blocks"]
    n_pix = 48 * 72
    # end_subdivision (1.5 %) lies before the first checkpoint (2 %): placed, but not on the curve.
    name, n, x, y = stages["dcm"][0]
    np.testing.assert_allclose(x, 100 * int(0.015 * n_pix) / n_pix)
    assert math.isnan(y)
    name, n, x, y = stages["dcm"][1]
    assert n == int(0.04 * n_pix)
    np.testing.assert_allclose(x, 100 * n / n_pix)
    c = curves["dcm"]
    np.testing.assert_allclose(y, np.interp(x, c["x"], c["mean"]))
    curves_s = plots.curve_data(rows, metric="rel_l1", scene="tiny", x="n_samples")
    st = plots.stage_points(run.root, rows, curves_s, scene="tiny", x="n_samples")
    # On the samples axis a mark outside the curve cannot be placed, so end_subdivision is left out.
    assert [p[0] for p in st["dcm"]] == ["end_8x8_boundaries", "end_4x4_blocks"]
    np.testing.assert_allclose([p[2] for p in st["dcm"]], [4 * p[1] for p in st["dcm"]], rtol=1e-6)


def test_metric_figure_draws_floor_bands_and_stage_markers(run):
    rows = results.read_results(run.root)
    curves = plots.curve_data(rows, metric="rel_l1", scene="tiny")
    stages = plots.stage_points(run.root, rows, curves, scene="tiny")
    fig = plots.metric_figure(curves, metric="rel_l1", scene="tiny", log=True, floor=0.004, stages=stages)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert labels[:3] == ["dcm", "stratified", "random"]
    assert "reference noise floor" in labels and "dcm: end 4x4 blocks" in labels
    vline = ax.get_lines()[labels.index("dcm: end subdivision")]
    np.testing.assert_allclose(vline.get_xdata(), [stages["dcm"][0][2]] * 2)
    floor = ax.get_lines()[labels.index("reference noise floor")]
    np.testing.assert_allclose(floor.get_ydata(), [0.004, 0.004])
    assert len(ax.collections) == 3  # one min-max band per sampler (two seeds each)


def test_plot_run_writes_png_and_svg_per_metric_and_scene(run, tmp_path):
    paths = plots.plot_run(run.root, metrics=["rel_l1", "psnr"], log=True, x="oracle_s", out_dir=tmp_path)
    names = sorted(p.name for p in paths)
    assert names == ["tiny__psnr__oracle_s__log.png", "tiny__psnr__oracle_s__log.svg",
                     "tiny__rel_l1__oracle_s__log.png", "tiny__rel_l1__oracle_s__log.svg"]
    with Image.open(tmp_path / "tiny__rel_l1__oracle_s__log.png") as im:
        assert im.size[0] > 300 and im.size[1] > 200
    assert "<svg" in (tmp_path / "tiny__psnr__oracle_s__log.svg").read_text()[:2000]
    every = plots.plot_run(run.root, formats=("png",), out_dir=tmp_path / "all")
    assert len(every) == len(METRIC_COLUMNS)  # the fake run measures every metric


def test_plot_run_rejects_bad_input(run, tmp_path):
    with pytest.raises(ValueError, match="is not a directory"):
        plots.plot_run(tmp_path / "missing")
    with pytest.raises(ValueError, match="has no results.csv"):
        plots.plot_run(tmp_path)
    with pytest.raises(ValueError, match="unknown metric"):
        plots.plot_run(run.root, metrics=["rel_l3"])
    with pytest.raises(ValueError, match="valid axes"):
        plots.plot_run(run.root, x="seconds")


def test_plot_run_rejects_unmeasured_metric(tmp_path):
    lay = make_fake_run(tmp_path / "r", samplers=("random",), seeds=1, checkpoints=(5, 50))
    text = lay.results.read_text().splitlines()
    head = text[0].split(",")
    k = head.index("flip")
    lay.results.write_text("\n".join([text[0]] + [",".join(v if i != k else "" for i, v in
                                                          enumerate(line.split(","))) for line in text[1:]]) + "\n")
    with pytest.raises(ValueError, match="flip never measured"):
        plots.plot_run(lay.root, metrics=["flip"])


def test_abs_error_is_channel_mean():
    ref = np.zeros((2, 3, 3), np.float32)
    approx = ref.copy()
    approx[1, 2] = (0.3, -0.6, 0.0)
    err = plots.abs_error(ref, approx)
    assert err.shape == (2, 3) and err.dtype == np.float32
    np.testing.assert_allclose(err[1, 2], 0.3)
    assert err.sum() == pytest.approx(0.3)
    with pytest.raises(ValueError, match="approx: expected shape"):
        plots.abs_error(ref, approx[:1])


def test_error_scale():
    errs = [np.arange(100, dtype=np.float32).reshape(10, 10), np.full((10, 10), np.nan, np.float32)]
    assert plots.error_scale(errs) == pytest.approx(np.percentile(np.arange(100), 99))
    assert plots.error_scale([np.zeros((3, 3))]) == 1.0


def test_find_region_picks_the_window_where_samplers_differ():
    ref = np.zeros((30, 40, 3), np.float32)
    a = ref + 0.1  # the same error everywhere
    b = a.copy()
    b[12:18, 5:11] += 1.0
    assert plots.find_region(ref, [a, b], size=(6, 6)) == (12, 5, 6, 6)
    # With one sampler, the window of largest error.
    assert plots.find_region(ref, [b], size=(6, 6)) == (12, 5, 6, 6)
    r0, c0, rows, cols = plots.find_region(ref, [a, b])
    assert rows == cols == 10 and r0 + rows <= 30 and c0 + cols <= 40
    with pytest.raises(ValueError, match="size"):
        plots.find_region(ref, [a], size=(31, 2))


def test_parse_region():
    assert plots.parse_region("3, 4,10,12") == (3, 4, 10, 12)
    for bad in ("1,2,3", "a,b,c,d", "-1,0,4,4", "0,0,0,4"):
        with pytest.raises(ValueError, match="row0,col0,rows,cols"):
            plots.parse_region(bad)


def test_load_checkpoint_unpacks_the_mask(run):
    out, mask = rundir.load_checkpoint(run.root, "tiny", "dcm", 1, 6)
    assert out.shape == (16, 24, 3) and out.dtype == np.float32
    assert mask.shape == (48, 72) and mask.dtype == bool
    (row,) = _rows(run, sampler="dcm", seed=1, checkpoint_pct=6.0)
    assert mask.sum() == row["n_evaluated"]
    with pytest.raises(ValueError, match="no artifact"):
        rundir.load_checkpoint(run.root, "tiny", "dcm", 7, 6)


def test_pictures(run, tmp_path):
    p = plots.sample_pattern_figure(run.root, "tiny", 10, out_dir=tmp_path)
    e = plots.error_maps(run.root, "tiny", 10, samplers=["random", "dcm"], out_dir=tmp_path)
    z = plots.zoom_crops(run.root, "tiny", 10, region="2,3,6,8", out_dir=tmp_path)
    for path, name in ((p, "tiny__pattern__10.png"), (e, "tiny__error__10.png"), (z, "tiny__crops__10.png")):
        assert path.name == name
        with Image.open(path) as im:
            assert im.size[0] > 200
    with pytest.raises(ValueError, match="does not fit"):
        plots.zoom_crops(run.root, "tiny", 10, region=(10, 0, 7, 4), out_dir=tmp_path)
    with pytest.raises(ValueError, match="measured: 2, 6, 10, 50"):
        plots.sample_pattern_figure(run.root, "tiny", 7, out_dir=tmp_path)
    with pytest.raises(ValueError, match="not in this run"):
        plots.error_maps(run.root, "tiny", 10, samplers=["painter"], out_dir=tmp_path)
    # Default checkpoint: the measured one nearest the paper's 6 %.
    names = sorted(q.name for q in plots.picture_figures(run.root, out_dir=tmp_path / "d"))
    assert names == ["tiny__crops__6.png", "tiny__error__6.png", "tiny__pattern__6.png"]


def test_cli_plot(run, tmp_path, capsys):
    out = tmp_path / "p"
    assert main(["plot", str(run.root), "--metric", "rel_l1", "--x", "n_samples", "-o", str(out),
                 "--checkpoint", "10", "--region", "0,0,4,4"]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[-1] for p in printed) == [
        "tiny__crops__10.png", "tiny__error__10.png", "tiny__pattern__10.png",
        "tiny__rel_l1__n_samples.png", "tiny__rel_l1__n_samples.svg"]
    assert all((out / p.rsplit("/", 1)[-1]).is_file() for p in printed)
    assert main(["plot", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dcm-bench: error: run_dir:")
    assert main(["plot", str(run.root), "--region", "1,2", "-o", str(out)]) == 2
    assert "row0,col0,rows,cols" in capsys.readouterr().err


def test_plot_from_the_csv_alone(run, tmp_path, capsys):
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "results.csv").write_bytes(run.results.read_bytes())
    assert main(["plot", str(bare), "--metric", "rel_l2"]) == 0
    printed = sorted(p.rsplit("/", 1)[-1] for p in capsys.readouterr().out.split())
    # No references.json (so no floor line) and no artifacts (so no pictures): the curves still come.
    assert printed == ["tiny__rel_l2__evaluated_pct.png", "tiny__rel_l2__evaluated_pct.svg"]
    assert (bare / "plots" / "tiny__rel_l2__evaluated_pct.png").is_file()
