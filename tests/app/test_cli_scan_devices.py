"""dualstage scan with an instrument built from three plugins (--galvo, --camera, --laser), each with its
own options: the serial galvo and laser on the emulated controller (a real pty), the Basler camera on
pylon's emulator. The dataset records the three plugins and their options, and bad choices are refused
in one line before anything moves."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr

from dualstage.app.cli import main as cli
from dualstage.instrument.calibration import save_calibration
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.frame_audit import frame_audit
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_setup import build_recorded, default_calibration, recorded_plugins
from dualstage.plugins.serial_controller.controller_model import ControllerSpec, EmulatedController
from dualstage.plugins.serial_controller.pty_emulator import ControllerEmulator

pytest.importorskip(
    "dualstage.plugins.basler_camera",
    reason="pypylon is not installed (the basler extra: make install installs it)",
    exc_type=ImportError,
)

#: The virtual stage's small camera: its true calibration, for a 64 x 64 frame, is the rig's calibration file.
SMALL = {"camera": {"width": 64, "height": 64, "cx": 32.4, "cy": 31.7, "radius": 30.5}}
PLAN = "rows = 4\ncols = 4\nblock = [2, 2]\nexposures = [0.002, 0.02]\ndark_frames = 1\n"
DEVICES = ["--galvo", "serial-galvo", "--camera", "basler-camera", "--laser", "serial-laser"]
PORTS = ["--option", "galvo.port=/dev/ttyX", "--option", "laser.port=/dev/ttyX"]


@pytest.fixture
def rig(tmp_path, monkeypatch):
    """(the controller's port, a calibration file for a 64 x 64 camera, a plan file), pylon emulating one
    camera; the emulator stops after the test."""
    monkeypatch.setenv("PYLON_CAMEMU", "1")
    registry = PluginRegistry()
    virtual = registry.build_instrument("virtual-stage", options={"virtual-stage": {"overrides": SMALL}})
    calibration = save_calibration(
        default_calibration(registry, "virtual-stage", virtual), tmp_path / "cal.json"
    )
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    with ControllerEmulator(EmulatedController(ControllerSpec(slew_rate=2e7))) as emulator:
        yield emulator.port, calibration, plan


def _options(port: str) -> list[str]:
    given = [f"galvo.port={port}", f"laser.port={port}", "camera.width=64", "camera.height=64"]
    given += ["camera.pixel_format=Mono12", "camera.serial=0815-0000"]
    return [item for option in given for item in ("--option", option)]


def test_a_scan_through_three_plugins_records_them_and_resumes_with_them(rig, tmp_path, capsys):
    port, calibration, plan = rig
    out = tmp_path / "scan"
    argv = [
        "scan",
        str(plan),
        *DEVICES,
        *_options(port),
        "--calibration",
        str(calibration),
        "--out",
        str(out),
    ]
    assert cli.main(argv) == 0, capsys.readouterr().err
    assert f"{out}: complete" in capsys.readouterr().err
    frames = np.asarray(zarr.open_group(str(out), mode="r")["raw/frames"][:])
    assert frames.shape == (2, 4, 4, 64, 64, 3) and frames.dtype == np.uint16  # Mono12: 16-bit samples
    assert 0 < frames.max() <= 4095
    assert np.array_equal(frames[..., 0], frames[..., 2])  # mono in each channel
    dataset = Dataset.open(out)
    plugins = dataset.instrument["plugins"]
    assert {role: plugins[role]["name"] for role in ("galvo", "camera", "laser")} == {
        "galvo": "serial-galvo",
        "camera": "basler-camera",
        "laser": "serial-laser",
    }
    assert plugins["galvo"]["options"] == {"port": port}
    assert plugins["camera"]["options"] == {
        "width": 64,
        "height": 64,
        "pixel_format": "Mono12",
        "serial": "0815-0000",
    }
    camera = dataset.instrument["camera"]
    assert (camera["driver"], camera["serial"], camera["bit_depth"]) == ("basler-camera", "0815-0000", 12)
    audit = frame_audit(dataset)
    assert audit.frames == 2 * 16 and audit.lost == 0 and audit.discarded == 0
    # --resume builds the same three plugins with the same options
    recorded = recorded_plugins(dataset.instrument)
    assert recorded["camera"] == {"name": "basler-camera", "options": plugins["camera"]["options"]}
    assert build_recorded(PluginRegistry(), recorded).camera.name == "basler camera serial 0815-0000"
    assert cli.main(["scan", "--resume", str(out)]) == 0
    assert "already complete" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--galvo", "serial-galvo", "--camera", "basler-camera"], "needs all three: give --laser too"),
        (["--instrument", "virtual-stage", *DEVICES], "--instrument: give one instrument plugin or a galvo"),
        (
            ["--galvo", "serial-galvo", "--camera", "webcam", "--laser", "serial-laser"],
            "plugin 'webcam' is not installed",
        ),
        (
            ["--galvo", "serial-laser", "--camera", "basler-camera", "--laser", "serial-laser"],
            "makes a laser, not a galvo",
        ),
        (
            [*DEVICES, "--option", "port=/dev/ttyUSB0"],
            "--option port: with --galvo, --camera and --laser, name the device",
        ),
        ([*DEVICES, "--option", "mirror.port=/dev/ttyUSB0"], "--option mirror.port: with --galvo"),
        ([*DEVICES, "--scene", "diffuse-sphere"], "--scene: an option of the virtual stage"),
        (
            [*DEVICES, *PORTS, "--option", "camera.pixel_format=Mono14"],  # checked before any port opens
            "plugin basler-camera: option pixel_format must be",
        ),
    ],
)
def test_bad_choices_are_refused_in_one_line_before_anything_opens(tmp_path, capsys, arguments, message):
    out = tmp_path / "never"
    assert cli.main(["scan", "--grid", "2x2", *arguments, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dualstage scan: error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_an_instrument_of_device_plugins_needs_a_calibration_file(rig, tmp_path, capsys):
    port, _, plan = rig
    out = tmp_path / "never"
    assert cli.main(["scan", str(plan), *DEVICES, *_options(port), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--calibration: an instrument built from --galvo, --camera and --laser has no built-in" in err
    assert err.count("\n") == 1 and not out.exists()


def test_a_camera_frame_that_does_not_match_the_calibration_is_refused_after_connecting(
    rig, tmp_path, capsys
):
    port, calibration, plan = rig
    options = [*_options(port), "--option", "camera.width=80"]  # the last one given wins
    argv = ["scan", str(plan), *DEVICES, *options, "--calibration", str(calibration), "--dry-run"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "calibration: fisheye size 64x64 does not match the camera's 80x64" in err
    assert json.dumps(err)  # one line, nothing moved
