"""The split script's geometric-mean ratio to the best other sampler, on a hand-made run with known ratios."""

import math

import pytest

from studies import geomean
from test_leaderboard import write_run

# scene -> sampler -> rel_l1 of two seeds, at 6%: dcm 0.5x on "a"; on "b" both below the noise floor.
VALUES = {
    "a": {"dcm": (0.10, 0.10), "painter": (0.20, 0.20)},
    "b": {"dcm": (1e-5, 1e-5), "painter": (4e-6, 4e-6)},
}
FLOORS = {"a": {"rel_l1": 0.001}, "b": {"rel_l1": 1e-4}}


def test_errors_below_the_noise_floor_are_a_tie(tmp_path):
    run = write_run(tmp_path / "run", VALUES, FLOORS)
    rows, geo = geomean.table([run], others=("painter",))
    by_scene = {r[0]: r for r in rows}
    assert by_scene["a"][5] == pytest.approx(0.5) and by_scene["a"][6] == 0.0
    assert by_scene["b"][5] == pytest.approx(1.0) and by_scene["b"][6] == pytest.approx(1e-4)
    assert geo["rel_l1"] == pytest.approx(math.sqrt(0.5))


def test_plain_ratios_without_the_floor(tmp_path):
    run = write_run(tmp_path / "run", VALUES, FLOORS)
    rows, geo = geomean.table([run], others=("painter",), use_floor=False)
    assert {r[0]: r[5] for r in rows}["b"] == pytest.approx(2.5)
    assert geo["rel_l1"] == pytest.approx(math.sqrt(0.5 * 2.5))


def test_a_target_above_the_floor_keeps_its_ratio_to_the_floor(tmp_path):
    values = {"b": {"dcm": (3e-4, 3e-4), "painter": (4e-6, 4e-6)}}
    run = write_run(tmp_path / "run", values, FLOORS)
    rows, _ = geomean.table([run], others=("painter",))
    assert rows[0][5] == pytest.approx(3.0)


def test_curve_prints_the_geomean_and_the_worst_scene_per_checkpoint(tmp_path):
    run = write_run(tmp_path / "run", VALUES, FLOORS)
    lines = geomean.curve([run], [6.0], others=("painter",))
    plain, floored = lines[: len(lines) // 2], lines[len(lines) // 2:]
    # As measured: sqrt(0.5 * 2.5), worst b (2.5); with the floor: sqrt(0.5 * 1), worst a (0.5).
    assert f"| rel_l1, geomean | {math.sqrt(0.5 * 2.5):.2f} |" in plain and "| rel_l1, worst | 2.50 (b) |" in plain
    assert f"| rel_l1, geomean | {math.sqrt(0.5):.2f} |" in floored and "| rel_l1, worst | 1.00 (b) |" in floored


def test_an_exact_target_is_left_out_of_the_plain_geomean_and_counted(tmp_path):
    # dcm is exact on "c" where painter is not: a ratio of 0, which has no log.
    values = dict(VALUES, c={"dcm": (0.0, 0.0), "painter": (0.01, 0.01)})
    run = write_run(tmp_path / "run", values, FLOORS)
    rows, geo = geomean.table([run], others=("painter",), use_floor=False)
    assert {r[0]: r[5] for r in rows}["c"] == 0.0
    assert geo["rel_l1"] == pytest.approx(math.sqrt(0.5 * 2.5))
    plain = geomean.curve([run], [6.0], others=("painter",))
    assert f"| rel_l1, geomean | {math.sqrt(0.5 * 2.5):.2f} (+1 exact) |" in plain


def test_curve_says_where_the_target_holds(tmp_path):
    # as measured the worst scene is 2.5 (over 1.25); with the floor the geomean is 0.71 and the worst 1.0
    run = write_run(tmp_path / "run", VALUES, FLOORS)
    lines = geomean.curve([run], [6.0], others=("painter",))
    plain, floored = lines[: len(lines) // 2], lines[len(lines) // 2:]
    assert "| target met | no |" in plain and any(" in 0 of 2 " in ln for ln in plain)
    assert "| target met | rel_l1 |" in floored and any(" in 1 of 2 " in ln for ln in floored)
    # a worst scene of 1.3 alone breaks it: dcm 1.3 times painter on one scene, 0.5 on the other
    near = {"a": VALUES["a"], "c": {"dcm": (0.13, 0.13), "painter": (0.10, 0.10)}}
    lines = geomean.curve([write_run(tmp_path / "near", near, FLOORS)], [6.0], others=("painter",))
    assert "| rel_l1, worst | 1.30 (c) |" in lines and "| target met | no |" in lines


def test_target_lines_counts_cells_and_exact_scenes():
    ratios = {("A", 6.0): {"rel_l1": 0.9, "flip": 1.3}, ("B", 6.0): {"rel_l1": 1.0, "flip": 0.7},
              ("A", 10.0): {"rel_l1": 0.0, "flip": 1.0}, ("B", 10.0): {"rel_l1": 0.0, "flip": 1.01}}
    lines = geomean.target_lines("t", ratios)
    assert lines[0] == "t (2 scenes)"
    assert "| rel_l1, geomean | 0.95 |  |" in lines  # at 10% both exact: no geomean, and met
    assert "| flip, worst | 1.30 (A) | 1.01 (B) |" in lines
    # FLIP at 6%: geomean 0.95 but A over 1.25; at 10%: geomean 1.005, printed 1.00, so met
    assert "| target met | rel_l1 | rel_l1 + flip |" in lines
    assert lines[-2].endswith("in 3 of 4 checkpoint-metric cells")


def test_target_lines_a_metric_without_rows_is_not_met():
    # rel L1 exact on both scenes (met, no geomean); FLIP never measured (not met), over a given column
    ratios = {("A", 6.0): {"rel_l1": 0.0, "flip": 0.8}, ("B", 6.0): {"rel_l1": 0.0}}
    lines = geomean.target_lines("t", ratios, pcts=[6.0, 8.0])
    assert "| rel_l1, geomean |  |  |" in lines and "| flip, geomean | 0.80 |  |" in lines
    assert "| target met | rel_l1 + flip | no |" in lines
    partly = geomean.target_lines("t", {("A", 6.0): {"rel_l1": 0.0}, ("B", 6.0): {"rel_l1": 0.5}})
    assert "| rel_l1, geomean | 0.50 (+1 exact) |" in partly
