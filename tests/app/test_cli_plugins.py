"""`dualstage plugins` lists every plugin, loaded or not; the command line reports device and plugin errors.

The plugins listed are real distributions in a folder on sys.path (tests/conftest.py, install_distribution).
"""

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from dualstage.app.cli import main as cli
from dualstage.app.cli.plugins_command import format_table
from dualstage.instrument.errors import DeviceTimeout
from dualstage.instrument.registry import PluginError

DUALSTAGE = Path(sys.executable).with_name("dualstage")

GOOD = """
    from dualstage.instrument.plugin import PluginKind, PluginSpec

    PLUGIN = PluginSpec(
        name="test-lamp",
        kind=PluginKind.LASER,
        version="4.2",
        summary="a lamp that pretends to be a laser",
        create=lambda options: None,
        options={"colour": "the lamp's colour", "brightness": "how bright, 0 to 1"},
    )
"""

BROKEN = """
    raise ImportError("the vendor SDK is not installed")
"""


@pytest.fixture
def site(install_distribution):
    install_distribution("ds-test-lamp", {"ds_test_lamp": GOOD}, {"test-lamp": "ds_test_lamp:PLUGIN"})
    return install_distribution(
        "ds-test-broken", {"ds_test_sdk": BROKEN}, {"test-sdk": "ds_test_sdk:PLUGIN"}, version="0.9"
    )


def _rows(out):
    """The table's rows by plugin name (the header's under NAME), each split into its six columns."""
    table = out.split("\n\n")[0]
    return {line.split()[0]: line.split(maxsplit=5) for line in table.splitlines() if line[0] != " "}


def test_it_lists_loaded_and_failed_plugins_and_exits_0(site, capsys):
    assert cli.main(["plugins"]) == 0
    out = capsys.readouterr().out
    rows = _rows(out)
    assert rows["NAME"][:5] == ["NAME", "KIND", "VERSION", "STATUS", "DISTRIBUTION"]
    assert rows["test-lamp"] == [
        "test-lamp",
        "laser",
        "4.2",
        "loaded",
        "ds-test-lamp",
        "a lamp that pretends to be a laser",
    ]
    assert rows["test-sdk"][:5] == ["test-sdk", "-", "0.9", "FAILED", "ds-test-broken"]
    assert rows["test-sdk"][5] == "import failed: ImportError: the vendor SDK is not installed"
    assert rows["opencv-camera"][1:5] == ["camera", rows["opencv-camera"][2], "loaded", "dualstage"]
    assert "Traceback" not in out
    loaded = sum(r[3] == "loaded" for r in rows.values())
    assert f"{len(rows) - 1} plugins: {loaded} loaded, {len(rows) - 1 - loaded} failed" in out


def test_verbose_shows_options_and_tracebacks(site, capsys):
    assert cli.main(["plugins", "--verbose"]) == 0
    out = capsys.readouterr().out
    lamp = out[out.index("test-lamp ") : out.index("test-sdk ")]
    assert "entry point: ds_test_lamp:PLUGIN" in lamp
    assert "colour      the lamp's colour" in lamp
    assert "brightness  how bright, 0 to 1" in lamp
    sdk = out[out.index("test-sdk ") :]
    assert "Traceback (most recent call last)" in sdk
    assert "ds_test_sdk.py" in sdk
    assert "ImportError: the vendor SDK is not installed" in sdk


def test_json_is_a_list_of_every_plugin(site, capsys):
    assert cli.main(["plugins", "--json"]) == 0
    records = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert records["test-lamp"] == {
        "name": "test-lamp",
        "kind": "laser",
        "version": "4.2",
        "loaded": True,
        "error": None,
        "distribution": "ds-test-lamp",
        "target": "ds_test_lamp:PLUGIN",
        "summary": "a lamp that pretends to be a laser",
        "options": {"colour": "the lamp's colour", "brightness": "how bright, 0 to 1"},
        "option_specs": {  # plain descriptions: no default, any value
            "colour": {"description": "the lamp's colour", "default": None, "choices": []},
            "brightness": {"description": "how bright, 0 to 1", "default": None, "choices": []},
        },
        "traceback": None,
    }
    sdk = records["test-sdk"]
    assert (sdk["loaded"], sdk["kind"], sdk["version"]) == (False, None, "0.9")
    assert sdk["error"] == "import failed: ImportError: the vendor SDK is not installed"
    assert "Traceback" in sdk["traceback"]
    assert records["opencv-camera"]["loaded"]
    assert {len(r) for r in records.values()} == {11}
    scene = records["virtual-stage"]["option_specs"]["scene"]
    assert scene["default"] == "glossy-sphere" and "still-life" in scene["choices"]
    assert records["virtual-stage"]["option_specs"]["realtime"]["choices"] == [False, True]


def test_verbose_shows_defaults_and_choices(capsys):
    assert cli.main(["plugins", "--verbose"]) == 0
    out = capsys.readouterr().out
    lines = {
        line.split()[0]: " ".join(line.split()[1:]) for line in out.splitlines() if line.startswith(" " * 6)
    }
    assert lines["scene"].startswith("the object in the sphere (default glossy-sphere; one of empty, diffuse")
    assert lines["seed"] == "integer seed of all simulated noise (default 0)"
    assert lines["realtime"].endswith("(default false; one of false, true)")
    assert lines["baudrate"] == "line speed, baud; the same for the galvo and the laser (default 115200)"


def test_the_installed_command_sees_plugins_on_pythonpath(site):
    path = os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": path}
    result = subprocess.run(
        [DUALSTAGE, "plugins", "--json"], capture_output=True, text=True, check=False, env=env
    )
    assert result.returncode == 0, result.stderr
    records = {r["name"]: r for r in json.loads(result.stdout)}
    assert records["test-lamp"]["loaded"]
    assert not records["test-sdk"]["loaded"]


def test_with_nothing_installed_it_says_so():
    assert format_table([]) == "no plugins installed (entry-point group dualstage.plugins)"


def test_help_lists_the_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "plugins" in capsys.readouterr().out


# -- how the command line reports errors from devices and the registry ------------------------------------


@pytest.fixture
def failing_command(monkeypatch):
    """A command ``fail`` that raises what the test gives it."""
    raised = []

    def register(subparsers):
        def fail(args):
            raise raised[0]

        subparsers.add_parser("fail").set_defaults(func=fail)

    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, SimpleNamespace(register=register)))
    return raised.append


@pytest.mark.parametrize(
    ("error", "status", "message"),
    [
        (
            DeviceTimeout("serial galvo on /dev/ttyUSB0", "move to (10, 20)", "no answer within 2 s"),
            cli.EXIT_DEVICE,
            "dualstage fail: error: serial galvo on /dev/ttyUSB0: move to (10, 20): no answer within 2 s",
        ),
        (
            PluginError("plugin 'x' is not installed (loaded plugins: none)"),
            cli.EXIT_BAD_INPUT,
            "dualstage fail: error: plugin 'x' is not installed (loaded plugins: none)",
        ),
    ],
)
def test_device_and_plugin_errors_are_one_line(failing_command, capsys, error, status, message):
    failing_command(error)
    assert cli.main(["fail"]) == status
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == message + "\n"


def test_a_device_failure_has_its_own_exit_status():
    assert cli.EXIT_DEVICE not in (0, cli.EXIT_BAD_INPUT)
