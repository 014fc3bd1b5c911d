"""The ``dcm-bench`` command line: one parser, one module per command (``bench.cli.<command>``).

Each command module exposes ``register(subparsers)``, parses its arguments and
calls into the library. The toolkit's own errors (:class:`oracle.errors.DcmBenchError`)
are the user's: one line and exit 2. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
import traceback

from oracle.errors import DcmBenchError

# In the order ``dcm-bench --help`` lists them.
COMMANDS = ("scenes", "render", "inspect", "samplers", "run", "plot", "report", "leaderboard", "check", "equal-cost",
            "timing")


def invoked_command():
    """The command line as the user typed it, for manifests."""
    return shlex.join(["dcm-bench", *sys.argv[1:]])


def build_parser():
    from bench import __version__

    parser = argparse.ArgumentParser(
        prog="dcm-bench",
        description="Benchmark progressive image-space samplers (Guo's Directional Coherence Maps and baselines).",
    )
    parser.add_argument("--version", action="version", version=f"dcm-bench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("dcm-bench: interrupted", file=sys.stderr)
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
