"""Limits shared by all drivers, and the Instrument bundle's connect/close."""

from __future__ import annotations

import pytest

from dualstage.instrument.errors import DeviceDisconnected, OutOfLimits
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits


def test_galvo_limits() -> None:
    limits = GalvoLimits(-100, 100, -50, 50)
    assert limits.check("g", 100, -50) == (100, -50)
    assert limits.check("g", 3.0, 4) == (3, 4)
    with pytest.raises(OutOfLimits, match=r"g: move to \(101, 0\): x outside \[-100, 100\]"):
        limits.check("g", 101, 0)
    with pytest.raises(OutOfLimits, match="y outside"):
        limits.check("g", 0, -51)
    with pytest.raises(OutOfLimits, match="whole command unit"):
        limits.check("g", 0.5, 0)
    with pytest.raises(OutOfLimits, match="must be a number"):
        limits.check("g", True, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x_min must be an integer"):
        GalvoLimits(x_min=-40000)
    with pytest.raises(ValueError, match="minimum must not exceed"):
        GalvoLimits(10, 0)


def test_laser_and_camera_limits() -> None:
    assert LaserLimits(0.02).check("l", 0.02) == 0.02
    with pytest.raises(OutOfLimits, match=r"power must be in \[0, 0.02\] W"):
        LaserLimits(0.02).check("l", float("nan"))
    cam = CameraLimits(1e-5, 1.0, 1.0, 8.0)
    assert cam.check_exposure("c", 0.5) == 0.5 and cam.check_gain("c", 8) == 8.0
    with pytest.raises(OutOfLimits, match="exposure must be in"):
        cam.check_exposure("c", 0.0)
    with pytest.raises(OutOfLimits, match="gain must be in"):
        cam.check_gain("c", 9)


class _Device:
    def __init__(self, name: str, log: list[str], fail: bool = False) -> None:
        self.name, self.log, self.fail, self.connected = name, log, fail, False

    def connect(self, *, timeout: float = 1.0) -> None:
        if self.fail:
            raise DeviceDisconnected(self.name, "connect", "no answer")
        self.connected = True
        self.log.append(f"connect {self.name}")

    def close(self) -> None:
        self.connected = False
        self.log.append(f"close {self.name}")

    def describe(self) -> dict[str, str]:
        return {"model": self.name}


def test_instrument_connects_all_or_none_and_closes_the_laser_first() -> None:
    log: list[str] = []
    good = Instrument(_Device("galvo", log), _Device("camera", log), _Device("laser", log))  # type: ignore[arg-type]
    with good:
        assert good.describe()["camera"] == {"model": "camera"}
    assert log == [
        "connect galvo",
        "connect camera",
        "connect laser",
        "close laser",
        "close camera",
        "close galvo",
    ]
    log.clear()
    bad = Instrument(_Device("galvo", log), _Device("camera", log, fail=True), _Device("laser", log))  # type: ignore[arg-type]
    with pytest.raises(DeviceDisconnected, match="camera: connect: no answer"):
        bad.connect()
    assert log == ["connect galvo", "close galvo"]  # what had connected is closed again
