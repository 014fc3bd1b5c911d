"""``SOURCE+denoiser`` in the drivers: ``dcm-bench run``, ``dcm-bench equal-cost --denoise`` and ``dcm-bench timing --denoise``.

Real parts throughout: the real OIDN (``mitsuba-oidn``, CPU) and non-local
means on small synthetic stacks, and Mitsuba at CI size for ``timing``
(marked slow).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import write_sphere_xml
from test_runner import tiny_reference, write_exr

from bench.cli import main
from bench.cost import equal_cost, timing
from bench.cost.equal_cost_table import allpixel_column, cost_table, is_denoised
from bench.cost.timing_peers import DENOISED_FIELDS
from bench.measure.metrics import rel_l1
from bench.run import registry
from bench.run.denoisers import make_denoiser
from bench.run.single import run_one
from bench.store.results import COLUMNS, read_results
from oracle.noisy import NoisyStack

N_SPP, K = 2, 4


def _stack(scene_like, *, aux=True, shape=(30, 36), seed=3):
    """K passes of multiplicative noise around ``scene_like``'s radiance, with per-pass albedo and normal."""
    ref = scene_like(shape, seed=seed)
    rng = np.random.default_rng(seed)
    rad = ref.radiance
    passes = (rad[None] * rng.uniform(0.4, 1.6, (K,) + rad.shape)).astype(np.float32)
    extra = {}
    if aux:
        albedo = np.clip(rad[None] / rad.max() + 0.1 * rng.standard_normal(passes.shape), 0, 1).astype(np.float32)
        normal = rng.standard_normal(passes.shape).astype(np.float32)
        extra = {"albedo": albedo, "normal": normal / np.linalg.norm(normal, axis=-1, keepdims=True)}
    return NoisyStack(passes, N_SPP, rad, ids=ref.ids, lines=ref.lines,
                      meta={"scene": "synthetic", "pass_time_s": [0.25] * K}, **extra)


def _one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dcm-bench: error: "), err
    return err[0]


# -- dcm-bench run ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_exr(tmp_path_factory):
    return write_exr(tmp_path_factory.mktemp("scene") / "tiny.exr", tiny_reference())


@pytest.mark.parametrize("sampler, message", [
    ("dcm+oidn[aux=albedo]", "oidn uses albedo images from a renderer's passes"),
    ("stratified+fsr+oidn[aux=albedo+normal]", "oidn uses albedo and normal images"),
    ("random+nosuch", "valid denoisers: nlmeans, oidn; valid reconstructors: "),
    ("random+oidn+fsr", "has a reconstructor after its denoiser"),
])
def test_run_refuses_aux_and_bad_denoisers_before_any_work(tmp_path, capsys, tiny_exr, sampler, message):
    line = _one_line_error(capsys, ["run", "--scene", str(tiny_exr), "--sampler", sampler, "--checkpoints", "5",
                                    "-o", str(tmp_path / "o"), "--no-report"])
    assert message in line
    assert not (tmp_path / "o").exists()


def test_run_one_denoises_after_reconstruct_and_counts_its_time(scene_like):
    ref = scene_like((30, 36))
    spec = registry.parse_spec("stratified+linear+nlmeans[h=1.2]")
    rows = run_one(ref, spec, 0, (10.0, 100.0), scene="synth")
    bare = run_one(ref, "stratified+linear", 0, (10.0, 100.0), scene="synth")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for r, b in zip(rows, bare):
        assert r["sampler"] == "stratified+linear+nlmeans[h=1.2]" and json.loads(r["params"]) == {
            "+nlmeans": {"h": 1.2}}
        # The denoiser changes the image, not the pixels.
        assert (r["n_evaluated"], r["n_requests"], r["n_samples"]) == (b["n_evaluated"], b["n_requests"],
                                                                       b["n_samples"])
        share = float(r["notes"].rsplit("nlmeans's ", 1)[1].split(" s")[0])
        assert 0 < share <= r["reconstruct_s"] <= r["wall_s"]
    # At 100% the source gives the reference, so the row scores the denoised reference.
    want = make_denoiser("nlmeans", h=1.2).denoise(ref.radiance)
    assert rows[1]["rel_l1_work"] == pytest.approx(rel_l1(ref.radiance, want), rel=1e-6)
    assert rows[1]["rel_l1_work"] > 0 == bare[1]["rel_l1_work"]


