"""``dcm-bench samplers``: the registered samplers and reconstructors, their parameters and the spec syntax."""

from __future__ import annotations


def register(subparsers):
    s = subparsers.add_parser("samplers", help="list samplers, reconstructors and the spec syntax",
                              description="List registered samplers and reconstructors with their parameters.")
    s.set_defaults(func=samplers_command)


def samplers_command(args):
    from bench.run.registry import describe_registry

    for line in describe_registry():
        print(line)
    return 0
