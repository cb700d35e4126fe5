"""The command line: lists what is built, refuses bad input in one line, starts without Qt."""

import subprocess
import sys
from pathlib import Path

import pytest

from dualstage.app.cli import main as cli

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def test_help_lists_the_built_commands(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("envmap", "demo"):
        assert command in out


def test_every_command_has_help(capsys):
    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices  # argparse keeps them here
    for name in commands:
        with pytest.raises(SystemExit) as exit_info:
            cli.main([name, "--help"])
        assert exit_info.value.code == 0, name
        assert "usage: dualstage" in capsys.readouterr().out


def test_unknown_command_exits_non_zero():
    result = subprocess.run([DUALSTAGE, "teleport"], capture_output=True, text=True, check=False)
    assert result.returncode != 0
    assert "invalid choice" in result.stderr


def test_headless_commands_do_not_import_qt():
    code = (
        "import sys; from dualstage.app.cli import main; main.build_parser(); "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('PySide6', 'pyqtgraph', 'shiboken6')]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def _commands(parser):
    return list(parser._subparsers._group_actions[0].choices)


def test_the_command_table_names_what_each_module_registers():
    assert _commands(cli.build_parser()) == [command.name for command in cli.COMMANDS]
    for command in cli.COMMANDS:
        assert _commands(cli.build_parser(command.name)) == [command.name]


def test_a_command_imports_no_other_command():
    # What keeps `dualstage process` from paying for scipy's fits, zarr's benchmarks and moderngl at start-up.
    code = (
        "import sys; from dualstage.app.cli import main; main.build_parser('process'); "
        "others = [m for m in sys.modules if m.startswith('dualstage.app.cli.') and m.endswith('_command')]; "
        "assert others == ['dualstage.app.cli.process_command'], others; "
        "assert 'dualstage.app.cli.bench_relight' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    ("argv", "blamed"),
    [
        (["render", "scans/x", "--env", "builtin:studio", "--out", "x.png", "--bogus"], "dualstage render"),
        (["envmap", "builtin", "sun-sky", "--out", "sky.exr"], "dualstage envmap builtin"),
        (["--bogus"], "dualstage"),
    ],
)
def test_an_unknown_option_is_blamed_on_the_command_it_was_given_to(argv, blamed, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith(f"{blamed}: error: unrecognized arguments: ")
    assert err.endswith(f"(see {blamed} --help)\n") and err.count("\n") == 1


def test_help_shows_no_docstring_markup(capsys):
    for command in ("info", "render", "process", "truth"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        assert "``" not in capsys.readouterr().out, command


def test_negative_angles_and_ev_are_values_not_options():
    render = ["render", "scan", "--env", "builtin:studio", "--out", "a.exr"]
    args = cli.build_parser("render").parse_args([*render, "--rotate", "-90,0,-5", "--exposure", "-2"])
    assert (args.rotate, args.exposure) == ("-90,0,-5", -2.0)
    convert = ["envmap", "convert", "a.exr", "b.exr", "--to", "cube", "--rotate", "-1.5e1"]
    assert cli.build_parser("envmap").parse_args(convert).rotate == "-1.5e1"