# -- dcm-bench equal-cost --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def denoised_run(tmp_path_factory, scene_like):
    stack = _stack(scene_like)
    out = tmp_path_factory.mktemp("ec_denoised")
    rows = equal_cost.run_equal_cost(stack, out, scene="synth", samplers=["dcm[confidence=4]", "uniform-spp"],
                                     budgets=[1, 2, 4], denoise=["nlmeans", "oidn[aux=albedo+normal]", "nlmeans"])
    plain_out = tmp_path_factory.mktemp("ec_plain")
    plain = equal_cost.run_equal_cost(stack, plain_out, scene="synth", samplers=["dcm[confidence=4]", "uniform-spp"],
                                      budgets=[1, 2, 4])
    return stack, out, rows, plain


def test_equal_cost_denoise_adds_allpixel_and_every_contestant_denoised(denoised_run):
    _, out, rows, _ = denoised_run
    names = {r["sampler"] for r in rows}
    for den in ("nlmeans", "oidn[aux=albedo+normal]"):  # the repeated one is run once
        assert {f"allpixel[c={c}]+{den}" for c in (1, 2, 4)} <= names
        assert {f"dcm[confidence=4]+{den}", f"uniform-spp+{den}"} <= names
    assert len(names) == 3 * 3 + 2 * 3 and all(r["status"] == "ok" for r in rows)
    assert json.loads((out / "manifest.json").read_text())["denoisers"] == ["nlmeans", "oidn[aux=albedo+normal]"]
    assert len(read_results(out)) == len(rows)


def _source(name):
    """The row the denoised row ``name`` denoises: ``allpixel[c=2]+oidn`` -> ``allpixel[c=2]``."""
    if allpixel_column(name):
        return name.split("]+")[0] + "]"
    s = registry.parse_spec(name)
    return str(registry.SamplerSpec(s.sampler, s.params, s.reconstructor, s.recon_params))


def test_equal_cost_denoised_rows_spend_what_their_source_spends(denoised_run):
    _, _, rows, _ = denoised_run
    by = {(r["sampler"], r["checkpoint_pct"]): r for r in rows}
    for (name, pct), r in by.items():
        if not is_denoised(name):
            continue
        s = by[(_source(name), pct)]
        assert (r["n_samples"], r["n_evaluated"], r["oracle_s"]) == (s["n_samples"], s["n_evaluated"], s["oracle_s"])
        assert "reconstruct_s includes" in r["notes"] and r["reconstruct_s"] > 0


def test_equal_cost_allpixel_denoised_is_the_denoiser_on_the_mean_and_aux_of_c_passes(denoised_run):
    stack, _, rows, _ = denoised_run
    by = {(r["sampler"], r["checkpoint_pct"]): r for r in rows}
    for c in (1, 2, 4):
        pct = 100.0 * c / K
        albedo, normal = stack.aux_of(c)
        want = make_denoiser("oidn", aux="albedo+normal").denoise(stack.mean_of(c), albedo=albedo, normal=normal)
        r = by[(f"allpixel[c={c}]+oidn[aux=albedo+normal]", pct)]
        assert r["rel_l1_work"] == pytest.approx(rel_l1(stack.reference, want), rel=1e-6)
        assert json.loads(r["params"]) == {"+oidn": {"aux": "albedo+normal"}, "c": c}
        # uniform-spp at whole passes is the renderer's image, so denoised they are the same image.
        u = by[(f"uniform-spp+oidn[aux=albedo+normal]", pct)]
        assert (u["rel_l1"], u["flip"]) == (r["rel_l1"], r["flip"])


