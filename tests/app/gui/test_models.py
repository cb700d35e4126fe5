"""The desktop application's Qt-free models: the display hand-off, the scan record, the instrument choice."""

from __future__ import annotations

import threading

import numpy as np

from dualstage.app.models.device_session import InstrumentChoice
from dualstage.app.models.latest_value import LatestValue
from dualstage.app.models.scan_record import ScanRecord
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState

from ...scan_events import frame_event


def test_the_hand_off_gives_the_newest_value_once_and_counts_what_the_display_skipped():
    slot = LatestValue[int]()
    assert slot.take() is None and not slot.pending
    producer = threading.Thread(target=lambda: [slot.put(i) for i in range(10_000)])
    producer.start()
    producer.join()
    assert slot.pending
    assert slot.take() == 9_999  # the newest, whatever came before
    assert slot.take() is None  # once
    assert slot.skipped == 9_999 and slot.put_count == 10_000


def _event(row, col, exposure, value, *, saturated=0.0, retakes=0):
    return frame_event((0, row, col), exposure, value, saturated=saturated, retakes=retakes)


def test_the_record_keeps_the_longest_unsaturated_exposure_and_counts_retakes():
    record = ScanRecord(2, 2, black_dn=10.0, saturation_dn=4095.0)
    record.pick_direction(1, 1)
    record.add(_event(0, 0, 1e-3, 1000.0))
    record.add(_event(0, 0, 4e-3, 1250.0))  # longer and clean: wins
    record.add(_event(0, 0, 2e-3, 900.0))  # shorter: loses
    record.add(_event(0, 1, 4e-3, 5000.0, saturated=0.2, retakes=2))  # saturated, but the only one so far
    record.add(_event(0, 1, 1e-3, 4000.0, saturated=0.0))  # clean beats saturated
    record.add(_event(1, 0, 4e-3, 7000.0, saturated=0.3))
    record.add(_event(1, 0, 8e-3, 7100.0, saturated=0.1))  # both saturated: the less saturated wins
    record.add(RunEvent(RunState.PAUSED, Reason.PAUSED_BY_USER, 7, 8, 0.0, None))  # no frame: no point
    energy = record.progress_image("energy")
    np.testing.assert_allclose(energy[0], [1250.0, 4000.0])
    assert energy[1, 0] == 7100.0 and np.isnan(energy[1, 1])
    direction = record.progress_image("direction")
    assert direction[0, 0] == 1250.0  # (raw - black) / t of the picked pixel: (15 - 10) / 4 ms
    series = record.series()
    assert len(series.frame) == 7
    assert list(series.dropped) == [0, 0, 0, 2, 2, 2, 2]


def test_the_saved_choice_falls_back_to_the_virtual_stage_when_it_is_unusable():
    assert InstrumentChoice.from_settings(None) == InstrumentChoice()
    assert InstrumentChoice.from_settings({"instrument": None, "galvo": "g"}) == InstrumentChoice()
    parts = {
        "instrument": None,
        "galvo": "g",
        "camera": "c",
        "laser": "l",
        "options": {"c": {"index": 1}, "x": 3},
    }
    choice = InstrumentChoice.from_settings(parts)
    assert (choice.galvo, choice.camera, choice.laser, choice.options) == ("g", "c", "l", {"c": {"index": 1}})
    assert InstrumentChoice.from_settings(choice.to_settings()) == choice
    recorded = {kind: {"name": kind[0], "options": {}} for kind in ("galvo", "camera", "laser")}
    assert InstrumentChoice.from_recorded(recorded).describe() == "galvo g, camera c, laser l"
