"""Scan plans: validation naming the field, geometry, order, checks against limits, estimates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits
from dualstage.instrument.scan_plan import ScanPlan, load_plan, plan_from_dict
from dualstage.processing.errors import InputError


def test_commands_are_cell_centres_row_zero_at_the_top() -> None:
    plan = ScanPlan(rows=2, cols=4, region={"x_min": -400, "x_max": 400, "y_min": -100, "y_max": 100})
    c = plan.commands()
    assert c.shape == (2, 4, 2)
    np.testing.assert_array_equal(c[0, :, 0], [-300, -100, 100, 300])
    np.testing.assert_array_equal(c[:, 0, 1], [50, -50])


def test_blocks_cover_every_pixel_once_in_serpentine_order() -> None:
    plan = ScanPlan(rows=5, cols=7, block=(2, 3), order="serpentine")
    assert plan.blocks == (3, 3)
    order = plan.block_order()
    assert order[:6] == [(0, 0), (0, 1), (0, 2), (1, 2), (1, 1), (1, 0)]
    pixels = [p for b in order for p in plan.pixel_order(*b)]
    assert sorted(pixels) == [(i, j) for i in range(5) for j in range(7)]
    assert plan.pixel_order(0, 0) == [(0, 0), (0, 1), (0, 2), (1, 2), (1, 1), (1, 0)]
    raster = ScanPlan(rows=5, cols=7, block=(2, 3), order="raster")
    assert raster.block_order()[3] == (1, 0)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"rows": 0}, "rows: Input should be greater than or equal to 1"),
        ({"exposures": []}, "exposures: give at least one exposure time"),
        ({"exposures": [0.01, -1]}, "exposures.1: Input should be greater than 0"),
        ({"exposures": 0.004}, "exposures: expected a list, e.g. [0.004]"),
        ({"block": "8x8"}, 'block: expected a list, e.g. ["8x8"]'),
        ({"region": {"x_min": 10, "x_max": 0}}, "region: x_min must be below x_max"),
        ({"trigger": "hardware", "bracket": "point"}, "hardware timing needs bracket = 'pass'"),
        ({"cols": 64, "region": {"x_min": 0, "x_max": 10}}, "smaller than one command unit per scan pixel"),
        ({"speed": 3}, "speed: unknown field"),
        ({"order": "spiral"}, "order: Input should be 'raster' or 'serpentine'"),
    ],
)
def test_bad_plans_name_the_field(data, message) -> None:
    with pytest.raises(InputError, match="scan plan: ") as info:
        plan_from_dict(data)
    assert message in str(info.value)


def test_plan_files(tmp_path: Path) -> None:
    path = tmp_path / "plan.toml"
    path.write_text("rows = 8\ncols = 6\nexposures = [0.001, 0.01]\n[region]\nx_min = -5000\nx_max = 5000\n")
    plan = load_plan(path, {"rows": 4})
    assert (plan.rows, plan.cols, plan.exposures) == (4, 6, (0.001, 0.01))
    assert plan.region.y_max == 12000
    path.write_text("rows = [\n")
    with pytest.raises(InputError, match=r"plan\.toml: not valid TOML"):
        load_plan(path)
    path.write_text("rows = 'many'\n")
    with pytest.raises(InputError, match=r"plan\.toml: rows: Input should be a valid integer"):
        load_plan(path)


def test_dry_run_checks_the_instruments_limits() -> None:
    plan = ScanPlan(exposures=(1e-6, 0.01), laser_power_w=0.05, region={"x_min": -40000 // 2, "x_max": 30000})
    problems = plan.problems(
        galvo=GalvoLimits(-25000, 25000, -25000, 25000),
        camera=CameraLimits(1e-5, 1.0),
        laser=LaserLimits(0.02),
    )
    assert any(p.startswith("region:") for p in problems)
    assert any(p.startswith("exposures[0]: 1e-06 s") for p in problems)
    assert any(p.startswith("laser_power_w: 0.05 W exceeds") for p in problems)
    limits = {"galvo": GalvoLimits(), "camera": CameraLimits(1e-7, 2.0), "laser": LaserLimits(0.02)}
    assert ScanPlan().problems(**limits) == []  # the defaults fit the virtual stage


def test_estimate() -> None:
    plan = ScanPlan(rows=10, cols=20, exposures=(0.001, 0.004), dark_frames=2)
    est = plan.estimate(frame_shape=(100, 100, 3), bytes_per_sample=2, frame_interval_s=0.002, move_s=0.001)
    assert est.points == 200 and est.frames == 200 * 2 + 2 * 2
    assert est.raw_bytes == est.frames * 100 * 100 * 3 * 2
    # per point: max(0.001, 0.002) + max(0.004, 0.002); one move per exposure pass; darks as one bracket each
    assert est.seconds == pytest.approx(200 * 0.006 + 400 * 0.001 + 2 * 0.006)
    assert "200 points" in est.describe()
