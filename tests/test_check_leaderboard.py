"""``dcm-bench check`` with [[leaderboard]] statements, on the hand-made run whose standings are known."""

import pytest
from test_leaderboard import write_run

from bench import cli
from bench.score.check import check_run, load_thresholds, update_thresholds
from bench.run.registry import parse_spec


def statements(tmp_path, text):
    path = tmp_path / "th.toml"
    path.write_text(text)
    return path


GOOD = '''
[[leaderboard]]            # dcm wins 2 of the 3 scenes (a outright, b and c shared)
sampler = "dcm"
metric = "rel_l1"
checkpoint = 6
scenes = 3
min_wins = 2

[[leaderboard]]
sampler = "painter"
metric = "rel_l1"
checkpoint = 6
max_mean_rank = 1.34
max_geomean_ratio = 1.3

[[leaderboard]]
sampler = "random"
metric = "rel_l1"
checkpoint = 6
max_wins = 0
'''


def test_statements_that_hold_pass(tmp_path, capsys):
    run = write_run(tmp_path / "run")
    results = check_run(run, statements(tmp_path, GOOD))
    assert len(results) == 5 and all(r.passed for r in results), [r.detail for r in results]
    assert cli.main(["check", str(run), "--thresholds", str(tmp_path / "th.toml")]) == 0
    assert "5 of 5 checks passed" in capsys.readouterr().out


def test_statements_that_fail_say_by_how_much(tmp_path, capsys):
    run = write_run(tmp_path / "run")
    path = statements(tmp_path, GOOD.replace("min_wins = 2", "min_wins = 2.5").replace("scenes = 3", "scenes = 4"))
    failed = [r for r in check_run(run, path) if not r.passed]
    assert [r.bound for r in failed] == ["scenes = 4", "wins >= 2.5"]
    assert failed[1].detail == "dcm wins 2 of 3, needs >= 2.5"
    assert cli.main(["check", str(run), "--thresholds", str(path)]) == 1
    assert "3 of 5 checks passed, 2 failed" in capsys.readouterr().out


@pytest.mark.parametrize("text, message", [
    ('[[leaderboard]]\nsampler = "dcm"\nmetric = "rel_l1"\ncheckpoint = 6\nwins = 2\n', r"unknown key\(s\) wins"),
    ('[[leaderboard]]\nsampler = "dcm"\nmetric = "rel_l1"\ncheckpoint = 6\n', "needs at least one of min_wins"),
    ('[[leaderboard]]\nsampler = "dcm"\nmetric = "fl1p"\ncheckpoint = 6\nmin_wins = 1\n', "unknown metric 'fl1p'"),
])
def test_malformed_statements_are_refused(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load_thresholds(statements(tmp_path, text))


@pytest.mark.parametrize("change, message", [
    (("\"dcm\"", "\"painter+fsr\""), r"never ranked on rel_l1 at 6% \(ranked: dcm, painter, random\)"),
    (("checkpoint = 6", "checkpoint = 10"), "checkpoint 10%, which the run never measured"),
])
def test_statements_naming_what_the_run_lacks_are_errors(tmp_path, change, message):
    run = write_run(tmp_path / "run")
    with pytest.raises(ValueError, match=message):
        check_run(run, statements(tmp_path, GOOD.replace(*change, 1)))


def test_update_keeps_leaderboard_statements(tmp_path):
    run = write_run(tmp_path / "run")
    path = statements(tmp_path, GOOD + '\n[[threshold]]\nscene = "a"\nsampler = "dcm"\ncheckpoint = 6\n'
                                       'metric = "rel_l1"\nmax = 1.0\n')
    update_thresholds(run, path, margin=0.1)
    th = load_thresholds(path)
    assert len(th.leaderboards) == 3 and th.leaderboards[0] == {
        "sampler": "dcm", "spec": parse_spec("dcm"), "metric": "rel_l1", "checkpoint": 6.0, "scenes": 3,
        "min_wins": 2.0}
    assert th.thresholds[0]["max"] == pytest.approx(0.116)


AMONG = '''
[[leaderboard]]            # painter wins every scene once dcm is left out of the field
sampler = "painter"
metric = "rel_l1"
checkpoint = 6
min_wins = 3
max_mean_rank = 1
among = ["painter", "random"]
'''


def test_among_ranks_only_the_samplers_it_names(tmp_path):
    run = write_run(tmp_path / "run")
    results = check_run(run, statements(tmp_path, AMONG))
    assert all(r.passed for r in results) and results[0].scene == "leaderboard (3 of 3 scenes, among 2)"
    # Without among, dcm is in the field and takes painter's wins.
    failed = [r for r in check_run(run, statements(tmp_path, AMONG.replace('among = ["painter", "random"]\n', '')))
              if not r.passed]
    assert [r.bound for r in failed] == ["wins >= 3", "mean rank <= 1"]
    update_thresholds(run, statements(tmp_path, AMONG), margin=0.1)  # --update writes it back
    assert load_thresholds(tmp_path / "th.toml").leaderboards[0]["among"] == ["painter", "random"]


@pytest.mark.parametrize("among, message", [
    ('["painter"]', "among must list at least two sampler specs"),
    ('["dcm", "random"]', "among must name the statement's own sampler 'painter'"),
])
def test_malformed_among_is_refused(tmp_path, among, message):
    with pytest.raises(ValueError, match=message):
        load_thresholds(statements(tmp_path, AMONG.replace('["painter", "random"]', among)))
