"""``python -m studies.same_results`` finds its recorded baseline from studies/ and tells equal from different."""

from __future__ import annotations

import csv
import json
import math

from studies import same_results


def _run_from_baseline(run_dir, *, bump=None):
    """A run directory whose results.csv holds the baseline's rows (the ``bump``-th one 1 ulp off)."""
    with open(same_results.BASELINE, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    run_dir.mkdir()
    with open(run_dir / "results.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([*same_results.KEY, "rel_l1", "status"])
        for i, r in enumerate(rows):
            value = float(r["rel_l1"])
            if i == bump:
                value = math.nextafter(value, math.inf)
            w.writerow([*(r[k] for k in same_results.KEY), repr(value), "ok"])
    digests = json.loads(same_results.BASELINE.with_suffix(".references.json").read_text(encoding="utf-8"))
    (run_dir / "references.json").write_text(json.dumps({s: {"sha256": d} for s, d in digests.items()}))
    return len(rows)


def test_baseline_is_found_beside_the_study():
    assert same_results.BASELINE.is_file()
    assert same_results.BASELINE.parent.name == "baselines" and same_results.BASELINE.parent.parent.name == "studies"


def test_same_and_different(tmp_path, capsys):
    n = _run_from_baseline(tmp_path / "same")
    assert n > 0
    assert same_results.main(["--run", str(tmp_path / "same")]) == 0
    assert f"same: all {n} rel L1 values equal" in capsys.readouterr().out
    _run_from_baseline(tmp_path / "off", bump=3)
    assert same_results.main(["--run", str(tmp_path / "off")]) == 1
    assert f"DIFFERENT: 1 of {n} rows differ" in capsys.readouterr().out
