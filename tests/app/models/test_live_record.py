"""The bounce-light series of the live view (Qt-free)."""

from __future__ import annotations

import itertools

import numpy as np

from dualstage.app.models.live_record import LiveRecord
from dualstage.instrument.devices import Frame, FrameMetadata
from dualstage.instrument.plans.raster_scan import QuickLevel


def live_frame(value, *, exposure=1e-2, saturated=0.0, size=4):
    meta = FrameMetadata(index=0, timestamp=0.0, exposure=exposure, gain=1.0, saturated_fraction=saturated)
    return Frame(np.full((size, size, 3), value, dtype=np.uint16), meta)


def test_each_live_frame_has_its_quick_level_rate_and_exposure_and_only_the_newest_are_kept():
    clock = itertools.count(0.0, 0.05)  # 20 frames a second
    level = QuickLevel(np.full(16, 1 / 16, dtype=np.float32), black_dn=10.0)
    record = LiveRecord(level, pixels=16, capacity=5, clock=lambda: next(clock))
    for k in range(8):
        record.add(live_frame(10 + 10 * k, saturated=0.01 * k))
    series = record.series()
    assert record.frames == 8 and list(series.frame) == [3, 4, 5, 6, 7]
    np.testing.assert_allclose(series.l_avg[:, 0], [3000.0, 4000.0, 5000.0, 6000.0, 7000.0], rtol=1e-6)
    np.testing.assert_allclose(series.fps[-1], 20.0)
    np.testing.assert_allclose(series.saturated, [0.03, 0.04, 0.05, 0.06, 0.07])
    np.testing.assert_array_equal(series.exposure, np.full(5, 1e-2))
    assert not series.dropped.any()


def test_without_a_level_for_these_frames_l_avg_is_unknown_and_the_rest_is_measured():
    record = LiveRecord(None)
    record.add(live_frame(100))
    other = LiveRecord(QuickLevel(np.ones(16, dtype=np.float32), 0.0), pixels=16)
    other.add(live_frame(100, size=8))  # a calibration of another camera size
    for series in (record.series(), other.series()):
        assert np.isnan(series.l_avg).all() and series.exposure[0] == 1e-2
    assert len(LiveRecord(None).series().frame) == 0
