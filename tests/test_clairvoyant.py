"""The clairvoyant greedy probe (studies.clairvoyant): known answers on synthetic images."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies.clairvoyant import clairvoyant_series, main
from bench.run.registry import sampler_names
from oracle.io.exr import write_reference
from oracle.reconstruct import linear_fill


def test_ramp_is_exact_at_any_budget():
    r, c = np.mgrid[0:40, 0:56].astype(np.float32)
    img = np.stack([0.1 + 0.01 * r, 0.2 + 0.005 * c, 0.3 + 0.002 * (r + c)], axis=-1).astype(np.float32)
    rows = clairvoyant_series(img, [5, 10], rounds=4)
    for row in rows:
        assert row["rel_l1"] < 1e-5 and row["rel_l2"] < 1e-5


def test_full_budget_is_the_reference(scene_like):
    img = scene_like((30, 41)).radiance
    (row,) = clairvoyant_series(img, [100], rounds=3)
    assert row["n_evaluated"] == 30 * 41
    assert row["rel_l1"] == 0.0


def test_pixels_go_to_the_edge_and_beat_random(slanted_step):
    img = slanted_step((48, 64), np.pi - 0.6, (24, 32))  # through the centre, bright towards the lower left
    rows = clairvoyant_series(img, [8], rounds=8)
    H, W = img.shape[:2]
    n = rows[0]["n_evaluated"]
    flat = np.random.default_rng(0).permutation(H * W)[:n]
    r, c = np.divmod(flat, W)
    rand = np.abs(linear_fill(r, c, img[r, c], (H, W)) - img).sum() / np.abs(img).sum()
    assert rows[0]["rel_l1"] < 0.5 * rand
    assert n == round(0.08 * H * W)


def test_monotone_over_checkpoints_and_deterministic(scene_like):
    img = scene_like((48, 72)).radiance
    a = clairvoyant_series(img, [3, 6, 12, 25], rounds=20)
    b = clairvoyant_series(img, [3, 6, 12, 25], rounds=20)
    assert a == b
    l1 = [row["rel_l1"] for row in a]
    assert all(x >= y for x, y in zip(l1, l1[1:]))


def test_below_the_starting_grid(scene_like):
    img = scene_like((40, 40)).radiance
    (row,) = clairvoyant_series(img, [1], rounds=2)
    assert row["n_evaluated"] == 16


@pytest.mark.parametrize("kw, match", [({"rounds": 0}, "rounds"), ({"grid": 0}, "grid"), ({"rounds": 1.5}, "rounds")])
def test_bad_options(kw, match, scene_like):
    with pytest.raises(ValueError, match=match):
        clairvoyant_series(scene_like((20, 20)).radiance, [6], **kw)


@pytest.mark.parametrize("pts", [[], [0], [101], [-2, 6]])
def test_bad_checkpoints(pts, scene_like):
    with pytest.raises(ValueError, match="checkpoints"):
        clairvoyant_series(scene_like((20, 20)).radiance, pts)


def test_bad_image(scene_like):
    img = scene_like((20, 20)).radiance
    with pytest.raises(ValueError, match="float32"):
        clairvoyant_series(img.astype(np.float64), [6])
    img[3, 4, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        clairvoyant_series(img, [6])


def test_not_a_sampler():
    # it reads the reference, so it must never be offered as a sampler
    assert not any("clairvoyant" in name for name in sampler_names())


@pytest.fixture
def tiny_exr(tmp_path, scene_like):
    """A small reference EXR and a path for the study's JSON rows."""
    path = tmp_path / "tiny.exr"
    write_reference(path, scene_like((36, 54)))
    return path, tmp_path / "rows.json"


def test_main_on_an_exr(tiny_exr, capsys):
    path, out = tiny_exr
    assert main(["--scene", str(path), "--checkpoints", "6,12", "--rounds", "5", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tiny" in text and "dcm / clairvoyant" in text
    rows = json.loads(out.read_text())
    assert [r["evaluated_pct"] for r in rows] == [6, 12]
    assert all(r["dcm_rel_l1"] > 0 and r["rel_l1"] > 0 for r in rows)


def test_main_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["--checkpoints", "0,6"])
    assert "--checkpoints" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--scene", "nosuchscene"])
    assert "valid scenes" in capsys.readouterr().err


def test_main_scores_named_samplers_and_a_coarser_grid(tiny_exr, capsys):
    path, out = tiny_exr
    assert main(["--scene", str(path), "--checkpoints", "12", "--rounds", "3", "--grid", "16",
                 "--sampler", "painter", "--sampler", "random", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "painter / clairvoyant" in text and "grid 16" in text
    (row,) = json.loads(out.read_text())
    assert row["grid"] == 16 and row["painter_rel_l1"] > 0 and row["random_rel_l1"] > row["rel_l1"]
    with pytest.raises(SystemExit):
        main(["--scene", str(path), "--sampler", "nosuch"])
    assert "--sampler" in capsys.readouterr().err


def test_spread_covers_the_gaps_and_greedy_finds_the_edge(slanted_step):
    # on a step edge, greedy puts its pixels on the edge; full spread puts them where the gaps are widest
    img = slanted_step((48, 64), np.pi - 0.6, (24, 32))
    greedy, = clairvoyant_series(img, [10], rounds=6)
    spread, = clairvoyant_series(img, [10], rounds=6, spread=1.0)
    assert greedy["n_evaluated"] == spread["n_evaluated"]
    assert greedy["rel_l1"] < 0.5 * spread["rel_l1"]


def test_spread_one_is_a_lattice_on_a_flat_image():
    # with nothing to be greedy about, full spread fills the widest holes: every 8x8 cell gets its centre
    img = np.full((33, 41, 3), 0.5, np.float32)
    from dcm.tail import farthest_points
    from studies.clairvoyant import _corner_grid
    mask = _corner_grid((33, 41), 8)
    n_cells = 4 * 5
    mask.ravel()[farthest_points(mask, n_cells)] = True
    added = np.argwhere(mask & ~_corner_grid((33, 41), 8))
    cells = {(r // 8, c // 8) for r, c in added}
    assert len(added) == n_cells and len(cells) == n_cells
    assert all(2 <= r % 8 <= 6 and 2 <= c % 8 <= 6 for r, c in added)


def test_bad_spread(scene_like):
    with pytest.raises(ValueError, match="spread"):
        clairvoyant_series(scene_like((20, 20)).radiance, [6], spread=1.5)
    with pytest.raises(SystemExit):
        main(["--spread", "0,2"])


def test_main_prints_one_table_per_spread(tiny_exr, capsys):
    path, out = tiny_exr
    assert main(["--scene", str(path), "--checkpoints", "12", "--rounds", "3", "--spread", "0,0.5",
                 "--sampler", "random", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "spread 0," in text and "spread 0.5," in text and "best of random" in text
    rows = json.loads(out.read_text())
    assert [r["spread"] for r in rows] == [0.0, 0.5]
    assert main(["--scene", str(path), "--checkpoints", "12", "--rounds", "3", "--sampler", "random",
                 "--sampler", "painter", "--best-of", "painter"]) == 0
    text = capsys.readouterr().out
    assert "best of painter (L1, FLIP, floor rule)" in text and "random / best (L1, FLIP)" in text
    with pytest.raises(SystemExit):
        main(["--scene", str(path), "--sampler", "random", "--best-of", "adaptive"])
    assert "--best-of" in capsys.readouterr().err
