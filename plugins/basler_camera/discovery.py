"""Finding the camera to open: by serial number, by the user-defined name set in pylon Viewer
(``DeviceUserID``), or by its place in pylon's enumeration, and opening it within a timeout.

pylon enumerates cameras on every call, so a camera plugged in (or, with ``PYLON_CAMEMU=N``, an emulated
one) is found without restarting the application.

"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pypylon import genicam, pylon

from dualstage.instrument.errors import DeviceDisconnected, DeviceTimeout


@dataclass(frozen=True)
class Selector:
    """Which camera: ``serial`` or ``user_name`` when given (at most one of them), else the ``index``-th
    camera pylon lists (0 is the first)."""

    serial: str | None = None
    user_name: str | None = None
    index: int = 0

    def __post_init__(self) -> None:
        if self.serial is not None and self.user_name is not None:
            raise ValueError("give the serial number or the user-defined name of the camera, not both")
        if self.index < 0:
            raise ValueError(f"a camera index is 0 or more, got {self.index}")

    def text(self) -> str:
        """The selector as the operator gave it: ``serial 40012345``, ``'fisheye'``, ``index 0``."""
        if self.serial is not None:
            return f"serial {self.serial}"
        if self.user_name is not None:
            return repr(self.user_name)
        return f"index {self.index}"


def listing(devices: Sequence[Any]) -> str:
    """The cameras found, for a message: ``0815-0000 (Emulation), 40012345 'fisheye' (acA1440-220um)``."""
    if not devices:
        return "no camera found (is it connected and powered? for the emulator, set PYLON_CAMEMU=1)"
    shown = []
    for device in devices:
        name = device.GetUserDefinedName()
        label = f" {name!r}" if name else ""
        shown.append(f"{device.GetSerialNumber()}{label} ({device.GetModelName()})")
    return "found: " + ", ".join(shown)


def release(camera: Any) -> None:
    """Close ``camera`` (not grabbing) and release its device; pylon's errors from a removed camera are
    ignored, the device is released all the same."""
    try:
        camera.Close()
    except genicam.GenericException:
        pass
    finally:
        camera.DestroyDevice()


def choose(devices: Sequence[Any], selector: Selector, device: str) -> Any:
    """The ``pylon.DeviceInfo`` among ``devices`` that ``selector`` names; ``DeviceDisconnected`` naming
    what was found when none (or, for a user-defined name, more than one) matches."""
    if selector.serial is not None:
        matches = [d for d in devices if d.GetSerialNumber() == selector.serial]
    elif selector.user_name is not None:
        matches = [d for d in devices if d.GetUserDefinedName() == selector.user_name]
    else:
        matches = list(devices[selector.index : selector.index + 1])
    if len(matches) == 1:
        return matches[0]
    if matches:
        reason = f"{len(matches)} cameras are named {selector.user_name!r}: open one by its serial number"
    else:
        reason = f"no camera with {selector.text()}; {listing(devices)}"
    raise DeviceDisconnected(device, "connect", reason)


def open_camera(selector: Selector, device: str, timeout: float) -> Any:
    """Enumerate, choose and open the camera (a ``pylon.InstantCamera``) within ``timeout`` seconds.

    Opening runs in a worker thread, as a camera on a network can take seconds to answer; one that opens
    after the caller gave up is closed there. ``DeviceTimeout`` or ``DeviceDisconnected`` otherwise."""
    outcome: dict[str, Any] = {}
    lock = threading.Lock()
    done = threading.Event()

    def work() -> None:
        try:
            factory = pylon.TlFactory.GetInstance()
            info = choose(factory.EnumerateDevices(), selector, device)
            camera = pylon.InstantCamera(factory.CreateDevice(info))
            try:
                camera.Open()
            except BaseException:
                release(camera)
                raise
        except Exception as exc:  # handed to the caller below
            outcome["error"] = exc
            done.set()
            return
        with lock:
            if outcome.get("abandoned"):
                release(camera)
                return
            outcome["camera"] = camera
            done.set()

    threading.Thread(target=work, name=f"{device}: connect", daemon=True).start()
    if not done.wait(max(timeout, 0.0)):
        with lock:
            if not done.is_set():
                outcome["abandoned"] = True
                raise DeviceTimeout(device, "connect", f"the camera did not open within {timeout:g} s")
    error = outcome.get("error")
    if isinstance(error, DeviceDisconnected):
        raise error
    if error is not None:
        raise DeviceDisconnected(device, "connect", f"cannot open the camera: {error}") from error
    return outcome["camera"]
