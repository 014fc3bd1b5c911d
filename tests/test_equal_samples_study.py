"""The equal-samples page's tables, on a hand-made run whose ratios and lowest cells are known."""

import csv
import json

from studies import equal_samples

from bench.store.results import COLUMNS

# (scene, sampler, checkpoint) -> rel_l1, flip, evaluated_pct
ROWS = {
    ("a", "new", 6): (0.010, 0.05, 6.0), ("a", "peer", 6): (0.020, 0.04, 6.0),
    ("b", "new", 6): (0.010, 0.02, 6.0), ("b", "peer", 6): (0.040, 0.08, 3.0),
}


def write(root):
    root.mkdir()
    with open(root / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for (scene, sampler, p), (l1, flip, ev) in ROWS.items():
            row = {c: "" for c in COLUMNS}
            row.update(scene=scene, sampler=sampler, seed=0, checkpoint_pct=p, evaluated_pct=ev, rel_l1=l1,
                       flip=flip, wall_s=1.0, status="ok")
            w.writerow(row)
    (root / "references.json").write_text(json.dumps({"a": {"floor": {"rel_l1": 0.015}}}))
    return root


def test_tables_mark_the_lowest_and_the_unspent_share(tmp_path):
    data = equal_samples.collect([write(tmp_path / "run")])
    text = "\n".join(equal_samples.scene_tables(data, samplers=["new", "peer"], checkpoints=[6.0]))
    assert "| `new` | **0.0100** / 0.050 / 1.0 |" in text
    assert "| `peer` | 0.0200 / **0.040** / 1.0 |" in text
    assert "(spent 3%)" in text
    assert "| 6% | `new` 2 | `peer` 1, `new` 1 |" in text


def test_ratios_count_wins_in_both_metrics_and_the_geomeans(tmp_path):
    run = write(tmp_path / "run")
    data = equal_samples.collect([run])
    text = "\n".join(equal_samples.ratios(data, equal_samples.floors([run]), method="new", peer="peer",
                                          checkpoints=[6.0]))
    assert "| `a` | 0.50 / 1.25 |" in text and "| `b` | 0.25 / 0.25 |" in text
    # Plain: sqrt(0.5 * 0.25) and sqrt(1.25 * 0.25); with a's rel L1 floor 0.015: sqrt(0.75 * 0.25).
    assert "| 6% | 1 of 2 | 0.354 | 0.559 | 0.433 | 0.559 |" in text
