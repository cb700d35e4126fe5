"""A whole scan through the real drivers on emulators, processed and relit, against the same scan on the
virtual stage: the serial galvo and laser drive the emulated controller on a pty, the Basler driver grabs
from pylon's emulator, and each frame the emulated camera serves is the virtual stage's optics rendered for
where the emulated controller says the mirrors point, with the laser as the controller says it is.

**How a frame is served.** pylon's emulator has no hook that runs as it makes a frame, and it reads its
image file when grabbing starts (a file rewritten while it grabs is not read again: it serves the old one).
So ``OpticsServedCamera`` wraps the Basler driver: before each grab (the software trigger) it asks the
emulated controller for its read-back position, laser emission and power, renders the virtual stage's
frame there (``Optics.frame_radiance`` and its ``Sensor.expose``: the fisheye, vignetting, shot and read
noise, black level, clip) at the exposure and gain the camera read back, writes it to a new file, and
points the emulator's ``ImageFilename`` at it (``emulator.serve_images``, which restarts grabbing; the
driver's frame numbers go on). The runner, the driver's trigger, frame counting and conversion, and the
dataset all run as in a real scan; only the photons come from the simulation.

**Why Mono12.** The virtual sensor gives 12-bit linear samples. The emulator serves a 16-bit PNG to a
Mono12 camera as its top 12 bits, so a frame written as ``samples << 4`` arrives bit for bit, and the
comparison has no quantisation of its own. RGB8 would cut the samples to 8 bits and a Bayer format would
be demosaiced (bilinear, across a spot a few pixels wide): errors far above the noise that say nothing of
the drivers. A mono camera sees one band: the green channel is served, and the green channel compared
(processing and relighting treat channels apart: HDR, flat field, ``L - rho L_avg``, ``k``).

**The tolerance** comes from the noise: the relative L2 difference between two virtual-stage scans that
differ only in their noise seed (the served frames draw their noise from a third seed), times
``NOISE_MARGIN``, the spread of that figure between draws as measured. A negative control
serves each frame for the point the mirrors just left (one frame late, the bug such a harness could have)
and must fail by far.

**What the emulator cannot do** is tested elsewhere with stand-ins (test_basler_scan.py): a trigger line
driven by the controller (a thread gives one emulator pulse per controller trigger) and a frame lost on
the way (the emulator's failed buffer). This scan is software-triggered and loses nothing.

Approximated: the served frames are rendered at the controller's integer read-back, where the virtual
stage's own galvo adds its repeatability jitter (0.3 units rms; its share is inside the noise figure);
the emulator does not wait for the exposure, so timing is not compared.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.devices import DEFAULT_TIMEOUT, Frame
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.field_kernel import field_array
from dualstage.instrument.frame_audit import frame_audit
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.relight_dataset import relight_dataset
from dualstage.instrument.scan_plan import plan_from_dict
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.instrument.scan_setup import create_scan_dataset, default_calibration
from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.pty_emulator import ControllerEmulator

pytest.importorskip(
    "dualstage.plugins.basler_camera",
    reason="pypylon is not installed (the basler extra: make install installs it)",
    exc_type=ImportError,
)

from dualstage.plugins.basler_camera import emulator as camemu
from dualstage.plugins.virtual_stage.simulated_rig import Optics

SIZE = 64
CAMERA = {"width": SIZE, "height": SIZE, "cx": 32.4, "cy": 31.7, "radius": 30.5}
PLAN = {
    "rows": 4,
    "cols": 4,
    "block": [2, 2],
    "exposures": [2e-5, 2e-3],
    "dark_frames": 1,
    "region": {"x_min": -16000, "x_max": 16000, "y_min": -16000, "y_max": 16000},
}
GREEN = 1
#: Seeds of the noise: the reference scan, the second virtual scan (the noise level), the served frames.
REFERENCE_SEED, SECOND_SEED, SERVED_SEED = 0, 1, 2
#: The relative L2 difference of two noise draws is itself a random number, and it has few degrees of
#: freedom (the one dark frame per exposure is common to every scan point; the brightest texels weigh
#: most). Measured over ten draws against the reference (five virtual seeds, five served seeds), it spread
#: from 0.0034 to 0.0105 for the relit image and from 0.0108 to 0.0150 for the field: the largest virtual
#: draw is 1.5 times the smallest, so a tolerance of 1.5 times any one draw holds every draw seen.
NOISE_MARGIN = 1.5
ENVIRONMENT = "builtin:studio"


class OpticsServedCamera:
    """The Basler driver, with the emulator serving the virtual stage's frame for where the emulated
    controller's mirrors point before each grab (see the module docstring). ``late`` serves the frame of
    the position the mirrors held before their last move instead (the negative control)."""

    def __init__(
        self,
        camera: Any,
        controller: EmulatedController,
        optics: Optics,
        folder: Path,
        *,
        seed: int,
        late: bool,
    ) -> None:
        self._camera = camera
        self._controller = controller
        self._optics = optics
        self._folder = folder
        self._seed = seed
        self._late = late
        self.positions: list[tuple[int, int]] = [(0, 0)]  # distinct positions, in the order reached
        self.served = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)

    def grab(self, *, timeout: float = DEFAULT_TIMEOUT) -> Frame:
        controller, camera = self._controller, self._camera
        position = controller.position()
        if position != self.positions[-1]:
            self.positions.append(position)
        where = self.positions[-2] if self._late and len(self.positions) > 1 else position
        on = controller.laser_on and controller.interlock_closed
        watts = float(controller.power) if on else 0.0
        radiance = self._optics.frame_radiance((float(where[0]), float(where[1])), watts)
        rng = np.random.default_rng([self._seed, self.served])
        image, _ = self._optics.sensor.expose(radiance, camera.exposure, camera.gain, rng)
        path = self._folder / f"frame-{self.served:04d}.png"
        assert cv2.imwrite(str(path), np.ascontiguousarray(image[..., GREEN] << 4))  # Mono12: the top 12 bits
        camemu.serve_images(camera, path)
        self.served += 1
        frame = camera.grab(timeout=timeout)
        np.testing.assert_array_equal(frame.image[..., 0], image[..., GREEN])  # served bit for bit
        return frame


def _run(instrument, plan, dataset, calibration) -> Dataset:
    runner = ScanRunner(instrument, plan, dataset, calibration)
    runner.start()
    deadline = time.monotonic() + 60
    while runner.wait(0.05).active and time.monotonic() < deadline:
        pass
    assert runner.state is RunState.DONE, (runner.state, runner.message, runner.error)
    return Dataset.open(dataset.path)


@dataclasses.dataclass(frozen=True)
class Scanned:
    """A scan's dataset, its image relit under ``ENVIRONMENT`` (R, C) and its field (R, C, texels), green."""

    dataset: Dataset
    relit: np.ndarray
    field: np.ndarray


