"""Reading a calibration file: another kind of file given by mistake is named as such."""

import pytest

from dualstage.instrument.calibration import load_calibration
from dualstage.processing.errors import InputError


def test_a_scan_plan_given_as_the_calibration_is_called_not_a_calibration(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text("rows = 6\ncols = 6\nexposures = [0.004]\n")
    with pytest.raises(InputError) as error:
        load_calibration(plan)
    assert str(error.value) == (
        f"{plan}: not a calibration (it has no 'version' or 'fisheye'; it has cols, exposures, rows): "
        "give a file that dualstage calibrate or the calibration wizard wrote"
    )


def test_a_calibration_with_missing_fields_still_names_them(tmp_path):
    partial = tmp_path / "cal.json"
    partial.write_text('{"version": 1, "fisheye": {}}')
    with pytest.raises(InputError, match=r"cal\.json: fisheye\.width: missing"):
        load_calibration(partial)
