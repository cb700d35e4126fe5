"""A calibration file from the steps' results: the nominal calibration, its measured sections replaced."""

from __future__ import annotations

from collections.abc import Mapping

from .calibration import Calibration, calibration_from_dict
from .calibration_steps import StepResult


def merged_calibration(
    nominal: Calibration, results: Mapping[str, StepResult], *, source: str = "dualstage calibrate"
) -> Calibration:
    """``nominal`` with the values of each step in ``results`` (by step name) put in; validated."""
    data = nominal.to_dict()
    data["source"] = source
    if "dark" in results:
        data["camera"].update(results["dark"].values)  # an 8-bit camera's: black 0 only
    if "response" in results:
        data["camera"].update(results["response"].values)
    if "fisheye" in results:
        data["fisheye"].update(results["fisheye"].values)
    if "sphere" in results:
        values = results["sphere"].values
        data["sphere"]["albedo"] = values["albedo"]
        data["flat_field"] = {"radial": values["flat_field"]}
        data["radiometry"]["direct_scale"] = values["direct_scale"]
    if "laser_frame" in results:
        data["laser_frame"] = results["laser_frame"].values["laser_frame"]
        data["fisheye"].update(results["laser_frame"].values["fisheye"])
    return calibration_from_dict(data, source=source)
