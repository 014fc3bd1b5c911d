"""adaptive-spp in the equal-cost comparison: within budget, kept apart from relocation, and in the table."""

from __future__ import annotations

import numpy as np
import pytest

from bench.cost import equal_cost
from bench.cost.equal_cost_table import cost_table, format_table, write_tables
from oracle.noisy import NoisyStack

N_SPP = 4


def _two_noise_stack(shape=(30, 40), passes=16, seed=2):
    """Smooth truth; the left quarter's passes are 20x noisier than the rest."""
    H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    truth = np.stack([0.4 + 0.2 * c / W, 0.3 + 0.2 * r / H, np.full((H, W), 0.35, np.float32)], axis=-1)
    sigma = np.where(c < W // 4, 0.4, 0.02).astype(np.float32)[..., None]
    rng = np.random.default_rng(seed)
    noisy = truth[None] + sigma[None] * rng.standard_normal((passes, H, W, 3)).astype(np.float32)
    return NoisyStack(noisy, N_SPP, truth, meta={"scene": "two-noise", "pass_time_s": [0.1] * passes})


@pytest.fixture(scope="module")
def peer_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("peer")
    stack = _two_noise_stack()
    rows = equal_cost.run_equal_cost(stack, out, scene="two", samplers=["adaptive-spp", "dcm[confidence=16]"],
                                     budgets=[1, 2, 4, 8])
    return out, stack, rows


def test_adaptive_spp_stays_within_each_budget(peer_run):
    _, stack, rows = peer_run
    H, W = stack.shape
    mine = [r for r in rows if r["sampler"] == "adaptive-spp"]
    assert [r["status"] for r in mine] == ["ok"] * len(mine) and len(mine) >= 3
    for r in mine:
        budget = r["checkpoint_pct"] / 100.0 * stack.n_passes * N_SPP * H * W
        assert r["n_samples"] <= budget
    # From two passes on, every pixel is rendered (what a renderer does), and passes keep going in.
    assert all(r["n_evaluated"] == H * W for r in mine if r["checkpoint_pct"] >= 12.5)
    assert mine[2]["n_samples"] > mine[1]["n_samples"]


def test_summary_keeps_the_peer_apart_and_it_beats_uniform(peer_run):
    _, _, rows = peer_run
    lines = {line["allpixel_spec"]: line for line in equal_cost.summarize(rows, metric="relmse")}
    for line in lines.values():
        assert line["best"] == "dcm[confidence=16]" and line["peer"] == "adaptive-spp"
    # At two passes adaptive-spp has just given every pixel its first two: the uniform image itself.
    assert lines["allpixel[c=2]"]["peer_value"] == pytest.approx(lines["allpixel[c=2]"]["allpixel"])
    # With passes to move, the noisy quarter gets them: relMSE well below uniform spp at the same samples.
    for c in (4, 8):
        assert lines[f"allpixel[c={c}]"]["peer_value"] < 0.8 * lines[f"allpixel[c={c}]"]["allpixel"]


def test_table_has_every_contestant_and_marks_the_best(peer_run):
    out, _, rows = peer_run
    budgets, columns, values, samples = cost_table(rows, metric="relmse")
    assert budgets == [1, 2, 4, 8]
    assert columns == ["allpixel", "adaptive-spp", "dcm[confidence=16]"]
    assert samples[4] == 4 * N_SPP * 30 * 40
    text = format_table(rows, metric="relmse", floor={"relmse": 0.001})
    best8 = min(values[(8, c)] for c in columns)
    assert f"**{best8:.4g}**" in text and "noise floor" in text and text.count("\n| ") == 4
    md = write_tables(out)
    assert (out / "equal_cost_tables.md").read_text() == md and "### two: flip at equal cost" in md
