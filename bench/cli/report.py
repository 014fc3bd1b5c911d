"""``dcm-bench report``: write a run's self-contained HTML page."""

from __future__ import annotations

from bench.show.report import write_report


def register(subparsers):
    r = subparsers.add_parser(
        "report",
        help="write the self-contained HTML report of a run directory",
        description="Write one self-contained HTML page (plots, metric tables, image comparison).",
    )
    r.add_argument("run_dir", metavar="RUN_DIR")
    r.add_argument("-o", "--output", metavar="FILE", help="output file (default RUN_DIR/report.html)")
    r.add_argument("--seed", type=int, help="seed whose images the comparison shows (default: smallest)")
    r.add_argument("--metric", action="append", dest="metrics", metavar="M",
                   help="metric drawn as error curves (repeatable; default all measured)")
    r.add_argument("--checkpoint", action="append", dest="checkpoints", type=float, metavar="PCT",
                   help="checkpoint whose images the comparison embeds (repeatable; default all)")
    r.set_defaults(func=_report)


def _report(args):
    print(write_report(args.run_dir, output=args.output, seed=args.seed, metrics=args.metrics,
                       checkpoints=args.checkpoints))
    return 0
