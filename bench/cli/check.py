"""The ``check`` command: compare a run with accuracy thresholds, or rewrite them from the run (``--update``)."""

from __future__ import annotations

import sys
from pathlib import Path

from oracle.errors import ConfigError

from bench.score.check import check_run, format_results, packaged_thresholds, update_thresholds


def register(subparsers):
    p = subparsers.add_parser(
        "check",
        help="check a run against accuracy thresholds (exit 1 if any fails)",
        description=(
            "Compare a run directory's results with the bounds and orderings of a thresholds file and print "
            "what failed and by how much. Without --thresholds, the packaged file of the run's matrix is used "
            "(bench/thresholds/MATRIX.toml). With --update, rewrite the file's bounds from the run instead."
        ),
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--thresholds", metavar="FILE.toml", help="thresholds file (default: the run's matrix's)")
    p.add_argument("--update", action="store_true",
                   help="rewrite the thresholds' bounds from this run (prints every change; keeps orders)")
    p.add_argument("--margin", metavar="M", default="0.1",
                   help="with --update: relative error growth allowed, default 0.1 (10%%)")
    p.add_argument("--all", action="store_true", help="list passing checks too")
    p.set_defaults(func=check_command)


def check_command(args):
    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise ConfigError(f"run directory {str(run_dir)!r} does not exist")
    path = Path(args.thresholds) if args.thresholds else packaged_thresholds(run_dir)
    if args.update:
        try:
            margin = float(args.margin)
        except ValueError:
            raise ConfigError(f"--margin: expected a number, got {args.margin!r}") from None
        existed = path.is_file()
        changes = update_thresholds(run_dir, path, margin=margin)
        print(f"{'updated' if existed else 'created'} {path} from {run_dir} with margin {margin:g}:")
        for line in changes:
            print(f"  {line}")
        return 0
    results = check_run(run_dir, path)
    print(f"thresholds: {path}")
    print(format_results(results, failures_only=not args.all))
    failed = sum(not r.passed for r in results)
    if failed:
        print(f"dcm-bench: check failed: {failed} of {len(results)} checks", file=sys.stderr)
        return 1
    return 0
