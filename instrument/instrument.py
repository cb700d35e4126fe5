"""An ``Instrument``: one galvo, one camera and one laser, and the description every dataset records."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

from .devices import DEFAULT_TIMEOUT, Camera, Galvo, Laser
from .sphere_contents import SphereContents


@dataclass
class Instrument:
    """The devices of one rig and what a dataset should record about them.

    ``description`` holds what the plugins that built it know (plugin names and versions, configuration,
    for the virtual stage its whole configuration and scene); ``describe()`` adds each device's own
    ``describe()`` and, where the software can move the object (``contents``: the virtual stage), what
    the sphere holds now.
    """

    galvo: Galvo
    camera: Camera
    laser: Laser
    description: dict[str, Any] = field(default_factory=dict)
    contents: SphereContents | None = None

    def devices(self) -> tuple[Galvo, Camera, Laser]:
        return (self.galvo, self.camera, self.laser)

    def connect(self, *, timeout: float = DEFAULT_TIMEOUT) -> None:
        """Connect every device; on a failure, close the ones already connected and re-raise."""
        done: list[Galvo | Camera | Laser] = []
        try:
            for device in self.devices():
                device.connect(timeout=timeout)
                done.append(device)
        except BaseException:
            for device in reversed(done):
                device.close()
            raise

    def close(self) -> None:
        """Close every device (laser first: never leave the beam on)."""
        for device in (self.laser, self.camera, self.galvo):
            device.close()

    def describe(self) -> dict[str, Any]:
        return {
            **self.description,
            **(self.contents.describe() if self.contents is not None else {}),
            "galvo": self.galvo.describe(),
            "camera": self.camera.describe(),
            "laser": self.laser.describe(),
        }

    def __enter__(self) -> Instrument:
        self.connect()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
