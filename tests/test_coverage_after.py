"""studies.coverage_after: DCM's pixels to a switch, then stratified's order; known answers on small images."""

from __future__ import annotations

import numpy as np
import pytest

from bench import cli
from bench.run.registry import make_sampler
from oracle import PixelOracle, Reference
from oracle.io.exr import write_reference
from studies.coverage_after import FILLS, coverage_after, main


def test_ramp_is_exact_with_every_fill(ramp):
    ref = Reference(radiance=ramp((40, 56)))
    rows = coverage_after(ref, [10, 20], switch=4)
    assert {r["fill"] for r in rows} == set(FILLS)
    for r in rows:
        assert r["rel_l1"] < 1e-5, r


def test_the_set_is_dcms_pixels_then_stratified(scene_like):
    ref = scene_like((48, 64))
    H, W = ref.shape
    oracle = PixelOracle(ref)
    dcm = make_sampler("dcm")
    dcm.bind(oracle, seed=0)
    dcm.run_to(round(0.06 * H * W))
    rows = coverage_after(ref, [15, 30, 100], switch=6)
    for r in rows:
        assert r["n_dcm"] == oracle.n_evaluated
        assert r["n_evaluated"] == round(r["evaluated_pct"] / 100 * H * W)
    # every fill keeps the evaluated pixels, so at 100 % each image is the reference
    assert all(r["rel_l1"] == 0 for r in rows if r["evaluated_pct"] == 100)
    # more pixels of the same order: the Delaunay fill's error falls
    d = [r["rel_l1"] for r in rows if r["fill"] == "delaunay"]
    assert d[0] > d[1] > d[2]


def test_corrected_base_beats_dcm_alone(slanted_step):
    # the residual fills correct DCM's image at the switch with the coverage pixels
    ref = Reference(radiance=slanted_step((48, 64), np.pi - 0.6, (24, 32)))
    oracle = PixelOracle(ref)
    dcm = make_sampler("dcm")
    dcm.bind(oracle, seed=0)
    dcm.run_to(round(0.06 * 48 * 64))
    alone = np.abs(dcm.reconstruct() - ref.radiance).sum() / np.abs(ref.radiance).sum()
    rows = {r["fill"]: r for r in coverage_after(ref, [40], switch=6)}
    assert rows["tail"]["rel_l1"] < alone and rows["tail, linear"]["rel_l1"] < alone


@pytest.mark.parametrize("switch", [0, 10, 12])
def test_switch_must_be_below_every_checkpoint(switch, scene_like):
    with pytest.raises(ValueError, match="switch"):
        coverage_after(scene_like((20, 20)), [10, 20], switch=switch)


def test_main_against_a_real_run(tmp_path, scene_like, capsys):
    path = tmp_path / "tiny.exr"
    write_reference(path, scene_like((36, 54)))
    run = tmp_path / "run"
    argv = ["run", "--scene", str(path), "--checkpoints", "10,20", "--no-report", "-o", str(run)]
    for s in ("painter", "adaptive", "stratified", "random"):
        argv += ["--sampler", s]
    assert cli.main(argv) == 0
    capsys.readouterr()
    assert main([str(run), "--scene", str(path), "--checkpoints", "10,20"]) == 0
    text = capsys.readouterr().out
    assert "dcm to 6%, then stratified's order; fill: tail, linear (1 scene)" in text
    assert text.count("| target met |") == len(FILLS)
    # a checkpoint the run does not have, and a switch above the checkpoints, are one-line errors
    with pytest.raises(SystemExit):
        main([str(run), "--scene", str(path), "--checkpoints", "30"])
    assert "no rows of painter on tiny at 30%" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(run), "--scene", str(path), "--checkpoints", "10", "--switch", "12"])
    assert "switch" in capsys.readouterr().err
