"""The clairvoyant greedy probe (studies.clairvoyant): known answers on synthetic images."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies.clairvoyant import clairvoyant_series, main, probe_suite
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


def _row(scene, spread, pct, probe, peers, dcm=None, floor=None):
    """A --json row: the probe's (rel L1, FLIP), each peer's, and dcm's when given."""
    row = {"scene": scene, "spread": spread, "evaluated_pct": pct, "rel_l1": probe[0], "flip": probe[1]}
    for name, (l1, fl) in peers.items():
        row.update({f"{name}_rel_l1": l1, f"{name}_flip": fl})
    if dcm is not None:
        row.update({"dcm_rel_l1": dcm[0], "dcm_flip": dcm[1]})
    row.update({"floor_rel_l1": floor, "floor_flip": floor})
    return row


PEERS = {"painter": (0.10, 0.20), "adaptive": (0.20, 0.10), "stratified": (0.30, 0.30), "random": (0.40, 0.40)}


def _table(lines, title):
    """``{row label: [cells]}`` of the table under ``title``, and the count line after it."""
    i = next(k for k, line in enumerate(lines) if line.startswith(title))
    rows, k = {}, i + 4
    while lines[k].startswith("| "):
        cells = [c.strip() for c in lines[k].strip("|").split("|")]
        rows[cells[0]] = cells[1:]
        k += 1
    return rows, lines[k + 1]


def test_probe_suite_counts_the_target_per_spread_and_with_hindsight():
    # ratios to the best peer (painter in rel L1 at 0.10, adaptive in FLIP at 0.10) are the probe's errors x 10
    rows = [_row("A", 0.25, 6, (0.08, 0.14), PEERS, dcm=(0.15, 0.15)), _row("B", 0.25, 6, (0.05, 0.08), PEERS),
            _row("A", 0.5, 6, (0.11, 0.09), PEERS), _row("B", 0.5, 6, (0.10, 0.07), PEERS),
            _row("A", 0.25, 10, (0.02, 0.03), PEERS), _row("B", 0.25, 10, (0.02, 0.03), PEERS)]
    lines = probe_suite(rows)
    quarter, count = _table(lines, "clairvoyant, spread 0.25 (2 scenes)")
    # geomean rel L1 at 6%: sqrt(0.8 * 0.5); the worst FLIP is A's 1.4, over the 1.25 bound
    assert quarter["rel_l1, geomean"] == [f"{(0.8 * 0.5) ** 0.5:.2f}", "0.20"]
    assert quarter["flip, worst"][0] == "1.40 (A)"
    assert quarter["target met"] == ["rel_l1", "rel_l1 + flip"]
    assert count.endswith("in 3 of 4 checkpoint-metric cells")
    half, count = _table(lines, "clairvoyant, spread 0.5 (2 scenes)")
    assert half["target met"] == ["flip"] and count.endswith("in 1 of 2 checkpoint-metric cells")
    # with the answer known, A takes spread 0.5 (larger ratio 1.1 < 1.4) and B spread 0.25 (0.8 < 1.0)
    best, count = _table(lines, "clairvoyant, the best spread of each scene and checkpoint (2 scenes)")
    assert best["rel_l1, worst"][0] == "1.10 (A)" and best["flip, worst"][0] == "0.90 (A)"
    assert best["rel_l1, geomean"][0] == f"{(1.1 * 0.5) ** 0.5:.2f}" and best["target met"][0] == "rel_l1 + flip"
    dcm, count = _table(lines, "dcm, scored beside it (1 scene)")
    assert dcm["rel_l1, geomean"] == ["1.50"] and dcm["target met"] == ["no"]


def test_probe_suite_floor_rule_later_rows_and_bad_rows():
    # both errors under the floor: a tie (1.00), not 0.01 / 0.02
    lines = probe_suite([_row("A", 0.0, 6, (0.01, 0.01), {k: (0.02, 0.02) for k in PEERS}, floor=0.05)])
    assert [x for x in lines if x.startswith("| rel_l1, geomean")] == ["| rel_l1, geomean | 1.00 |"] * 2
    # a later row of the same scene, spread and checkpoint replaces the earlier one
    rows = [_row("A", 0.0, 6, (0.5, 0.5), PEERS), _row("A", 0.0, 6, (0.05, 0.05), PEERS)]
    assert "| rel_l1, geomean | 0.50 |" in probe_suite(rows)
    with pytest.raises(ValueError, match="random"):
        probe_suite([_row("A", 0.0, 6, (0.1, 0.1), {k: v for k, v in PEERS.items() if k != "random"})])
    with pytest.raises(ValueError, match="no probe rows"):
        probe_suite([])


def test_main_summary_reads_json_files(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps([_row("A", 0.5, 6, (0.05, 0.05), PEERS)]))
    b.write_text(json.dumps([_row("B", 0.5, 6, (0.2, 0.2), PEERS)]))
    assert main(["--summary", str(a), str(b)]) == 0
    text = capsys.readouterr().out
    assert "clairvoyant, spread 0.5 (2 scenes)" in text and "| flip, worst | 2.00 (B) |" in text
    with pytest.raises(SystemExit):
        main(["--summary", str(tmp_path / "missing.json")])
    assert "--summary" in capsys.readouterr().err
    b.write_text(json.dumps([{"scene": "B", "spread": 0.5, "evaluated_pct": 6, "rel_l1": 0.1, "flip": 0.1}]))
    with pytest.raises(SystemExit):
        main(["--summary", str(b)])
    assert "painter" in capsys.readouterr().err