def test_equal_cost_rows_without_a_denoiser_are_unchanged_by_denoise(denoised_run):
    _, _, rows, plain = denoised_run
    timed = {"sampler_s", "reconstruct_s", "oracle_s", "wall_s"}
    mine = {(r["sampler"], r["checkpoint_pct"]): r for r in rows if not is_denoised(r["sampler"])}
    assert len(mine) == len(plain)
    for p in plain:
        r = mine[(p["sampler"], p["checkpoint_pct"])]
        assert {c: r[c] for c in COLUMNS if c not in timed} == {c: p[c] for c in COLUMNS if c not in timed}


def test_equal_cost_table_and_summary_keep_denoised_apart(denoised_run):
    _, _, rows, plain = denoised_run
    budgets, columns, values, _ = cost_table(rows, metric="rel_l1")
    assert columns[:3] == ["allpixel", "allpixel+nlmeans", "allpixel+oidn[aux=albedo+normal]"]
    assert columns.index("dcm[confidence=4]+nlmeans") == columns.index("dcm[confidence=4]") + 1
    assert values[(1.0, "allpixel+nlmeans")] != values[(1.0, "allpixel")]
    # uniform-spp is a renderer-side peer: its column comes right after the all-pixel one, as adaptive-spp's does.
    assert cost_table(plain, metric="rel_l1")[1] == ["allpixel", "uniform-spp", "dcm[confidence=4]"]
    lines, bare = equal_cost.summarize(rows), equal_cost.summarize(plain)
    assert [{k: v for k, v in d.items() if not k.startswith("denoised")} for d in lines] == [
        {k: v for k, v in d.items() if not k.startswith("denoised")} for d in bare]
    for d in lines:
        assert is_denoised(d["denoised"]) and not is_denoised(d["best"])
        assert d["denoised_value"] == min(float(r["rel_l1"]) for r in rows if is_denoised(r["sampler"])
                                          and r["checkpoint_pct"] == d["budget_pct"])
    assert all(d["denoised"] is None for d in bare)


def test_equal_cost_refuses_aux_on_a_stack_without_it_before_any_row(tmp_path, scene_like):
    with pytest.raises(ValueError, match=r"--denoise oidn\[aux=albedo\]: oidn uses albedo images and this stack "
                                         "has none") as info:
        equal_cost.run_equal_cost(_stack(scene_like, aux=False), tmp_path / "o", scene="synth",
                                  samplers=["uniform-spp"], denoise=["oidn[aux=albedo]"])
    assert "\n" not in str(info.value) and not (tmp_path / "o" / "results.csv").exists()


@pytest.mark.parametrize("denoise, message", [
    ("nosuch", "unknown denoiser 'nosuch'; valid denoisers: nlmeans, oidn"),
    ("oidn[aux=depth]", "oidn: parameter aux must be one of"),
    ("oidn[cleanaux=true]", "cleanaux=true needs aux"),
    ("oidn+nlmeans", "cannot parse denoiser"),
])
def test_equal_cost_cli_refuses_a_bad_denoiser_before_any_render(tmp_path, capsys, denoise, message):
    line = _one_line_error(capsys, ["equal-cost", "--scene", "bath", "--quality", "ci", "--denoise", denoise,
                                    "-o", str(tmp_path / "o")])
    assert message in line and not (tmp_path / "o").exists()


# -- dcm-bench timing ------------------------------------------------------------------------------------------
def test_timing_settings_parse_the_denoisers_once():
    s = timing.TimingSettings(quality="ci", denoise=("oidn[aux=albedo+normal]", "nlmeans", "nlmeans"))
    assert s.denoise == (("oidn", (("aux", "albedo+normal"),), "oidn[aux=albedo+normal]"), ("nlmeans", (), "nlmeans"))
    assert timing.TimingSettings(quality="ci", denoise=s.denoise).denoise == s.denoise
    assert timing.TimingSettings(quality="ci").denoise == ()
    hash(s)
    for kw, match in [({"denoise": ("nosuch",)}, "valid denoisers: nlmeans, oidn"),
                      ({"denoise": ("oidn",), "peers": False}, "cannot go with --no-peers")]:
        with pytest.raises(ValueError, match=match):
            timing.TimingSettings(quality="ci", **kw)


