"""The 8-bit camera path: the calibration's response step on perturbed virtual stages, the later steps
through the response it measures, and ``camera.response`` in the calibration file.

The virtual 8-bit sensor writes ``z = round(255 (e / full_well)^(1 / gamma))``, so its true inverse response
(1 at code 128) is ``(z / 128)^gamma`` (``true_calibration``). A recovered ``ln f^-1`` can be off, at code
``z``, by the rounding bound of tests/processing/test_response.py, ``2 (hb(z) + hb(128))`` with the half
code ``hb(z) = gamma / (2 z)``, plus the shot noise of the electrons that make that code, of relative size
``1 / sqrt(n(z))`` with ``n(z) = full_well (z / 255)^gamma``: at the dark end a code is a few electrons
wide and the sweep's samples of it scatter by that much.
"""

from __future__ import annotations

import copy
import functools
import json

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict, load_calibration, save_calibration
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.response_sweep import DARK_CODE, answer_with, sweep_range
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for
from dualstage.processing.errors import InputError
from dualstage.processing.laser_frame_fit import ray_errors_deg

from .test_calibration_procedure import SCAN, _perturbed

CODES = np.arange(10, 246)  # mid codes: the ends carry little weight and a code there is wide
FULL_WELL_E = 20000.0  # resources/config/virtual_stage.toml


def _eight_bit(gamma: float) -> dict:
    return {"bit_depth": 8, "black_level_dn": 0, "response_gamma": gamma}


def _nominal(gamma: float):
    """The stage's design calibration for an 8-bit camera, before any response was measured."""
    data = calibration_for(build_virtual_stage(stage_config({"scene": "empty", "camera": _eight_bit(gamma)})))
    data["camera"]["response"] = []
    return calibration_from_dict(data)


def _stage(gamma: float, seed: int):
    config = _perturbed(seed)
    config["camera"].update(_eight_bit(gamma))
    return build_virtual_stage(stage_config(config))


def _tolerance(gamma: float) -> np.ndarray:
    half_code = gamma / (2.0 * CODES)
    shot = 1.0 / np.sqrt(FULL_WELL_E * (CODES / 255.0) ** gamma)
    return 2.0 * (half_code + gamma / 256.0) + shot


@pytest.mark.parametrize("gamma", [1.8, 2.6])
def test_the_response_step_recovers_the_true_response(gamma):
    instrument = _stage(gamma, seed=1)
    truth = np.asarray(calibration_for(instrument)["camera"]["response"])
    instrument.connect()
    try:
        run = CalibrationRun(instrument, _nominal(gamma))
        run.run_step("dark")
        result = run.run_step("response")
    finally:
        instrument.close()
    response = np.asarray(result.values["response"])
    assert response.shape == (256, 3) and result.values["bit_depth"] == 8
    np.testing.assert_allclose(response[128], 1.0, rtol=1e-6)
    assert np.all(np.diff(response, axis=0) >= 0)
    error = np.abs(np.log(response[CODES] / truth[CODES]))
    share = np.max(error / _tolerance(gamma)[:, None])
    print(
        f"gamma {gamma}: |ln error| max {error.max():.4f}, codes 64-192 {error[54:183].max():.4f}, "
        f"worst share of the bound {share:.2f}; {result.lines}"
    )
    # Measured: at most 0.043 (gamma 1.8) and 0.23 (gamma 2.6, at code 13), 0.18 and 0.42 of the bound;
    # codes 64-192 within 0.011.
    assert np.all(error <= _tolerance(gamma)[:, None])
    assert result.figures["codes_seen"] == 1.0 and result.figures["codes_raised"] == 0
    # The sweep linearised through the response: per code within 0.3-0.8 % rms (measured).
    assert result.figures["linearity_rms_rel"] < 0.015
    assert result.residuals is not None and result.residuals.shape == (256,)


def test_an_eight_bit_run_calibrates_the_perturbed_stage_through_its_response():
    gamma = 2.6  # the steepest response: the darkest codes are the widest
    instrument = _stage(gamma, seed=0)
    truth = calibration_from_dict(calibration_for(instrument))
    instrument.connect()
    try:
        run = CalibrationRun(instrument, _nominal(gamma))
        names = [step.name for step in run.steps()]
        results = {name: run.run_step(name) for name in names}
    finally:
        instrument.close()
    assert names.index("response") == names.index("dark") + 1
    measured = run.calibration()
    f, t = measured.fisheye, truth.fisheye
    centre = float(np.hypot(f.cx - t.cx, f.cy - t.cy))
    rays = ray_errors_deg(measured.scanner(), truth.scanner(), SCAN)
    albedo = np.abs(np.asarray(measured.sphere.albedo) / np.asarray(truth.sphere.albedo) - 1.0)
    scale = np.abs(np.divide(measured.radiometry.direct_scale, truth.radiometry.direct_scale) - 1.0)
    print(
        f"8-bit run: centre {centre:.4f} px, rays {np.sqrt(np.mean(rays.direction_deg**2)):.4f} rms "
        f"{rays.direction_deg.max():.4f} max deg, albedo {albedo}, scale {scale}, "
        f"{results['sphere'].lines}"
    )
    # The requirements of the linear camera (test_calibration_procedure.py). Measured on gamma 1.8-2.6:
    # centre 0.003-0.005 px, rays 0.004-0.010 deg rms, albedo within 0.44 %, scale within 0.8 %.
    assert centre < 0.2
    assert np.sqrt(np.mean(rays.direction_deg**2)) < 0.05 and rays.direction_deg.max() < 0.1
    assert albedo.max() < 0.02
    assert scale.max() < 0.015
    # The flat field compares the lit wall's codes at the centre and the rim, so the response's error between
    # them enters it directly: up to 0.011 in ln f^-1 over codes 64-192 (the test above). Measured 1e-5 to
    # 2.2e-3 in c_1 (gamma 1.8, seed 0); the linear camera's steps reach 3e-4.
    assert abs(measured.flat_field.radial[0] - truth.flat_field.radial[0]) < 0.011
    assert measured.camera.bit_depth == 8 and measured.camera.black_level_dn == 0
    assert measured.camera_response() is not None
    assert "code-128 units/s" in results["sphere"].lines[-1]


