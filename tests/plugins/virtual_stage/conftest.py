"""Fixtures: virtual stages built from the shipped defaults with a few keys changed."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from dualstage.instrument.instrument import Instrument
from dualstage.plugins.virtual_stage.config import StageConfig, stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage

#: A smaller camera with the same optics for tests where resolution does not matter (4x faster).
SMALL_CAMERA = {"width": 160, "height": 160, "cx": 80.7, "cy": 79.4, "radius": 77.0}


@pytest.fixture
def make_stage() -> Iterator[Callable[..., tuple[Instrument, StageConfig]]]:
    """``make_stage(overrides)`` -> (connected instrument, config); closed after the test."""
    built: list[Instrument] = []

    def make(overrides: dict[str, Any] | None = None) -> tuple[Instrument, StageConfig]:
        config = stage_config(overrides or {})
        instrument = build_virtual_stage(config)
        instrument.connect()
        built.append(instrument)
        return instrument, config

    yield make
    for instrument in built:
        instrument.close()
