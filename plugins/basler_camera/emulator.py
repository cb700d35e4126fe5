"""pylon's camera emulator, to try the Basler driver without a camera, and its hooks for tests.

With the environment variable ``PYLON_CAMEMU=N`` pylon lists N emulated cameras, serial numbers
``0815-0000``, ``0815-0001``, ...: they open, take the features a real camera has (pixel formats, exposure,
gain, black level, region, trigger sources), and grab test images or image files (``serve_images``).
pylon reads the variable on every enumeration, so setting it before ``connect`` is enough.

The hooks do to an emulated camera what happens to a real one: ``pulse`` stands in for the galvo
controller's trigger pulse on the wired line (the emulator has no input lines to drive), ``lose_next_frame``
makes the next frame arrive incomplete (the emulator's ``ForceFailedBuffer``, as a frame corrupted in
transport), ``remove`` is pylon's notice that the camera was unplugged (its ``FirePnPCallback``).

Not runtime code: nothing in dualstage imports this module.
"""

from __future__ import annotations

import os
from pathlib import Path

from pypylon import pylon

from .driver import BaslerCamera

#: The environment variable that makes pylon list emulated cameras.
CAMEMU = "PYLON_CAMEMU"

#: The serial number of the first emulated camera; the k-th is 0815-000k.
FIRST_SERIAL = "0815-0000"


def enable(count: int = 1) -> None:
    """Make pylon list ``count`` emulated cameras from its next enumeration on (0: none)."""
    if count < 0:
        raise ValueError(f"{CAMEMU}: a number of cameras, 0 or more, got {count}")
    os.environ[CAMEMU] = str(count)


def _open(camera: BaslerCamera) -> pylon.InstantCamera:
    instant = camera.instant_camera
    if instant is None:
        raise RuntimeError(f"{camera.name}: connect it first")
    if instant.GetDeviceInfo().GetDeviceClass() != "BaslerCamEmu":
        raise RuntimeError(f"{camera.name} is a real camera, not pylon's emulator")
    return instant


def serve_images(camera: BaslerCamera, path: Path | None) -> None:
    """Serve frames from the image file ``path`` (or each file of a folder in turn) instead of the
    emulator's test pattern; None goes back to the test pattern (Testimage1). Colour files are mosaiced for
    Bayer formats and converted for mono ones; 8-bit samples are shifted up for deeper formats (x16 for
    Mono12). The file can only change while the camera is not grabbing: grabbing restarts, through the
    driver, so that its frame numbers go on."""
    instant = _open(camera)
    if instant.IsGrabbing():
        instant.StopGrabbing()
    if path is None:
        instant.ImageFileMode.SetValue("Off")
        instant.TestImageSelector.SetValue("Testimage1")
    else:
        instant.TestImageSelector.SetValue("Off")
        instant.ImageFilename.SetValue(str(path))
        instant.ImageFileMode.SetValue("On")
    camera.set_trigger(camera.trigger_mode)


def pulse(camera: BaslerCamera) -> None:
    """One trigger pulse for a camera on the hardware trigger: the line's source is switched to the
    software command, which the emulator can execute, and the command given once."""
    instant = _open(camera)
    if instant.TriggerSource.GetValue() != "Software":
        instant.TriggerSource.SetValue("Software")
    if not instant.WaitForFrameTriggerReady(1000, pylon.TimeoutHandling_Return):
        raise RuntimeError(f"{camera.name}: not ready for a trigger")
    instant.ExecuteSoftwareTrigger()


def lose_next_frame(camera: BaslerCamera) -> None:
    """Make the emulator deliver the next frame incomplete (a failed buffer)."""
    instant = _open(camera)
    instant.ForceFailedBufferCount.SetValue(1)
    instant.ForceFailedBuffer.Execute()


def remove(camera: BaslerCamera) -> None:
    """pylon's notice that the camera was removed, as when its cable is pulled."""
    _open(camera).FirePnPCallback.Execute()