def test_the_calibration_file_keeps_the_response(tmp_path):
    data = _truth_dict()
    path = save_calibration(calibration_from_dict(data), tmp_path / "rig.json")
    loaded = load_calibration(path)
    expected = np.asarray(data["camera"]["response"], dtype=np.float32)
    np.testing.assert_array_equal(loaded.camera_response(), expected)
    # A linear camera's file (version 1, written before the field existed) reads as it did: no response.
    linear = calibration_for(build_virtual_stage(stage_config({"scene": "empty"})))
    assert "response" not in linear["camera"]
    assert calibration_from_dict(linear).camera_response() is None
    assert calibration_from_dict(linear).to_dict() == calibration_from_dict(linear).model_dump(
        mode="json", exclude={"camera": {"response"}}
    )


@functools.cache
def _truth_dict() -> dict:
    return calibration_for(_stage(2.2, seed=0))


def _with_response(response, *, bit_depth=8) -> dict:
    data = copy.deepcopy(_truth_dict())
    data["camera"].update({"response": response, "bit_depth": bit_depth})
    return data


RAMP = [[z / 128.0] * 3 for z in range(256)]


@pytest.mark.parametrize(
    ("response", "bit_depth", "reason"),
    [
        (RAMP[:255], 8, r"must have 256 rows, one per 8-bit code \(got 255\)"),
        ([*RAMP[:100], [0.5] * 3, *RAMP[101:]], 8, r"channel 0 falls from code 99 to 100 \(got 0.7734"),
        ([[-1.0, 0.0, 0.0], *RAMP[1:]], 8, r"finite and non-negative; code 0, channel 0 is not \(got -1.0\)"),
        ([[0.0, float("nan"), 0.0], *RAMP[1:]], 8, r"code 0, channel 1 is not \(got nan\)"),
        (RAMP, 12, r"for 8-bit cameras; this camera's bit_depth is 12"),
    ],
)
def test_a_bad_response_is_rejected_naming_the_file_and_field(tmp_path, response, bit_depth, reason):
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(_with_response(response, bit_depth=bit_depth)))
    with pytest.raises(InputError, match=rf"^{path}: camera\.response: .*{reason}"):
        load_calibration(path)


def test_an_eight_bit_camera_without_a_response_is_refused_where_it_is_needed():
    data = _with_response([])
    calibration = calibration_from_dict(data)  # a design file may have none yet ...
    with pytest.raises(InputError, match=r"camera\.response: .*response step \(`dualstage calibrate`"):
        calibration.camera_response()  # ... but processing needs it
    instrument = _stage(2.2, seed=0)
    instrument.connect()
    try:
        run = CalibrationRun(instrument, calibration)
        with pytest.raises(ValueError, match="run the response step first"):
            run.fisheye()
    finally:
        instrument.close()
    linear = build_virtual_stage(stage_config({"scene": "empty"}))
    linear_run = CalibrationRun(linear, calibration_from_dict(calibration_for(linear)))
    assert "response" not in [step.name for step in linear_run.steps()]
    with pytest.raises(ValueError, match="not one of"):
        linear_run.run_step("response")


def test_the_sweep_spans_dark_to_clipped_and_refuses_a_dark_wall():
    wall = np.ones((4, 4), dtype=bool)

    def lit(t):  # a wall that clips at 50 ms, gamma 1 / 0.45
        return np.full((4, 4, 3), round(255 * min(1.0, t / 0.05) ** 0.45), dtype=np.uint8)

    short, long = answer_with(sweep_range(wall, start=0.02, exposure_min=1e-7, exposure_max=2.0), lit)
    assert lit(short)[0, 0, 0] <= DARK_CODE < lit(2 * short)[0, 0, 0]
    assert lit(long)[0, 0, 0] == 255 > lit(long / 2)[0, 0, 0]

    def dark(t):
        return np.zeros((4, 4, 3), dtype=np.uint8)

    with pytest.raises(ValueError, match="the wall stays dark up to 2 s: check that the laser is on"):
        answer_with(sweep_range(wall, start=0.02, exposure_min=1e-7, exposure_max=2.0), dark)
