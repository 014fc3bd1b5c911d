"""``dcm-bench timing``: stop exactly at a stage mark, the full-render passes, and a real (tiny) Mitsuba run."""

from __future__ import annotations

import csv
import json

import pytest

from bench.cost import timing

from bench.run import registry
from bench.cli import main
from oracle.core import PixelOracle


def test_run_to_stage_stops_exactly_at_the_mark(scene_like):
    ref = scene_like((48, 72))
    full = registry.make_sampler("dcm").bind(PixelOracle(ref), seed=2)
    full.run_to(full.oracle.n_pixels)
    want = full.stage_marks["end_4x4_blocks"]
    assert 0 < want < full.oracle.n_pixels

    oracle = PixelOracle(ref)
    dcm = registry.make_sampler("dcm").bind(oracle, seed=2)
    assert timing.run_to_stage(dcm, "end_4x4_blocks")
    assert oracle.n_evaluated == want
    assert dcm.stage_marks["end_4x4_blocks"] == want
    assert "end_2x2_blocks" not in dcm.stage_marks
    img = dcm.reconstruct()
    assert img.shape == (48, 72, 3)
    # Already reached: nothing more is evaluated.
    assert timing.run_to_stage(dcm, "end_4x4_blocks") and oracle.n_evaluated == want


def test_run_to_stage_reports_a_mark_never_reached(scene_like):
    ref = scene_like((24, 36))
    smp = registry.make_sampler("stratified").bind(PixelOracle(ref), seed=0)
    assert not timing.run_to_stage(smp, "end_4x4_blocks")
    assert smp.finished and smp.oracle.n_evaluated == 24 * 36


def test_run_to_stage_needs_a_bound_sampler():
    with pytest.raises(ValueError, match="bind it"):
        timing.run_to_stage(registry.make_sampler("dcm"), "end_4x4_blocks")


@pytest.mark.parametrize("spp, chunk", [(256, 64), (16, 64), (20, 64), (512, 64), (64, 16), (4, 4)])
def test_full_render_passes_are_powers_of_four(spp, chunk):
    from oracle.rendering.render import spp_passes

    parts = spp_passes(spp, max_pass=chunk)
    assert sum(parts) == spp
    assert all(p <= chunk and p >= 4 and (p & (p - 1)) == 0 and p.bit_length() % 2 == 1 for p in parts)


@pytest.mark.slow
def test_cli_timing_runs_mitsuba_and_writes_every_field(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["timing", "--scene", "cornell", "--quality", "ci", "--spp", "4", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "cornell" in text and "ratio" in text
    doc = json.loads((out / "timing.json").read_text())
    (r,) = doc["results"]
    assert set(timing.FIELDS) <= set(r)
    assert r["scene"] == "cornell" and r["reached"] and r["stage"] == "end_4x4_blocks"
    assert (r["work_height"], r["work_width"], r["spp"]) == (96, 144, 4)
    assert r["full_samples"] == 4 * 96 * 144
    # Only the pixels DCM asked for were traced, each at the requested spp.
    assert 0 < r["n_evaluated"] < 96 * 144 and r["n_samples"] == 4 * r["n_evaluated"]
    assert r["full_s"] > 0 and r["dcm_s"] > 0 and r["ratio"] == pytest.approx(r["dcm_s"] / r["full_s"])
    assert 0 < r["rel_l1"] < 1
    # The peers ran against the same full render: uniform spp and adaptive-spp, never past its spp.
    assert 0 < r["uniform_spp"] <= 4 and r["uniform_s"] > 0 and isinstance(r["uniform_reached"], bool)
    assert r["adaptive_spec"].startswith("adaptive-spp[") and r["adaptive_s"] > 0
    assert r["adaptive_samples"] <= 4 * 96 * 144 and r["adaptive_reached"] == (r["adaptive_rel_l1"] <= r["rel_l1"])
    assert "time to reach DCM's rel L1" in text
    with open(out / "timing.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == timing.FIELDS and rows[0]["scene"] == "cornell"


@pytest.mark.parametrize("argv, match", [
    (["--spp", "6"], "spp must be a positive multiple of 4"),
    (["--spp", "x"], "--spp: expected a positive integer"),
    (["--scene", "nosuch"], "unknown scene 'nosuch'"),
    (["--sampler", "dcm[nope=1]"], "unknown parameter(s) nope"),
    (["--quality", "huge"], "quality must be one of"),
    (["--peer", "dcm"], "--peer: expected an adaptive-spp spec"),
    (["--peer", "adaptive-spp[nope=1]"], "unknown parameter(s) nope"),
])
def test_cli_timing_bad_input_is_one_line(argv, match, tmp_path, capsys):
    rc = main(["timing", "--quality", "ci", "--scene", "cornell", *argv, "-o", str(tmp_path / "t")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("dcm-bench: error: ") and match in err and err.count("\n") == 1


def test_timing_settings_parse_and_check_once():
    import dataclasses

    from oracle.rendering.scenes import QUALITY

    s = timing.TimingSettings(quality="ci", sampler="dcm[tc=0.1]", peer="adaptive-spp[min_passes=2]")
    assert s.spp == QUALITY["ci"]["spp"] and s.scale == QUALITY["ci"]["scale"]
    assert s.sampler == registry.parse_spec("dcm[tc=0.1]") and str(s.peer) == "adaptive-spp[min_passes=2]"
    assert str(timing.TimingSettings().peer) == "adaptive-spp[min_passes=4]"
    spec = registry.parse_spec("dcm")
    assert timing.TimingSettings(sampler=spec).sampler is spec
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.spp = 8
    for kw, match in [({"spp": 6}, "spp must be a positive multiple of 4"), ({"chunk_spp": 2}, "at least 4"),
                      ({"quality": "huge"}, "quality must be one of"), ({"peer": "dcm"}, "expected an adaptive-spp"),
                      ({"sampler": "dcm[nope=1]"}, r"unknown parameter\(s\) nope")]:
        with pytest.raises(ValueError, match=match):
            timing.TimingSettings(**kw)
