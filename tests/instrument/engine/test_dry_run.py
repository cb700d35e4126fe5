"""The engine's dry run: the scan walked with no hardware, timed and checked against the limits."""

from __future__ import annotations

import math

import pytest

from dualstage.instrument.scan_plan import plan_from_dict
from dualstage.instrument.scan_setup import scan_dry_run
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage


@pytest.fixture(scope="module")
def instrument():
    return build_virtual_stage(stage_config({"scene": "empty"}))


@pytest.mark.parametrize(
    ("bracket", "trigger"), [("pass", "software"), ("point", "software"), ("pass", "hardware")]
)
def test_the_dry_run_counts_what_the_plan_takes(instrument, bracket, trigger) -> None:
    exposures = (0.001, 0.004) if trigger == "software" else (0.002,)
    plan = plan_from_dict(
        {
            "rows": 5,
            "cols": 7,
            "block": [2, 3],
            "exposures": list(exposures),
            "dark_frames": 2,
            "bracket": bracket,
            "trigger": trigger,
        }
    )
    walked = scan_dry_run(plan, instrument)
    points = 5 * 7 * len(exposures)
    assert walked.points == points and walked.problems == ()
    assert walked.frames == points + 2 * len(exposures) and walked.dark_frames == 2 * len(exposures)
    assert walked.writes == 3 * 3 * len(exposures) + len(exposures)  # blocks and darks
    # pass order moves once per point and exposure, point order once per point
    assert walked.moves == 35 * (len(exposures) if bracket == "pass" else 1)
    if trigger == "software":  # the exposures themselves: the analytic estimate of the plan, exactly
        estimate = plan.estimate(frame_shape=(1, 1, 3), bytes_per_sample=2, frame_interval_s=0, move_s=0)
        assert math.isclose(walked.seconds, estimate.seconds, rel_tol=1e-12)
    else:  # each point of a waveform dwells 1.25 t + 1 ms
        assert math.isclose(walked.seconds, 35 * (1.25 * 0.002 + 1e-3) + 2 * 0.002, rel_tol=1e-9)


def test_the_dry_run_names_what_the_limits_refuse(instrument) -> None:
    galvo, camera, laser = instrument.galvo.limits, instrument.camera.limits, instrument.laser.limits
    plan = plan_from_dict(
        {
            "rows": 2,
            "cols": 2,
            "region": {"x_min": galvo.x_max - 10, "x_max": galvo.x_max + 1000},
            "exposures": [camera.exposure_max * 2],
            "laser_power_w": laser.max_power * 3,
        }
    )
    problems = scan_dry_run(plan, instrument).problems
    assert any(p.startswith("move to (") and "galvo's limits" in p for p in problems)
    assert any(p.startswith(f"exposure {camera.exposure_max * 2:g} s") for p in problems)
    assert any(p.startswith(f"laser power {laser.max_power * 3:g} W") for p in problems)
