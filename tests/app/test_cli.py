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