def _relative_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture
def stage(tmp_path, monkeypatch):
    """``stage(kind, seed, late=False)`` -> ``Scanned``: the plan's scan on the virtual stage (``kind``
    "virtual") or through the drivers on the emulators ("emulators"), processed and relit."""
    monkeypatch.setenv(camemu.CAMEMU, "1")
    registry = PluginRegistry()
    plan = plan_from_dict(PLAN)

    def virtual(seed: int):
        overrides = {"camera": CAMERA, "seed": seed}
        return registry.build_instrument("virtual-stage", options={"virtual-stage": {"overrides": overrides}})

    truth = virtual(REFERENCE_SEED)
    calibration = calibration_from_dict(default_calibration(registry, "virtual-stage", truth).to_dict())
    optics = truth.camera.rig.optics
    closing: list[Any] = []

    def scan(kind: str, seed: int, *, late: bool = False):
        out = tmp_path / f"{kind}-{seed}-{'late' if late else 'served'}"
        if kind == "virtual":
            instrument = virtual(seed)
            instrument.connect()
            closing.append(instrument.close)
            served = None
        else:
            controller = EmulatedController(ControllerSpec(slew_rate=2e7))
            emulator = ControllerEmulator(controller).__enter__()
            closing.append(lambda: emulator.__exit__(None, None, None))
            options = {
                "serial-galvo": {"port": emulator.port},
                "serial-laser": {"port": emulator.port},
                "basler-camera": {"width": SIZE, "height": SIZE, "pixel_format": "Mono12"},
            }
            drivers = registry.build_instrument(
                galvo="serial-galvo", camera="basler-camera", laser="serial-laser", options=options
            )
            drivers.connect()
            closing.append(drivers.close)
            (folder := out.with_name(out.name + "-frames")).mkdir()
            served = OpticsServedCamera(drivers.camera, controller, optics, folder, seed=seed, late=late)
            instrument = dataclasses.replace(drivers, camera=served)
        setup = create_scan_dataset(out, plan, instrument, calibration, instrument_name=None, options={})
        done = _run(instrument, plan, setup.dataset, calibration)
        audit = frame_audit(done)
        assert audit.frames == len(plan.exposures) * plan.rows * plan.cols and audit.lost == 0
        if served is not None:
            assert served.served == audit.frames + len(plan.exposures) * plan.dark_frames
            # the frames were rendered where the controller put the mirrors: at every point of the plan
            points = {(int(x), int(y)) for x, y in plan.commands().reshape(-1, 2)}
            assert set(served.positions) - {(0, 0)} == points
        process_dataset(out)
        relit = relight_dataset(out, ENVIRONMENT)[..., GREEN]
        field = np.asarray(field_array(str(out), "reflectance")[..., GREEN], dtype=np.float64)
        return Scanned(done, relit, field)

    yield scan
    for close in reversed(closing):
        close()


def test_a_scan_through_the_drivers_on_emulators_matches_the_virtual_stage_within_its_noise(stage):
    started = time.monotonic()
    reference = stage("virtual", REFERENCE_SEED)
    second = stage("virtual", SECOND_SEED)
    emulated = stage("emulators", SERVED_SEED)
    late = stage("emulators", SERVED_SEED, late=True)
    assert emulated.dataset.instrument["camera"]["driver"] == "basler-camera"
    report = []
    for what in ("relit", "field"):
        noise = _relative_l2(getattr(second, what), getattr(reference, what))
        error = _relative_l2(getattr(emulated, what), getattr(reference, what))
        wrong = _relative_l2(getattr(late, what), getattr(reference, what))
        tolerance = NOISE_MARGIN * noise
        report.append(
            f"{what}: emulators {error:.3g}, tolerance {tolerance:.3g}, one position late {wrong:.3g}"
        )
        assert noise > 0 and error <= tolerance, report[-1]
        assert wrong > 10 * tolerance, report[-1]
    print("; ".join(report), f"({time.monotonic() - started:.1f} s)")