@pytest.mark.parametrize("argv, match", [
    (["--denoise", "nosuch"], "unknown denoiser 'nosuch'; valid denoisers: nlmeans, oidn"),
    (["--denoise", "nlmeans[h=-1]"], "nlmeans: parameter h must be"),
    (["--denoise", "oidn", "--no-peers"], "cannot go with --no-peers"),
])
def test_timing_cli_refuses_a_bad_denoiser_before_any_render(argv, match, tmp_path, capsys):
    line = _one_line_error(capsys, ["timing", "--quality", "ci", "--scene", "cornell", *argv,
                                    "-o", str(tmp_path / "t")])
    assert match in line and not (tmp_path / "t").exists()


@pytest.mark.slow
def test_timing_times_both_peers_denoised_with_the_denoise_time_included(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["timing", "--scene", "cornell", "--quality", "ci", "--spp", "4", "--denoise", "nlmeans",
               "--denoise", "oidn[aux=albedo+normal]", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "denoised, denoise time included" in text
    (r,) = json.loads((out / "timing.json").read_text())["results"]
    assert [d["denoiser"] for d in r["denoised"]] == ["nlmeans", "oidn[aux=albedo+normal]"]
    for d in r["denoised"]:
        assert d["scene"] == "cornell" and d["target_rel_l1"] == r["rel_l1"]
        assert 0 < d["uniform_denoise_s"] < d["uniform_s"] and 0 < d["uniform_spp"] <= 4
        assert d["uniform_reached"] == (d["uniform_rel_l1"] <= r["rel_l1"])
        assert d["adaptive_spec"].endswith("+" + d["denoiser"]) and 0 < d["adaptive_denoise_s"] < d["adaptive_s"]
        assert d["adaptive_samples"] <= 4 * 96 * 144
    with open(out / "timing_denoised.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [x["denoiser"] for x in rows] == ["nlmeans", "oidn[aux=albedo+normal]"]
    assert tuple(rows[0]) == DENOISED_FIELDS


# -- real renders: a scene whose integrator gives no albedo or normal ------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("integrator, has_aux", [("path", True), ("ptracer", False)])
def test_equal_cost_on_rendered_stacks_denoises_with_aux_only_where_the_render_has_it(tmp_path, integrator, has_aux):
    from oracle.rendering.stack import render_stack

    path = write_sphere_xml(tmp_path, f"<integrator type='{integrator}'/>", f"{integrator}.xml")
    stack = render_stack(str(path), quality="ci", work_shape=(30, 30), passes=2, spp_per_pass=4, reference_spp=8,
                         cache_dir=tmp_path / "refs", progress=False)
    assert stack.has_aux == has_aux

    def run(den, out):
        return equal_cost.run_equal_cost(stack, tmp_path / out, scene="s", samplers=["uniform-spp"], budgets=[1, 2],
                                         scale=1, denoise=[den])

    if not has_aux:
        with pytest.raises(ValueError, match=r"oidn uses albedo images and this stack has none \(none: .*cannot "
                                             r"wrap"):
            run("oidn[aux=albedo]", "refused")
        assert not (tmp_path / "refused" / "results.csv").exists()
    rows = run("oidn[aux=albedo+normal]" if has_aux else "oidn", "ok")
    assert all(r["status"] == "ok" for r in rows)
    den = [r for r in rows if r["sampler"].startswith("allpixel[c=2]+oidn")]
    assert len(den) == 1 and np.isfinite(den[0]["rel_l1"])


@pytest.mark.slow
def test_timing_refuses_aux_on_a_scene_without_aovs_before_timing_anything(tmp_path, capsys):
    path = write_sphere_xml(tmp_path, "<integrator type='ptracer'/>", "pt.xml")
    line = _one_line_error(capsys, ["timing", "--scene", str(path), "--quality", "ci", "--spp", "4",
                                    "--denoise", "oidn[aux=albedo+normal]", "-o", str(tmp_path / "t")])
    assert "oidn uses albedo and normal images and Mitsuba's aov integrator cannot wrap" in line
    assert not (tmp_path / "t").exists()
