"""``dcm-bench leaderboard``: wins, mean rank and error ratio of each sampler over the scenes of a run."""

from __future__ import annotations

from bench.run.config import parse_checkpoints
from bench.score.leaderboard import run_leaderboard


def register(subparsers):
    p = subparsers.add_parser(
        "leaderboard",
        help="rank the samplers over a run's scenes: wins, mean rank, geometric-mean error ratio to the best",
        description=(
            "For each metric and checkpoint: each sampler's wins (lowest error on a scene; ties shared), mean rank "
            "and geometric mean over scenes of its error divided by the scene's best. Samplers whose seed ranges "
            "overlap, or whose means differ by less than the reference's noise floor, tie. With --target, the "
            "equal-quality view instead: per scene, the pixel percentage each sampler needs to reach that error."
        ),
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory (with results.csv)")
    p.add_argument("--metric", action="append", metavar="M",
                   help="metric to rank on (repeatable; default every measured output-image metric)")
    p.add_argument("--checkpoint", action="append", metavar="P",
                   help="checkpoint percentage (repeatable; default every measured one)")
    p.add_argument("--target", action="append", metavar="METRIC=VALUE",
                   help="equal-quality view, e.g. rel_l1=0.02 or psnr=30 (repeatable)")
    p.add_argument("--format", default="text", choices=("text", "markdown", "csv"), help="output format")
    p.set_defaults(func=leaderboard_command)


def leaderboard_command(args):
    checkpoints = None
    if args.checkpoint:
        checkpoints = [c for text in args.checkpoint for c in parse_checkpoints(text)]
    print(run_leaderboard(args.run_dir, metrics=args.metric, checkpoints=checkpoints, targets=args.target or (),
                          fmt=args.format), end="")
    return 0
