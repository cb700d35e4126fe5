"""The serial-galvo and serial-laser plugins: declarations, option checks, devices built by the registry."""

from importlib import metadata

import pytest

from dualstage.instrument.devices import Galvo, Laser
from dualstage.instrument.plugin import PluginKind, PluginSpec
from dualstage.instrument.registry import PluginRegistry
from dualstage.plugins.serial_controller.galvo import SerialGalvo
from dualstage.plugins.serial_controller.laser import SerialLaser
from dualstage.plugins.serial_controller.plugin import GALVO_PLUGIN, LASER_PLUGIN


def test_declarations():
    assert isinstance(GALVO_PLUGIN, PluginSpec)
    assert (GALVO_PLUGIN.name, GALVO_PLUGIN.kind) == ("serial-galvo", PluginKind.GALVO)
    assert (LASER_PLUGIN.name, LASER_PLUGIN.kind) == ("serial-laser", PluginKind.LASER)
    for spec in (GALVO_PLUGIN, LASER_PLUGIN):
        assert spec.version == metadata.version("dualstage")
        assert spec.summary
        assert {"port", "baudrate", "timeout"} <= set(spec.options)
        assert "required" in spec.options["port"]
    assert {"x_min", "x_max", "y_min", "y_max"} <= set(GALVO_PLUGIN.options)
    assert "max_power" in LASER_PLUGIN.options


def test_created_devices_are_galvo_and_laser_and_open_nothing(tmp_path):
    port = str(tmp_path / "nothing-here")
    galvo = GALVO_PLUGIN.create({"port": port})
    laser = LASER_PLUGIN.create({"port": port, "max_power": 0.3})
    assert isinstance(galvo, Galvo)
    assert isinstance(laser, Laser)
    assert not galvo.connected
    assert not laser.connected
    assert laser.limits.max_power == 0.3
    galvo.close()
    laser.close()


def test_text_options_from_the_command_line():
    galvo = GALVO_PLUGIN.create(
        {"port": "/dev/ttyUSB0", "baudrate": "9600", "timeout": "0.5", "x_max": "1000"}
    )
    assert isinstance(galvo, SerialGalvo)
    info = galvo.describe()
    assert info["baudrate"] == 9600
    assert info["limits"]["x_max"] == 1000
    laser = LASER_PLUGIN.create({"port": "/dev/ttyUSB0", "max_power": "0.25"})
    assert isinstance(laser, SerialLaser)
    assert laser.limits.max_power == 0.25


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({}, "option port is required"),
        ({"port": ""}, "option port is required"),
        ({"port": 3}, "option port is required"),
        ({"port": "/dev/x", "prot": "/dev/y"}, "unknown option prot"),
        ({"port": "/dev/x", "baudrate": "fast"}, "option baudrate must be an integer"),
        ({"port": "/dev/x", "baudrate": 0}, r"option baudrate must be in \[50, "),
        ({"port": "/dev/x", "baudrate": True}, "option baudrate must be an integer"),
        ({"port": "/dev/x", "timeout": "-1"}, "option timeout must be a positive"),
        ({"port": "/dev/x", "timeout": "soon"}, "option timeout must be a number"),
        ({"port": "/dev/x", "x_min": 40000}, r"option x_min must be in \[-32768, 32767\]"),
        ({"port": "/dev/x", "x_min": 10, "x_max": 5}, "options x_min..y_max: .* must not exceed"),
        ({"port": "/dev/x", "y_max": 1.5}, "option y_max must be an integer"),
    ],
)
def test_galvo_option_errors_name_the_option(options, message):
    with pytest.raises(ValueError, match=f"plugin serial-galvo: {message}"):
        GALVO_PLUGIN.create(options)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"port": "/dev/x", "max_power": "0"}, "option max_power must be a positive"),
        ({"port": "/dev/x", "max_power": "lots"}, "option max_power must be a number"),
        ({"port": "/dev/x", "x_max": 3}, "unknown option x_max"),
    ],
)
def test_laser_option_errors_name_the_option(options, message):
    with pytest.raises(ValueError, match=f"plugin serial-laser: {message}"):
        LASER_PLUGIN.create(options)


def test_registry_finds_both_and_they_drive_the_emulator(emulator, controller):
    registry = PluginRegistry()
    assert "serial-galvo" in registry.names(PluginKind.GALVO)
    assert "serial-laser" in registry.names(PluginKind.LASER)
    galvo = registry.create_device("serial-galvo", PluginKind.GALVO, {"port": emulator.port, "timeout": 0.3})
    laser = registry.create_device("serial-laser", PluginKind.LASER, {"port": emulator.port, "timeout": 0.3})
    galvo.connect()
    laser.connect()
    try:
        galvo.move(100, 200)
        galvo.wait_settled()
        assert galvo.position() == (100, 200)
        laser.set_power(0.1)
        assert controller.power == pytest.approx(0.1)
    finally:
        laser.close()
        galvo.close()
