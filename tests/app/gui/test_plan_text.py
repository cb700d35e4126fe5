"""The plan editor's Qt-free helpers: times typed the way operators write them, messages mapped to fields,
every wrong field found at once, and TOML that reads back to the same plan."""

import pytest

from dualstage.app.models.plan_text import (
    check_plan,
    estimate_text,
    field_choices,
    field_range,
    flat_fields,
    format_bytes,
    format_exposures,
    format_seconds,
    message_field,
    nearest_existing,
    nested_fields,
    parse_exposures,
    parse_seconds,
    plan_to_toml,
    read_plan_file,
    tidy_message,
    write_plan_file,
)
from dualstage.instrument.limits import COMMAND_MAX, COMMAND_MIN, CameraLimits, GalvoLimits, LaserLimits
from dualstage.instrument.scan_plan import ScanPlan, load_plan, plan_from_dict
from dualstage.processing.errors import InputError

MU = "\u00b5"


@pytest.mark.parametrize(
    ("text", "seconds"),
    [
        ("200n", 2e-7),
        ("500u", 0.0005),
        ("4m", 0.004),
        ("32m", 0.032),
        ("0.5m", 0.0005),
        ("2e-7", 2e-7),
        ("0.0005", 0.0005),
        (f"0.2 {MU}s", 2e-7),
        ("0.2 \u03bcs", 2e-7),
        ("0.2us", 2e-7),
        ("4 ms", 0.004),
        ("  4 ms ", 0.004),
        ("1 s", 1.0),
        ("1s", 1.0),
        ("3", 3.0),
        (".5", 0.5),
        ("2e-1m", 0.0002),
        ("100 ps", 1e-10),
        ("-1", -1.0),
    ],
)
def test_parse_seconds_reads_si_prefixes_exactly(text, seconds):
    # Exact equality: 200n must be the very float 2e-7 the plan file holds (200 * 1e-9 is not).
    assert parse_seconds(text) == seconds


@pytest.mark.parametrize("text", ["abc", "", "  ", "4 M", "4 mss", "1,5", "ms", "4 m s", "1e", "4 ks"])
def test_parse_seconds_refuses_other_text_saying_what_it_accepts(text):
    with pytest.raises(ValueError, match=r"is not a time: write seconds .* 4 ms"):
        parse_seconds(text)


def test_parse_seconds_refuses_an_overflowing_time():
    with pytest.raises(ValueError, match="too large"):
        parse_seconds("1e999")


@pytest.mark.parametrize("seconds", [2e-7, 0.0005, 0.004, 0.032, 1.0, 60.0, 1.25e-5, 3.3e-11, 0.1 + 0.2])
def test_format_seconds_reads_back_to_the_same_float(seconds):
    assert parse_seconds(format_seconds(seconds)) == seconds


def test_format_seconds_uses_the_largest_prefix():
    assert [format_seconds(t) for t in (2e-7, 0.0005, 0.004, 1.5, 1e-10)] == [
        "200 ns",
        f"500 {MU}s",
        "4 ms",
        "1.5 s",
        "100 ps",
    ]


def test_parse_exposures_reads_lists_and_names_the_bad_entry():
    assert parse_exposures("2e-7, 0.0005") == (2e-7, 0.0005)
    assert parse_exposures("200n, 500u, 4m, 32m") == ScanPlan().exposures
    assert parse_exposures(format_exposures(ScanPlan().exposures)) == ScanPlan().exposures
    assert parse_exposures("  ") == ()
    with pytest.raises(ValueError, match=r"^exposures\[1\]: 'abc' is not a time"):
        parse_exposures("4m, abc")
    with pytest.raises(ValueError, match=r"^exposures\[1\]: empty"):
        parse_exposures("4m,, 8m")


def test_messages_are_tidied_and_mapped_to_their_field():
    assert tidy_message("scan plan: exposures.0: Input should be greater than 0 (and 2 more)") == (
        "exposures[0]: Input should be greater than 0"
    )
    assert tidy_message("scan plan: (top level): trigger: hardware timing needs bracket = 'pass'") == (
        "trigger: hardware timing needs bracket = 'pass'"
    )
    assert tidy_message("scan plan: region: x_min must be below x_max") == "region: x_min must be below x_max"
    assert message_field("exposures[2]: 3 s is outside the camera's 1e-06..1 s") == "exposures"
    assert message_field("region.x_min: Input should be less than or equal to 32767") == "region"
    assert message_field("laser_power_w: 0.005 W exceeds the laser's 0.001 W") == "laser_power_w"
    assert message_field("(top level): Input should be a valid dictionary") is None
    assert message_field("target: 3 GB will not fit") is None


def test_field_ranges_and_choices_come_from_the_model():
    assert field_range("rows") == (1, 4096)
    assert field_range("block") == field_range("block.1") == (1, 64)
    assert field_range("region.x_min") == (COMMAND_MIN, COMMAND_MAX)
    assert field_range("laser_power_w") == (0.0, None)
    assert field_range("grab_timeout_s") == (0.0, 120.0)
    assert set(field_choices("trigger")) == {"software", "hardware"}
    assert field_choices("rows") == ()


