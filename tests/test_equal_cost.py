"""Equal-cost comparison: rows at equal samples, the run directory, plots and report, the CLI, the stack cache."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from bench.cost import equal_cost

from bench.show import plots

from bench.store import results
from bench.cli import main
from bench.store.results import COLUMNS
from oracle.noisy import NoisyStack

N_SPP = 4


@pytest.fixture(scope="module")
def noisy_stack(scene_like):
    """A builder of stacks: ``scene_like``'s radiance (or flat 0.5) plus Gaussian noise of std ``sigma`` per pass."""

    def build(shape=(48, 72), passes=8, sigma=0.05, seed=5, flat=False):
        truth = scene_like(shape, seed=seed).radiance
        if flat:
            truth = np.full_like(truth, 0.5)
        rng = np.random.default_rng(seed)
        noise = sigma * rng.standard_normal((passes,) + truth.shape)
        return NoisyStack((truth[None] + noise).astype(np.float32), N_SPP, truth,
                          meta={"scene": "synthetic", "pass_time_s": [0.5] * passes})

    return build


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory, noisy_stack):
    out = tmp_path_factory.mktemp("equal_cost")
    stack = noisy_stack()
    rows = equal_cost.run_equal_cost(stack, out, scene="synth", quality="synthetic")
    return out, stack, rows


