"""Scans through the runner on real drivers against emulators: the serial galvo and laser on the emulated
controller (a pty), the Basler camera on pylon's emulator. A frame lost on the way is taken again, and the
dataset's audit counts it; with the hardware trigger, each pulse of the controller's trigger output starts
one exposure.

pylon's emulator has no input line to wire the controller's trigger output to: a thread stands in for the
wire, watching the emulated controller's trigger count and giving the camera one pulse
(``emulator.pulse``) for each. The emulator takes about 12 ms a frame, so the plan's dwell (1.25 x the
exposure + 1 ms) is kept above that with exposures of 20 ms and more.
"""

from __future__ import annotations

import threading
import time

import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.frame_audit import frame_audit
from dualstage.instrument.registry import PluginRegistry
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

SMALL = {"camera": {"width": 64, "height": 64, "cx": 32.4, "cy": 31.7, "radius": 30.5}}


@pytest.fixture
def controller():
    return EmulatedController(ControllerSpec(slew_rate=2e7))


@pytest.fixture
def rig(tmp_path, monkeypatch, controller):
    """``rig(**plan)`` -> (instrument, connected; plan; dataset; calibration): the three plugins on the
    emulators, a new dataset of ``plan`` (4 x 4 points in 2 x 2 blocks unless given)."""
    monkeypatch.setenv(camemu.CAMEMU, "1")
    registry = PluginRegistry()
    virtual = registry.build_instrument("virtual-stage", options={"virtual-stage": {"overrides": SMALL}})
    calibration = calibration_from_dict(default_calibration(registry, "virtual-stage", virtual).to_dict())
    built = []
    with ControllerEmulator(controller) as controller_emulator:
        port = controller_emulator.port

        def make(**plan_fields):
            plan = plan_from_dict({"rows": 4, "cols": 4, "block": [2, 2], "dark_frames": 1, **plan_fields})
            options = {
                "serial-galvo": {"port": port},
                "serial-laser": {"port": port},
                "basler-camera": {"width": 64, "height": 64, "pixel_format": "Mono12"},
            }
            instrument = registry.build_instrument(
                galvo="serial-galvo", camera="basler-camera", laser="serial-laser", options=options
            )
            instrument.connect()
            built.append(instrument)
            setup = create_scan_dataset(
                tmp_path / "scan", plan, instrument, calibration, instrument_name=None, options={}
            )
            return instrument, plan, setup.dataset, calibration

        yield make
        for instrument in built:
            instrument.close()


def _run(instrument, plan, dataset, calibration, listener=None):
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listener)
    runner.start()
    deadline = time.monotonic() + 60
    while runner.wait(0.05).active and time.monotonic() < deadline:
        pass
    assert runner.state is RunState.DONE, (runner.state, runner.message, runner.error)
    return Dataset.open(dataset.path)


def test_a_frame_lost_in_a_software_triggered_scan_is_grabbed_again_and_counted(rig):
    instrument, plan, dataset, calibration = rig(exposures=[0.002, 0.02])
    taken = {"n": 0}

    def listen(event: RunEvent) -> None:
        if event.frame is not None:
            taken["n"] += 1
            if taken["n"] == 7:
                camemu.lose_next_frame(instrument.camera)  # the next grab's frame arrives incomplete

    done = _run(instrument, plan, dataset, calibration, listen)
    audit = frame_audit(done)
    assert audit.frames == 2 * 16 and audit.lost == 1 and audit.regrabbed == 1
    assert instrument.camera.frames_lost == 1


def test_a_hardware_triggered_scan_takes_one_frame_per_pulse_and_a_lost_one_again_by_software(
    rig, controller
):
    instrument, plan, dataset, calibration = rig(
        exposures=[0.02, 0.04], trigger="hardware", grab_timeout_s=0.25
    )
    camera = instrument.camera
    pulses = {"given": 0, "lose_at": 6}
    stop = threading.Event()

    def wire() -> None:
        seen = controller.triggers
        while not stop.is_set():
            now = controller.triggers
            for _ in range(now - seen):
                pulses["given"] += 1
                if pulses["given"] == pulses["lose_at"]:
                    camemu.lose_next_frame(camera)
                camemu.pulse(camera)
            seen = now
            time.sleep(0.0005)

    thread = threading.Thread(target=wire, name="trigger wire", daemon=True)
    thread.start()
    try:
        done = _run(instrument, plan, dataset, calibration)
    finally:
        stop.set()
        thread.join(5)
    assert pulses["given"] == 2 * 16  # one pulse per point of each exposure's waveforms
    audit = frame_audit(done)
    assert audit.frames == 2 * 16 and audit.lost == 1 and audit.regrabbed == 1  # taken again by software
    assert camera.frames_lost == 1
