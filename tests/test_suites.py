"""Suites: scenes lists with built-in names, files, directories and globs; their labels; a suite that runs."""

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from test_runner import tiny_reference, write_exr

from bench import cli

from bench.run import config
from bench.score.leaderboard import leaderboard
from bench.store.rundir import read_floors
from bench.store.results import ok_rows, read_results
from bench.run.suites import resolve_scenes


@pytest.fixture
def tree(tmp_path):
    """photos/{a,b}.exr, more/c.exr, two scene.exr in different folders, and an empty folder."""
    for rel, seed in (("photos/a.exr", 1), ("photos/b.exr", 2), ("more/c.exr", 3), ("x/one/scene.exr", 4),
                      ("x/two/scene.exr", 5)):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        write_exr(tmp_path / rel, tiny_reference(seed=seed))
    (tmp_path / "photos" / "notes.txt").write_text("not a scene")
    (tmp_path / "empty").mkdir()
    return tmp_path


def test_names_directories_globs_and_labels(tree):
    got = resolve_scenes(["cornell", "photos", "more/*.exr", "x/**/*.exr", "photos/a.exr"], base=tree)
    assert [s.label for s in got] == ["cornell", "a", "b", "c", "one/scene", "two/scene"]
    assert [s.entry for s in got] == ["cornell", "photos", "photos", "more/*.exr", "x/**/*.exr", "x/**/*.exr"]
    assert got[1].scene == str((tree / "photos" / "a.exr").resolve())


def test_a_label_clashing_with_a_builtin_name_takes_its_folder(tree):
    write_exr(tree / "photos" / "office.exr", tiny_reference())
    labels = [s.label for s in resolve_scenes(["office", "photos"], base=tree)]
    assert labels == ["office", "a", "b", "photos/office"]


@pytest.mark.parametrize("entry, message", [
    ("photos/*.xml", "scenes: 'photos/*.xml' matches no .exr or .xml file (relative to "),
    ("empty", "scenes: directory 'empty' holds no .exr or .xml file"),
    ("gone.exr", "scene file 'gone.exr' does not exist"),
    ("atlantis", "unknown scene 'atlantis'; valid scenes: cornell"),
    ("nodata/openexr/*.exr", "scenes: 'nodata/openexr/*.exr' needs folder "),
])
def test_a_pattern_matching_nothing_is_a_one_line_error(tree, capsys, entry, message):
    cfg = tree / "suite.toml"
    cfg.write_text(f'[matrix.s]\nscenes = ["photos", "{entry}"]\nsamplers = ["random"]\ncheckpoints = [5]\n')
    assert cli.main(["run", "--config", str(cfg), "--matrix", "s", "-o", str(tree / "o"), "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tree / "o").exists()


SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def test_shared_suite_resolves_or_says_the_data_is_absent():
    path = Path(str(resources.files("bench").joinpath("configs/shared.toml")))
    if (SHARED / "openexr-images").is_dir():
        m = config.get_matrix("photographs", path=path)
        assert m.scene_labels == ("Desk", "MtTamWest", "Tree", "GoldenGate", "Flowers", "Garden", "MtTamNorth",
                                  "StarField", "Bonita")
    else:
        with pytest.raises(ValueError, match=r"needs folder .*shared.*, which does not exist"):
            config.get_matrix("photographs", path=path)


def test_packaged_builtin_suite_holds_the_five_scenes():
    from oracle.rendering.scenes import SCENES

    m = config.get_matrix("builtin")
    assert m.scenes == tuple(SCENES) == m.scene_labels and len(m.scenes) == 5


def test_scene_override_resolves_from_the_current_directory(tree, monkeypatch):
    monkeypatch.chdir(tree)
    m = config.get_matrix().replace(scenes=["photos"])
    assert m.scene_labels == ("a", "b") and m.scene_entries == ("photos", "photos")


@pytest.mark.slow
def test_a_suite_runs_and_its_leaderboard_agrees_with_results_csv(tree, capsys):
    cfg = tree / "suite.toml"
    cfg.write_text('[matrix.suite]\nscenes = ["cornell", "photos", "x/*/scene.exr"]\n'
                   'samplers = ["dcm", "stratified", "random"]\ncheckpoints = [5, 20]\nseeds = 2\n'
                   'quality = "ci"\n')
    out = tree / "run"
    assert cli.main(["run", "--config", str(cfg), "--matrix", "suite", "-o", str(out), "--no-report"]) == 0, \
        capsys.readouterr().err
    man = json.loads((out / "manifest.json").read_text())
    assert man["scenes"] == ["cornell", "a", "b", "one/scene", "two/scene"]
    assert man["scene_sources"]["cornell"] == {"kind": "builtin", "source": "cornell", "entry": "cornell"}
    assert man["scene_sources"]["one/scene"]["entry"] == "x/*/scene.exr"
    assert man["scene_sources"]["a"]["source"] == str((tree / "photos" / "a.exr").resolve())

    # Recompute every standing from the rows of results.csv by hand.
    rows = ok_rows(read_results(out))
    floors = read_floors(out)
    board = leaderboard(rows, floors=floors, metrics=["rel_l1", "flip"])
    assert {(t.metric, t.checkpoint_pct) for t in board} == {(m, c) for m in ("rel_l1", "flip") for c in (5, 20)}
    for t in board:
        wins = ranks = logs = 0.0
        n = n_ratios = 0
        for scene in man["scenes"]:
            vals = {}
            for r in rows:
                if r["scene"] == scene and r["checkpoint_pct"] == t.checkpoint_pct:
                    vals.setdefault(r["sampler"], []).append(r[t.metric])
            means = {s: np.mean(v) for s, v in vals.items()}
            floor = floors[scene][t.metric]

            def beats(a, b, vals=vals, means=means, floor=floor):
                overlap = min(vals[a]) <= max(vals[b]) and min(vals[b]) <= max(vals[a])
                return means[a] < means[b] and not overlap and abs(means[a] - means[b]) > floor

            rank = {s: 1 + sum(beats(o, s) for o in vals) for s in vals}
            winners = [s for s in vals if rank[s] == 1]
            assert min(means, key=means.get) in winners
            wins += (t.sampler in winners) / len(winners)
            ranks += rank[t.sampler]
            # errors below the noise floor count as the floor; an exact best with no floor gives no ratio
            denom = max(min(means.values()), floor)
            if denom > 0:
                logs += math.log(max(means[t.sampler], denom) / denom)
                n_ratios += 1
            n += 1
        assert t.scenes == n == 5
        assert t.wins == pytest.approx(wins) and t.mean_rank == pytest.approx(ranks / n)
        assert t.geomean_ratio_to_best == pytest.approx(math.exp(logs / n_ratios))
    capsys.readouterr()
    assert cli.main(["leaderboard", str(out), "--metric", "rel_l1", "--checkpoint", "5", "--format", "csv"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "metric,checkpoint_pct,sampler,scenes,wins,mean_rank,geomean_ratio_to_best"
    assert len(lines) == 4 and all(line.startswith("rel_l1,5,") for line in lines[1:])
