"""Same results after a change: a run's rel L1 against a recorded one, to the last digit of ``results.csv``.

Usage::

    python -m studies.same_results                    # runs office and museum at 2, 6, 10, 20%
    python -m studies.same_results --run RUN_DIR      # compares an existing run instead
    python -m studies.same_results --record FILE.csv  # writes the baseline from the run

The recorded baseline (``studies/baselines/office_museum.csv``) is the
run ``dcm-bench run --scene office --scene museum --checkpoints 2,6,10,20``
before the layout change; a change that means to alter results records a new
one and says why in its commit. Beside it, ``office_museum.references.json``
holds the SHA-256 of the references it was scored against: a reference
rendered anew on another machine need not match the recorded one to the last
bit, and then no rel L1 can, so the check says that (exit 2) instead of
listing every row. Re-record on your machine's references before a change.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.store.results import ok_rows, read_results

BASELINE = Path(__file__).with_name("baselines") / "office_museum.csv"
COMMAND = ["run", "--scene", "office", "--scene", "museum", "--checkpoints", "2,6,10,20", "--no-report"]
KEY = ("scene", "sampler", "seed", "checkpoint_pct")


def _digests_path(baseline):
    return Path(baseline).with_suffix(".references.json")


def _digests(run_dir):
    refs = json.loads((Path(run_dir) / "references.json").read_text(encoding="utf-8"))
    return {scene: info.get("sha256") for scene, info in sorted(refs.items())}


def reference_changes(run_dir, baseline=BASELINE):
    """Scenes whose reference differs from the one the baseline was recorded on (none: comparable)."""
    path = _digests_path(baseline)
    if not path.is_file():
        return []
    want = json.loads(path.read_text(encoding="utf-8"))
    got = _digests(run_dir)
    return [f"{scene}: reference sha256 {str(got.get(scene))[:12]}, recorded on {str(sha)[:12]}"
            for scene, sha in sorted(want.items()) if got.get(scene) != sha]


def _rows(run_dir):
    return {tuple(str(r[k]) for k in KEY): repr(float(r["rel_l1"])) for r in ok_rows(read_results(run_dir))}


def compare(run_dir, baseline=BASELINE):
    """Lines describing every difference between ``run_dir``'s rel L1 and the baseline's (none: the same)."""
    with open(baseline, newline="", encoding="utf-8") as fh:
        want = {tuple(r[k] for k in KEY): r["rel_l1"] for r in csv.DictReader(fh)}
    got = _rows(run_dir)
    out = [f"missing: {' '.join(k)}" for k in sorted(want.keys() - got.keys())]
    out += [f"extra: {' '.join(k)}" for k in sorted(got.keys() - want.keys())]
    out += [f"{' '.join(k)}: rel_l1 {got[k]} (recorded {want[k]})" for k in sorted(want.keys() & got.keys())
            if got[k] != want[k]]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.same_results", description=__doc__.split("\n")[0])
    ap.add_argument("--run", metavar="RUN_DIR", help="compare this run instead of running the matrix")
    ap.add_argument("--baseline", default=str(BASELINE), help="recorded rel L1 (default: studies/baselines/office_museum.csv)")
    ap.add_argument("--record", metavar="FILE.csv", help="write the run's rel L1 as a new baseline and stop")
    args = ap.parse_args(argv)
    run_dir = args.run
    if run_dir is None:
        run_dir = str(Path(tempfile.mkdtemp(prefix="dcm-same-")) / "run")
        subprocess.run([sys.executable, "-m", "bench.cli", *COMMAND, "-o", run_dir], check=True)
    if args.record:
        rows = _rows(run_dir)
        with open(args.record, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow([*KEY, "rel_l1"])
            for k in sorted(rows):
                w.writerow([*k, rows[k]])
        _digests_path(args.record).write_text(json.dumps(_digests(run_dir), indent=1) + "\n", encoding="utf-8")
        print(f"recorded {len(rows)} rows in {args.record} (and its references' sha256 beside it)")
        return 0
    changed = reference_changes(run_dir, args.baseline)
    if changed:
        print("\n".join(changed))
        print("NOT COMPARABLE: the references differ from those of the baseline (rendered on another machine?); "
              "record a baseline here with --record before the change")
        return 2
    diffs = compare(run_dir, args.baseline)
    n = sum(1 for _ in open(args.baseline)) - 1
    if diffs:
        print("\n".join(diffs))
        print(f"DIFFERENT: {len(diffs)} of {n} rows differ from {args.baseline}")
        return 1
    print(f"same: all {n} rel L1 values equal {args.baseline} to the last digit")
    return 0


if __name__ == "__main__":
    sys.exit(main())
