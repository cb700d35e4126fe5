"""``dualstage calibrate`` on a perturbed virtual stage with its default scene (the glossy sphere, which
calibrate takes out and puts back): the file it writes recovers the truth and a scan uses it."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np

from dualstage.instrument.calibration import calibration_from_dict, load_calibration
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing.laser_frame_fit import ray_errors_deg

OVERRIDES = {
    "camera": {"cx": 195.1, "cy": 189.9, "roll_deg": 2.5},
    "galvo": {"yaw_deg": 1.2, "gain_x_deg": 12.4},
}
SCAN = np.array([(x, y) for y in np.linspace(-12000, 12000, 9) for x in np.linspace(-12000, 12000, 9)])


def _dualstage(*args):
    return subprocess.run(
        [sys.executable, "-m", "dualstage.app.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_calibrate_writes_a_file_that_recovers_the_stage_and_scans_use_it(tmp_path):
    out = tmp_path / "rig.json"
    options = ["--option", f"overrides={json.dumps(OVERRIDES)}"]
    done = _dualstage("calibrate", *options, "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "holds the object (the glossy-sphere scene's object): taking it out" in done.stderr
    assert done.stderr.index("taking it out") < done.stderr.index("[1/4] dark ...")
    assert "the object is back in the sphere" in done.stderr
    assert "fail:" not in done.stderr and done.stderr.count("pass:") == 7, done.stderr
    assert re.search(r"\[3/4\] laser_frame: 2[0-9]{2} of 225 spots fitted", done.stderr), done.stderr
    assert "[4/4] sphere: albedo" in done.stderr
    measured = load_calibration(out)
    truth = calibration_from_dict(calibration_for(build_virtual_stage(stage_config(OVERRIDES))))
    assert np.hypot(measured.fisheye.cx - truth.fisheye.cx, measured.fisheye.cy - truth.fisheye.cy) < 0.2
    assert abs(measured.fisheye.roll_deg - truth.fisheye.roll_deg) < 0.1
    rays = ray_errors_deg(measured.scanner(), truth.scanner(), SCAN)
    assert np.sqrt(np.mean(rays.direction_deg**2)) < 0.05 and rays.direction_deg.max() < 0.1
    scan = _dualstage("scan", *options, "--grid", "2x2", "--calibration", str(out), "--dry-run")
    assert scan.returncode == 0, scan.stderr


def test_calibrate_refuses_what_it_cannot_write_in_one_line(tmp_path):
    done = _dualstage("calibrate", "--out", str(tmp_path / "rig.toml"))
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "written as .json" in done.stderr
    done = _dualstage("calibrate", "--out", str(tmp_path / "missing" / "rig.json"))
    assert done.returncode == 2 and "does not exist" in done.stderr
