"""The leaderboard on a hand-made results.csv whose standings are known, and the equal-quality view."""

import csv
import json
import math

import pytest

from bench import cli
from bench.score.leaderboard import (
    CSV_COLUMNS,
    leaderboard,
    pixels_to_target,
    run_leaderboard,
    scene_table,
)
from bench.store.results import COLUMNS, read_results
from bench.store.rundir import read_floors

# scene -> sampler -> rel_l1 of seeds 0 and 1, at 6%.
VALUES = {
    # dcm clearly best, then painter, then random.
    "a": {"dcm": (0.10, 0.11), "painter": (0.20, 0.21), "random": (0.40, 0.41)},
    # dcm and painter's seed ranges overlap: a tie, the win is shared.
    "b": {"dcm": (0.30, 0.31), "painter": (0.305, 0.35), "random": (0.50, 0.50)},
    # painter is lower by 0.005, inside the reference's noise floor (0.01): a tie again.
    "c": {"dcm": (0.200, 0.200), "painter": (0.195, 0.195), "random": (0.30, 0.30)},
}
FLOORS = {"a": {"rel_l1": 0.001}, "b": {"rel_l1": 0.001}, "c": {"rel_l1": 0.01}}


def write_run(root, values=VALUES, floors=FLOORS, *, checkpoint=6):
    root.mkdir(parents=True, exist_ok=True)
    with open(root / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for scene, per in values.items():
            for sampler, vals in per.items():
                for seed, v in enumerate(vals):
                    row = {c: "" for c in COLUMNS}
                    row.update(scene=scene, sampler=sampler, seed=seed, checkpoint_pct=checkpoint,
                               evaluated_pct=checkpoint, rel_l1=v, status="ok")
                    w.writerow(row)
    (root / "references.json").write_text(json.dumps({s: {"floor": f} for s, f in floors.items()}))
    return root


def test_known_standings(tmp_path):
    run = write_run(tmp_path / "run")
    got = {t.sampler: t for t in leaderboard(read_results(run), floors=read_floors(run))}
    assert [t.sampler for t in leaderboard(read_results(run), floors=read_floors(run))] == ["dcm", "painter",
                                                                                            "random"]
    assert got["dcm"].wins == 2.0 and got["painter"].wins == 1.0 and got["random"].wins == 0.0
    assert got["dcm"].mean_rank == 1.0 and got["painter"].mean_rank == pytest.approx(4 / 3)
    assert got["random"].mean_rank == 3.0
    assert got["dcm"].geomean_ratio_to_best == pytest.approx((0.2 / 0.195) ** (1 / 3))
    painter = (0.205 / 0.105) * (0.3275 / 0.305) * 1.0
    assert got["painter"].geomean_ratio_to_best == pytest.approx(painter ** (1 / 3))
    assert all(t.scenes == 3 and t.metric == "rel_l1" and t.checkpoint_pct == 6 for t in got.values())


def test_without_the_floor_painter_wins_scene_c(tmp_path):
    run = write_run(tmp_path / "run")
    got = {t.sampler: t for t in leaderboard(read_results(run))}
    assert got["dcm"].wins == 1.5 and got["painter"].wins == 1.5


def test_rank_counts_only_strictly_better_samplers():
    # b ties a and c, but a and c do not tie: a and b win, c is beaten by a only.
    table = scene_table({"a": [1.0, 1.2], "b": [1.1, 1.5], "c": [1.4, 1.6]})
    assert (table["a"]["rank"], table["b"]["rank"], table["c"]["rank"]) == (1, 1, 2)
    assert table["a"]["win"] == table["b"]["win"] == 0.5 and table["c"]["win"] == 0


def test_psnr_ranks_higher_first_and_ratios_are_of_mse(tmp_path):
    run = tmp_path / "run"
    root = write_run(run)
    rows = read_results(root)
    for r in rows:
        r["psnr"] = -10 * math.log10(r["rel_l1"])  # MSE = rel_l1 by construction
    by_metric = {(t.metric, t.sampler): t for t in leaderboard(rows, metrics=["psnr", "rel_l1"])}
    for s in ("dcm", "painter", "random"):
        assert by_metric["psnr", s].mean_rank == by_metric["rel_l1", s].mean_rank
        assert by_metric["psnr", s].geomean_ratio_to_best == pytest.approx(
            by_metric["rel_l1", s].geomean_ratio_to_best)


def test_cli_csv_columns_and_values(tmp_path, capsys):
    run = write_run(tmp_path / "run")
    assert cli.main(["leaderboard", str(run), "--format", "csv"]) == 0
    lines = list(csv.reader(capsys.readouterr().out.splitlines()))
    assert tuple(lines[0]) == CSV_COLUMNS
    assert lines[1][:5] == ["rel_l1", "6", "dcm", "3", "2"]
    for fmt, marker in (("text", "rel_l1 (relative L1) at 6%: 3 scenes"), ("markdown", "| sampler |")):
        assert cli.main(["leaderboard", str(run), "--format", fmt]) == 0
        assert marker in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--metric", "flip"], "--metric: flip not measured in this run; measured: rel_l1"),
    (["--checkpoint", "10"], "--checkpoint: 10 not measured in this run; measured: 6"),
    (["--target", "rel_l1"], "--target: expected METRIC=VALUE"),
    (["--target", "nope=1"], "--target: unknown metric 'nope'"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, argv, message):
    run = write_run(tmp_path / "run")
    assert cli.main(["leaderboard", str(run), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_missing_run_dir_is_one_line(tmp_path, capsys):
    assert cli.main(["leaderboard", str(tmp_path / "nothing")]) == 2
    assert "is not a directory" in capsys.readouterr().err


def _curve_rows(curves):
    rows = []
    for sampler, points in curves.items():
        for pct, err in points:
            row = {c: math.nan for c in COLUMNS}
            row.update(scene="s", sampler=sampler, seed=0, checkpoint_pct=pct, evaluated_pct=pct, rel_l1=err,
                       status="ok")
            rows.append(row)
    return rows


def test_pixels_to_target_interpolates_in_log_log():
    rows = _curve_rows({
        "dcm": [(1, 0.1), (10, 0.01)],         # a power law: 10**0.5 % reaches 10**-1.5
        "painter": [(1, 0.01), (10, 0.001)],   # already there at the first checkpoint
        "random": [(1, 0.5), (10, 0.2)],       # never
    })
    got = {r.sampler: r for r in pixels_to_target(rows, metric="rel_l1", target=10 ** -1.5)}
    assert got["dcm"].reached == "yes" and got["dcm"].pixels_pct == pytest.approx(10 ** 0.5)
    assert got["painter"].reached == "first" and got["painter"].pixels_pct == 1
    assert got["random"].reached == "never" and math.isnan(got["random"].pixels_pct)


def test_target_view_in_the_cli(tmp_path, capsys):
    run = write_run(tmp_path / "run")
    assert cli.main(["leaderboard", str(run), "--target", "rel_l1=0.25"]) == 0
    out = capsys.readouterr().out
    assert "pixels (%) to reach rel_l1 = 0.25" in out and "never" in out and "<=6" in out
    text = run_leaderboard(run, targets=["rel_l1=0.25"], fmt="csv").splitlines()
    assert text[0] == "metric,target,scene,sampler,pixels_pct,reached"
    assert "rel_l1,0.25,a,random,,never" in text


def test_a_scene_reproduced_exactly_has_no_ratio_and_errors_below_the_floor_count_as_the_floor(tmp_path):
    values = {"exact": {"dcm": (0.0, 0.0), "painter": (0.02, 0.02)},
              "floored": {"dcm": (0.001, 0.001), "painter": (0.004, 0.004)},
              "plain": {"dcm": (0.2, 0.2), "painter": (0.1, 0.1)}}
    floors = {"exact": {"rel_l1": 0.0}, "floored": {"rel_l1": 0.002}, "plain": {"rel_l1": 0.0}}
    run = write_run(tmp_path / "run", values, floors)
    got = {t.sampler: t for t in leaderboard(read_results(run), floors=read_floors(run))}
    # exact: no ratio; floored: 0.001 counts as 0.002, painter 2; plain: dcm 2, painter 1
    assert got["dcm"].geomean_ratio_to_best == pytest.approx(math.sqrt(1.0 * 2.0))
    assert got["painter"].geomean_ratio_to_best == pytest.approx(math.sqrt(2.0 * 1.0))
    assert got["dcm"].scenes == 3 and math.isfinite(got["painter"].geomean_ratio_to_best)
