"""``dcm-bench run``: a benchmark matrix into a run directory, then its plots and report."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

from oracle.errors import ConfigError

from bench.cli import invoked_command
from bench.run.cluster import ENV_ADDRESS, scheduler_from_env
from bench.run.config import get_matrix, positive_int
from bench.run.runner import run_matrix
from bench.run.sources import with_xml_options
from bench.run.suites import matrix_sources
from bench.show.report import plots_and_report

DEFAULT_OUTPUT = Path("runs") / "latest"


def register(subparsers):
    p = subparsers.add_parser(
        "run",
        help="run a benchmark matrix: scenes x samplers x seeds, scored at pixel-%% checkpoints",
        description=(
            "Run every sampler on every scene, once per seed, from 0% to the largest checkpoint, scoring the "
            "reconstruction at each checkpoint. With no arguments, runs the embedded default matrix. "
            "Flags override the chosen matrix. Writes DIR/results.csv, manifest.json, references.json, "
            "artifacts/, then plots/ and report.html."
        ),
    )
    p.add_argument("--scene", action="append", metavar="NAME|FILE.xml|FILE.exr",
                   help="built-in scene, Mitsuba scene file or reference EXR (repeatable)")
    p.add_argument("--sampler", action="append", metavar="SPEC",
                   help="sampler spec such as dcm, stratified+fsr or dcm[tc=0.1] (repeatable; see 'dcm-bench samplers')")
    p.add_argument("--checkpoints", metavar="PCT,...", help="percentages of pixels in (0, 100], e.g. 1,2,6,10")
    p.add_argument("--seeds", metavar="N", help="number of seeds (repetitions), seeds 0..N-1")
    p.add_argument("--quality", metavar="ci|default|paper", help="reference quality preset for rendered scenes")
    p.add_argument("--size", metavar="ROWSxCOLS|film",
                   help="work image size of the run's .xml scenes (multiples of 3), or 'film' for their own")
    p.add_argument("--define", "-D", action="append", metavar="KEY=VALUE",
                   help="a <default> parameter of the run's .xml scenes, like Mitsuba's -D (repeatable)")
    p.add_argument("--sensor", type=int, metavar="N", help="which <sensor> of the run's .xml scenes (default 0)")
    p.add_argument("--jobs", metavar="N", help="worker processes for independent runs (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask cluster (e.g. tcp://10.0.0.5:8786; default $DASK_SCHEDULER_ADDRESS if set); "
                        "missing references are rendered there in tiles")
    p.add_argument("--scheduler-file", metavar="FILE", help="the JSON file of 'dask scheduler --scheduler-file FILE'")
    p.add_argument("--resume", action="store_true",
                   help="skip runs already complete in DIR and run only what is missing")
    p.add_argument("-o", "--output", metavar="DIR", default=None, help=f"run directory (default {DEFAULT_OUTPUT})")
    p.add_argument("--config", metavar="FILE.toml", help="config file with [matrix.NAME] tables")
    p.add_argument("--matrix", metavar="NAME", help="matrix of the config file (default: 'default')")
    p.add_argument("--no-report", action="store_true", help="skip the plots and the HTML report")
    p.set_defaults(func=run_command)




def build_matrix(args):
    """The matrix of ``args.config``/``args.matrix`` with the command-line flags applied.

    This is where ``--sampler`` and ``--checkpoints`` text is parsed (by the matrix), once: the
    runner gets :class:`~bench.run.registry.SamplerSpec` objects and a tuple of floats.
    """
    matrix = get_matrix(args.matrix, path=args.config)
    return matrix.replace(
        scenes=args.scene,
        samplers=args.sampler,
        checkpoints=args.checkpoints,
        seeds=None if args.seeds is None else positive_int(args.seeds, "--seeds"),
        quality=args.quality,
        jobs=None if args.jobs is None else positive_int(args.jobs, "--jobs"),
    )


def run_command(args):
    matrix = build_matrix(args)
    flag = "--scheduler" if args.scheduler else "--scheduler-file" if args.scheduler_file else ENV_ADDRESS
    args.scheduler, args.scheduler_file = scheduler_from_env(args.scheduler, args.scheduler_file)
    if args.jobs is not None and (args.scheduler or args.scheduler_file):
        raise ConfigError(f"--jobs runs on this machine, {flag} on a Dask cluster; give one of them")
    sources = with_xml_options(matrix_sources(matrix), size=args.size, defines=args.define, sensor=args.sensor)
    out = Path(args.output) if args.output else DEFAULT_OUTPUT
    # A plain kill ends the run like Ctrl-C: finished rows are on disk already, the manifest says "interrupted".
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        summary = _run(out, matrix, sources, args, run_matrix)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    print(f"{summary.n_runs} run(s) done, {summary.n_skipped} already complete, {summary.n_failed} failed: "
          f"{summary.run_dir / 'results.csv'}")
    code = 0
    if summary.n_failed:
        print(f"dcm-bench: {summary.n_failed} run(s) failed; their rows have status 'error' "
              "and --resume will run them again", file=sys.stderr)
        code = 1
    if not args.no_report:
        ok, messages = plots_and_report(summary.run_dir)
        for message in messages:
            print(message, file=sys.stderr if message.startswith("dcm-bench: error") else sys.stdout)
        code = max(code, 0 if ok else 1)
    return code


def _terminate(signum, frame):
    raise KeyboardInterrupt


def _run(out, matrix, sources, args, run_matrix):
    return run_matrix(
        out,
        scenes=sources,
        samplers=matrix.samplers,
        checkpoints=matrix.checkpoints,
        seeds=matrix.seeds,
        quality=matrix.quality,
        jobs=matrix.jobs,
        resume=args.resume,
        command=invoked_command(),
        matrix_name=matrix.name,
        config=matrix.source,
        scheduler=args.scheduler,
        scheduler_file=args.scheduler_file,
    )
