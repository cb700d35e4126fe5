"""A scan rig of the serial controller on the emulator and the virtual stage's camera (a helper, not a test).

``ControllerLitCamera`` is the virtual stage's camera looking at what the *emulated controller* does: before
each exposure the controller's mirror position and laser emission are put into the simulated rig, so a frame
taken after a reset (the laser off, the mirrors at 0, 0) is dark or wrong, as on the real rig, and a kept
one shows in a bit-for-bit comparison with an undisturbed scan.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from dualstage.instrument.devices import DEFAULT_TIMEOUT, Frame
from dualstage.instrument.instrument import Instrument
from dualstage.plugins.serial_controller.controller_model import EmulatedController
from dualstage.plugins.serial_controller.galvo import SerialGalvo
from dualstage.plugins.serial_controller.laser import SerialLaser
from dualstage.plugins.virtual_stage.devices import VirtualCamera


class ControllerLitCamera:
    """``camera`` (the virtual stage's), exposed to ``controller``'s mirrors and laser (see the module)."""

    def __init__(self, camera: VirtualCamera, controller: EmulatedController) -> None:
        self._camera = camera
        self._controller = controller

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        rig, controller = self._camera.rig, self._controller
        x, y = controller.position()
        with rig.lock:
            if (x, y) != rig.galvo_target:
                rig.move_count += 1  # the camera's noise stream counts frames since the mirrors moved
            rig.galvo_target = (x, y)
            rig.galvo_start = rig.galvo_position = (float(x), float(y))
            rig.move_started = rig.settled_at = rig.clock
            rig.waveform_times = np.zeros(0)
            rig.laser_enabled, rig.laser_power = controller.laser_on, controller.power
        return self._camera.grab(timeout=timeout)


def on_emulator(
    virtual: Instrument, port: str, controller: EmulatedController, *, timeout: float
) -> Instrument:
    """``virtual``'s camera (connected) with the serial galvo and laser on ``port`` (connected here)."""
    assert isinstance(virtual.camera, VirtualCamera)
    galvo = SerialGalvo(port, timeout=timeout)
    laser = SerialLaser(port, timeout=timeout)
    rig = dataclasses.replace(
        virtual, galvo=galvo, laser=laser, camera=ControllerLitCamera(virtual.camera, controller)
    )
    galvo.connect()
    laser.connect()
    return rig
