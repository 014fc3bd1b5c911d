"""The ``dcm-bench`` command line: one parser, one module per command (``bench.cli.<command>``).

Each command module exposes ``register(subparsers)``, parses its arguments and
calls into the library, importing what it needs at module level. This
dispatcher is the one place that loads lazily: it imports only the module of
the command given, so ``dcm-bench --help`` and ``dcm-bench samplers`` start
without the renderer or matplotlib. The toolkit's own errors
(:class:`oracle.errors.DcmBenchError`) are the user's: one line and exit 2.
Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
import traceback

from oracle.errors import DcmBenchError

from bench import __version__

# Each command's one-line help, in the order ``dcm-bench --help`` lists them; each module registers the
# same line (tests/test_cli.py checks), so the listing needs none of them imported.
COMMANDS = {
    "scenes": "list the built-in scenes and quality presets",
    "render": "render a scene's reference EXR (cached)",
    "inspect": "describe a reference EXR (channels, size, value range, NaN/Inf) and write PNG previews",
    "samplers": "list samplers, reconstructors, denoisers and the spec syntax",
    "run": "run a benchmark matrix: scenes x samplers x seeds, scored at pixel-%% checkpoints",
    "plot": "redraw the plots of a run directory from its CSV (and pictures from its artifacts)",
    "report": "write the self-contained HTML report of a run directory",
    "leaderboard": "rank the samplers over a run's scenes: wins, mean rank, geometric-mean error ratio to the best",
    "check": "check a run against accuracy thresholds (exit 1 if any fails)",
    "equal-cost": "equal-cost comparison on a noisy stack: all-pixel low-spp images vs confidence relocation",
    "timing": "wall time of a full Mitsuba render against DCM up to the end of its 4x4 blocks (live oracle)",
}


def invoked_command():
    """The command line as the user typed it, for manifests."""
    return shlex.join(["dcm-bench", *sys.argv[1:]])


def command_module(name):
    """The module of command ``name`` (``bench.cli.<name>``, dashes as underscores), imported."""
    return importlib.import_module(f"{__name__}.{name.replace('-', '_')}")


def _chosen(argv):
    # The command is the first word that is not an option (the top-level parser has no option with a value).
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv=None, *, commands=None):
    """The ``dcm-bench`` parser for ``argv``: the full parser of the command it names, a help line for the others.

    Parameters
    ----------
    argv : sequence of str, optional
        Default ``sys.argv[1:]``.
    commands : sequence of str, optional
        Commands to register in full whatever ``argv`` names (default: only that one).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    full = {_chosen(argv)} if commands is None else set(commands)
    parser = argparse.ArgumentParser(
        prog="dcm-bench",
        description="Benchmark progressive image-space samplers (Guo's Directional Coherence Maps and baselines).",
    )
    parser.add_argument("--version", action="version", version=f"dcm-bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, line in COMMANDS.items():
        if name in full:
            command_module(name).register(sub)
        else:
            sub.add_parser(name, help=line)
    return parser


def _ignore_unraisable(unraisable):
    pass


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("dcm-bench: interrupted", file=sys.stderr)
        # What Ctrl-C cut short may complain when it is collected (an llvmlite object numba was building
        # prints "Exception ignored in ... __del__" and a traceback at exit); the rows are on disk and the line
        # above says what happened.
        sys.unraisablehook = _ignore_unraisable
        return 130
    except DcmBenchError as exc:
        print(f"dcm-bench: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:  # a path the user gave
        print(f"dcm-bench: error: {exc.filename or exc}: {exc.strerror or 'no such file'}", file=sys.stderr)
        return 2
    except Exception:
        traceback.print_exc()
        print("dcm-bench: this is a bug in dcm-bench, not in your input; please report it with the traceback above",
              file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
