"""Scans through the runner over the emulated controller on a real pty, meeting the controller's and the
line's faults: every fault that may have cost a device its state pauses the scan, the block in progress is
taken again whole, and the raw frames end up identical, bit for bit, to those of an undisturbed scan."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.frame_audit import frame_audit
from dualstage.instrument.scan_runner import ScanRunner

from ...instrument.test_scan_runner import _setup
from .conftest import TIMEOUT
from .stage_on_emulator import on_emulator

FRAMES_PER_BLOCK = 8  # _setup's plan with bracket "point": 2 x 2 points, two exposures each


def _scan(tmp_path, name, emulator, controller, *, faults: dict[int, Callable[[], None]], fixes: list):
    """Scan _setup's plan (bracket "point") over the emulator; ``faults[n]`` runs once the n-th frame is
    taken (in the scanning thread, between two steps of the plan), and every pause is answered by running
    what ``fixes`` holds then (the operator's repair), then resuming. Returns the dataset and the pauses'
    (reason, message)."""
    controller.reset()  # every scan starts from a controller just powered on
    virtual, plan, dataset, calibration = _setup(tmp_path, name, bracket="point")
    instrument = on_emulator(virtual, emulator.port, controller, timeout=TIMEOUT)
    taken = {"n": 0}

    def listen(event: RunEvent) -> None:
        if event.frame is not None:
            taken["n"] += 1
            if taken["n"] in faults:
                faults[taken["n"]]()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    pauses = []
    runner.start()
    deadline = time.monotonic() + 60
    try:
        while (state := runner.wait(0.02)).active and time.monotonic() < deadline:
            if state is RunState.PAUSED:
                pauses.append((runner.reason, runner.message))
                while fixes:
                    fixes.pop(0)()
                runner.resume()
        assert runner.state is RunState.DONE, (runner.state, runner.error)
    finally:
        runner.abort()
        runner.wait(10)
        instrument.close()
    return Dataset.open(dataset.path), pauses


def test_a_scan_meets_resets_a_hang_up_and_line_noise_and_ends_with_identical_frames(
    tmp_path, emulator, controller
):
    reference, pauses = _scan(tmp_path, "reference", emulator, controller, faults={}, fixes=[])
    assert pauses == []
    fixes: list[Callable[[], None]] = []

    def hang_up() -> None:
        emulator.hang_up()
        fixes.append(emulator.replug)  # the operator plugs the cable back in before resuming

    faults = {
        3: emulator.corrupt_next_reply,  # line faults: the driver resends or waits; the scan never notices
        5: emulator.garbage_before_next_reply,
        7: emulator.split_next_reply,
        9: emulator.drop_next_reply,  # a timeout: the engine tries the step again
        10: emulator.send_garbage,
        11: emulator.reset,  # mid-block (block 2's 2nd point): the next move notices it; the block ends dark
        # block 2 is taken again as frames 17-24, block 3 is 25-32: a reset between the two exposures of its
        # last point, after the last command of the block: the frame after it is dark, and only the laser's
        # check before the block is written can find it
        31: emulator.reset,
        37: hang_up,  # mid-block 4: the next move finds the port gone
    }
    scanned, pauses = _scan(tmp_path, "disturbed", emulator, controller, faults=faults, fixes=fixes)
    assert [reason for reason, _ in pauses] == [Reason.DEVICE_FAULT] * 3
    assert all("the controller reset" in message for _, message in pauses[:2]), pauses
    assert "ttyGALVO" in pauses[2][1], pauses
    np.testing.assert_array_equal(scanned.frames[:], reference.frames[:])
    assert scanned.dark is not None and reference.dark is not None
    np.testing.assert_array_equal(scanned.dark[:], reference.dark[:])
    assert scanned.frames[:].size == reference.frames[:].size > 0
    audit = frame_audit(scanned)
    # Each fault's block was taken whole again: its 8 frames are the gaps in session 0's frame_index.
    assert audit.discarded == 3 * FRAMES_PER_BLOCK and audit.duplicate_indices == 0
    assert audit.frames == 4 * 6 * 2 and audit.rewritten_blocks == ()
