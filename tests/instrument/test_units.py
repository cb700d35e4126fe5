"""Times and powers as an operator reads them (app/models/units.py, Qt-free)."""

from __future__ import annotations

import math

import pytest

from dualstage.app.models.plan_text import parse_seconds
from dualstage.instrument.units import format_duration, format_seconds, format_watts


@pytest.mark.parametrize(
    ("seconds", "text"),
    [
        (2e-4, "200 \u00b5s"),
        (2e-7, "200 ns"),
        (3.25e-8, "32.5 ns"),
        (5e-10, "0.5 ns"),
        (4.2e-3, "4.2 ms"),
        (4e-3, "4 ms"),
        (0.012345, "12.3 ms"),
        (999.96e-6, "1 ms"),  # rounded before the prefix is chosen
        (0.9999, "1 s"),
        (1.5, "1.5 s"),
        (1234.5, "1234 s"),
        (0.0, "0 s"),
        (-2e-3, "-2 ms"),
        (math.inf, "inf s"),
    ],
)
def test_format_seconds_picks_the_prefix_by_magnitude(seconds, text):
    assert format_seconds(seconds) == text


def test_format_seconds_digits_and_reads_back():
    assert format_seconds(1.23456e-3, digits=5) == "1.2346 ms"
    assert format_seconds(1.23456e-3, digits=1) == "1 ms"
    for seconds in (2e-7, 5e-4, 4e-3, 0.25, 2.0):
        assert parse_seconds(format_seconds(seconds)) == pytest.approx(seconds, rel=1e-12)


@pytest.mark.parametrize(
    ("seconds", "text"),
    [
        (0.012, "12 ms"),
        (45.0, "45 s"),
        (75.0, "75 s"),
        (100.0, "2 min"),
        (47 * 60 + 10, "47 min"),
        (5400.0, "1.5 h"),
        (40 * 3600.0, "40 h"),
    ],
)
def test_format_duration_goes_on_to_minutes_and_hours(seconds, text):
    assert format_duration(seconds) == text


def test_format_watts():
    assert format_watts(2.5e-3) == "2.5 mW"
    assert format_watts(1.0) == "1 W"
    assert format_watts(3e-6) == "3 \u00b5W"
    assert format_watts(0.0) == "0 W"
