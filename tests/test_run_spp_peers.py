"""Equal samples in ``dcm-bench run`` (issue 23, item 3): spp peers spend a stack's independent passes.

Real Mitsuba at CI size (cornell, 96x144 work pixels, a 16-spp reference),
marked slow; the plan, the seeds and the axis label are known answers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import write_sphere_xml
from test_baselines_adaptive_spp import noisy_stack
from test_runner import tiny_reference

from bench.cli import main
from bench.measure.metrics import rel_l1
from bench.run import registry
from bench.run.runner import run_matrix
from bench.run.single import run_one
from bench.run.sources import output_image
from bench.run.stacks import MAX_RUN_PASSES, RUN_HEADROOM, RUN_PASS_TAG, get_stack, is_spp_peer, run_stack_plan
from bench.score.leaderboard import leaderboard
from bench.show import plots
from bench.store.layout import RunLayout
from bench.store.results import read_results
from oracle.errors import ConfigError
from oracle.noisy import read_stack
from oracle.rendering.render import get_reference, spp_passes
from oracle.stats import derive_seed

PEERS = ["uniform-spp", "uniform-spp+oidn", "adaptive-spp+oidn[aux=albedo+normal]"]


def test_the_main_axis_is_the_share_of_a_full_renders_samples():
    assert plots.X_AXES["evaluated_pct"] == ("share of a full render's samples, % "
                                             "(= pixels evaluated, for pixel samplers)")


@pytest.mark.parametrize("spec, peer", [
    ("uniform-spp", True), ("uniform-spp+linear", True), ("uniform-spp+oidn[aux=albedo+normal]", True),
    ("adaptive-spp+oidn", True), ("adaptive-spp+linear+nlmeans", True),
    # Plain adaptive-spp stays the pixel sampler it was in run (every pixel once, on the reference).
    ("adaptive-spp", False), ("adaptive-spp+linear", False), ("dcm+oidn", False), ("random", False)])
def test_which_specs_are_spp_peers(spec, peer):
    assert is_spp_peer(registry.parse_spec(spec)) is peer


@pytest.mark.parametrize("ref_spp, top, plan", [
    (16, 10, (2, 4)),        # CI: 1.6 spp needed, 3.2 with headroom; passes of 4 spp (ldsampler's fewest), at least 2
    (16, 100, (8, 4)),       # K * n = twice the reference's 16 spp
    (1024, 20, (103, 4)),    # default quality to 20%: 204.8 spp, twice that in 103 passes of 4
    (1024, 100, (128, 16)),  # past MAX_RUN_PASSES passes of 4 (without headroom), passes of 16
])
def test_stack_plan_holds_twice_the_highest_checkpoints_samples(ref_spp, top, plan):
    K, n = run_stack_plan(ref_spp, top)
    need = ref_spp * top / 100
    assert (K, n) == plan and K * n >= RUN_HEADROOM * need and math.ceil(need / n) <= MAX_RUN_PASSES


def test_run_passes_share_no_seed_with_the_reference():
    # The reference's chunk k of half h is seeded with derive_seed(seed, h, k). derive_seed pads with zeros, so
    # equal-cost's untagged passes 0 and 1 have the seeds of each half's first chunk; the run's passes none.
    for seed in (0, 7):
        ref_seeds = {derive_seed(seed, h, k) for h in (0, 1) for k in range(len(spp_passes(512)) + 1)}
        assert {derive_seed(seed, 0), derive_seed(seed, 1)} <= ref_seeds
        assert not ref_seeds & {derive_seed(seed, RUN_PASS_TAG, k) for k in range(RUN_HEADROOM * MAX_RUN_PASSES)}


@pytest.fixture(scope="module")
def spp_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("spp") / "run"
    argv = ["run", "--scene", "cornell", "--quality", "ci", "--checkpoints", "5,50,100", "-o", str(out)]
    for spec in ["random", "stratified", *PEERS]:
        argv += ["--sampler", spec]
    assert main(argv) == 0
    return out


@pytest.mark.slow
def test_spp_peers_get_rows_at_their_share_of_the_references_samples(spp_run):
    rows = [r for r in read_results(spp_run / "results.csv") if r["status"] == "ok"]
    assert {r["sampler"] for r in rows} == {"random", "stratified", *PEERS}
    n_pix = 96 * 144
    for r in rows:
        # Both kinds sit at their checkpoint's share of the reference's 16 spp on the main axis.
        assert r["evaluated_pct"] == pytest.approx(r["checkpoint_pct"], abs=0.05) or (
            r["sampler"].startswith("adaptive-spp") and r["checkpoint_pct"] == 100)  # it may stop early
        assert r["n_samples"] <= round(r["checkpoint_pct"] / 100 * 16 * n_pix)
        if r["sampler"] in PEERS:
            assert "spp peer:" in r["notes"]
            # The notes say when a peer ended below its column's share, and only then.
            short = r["evaluated_pct"] < 0.99 * r["checkpoint_pct"]
            assert ("stopped below its" in r["notes"]) == short
    ref = json.loads((spp_run / "references.json").read_text())["cornell"]
    # 16 spp at 100%, twice that in the stack (RUN_HEADROOM): 8 passes of 4 spp.
    assert ref["stack"]["passes"] == 8 and ref["stack"]["spp_per_pass"] == 4 and ref["stack"]["pass_tag"] == 23
    assert ref["stack"]["aux"] == "albedo,normal"


@pytest.mark.slow
def test_uniform_spp_at_100_percent_is_the_mean_of_the_reference_spp_worth_of_passes(spp_run):
    info = json.loads((spp_run / "references.json").read_text())["cornell"]
    stack = read_stack(info["stack"]["path"])
    ref, _ = get_reference("cornell", quality="ci", progress=False)
    # 100% is the reference's 16 spp: the first 4 passes of 4 spp everywhere (the other 4 are the headroom).
    assert stack.n_passes == RUN_HEADROOM * 4
    mean = stack.mean_of(4)
    row = next(r for r in read_results(spp_run / "results.csv")
               if r["sampler"] == "uniform-spp" and r["checkpoint_pct"] == 100)
    assert row["n_evaluated"] == 96 * 144 and row["n_samples"] == 16 * 96 * 144
    assert row["rel_l1_work"] == pytest.approx(rel_l1(ref.radiance, mean), rel=1e-6)
    art = np.load(RunLayout(spp_run).checkpoint_npz("cornell", "uniform-spp", 0, 100.0))
    np.testing.assert_array_equal(art["out"], output_image(mean, scale=3))
    # Independent of the reference: the stack's mean is another 16-spp render, not the reference itself.
    assert row["rel_l1_work"] > 0.01


@pytest.mark.slow
def test_run_passes_are_not_the_references_samples(spp_run):
    # Known answer on cornell at CI: an untagged stack (equal-cost's seeds) shares half 0's first chunk in its
    # pass 0, so its error follows the halves' difference; the run's tagged passes do not.
    ref, _ = get_reference("cornell", quality="ci", progress=False)
    d = (ref.halves[0].astype(np.float64) - ref.halves[1]).ravel()
    corr = {}
    for tag in (None, RUN_PASS_TAG):
        stack, _ = get_stack("cornell", quality="ci", passes=2, spp_per_pass=4, pass_tag=tag, progress=False)
        corr[tag] = np.corrcoef((stack.passes[0].astype(np.float64) - ref.radiance).ravel(), d)[0, 1]
    assert corr[None] > 0.5 and abs(corr[RUN_PASS_TAG]) < 0.2, corr


@pytest.mark.slow
def test_spp_peers_are_on_the_leaderboard_the_report_and_the_plots(spp_run):
    board = leaderboard(read_results(spp_run / "results.csv"), metrics=["rel_l1"], checkpoints=[50.0])
    assert {t.sampler for t in board} == {"random", "stratified", *PEERS}
    html = (spp_run / "report.html").read_text()
    for spec in PEERS:
        assert spec in html
    assert "share of a full render&#x27;s samples" in html or "share of a full render's samples" in html
    assert list((spp_run / "plots").glob("*rel_l1*.svg"))


def test_an_in_memory_reference_has_no_renderer_either(tmp_path):
    with pytest.raises(ConfigError, match="'mine' is an in-memory reference with no renderer"):
        run_matrix(tmp_path / "o", scenes=[("mine", tiny_reference())], samplers=["uniform-spp"], checkpoints="5")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_an_xml_scene_gets_its_passes_and_their_albedo_and_normal(tmp_path, capsys):
    xml = write_sphere_xml(tmp_path, "<integrator type='path'/>", "s.xml")
    out = tmp_path / "o"
    assert main(["run", "--scene", str(xml), "--size", "30x30", "--quality", "ci", "--checkpoints", "50,100",
                 "--sampler", "uniform-spp+oidn[aux=albedo+normal]", "--sampler", "uniform-spp", "-o", str(out),
                 "--no-report"]) == 0
    rows = {(r["sampler"], r["checkpoint_pct"]): r for r in read_results(out / "results.csv")}
    assert all(r["status"] == "ok" for r in rows.values())
    assert rows[("uniform-spp", 100.0)]["n_samples"] == 16 * 900 and rows[("uniform-spp", 50.0)]["n_samples"] == 8 * 900
    # A path tracer without AOVs (ptracer): aux is refused once its passes say so, before any row.
    pt = write_sphere_xml(tmp_path, "<integrator type='ptracer'/>", "pt.xml")
    capsys.readouterr()
    assert main(["run", "--scene", str(pt), "--size", "30x30", "--quality", "ci", "--checkpoints", "50",
                 "--sampler", "uniform-spp+oidn[aux=albedo+normal]", "-o", str(tmp_path / "o2"), "--no-report"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("dcm-bench: error")]
    assert len(err) == 1 and "the passes of scene 'pt' have none" in err[0]
    assert not (tmp_path / "o2").exists()


def test_a_peer_that_stops_early_says_so_in_its_notes():
    # Low noise everywhere: adaptive-spp's threshold stops every pixel after 2 of 16 passes; spend=true goes on.
    stack, _ = noisy_stack(sigma_left=0.001, sigma_right=0.001)
    stack.meta["reference_spp"] = 16 * stack.spp_per_pass
    ref = stack.as_reference()
    rows = {spec: run_one(ref, spec, 0, (50.0,), scene="s", stack=stack)[0]
            for spec in ("adaptive-spp", "adaptive-spp[spend=true]")}
    plain, spent = rows["adaptive-spp"], rows["adaptive-spp[spend=true]"]
    assert plain["evaluated_pct"] == pytest.approx(12.5) and "stopped below its 50% share" in plain["notes"]
    assert spent["evaluated_pct"] == pytest.approx(50.0) and "stopped below" not in spent["notes"]
    assert "threshold lowered" in spent["notes"]
