"""The virtual stage's object holder: taking the object out shows the camera the empty sphere, the
instrument's description follows it, and the calibration refuses to run with the object in."""

from __future__ import annotations

import numpy as np
import pytest

from dualstage.instrument.calibration import calibration_from_dict
from dualstage.instrument.calibration_procedure import CalibrationRun
from dualstage.instrument.sphere_contents import SphereContents, contents_text
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage
from dualstage.plugins.virtual_stage.true_calibration import calibration_for


def _frame(instrument):
    instrument.galvo.move(0, 0)
    instrument.galvo.wait_settled()
    return instrument.camera.grab().image.astype(np.float64)


def test_taking_the_object_out_shows_the_empty_sphere_and_putting_it_back_restores_it():
    glossy = build_virtual_stage(stage_config({"seed": 3}))
    empty = build_virtual_stage(stage_config({"seed": 3, "scene": "empty"}))
    contents = glossy.contents
    assert isinstance(contents, SphereContents) and contents.holds_object
    for instrument in (glossy, empty):
        instrument.connect()
        instrument.laser.set_enabled(True)
    try:
        with_object, empty_sphere = _frame(glossy), _frame(empty)
        assert np.abs(with_object - empty_sphere).max() > 100  # the ball is in the beam at (0, 0)
        contents.take_out()
        assert not contents.holds_object and "is empty" in contents_text(contents)
        assert glossy.describe()["virtual_stage"]["scene"] == "empty"
        assert glossy.describe()["object_in_sphere"] is False
        # the same seed, the same moves: the very frame the empty stage takes
        out = _frame(glossy)
        reference = _frame(empty)
        assert np.array_equal(out, reference)
        contents.put_back()
        assert contents.holds_object and glossy.describe()["virtual_stage"]["scene"] == "glossy-sphere"
        back = _frame(glossy)
        assert np.abs(back - with_object).mean() < 1.0 < np.abs(back - empty_sphere).mean()
    finally:
        glossy.close()
        empty.close()


def test_the_true_calibration_keeps_the_object_region_while_the_object_is_out():
    instrument = build_virtual_stage(stage_config({}))
    before = calibration_for(instrument)
    instrument.contents.take_out()
    assert calibration_for(instrument) == before


def test_a_calibration_step_refuses_to_run_with_the_object_in_the_sphere():
    instrument = build_virtual_stage(stage_config({}))
    instrument.connect()
    try:
        run = CalibrationRun(instrument, calibration_from_dict(calibration_for(instrument)))
        with pytest.raises(ValueError, match=r"holds the object.*take the object out"):
            run.run_step("dark")
        instrument.contents.take_out()
        assert run.run_step("dark").name == "dark"
    finally:
        instrument.close()
