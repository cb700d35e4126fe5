"""A real pseudo-terminal with the emulated controller on its master side and the driver on its slave side."""

import pytest

from dualstage.plugins.serial_controller import connection
from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.galvo import SerialGalvo
from dualstage.plugins.serial_controller.laser import SerialLaser
from dualstage.plugins.serial_controller.pty_emulator import ControllerEmulator

#: Reply timeout in tests, seconds: a pty round trip takes well under a millisecond.
TIMEOUT = 0.3


@pytest.fixture(autouse=True)
def _no_link_left_open():
    yield
    assert not connection._LINKS, "a test left a controller connection open"


@pytest.fixture
def spec():
    """Fast mirrors, so that moves settle within a millisecond."""
    return ControllerSpec(slew_rate=2e7)


@pytest.fixture
def controller(spec):
    return EmulatedController(spec)


@pytest.fixture
def emulator(controller, tmp_path):
    """The emulator behind a stable link (as /dev/serial/by-id gives), stopped after the test."""
    with ControllerEmulator(controller, link=tmp_path / "ttyGALVO") as emu:
        yield emu


@pytest.fixture
def galvo(emulator):
    device = SerialGalvo(emulator.port, timeout=TIMEOUT)
    device.connect()
    yield device
    device.close()


@pytest.fixture
def laser(emulator):
    device = SerialLaser(emulator.port, timeout=TIMEOUT)
    device.connect()
    yield device
    device.close()