def test_flat_and_nested_fields_are_inverse():
    data = ScanPlan().to_dict()
    flat = flat_fields(data)
    assert flat["region.x_min"] == -12000
    assert flat["block.1"] == 8
    assert flat["exposures"] == list(ScanPlan().exposures)
    assert nested_fields(flat) == data


def test_check_plan_of_the_default_is_clean():
    check = check_plan(ScanPlan().to_dict())
    assert check.plan == ScanPlan()
    assert check.runnable == ScanPlan()
    assert check.problems == {}


def test_check_plan_flags_every_wrong_field_at_once():
    data = {
        **ScanPlan().to_dict(),
        "exposures": [-1.0],
        "gain": 0.5,
        "trigger": "hardware",
        "bracket": "point",
    }
    data["region"] = {"x_min": 0, "x_max": 20, "y_min": 0, "y_max": 20000}  # 20 units for 32 columns
    check = check_plan(data)
    assert check.plan is None
    assert check.runnable is None
    assert set(check.problems) == {"exposures", "gain", "trigger", "region"}
    assert check.problems["exposures"] == ["exposures[0]: Input should be greater than 0 (got -1.0)"]
    assert check.problems["region"] == ["region: smaller than one command unit per scan pixel"]
    # each message is exactly what plan_from_dict says once the other fields are right
    with pytest.raises(ValueError, match=r"gain: Input should be greater than or equal to 1 \(got 0.5\)$"):
        plan_from_dict({"gain": 0.5})


def test_check_plan_names_limits_only_for_the_fields_the_operator_set():
    data = {**ScanPlan().to_dict(), "gain": 4.0, "laser_power_w": 0.01}
    camera = CameraLimits(exposure_min=1e-3, exposure_max=1.0, gain_min=1.0, gain_max=2.0)
    unparsed = {"exposures": "exposures[0]: 'abc' is not a time"}
    check = check_plan(data, unparsed=unparsed, camera=camera, laser=LaserLimits(max_power=0.008))
    # the repaired exposures are the defaults (2e-7 s is below 1e-3 s): that is not the operator's doing
    assert check.problems["exposures"] == ["exposures[0]: 'abc' is not a time"]
    assert check.problems["gain"] == ["gain: 4 is outside the camera's 1..2"]
    assert check.problems["laser_power_w"] == ["laser_power_w: 0.01 W exceeds the laser's 0.008 W"]
    assert check.plan is None


def test_check_plan_keeps_a_plan_that_only_breaks_limits():
    galvo = GalvoLimits(x_min=-1000, x_max=1000, y_min=-1000, y_max=1000)
    check = check_plan(ScanPlan().to_dict(), galvo=galvo)
    assert check.plan == ScanPlan()  # valid as a plan: it can be estimated and saved
    assert check.runnable is None
    assert check.problems["region"][0].startswith("region: (-12000..12000, -12000..12000) leaves the galvo")


def test_plan_to_toml_reads_back_to_an_equal_plan(tmp_path):
    plan = plan_from_dict(
        {
            "rows": 17,
            "cols": 5,
            "region": {"x_min": -300, "x_max": 4000, "y_min": -7, "y_max": 99},
            "order": "raster",
            "exposures": [2e-7, 0.1 + 0.2, 1.25e-5],
            "bracket": "pass",
            "laser_power_w": 0.0075,
            "gain": 2.5,
            "dark_frames": 0,
            "trigger": "hardware",
            "block": [4, 16],
            "retries": 0,
            "settle_timeout_s": 0.25,
            "grab_timeout_s": 7.0,
        }
    )
    path = tmp_path / "plan.toml"
    path.write_text(plan_to_toml(plan), "utf-8")
    assert load_plan(path) == plan
    assert plan_to_toml(plan).startswith("# dualstage scan plan")


def test_nearest_existing_and_sizes(tmp_path):
    assert nearest_existing(tmp_path / "a" / "b") == tmp_path
    assert nearest_existing(tmp_path) == tmp_path
    assert [format_bytes(b) for b in (12, 1500, 2.5e6, 3.3e9, 4e12)] == [
        "12 B",
        "1.5 kB",
        "2.5 MB",
        "3.3 GB",
        "4.0 TB",
    ]


def test_plan_files_that_cannot_be_read_or_written_are_named(tmp_path):
    with pytest.raises(InputError, match=r"cannot write it \(Is a directory\); choose another file"):
        write_plan_file(tmp_path, ScanPlan())
    with pytest.raises(InputError, match=r"missing\.toml: cannot read it .*correct the file"):
        read_plan_file(tmp_path / "missing.toml")
    path = tmp_path / "plan.toml"
    write_plan_file(path, ScanPlan(rows=3))
    assert read_plan_file(path) == ScanPlan(rows=3)


def test_estimate_text_without_a_plan_or_a_camera():
    assert estimate_text(None, (4, 4, 3), 1, 0.0, None) == ("Estimate: fix the marked fields first", None)
    assert estimate_text(ScanPlan(), None, 1, 0.0, None)[0].startswith("Estimate: needs the camera's frame")
    text, problem = estimate_text(ScanPlan(rows=2, cols=3), (4, 4, 3), 1, 0.0, None)
    assert text.startswith("6 points, 24 scan frames (+ 8 dark)")
    assert problem is None
