"""The scan record of an HDR bracket taken pass by pass: each frame's pass, and a progress picture of one
pass at a time; a resumed scan's earlier blocks count as done (Qt-free)."""

from __future__ import annotations

import numpy as np

from dualstage.app.models.scan_record import ScanRecord

from ...scan_events import frame_event as progress_event

EXPOSURES = (1e-3, 8e-3)


def frame_event(e, row, col, value):
    """A frame of exposure ``e`` at scan pixel (row, col) whose quick L_avg is ``value`` DN/s."""
    return progress_event((e, row, col), EXPOSURES[e], value)


def pass_record():
    return ScanRecord(2, 2, black_dn=10.0, saturation_dn=4095.0, exposures=2, bracket="pass")


def test_each_frame_knows_its_pass_even_when_the_session_begins_in_the_second():
    record = pass_record()  # a resumed scan: the first pass was finished in an earlier session
    for row, col in [(0, 0), (0, 1)]:
        record.add(frame_event(1, row, col, 500.0))
    series = record.series()
    assert list(series.exposure_index) == [1, 1]
    np.testing.assert_array_equal(series.exposure, [8e-3, 8e-3])


def test_the_picture_shows_the_pass_in_progress_alone_then_the_best_of_the_bracket():
    record = pass_record()
    record.pick_direction(1, 1)
    for row in range(2):
        for col in range(2):
            record.add(frame_event(0, row, col, 100.0))
    record.add(frame_event(1, 0, 0, 250.0))  # the second pass has reached one scan pixel
    picture = record.picture("energy")
    assert picture.layer == 1 and picture.which == "pass 2 of 2"
    np.testing.assert_array_equal(np.isfinite(picture.values), [[True, False], [False, False]])
    assert picture.values[0, 0] == 250.0
    assert not picture.earlier.any()
    direction = record.picture("direction")
    assert direction.layer == 1 and np.isfinite(direction.values).sum() == 1
    for row, col in [(0, 1), (1, 0), (1, 1)]:
        record.add(frame_event(1, row, col, 250.0))
    done = record.picture("energy")  # every frame is in: the best exposure (the longer, unsaturated)
    assert done.layer is None and done.which == "best exposure of the bracket"
    np.testing.assert_array_equal(done.values, np.full((2, 2), 250.0))


def test_a_point_bracket_shows_the_best_exposure_as_it_goes():
    record = ScanRecord(2, 2, black_dn=10.0, saturation_dn=4095.0, exposures=2, bracket="point")
    record.add(frame_event(0, 0, 0, 100.0))
    record.add(frame_event(1, 0, 0, 250.0))
    record.add(frame_event(0, 0, 1, 100.0))
    picture = record.picture("energy")
    assert picture.layer is None
    assert picture.values[0, 0] == 250.0 and picture.values[0, 1] == 100.0


def test_blocks_written_in_an_earlier_session_are_done_in_every_mode():
    record = pass_record()
    done = np.zeros((2, 2, 2), dtype=bool)
    done[0, 0, :] = True  # the first pass's top row was written before the scan was interrupted
    l_avg = np.full((2, 2, 2, 3), 100.0)
    exposure = np.broadcast_to(np.asarray(EXPOSURES)[:, None, None], (2, 2, 2)).copy()
    record.seed_energy(l_avg, exposure, np.zeros((2, 2, 2)), done)
    record.pick_direction(1, 1)  # the monitors pick the operator's direction once the scan starts
    record.add(frame_event(0, 1, 0, 120.0))
    for mode in ("energy", "direction"):
        picture = record.picture(mode)
        assert picture.layer == 0
        np.testing.assert_array_equal(picture.earlier, [[True, True], [False, False]])
    energy = record.picture("energy").values
    np.testing.assert_array_equal(energy, [[100.0, 100.0], [120.0, np.nan]])
    direction = record.picture("direction").values  # its value is not in memory: the frames are on disk
    assert np.isnan(direction[0]).all() and np.isfinite(direction[1, 0])
