"""``dcm-bench plot``: redraw a run's error curves and pictures from its CSV and artifacts."""

from __future__ import annotations

from bench.measure.metrics import METRIC_COLUMNS
from bench.show import plots


def register(subparsers):
    p = subparsers.add_parser(
        "plot",
        help="redraw the plots of a run directory from its CSV (and pictures from its artifacts)",
        description="Draw one figure per metric and scene from RUN_DIR/results.csv into RUN_DIR/plots "
                    "(PNG and SVG); where image artifacts exist, also sample patterns, error maps and "
                    "zoomed crops at one checkpoint.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--log", action="store_true", help="logarithmic error axis")
    p.add_argument("--metric", action="append", dest="metrics", metavar="M",
                   help=f"metric to draw (repeatable; default all measured): {', '.join(METRIC_COLUMNS)}")
    p.add_argument("--x", default="evaluated_pct", choices=tuple(plots.X_AXES),
                   help="abscissa: pixel percentage, samples or seconds (default evaluated_pct)")
    p.add_argument("--checkpoint", type=float, metavar="PCT",
                   help="checkpoint of the pictures (default: the measured one nearest 6%%)")
    p.add_argument("--region", metavar="ROW0,COL0,ROWS,COLS",
                   help="crop region on the output image (default: where the samplers differ most)")
    p.add_argument("--no-pictures", action="store_true", help="only the curves, no image figures")
    p.add_argument("-o", "--out-dir", metavar="DIR", help="output folder (default RUN_DIR/plots)")
    p.set_defaults(func=_plot)


def _plot(args):
    region = plots.parse_region(args.region) if args.region else None
    paths = plots.plot_run(args.run_dir, log=args.log, metrics=args.metrics, x=args.x, out_dir=args.out_dir)
    if not args.no_pictures:
        paths += plots.picture_figures(args.run_dir, checkpoint=args.checkpoint, region=region,
                                       out_dir=args.out_dir)
    for path in paths:
        print(path)
    return 0
