"""``dcm-bench samplers``: the registered samplers, reconstructors and denoisers, their parameters and the spec syntax."""

from __future__ import annotations

from bench.run.denoisers import describe_denoisers
from bench.run.registry import describe_registry


def register(subparsers):
    s = subparsers.add_parser("samplers", help="list samplers, reconstructors, denoisers and the spec syntax",
                              description="List registered samplers, reconstructors and denoisers with their "
                                          "parameters.")
    s.set_defaults(func=samplers_command)


def samplers_command(args):
    lines = describe_registry()
    # Denoisers go before the spec-syntax lines that close the listing.
    at = next((k for k, line in enumerate(lines) if line.startswith("Spec syntax")), len(lines))
    for line in lines[:at] + describe_denoisers() + lines[at:]:
        print(line)
    return 0
