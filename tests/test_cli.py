"""The top-level command line: every subcommand's help renders (argparse formats help strings with %)."""

import subprocess
import sys

import pytest

from bench import cli


def _subcommands():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sorted(sub.choices)


def test_all_commands_registered():
    assert {"scenes", "render", "inspect", "run", "samplers", "check", "plot", "report", "timing"} <= set(
        _subcommands()
    )


@pytest.mark.parametrize("argv", [["--help"]] + [[c, "--help"] for c in _subcommands()])
def test_help_renders(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 0
    assert "usage: dcm-bench" in capsys.readouterr().out


def test_no_command_prints_help_and_fails(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


@pytest.mark.parametrize("name", list(cli.COMMANDS))
def test_dispatcher_help_line_is_the_commands_own(name):
    # --help lists the dispatcher's lines without importing the commands: they must say what the commands say.
    full = next(a for a in cli.build_parser([], commands=[name])._actions if a.dest == "command")
    own = next(a for a in full._choices_actions if a.dest == name)
    assert own.help == cli.COMMANDS[name]


@pytest.mark.parametrize("argv", [["--help"], ["samplers"]])
def test_start_up_imports_neither_the_renderer_nor_matplotlib(argv):
    code = ("import sys\nfrom bench.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('mitsuba', 'matplotlib', 'trimesh', 'bench.cli.run') if m in sys.modules))"
            % (argv,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