def test_rows_follow_the_runner_columns_and_spend_equal_samples(synthetic_run):
    out, stack, rows = synthetic_run
    with open(out / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == COLUMNS
        csv_rows = list(reader)
    assert len(csv_rows) == len(rows) and all(r["status"] == "ok" for r in csv_rows)
    K, (H, W) = stack.n_passes, stack.shape
    allpix = {r["sampler"]: r for r in rows if r["sampler"].startswith("allpixel[")}
    assert sorted(allpix) == ["allpixel[c=1]", "allpixel[c=2]", "allpixel[c=4]", "allpixel[c=8]"]
    for c in (1, 2, 4, 8):
        r = allpix[f"allpixel[c={c}]"]
        assert r["n_samples"] == c * N_SPP * H * W
        assert r["checkpoint_pct"] == pytest.approx(100.0 * c / K)
        assert r["oracle_s"] == pytest.approx(0.5 * c)  # the measured time of its c passes
    specs = {r["sampler"] for r in rows} - set(allpix)
    assert specs == set(equal_cost.default_samplers(K))
    for r in rows:
        if r["sampler"] in allpix:
            continue
        budget = r["checkpoint_pct"] / 100.0 * K * N_SPP * H * W
        bound = N_SPP * K  # the most one new pixel can cost here
        assert r["n_samples"] <= budget
        if r["n_evaluated"] < H * W:  # a sampler that covered every pixel may have spent less
            assert budget - bound < r["n_samples"]
        assert r["wall_s"] == pytest.approx(r["sampler_s"] + r["reconstruct_s"] + r["oracle_s"])
        np.testing.assert_allclose(r["oracle_s"], r["n_samples"] * 0.5 / (N_SPP * H * W))
    fixed = [r for r in rows if r["sampler"] == f"dcm[confidence={K}]"]
    # At confidence K every evaluated pixel costs K passes, so pixels = budget / K exactly.
    for r in fixed:
        assert r["n_samples"] == r["n_evaluated"] * K * N_SPP


def test_run_directory_supports_plot_and_report(synthetic_run, tmp_path):
    out, _, _ = synthetic_run
    refs = json.loads((out / "references.json").read_text())
    assert refs["synth"]["stack"]["passes"] == 8
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["kind"] == "equal-cost"
    assert (out / "artifacts" / "synth" / "reference.npz").is_file()
    paths = plots.plot_run(out, x="n_samples", metrics=["rel_l1"], out_dir=tmp_path, formats=("png",))
    assert [p.name for p in paths] == ["synth__rel_l1__n_samples.png"]
    curves = plots.curve_data(results.read_results(out), metric="rel_l1", scene="synth", x="n_samples")
    assert "allpixel[c=2]" in curves and "dcm[confidence=8]" in curves
    figs = equal_cost.equal_cost_figures(out, metrics=["rel_l1"], out_dir=tmp_path, formats=("png",))
    assert [p.name for p in figs] == ["synth__equal_cost__rel_l1.png"] and figs[0].stat().st_size > 1000
    rc = main(["report", str(out), "-o", str(tmp_path / "r.html"), "--metric", "rel_l1"])
    assert rc == 0 and (tmp_path / "r.html").stat().st_size > 1000


def test_relocation_wins_on_a_flat_noisy_image(tmp_path, noisy_stack):
    # Few pixels at K passes, interpolated, beat every pixel at the same cost where nothing varies.
    stack = noisy_stack(flat=True, sigma=0.3)
    rows = equal_cost.run_equal_cost(stack, tmp_path, scene="flat", samplers=["stratified[confidence=8]"],
                                     budgets=[1, 2])
    lines = equal_cost.summarize(rows)
    assert [line["allpixel_spec"] for line in lines] == ["allpixel[c=1]", "allpixel[c=2]"]
    assert all(line["wins"] for line in lines), lines


def test_spp_samplers_are_peers_not_relocation_contestants(tmp_path, noisy_stack):
    # uniform-spp and dcm-spp render every pixel, as adaptive-spp does: they must not decide "relocation wins".
    stack = noisy_stack(flat=True, sigma=0.3)
    rows = equal_cost.run_equal_cost(stack, tmp_path, scene="flat", samplers=["uniform-spp", "dcm-spp"], budgets=[2])
    (line,) = equal_cost.summarize(rows)
    assert line["best"] is None and line["verdict"] == "all-pixel" and not line["wins"]
    assert line["peer"] in ("uniform-spp", "dcm-spp")


def test_relocation_loses_where_the_stack_has_no_noise(tmp_path, noisy_stack):
    stack = noisy_stack(sigma=0.0)
    rows = equal_cost.run_equal_cost(stack, tmp_path, scene="clean", samplers=["dcm[confidence=8]"], budgets=[1])
    (line,) = equal_cost.summarize(rows)
    assert line["allpixel"] == pytest.approx(0.0, abs=1e-7)
    assert not line["wins"] and line["best_value"] > 0.001


def test_full_budget_at_full_confidence_is_a_tie(tmp_path, noisy_stack):
    # At budget K a confidence-K sampler has evaluated every pixel: the all-pixel image itself.
    rows = equal_cost.run_equal_cost(noisy_stack(passes=4), tmp_path, scene="s",
                                     samplers=["dcm[confidence=4]"], budgets=[2, 4])
    lines = {line["allpixel_spec"]: line for line in equal_cost.summarize(rows)}
    assert lines["allpixel[c=4]"]["verdict"] == "tie" and not lines["allpixel[c=4]"]["wins"]
    assert lines["allpixel[c=2]"]["verdict"] in ("relocation", "all-pixel")


def test_a_sampler_that_cannot_spend_more_stops_at_full_coverage(tmp_path, noisy_stack):
    stack = noisy_stack(passes=4)
    rows = equal_cost.run_equal_cost(stack, tmp_path, scene="s", samplers=["dcm"], budgets=[0.5, 1, 2, 4])
    mine = [r for r in rows if r["sampler"] == "dcm"]
    # Confidence 1 covers every pixel at one pass; larger budgets cannot be spent, so no rows for them.
    assert [r["checkpoint_pct"] for r in mine] == [12.5, 25.0]
    assert mine[-1]["n_evaluated"] == stack.shape[0] * stack.shape[1]


@pytest.mark.parametrize("samplers, match", [
    (["dcm[confidence=9]"], r"confidence=9 is beyond the stack's K=8 passes"),
    (["stratified[confidence=0]"], r"stratified: parameter confidence must be an integer >= 1 or 'auto', got 0"),
    (["dcm[confidence=high]"], r"dcm: parameter confidence must be an integer >= 1 or 'auto', got 'high'"),
    (["allpixel[c=2]"], r"always included"),
    (["nosuch"], r"unknown sampler"),
])
def test_bad_contestants_are_refused_before_any_work(samplers, match):
    with pytest.raises(ValueError, match=match):
        equal_cost.check_relocation_specs(samplers, 8)


def test_auto_needs_two_passes_and_budgets_stay_within_k(tmp_path, noisy_stack):
    with pytest.raises(ValueError, match="at least 2 passes"):
        equal_cost.check_relocation_specs(["dcm[confidence=auto]"], 1)
    with pytest.raises(ValueError, match=r"budgets: each must be in \(0, K=8\]"):
        equal_cost.run_equal_cost(noisy_stack(), tmp_path, scene="s", samplers=["dcm"], budgets=[9])


def test_default_budgets_and_levels():
    assert equal_cost.allpixel_levels(8) == [1, 2, 4, 8]
    assert equal_cost.allpixel_levels(6) == [1, 2, 4, 6]
    assert equal_cost.default_budgets(8) == [0.25, 0.5, 1, 2, 4, 8]


# -- real Mitsuba: the cached stack and the command line -----------------------------------------------------------
@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("DCM_BENCH_CACHE", str(cache))
    return cache


@pytest.mark.slow
def test_stack_is_rendered_once_then_read_from_the_cache(private_cache):
    a, path = equal_cost.get_stack("cornell", quality="ci", passes=2, spp_per_pass=4, progress=False)
    mtime = path.stat().st_mtime_ns
    b, path2 = equal_cost.get_stack("cornell", quality="ci", passes=2, spp_per_pass=4, progress=False)
    assert path2 == path and path.stat().st_mtime_ns == mtime
    assert path.parent == private_cache / "stacks"
    np.testing.assert_array_equal(a.passes, b.passes)
    assert a.n_passes == 2 and a.spp_per_pass == 4 and a.shape == (96, 144)
    assert not np.array_equal(a.passes[0], a.passes[1])  # independent seeds
    c, path3 = equal_cost.get_stack("cornell", quality="ci", passes=3, spp_per_pass=4, progress=False)
    assert path3 != path and c.n_passes == 3


@pytest.mark.slow
def test_cli_equal_cost_writes_a_plottable_run(private_cache, tmp_path, capsys):
    out = tmp_path / "ec"
    rc = main(["equal-cost", "--scene", "cornell", "--quality", "ci", "--passes", "2", "--spp-per-pass", "4",
               "--sampler", "dcm[confidence=2]", "--budgets", "0.5,1,2", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "rel_l1 at " in text and "allpixel[c=1]" in text
    rows = results.read_results(out)
    assert {r["sampler"] for r in rows} == {"allpixel[c=1]", "allpixel[c=2]", "dcm[confidence=2]"}
    assert (out / "plots" / "cornell__rel_l1__n_samples__log.png").is_file()
    refs = json.loads((out / "references.json").read_text())
    assert refs["cornell"]["floor"]["rel_l1"] > 0  # the converged reference's own noise, from its halves


@pytest.mark.parametrize("argv, match", [
    (["--passes", "2", "--sampler", "dcm[confidence=4]"], "beyond the stack's K=2 passes"),
    (["--passes", "0"], "--passes: expected a positive integer"),
    (["--scene", "nosuch"], "unknown scene 'nosuch'"),
    (["--budgets", "1,x"], "--budgets: expected comma-separated numbers"),
])
def test_cli_bad_input_is_one_line(argv, match, capsys, private_cache):
    rc = main(["equal-cost", "--quality", "ci", *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("dcm-bench: error: ") and match in err and err.count("\n") == 1
    assert not (private_cache / "stacks").exists()  # refused before rendering anything
