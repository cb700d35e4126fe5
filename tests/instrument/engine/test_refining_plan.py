"""A plan that refines from the data it read: runs on the engine, pauses, is killed, resumes the same."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.engine import RunEngine
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.scan_runner import quick_level

from ...kill_points import kill_after_blocks as kill_after
from . import refining_plan as rp

SCRIPT = Path(rp.__file__)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[list[int], np.ndarray]:
    path = tmp_path_factory.mktemp("refine") / "whole"
    order = rp.main(path)
    return order, np.asarray(Dataset.open(path).frames[:])


def test_the_plan_chooses_columns_from_its_frames(reference) -> None:
    order, frames = reference
    coarse = list(range(0, rp.COLUMNS, rp.COARSE))
    assert order[: len(coarse)] == coarse and len(order) == rp.BUDGET == len(set(order))
    # the refinements went where the frames change: not the even spread a raster of the budget would take
    refined = order[len(coarse) :]
    assert refined != sorted(refined)
    differences = {
        c: float(np.abs(frames[0, 0, c].astype(float) - frames[0, 0, c + 1].astype(float)).sum())
        for c in range(rp.COLUMNS - 1)
        if c in order and c + 1 in order
    }
    assert differences  # at least one refined pair of neighbours
    untouched = [c for c in range(rp.COLUMNS) if c not in order]
    assert np.all(frames[0, 0, untouched] == 0)  # never measured: nothing written there


def test_paused_and_resumed_it_takes_the_same_columns_and_frames(tmp_path, reference) -> None:
    instrument, calibration = rp.stage()
    dataset = rp.open_or_create(tmp_path / "paused", instrument, calibration)
    paused = threading.Event()
    reasons: list[Reason] = []

    def listen(event: RunEvent) -> None:
        if event.frame is not None and event.points_done == 7:
            engine.pause()
        if event.state is RunState.PAUSED:
            reasons.append(event.reason)
            paused.set()

    with instrument:
        engine = RunEngine(instrument, dataset=dataset, listener=listen)
        engine.start(rp.refine(dataset, quick_level(calibration)))
        assert paused.wait(60)
        assert not instrument.laser.enabled and reasons == [Reason.PAUSED_BY_USER]
        engine.resume()
        assert engine.wait(60) is RunState.DONE and engine.error is None
    order, frames = reference
    assert engine.result == order
    np.testing.assert_array_equal(dataset.frames[:], frames)


@pytest.mark.parametrize("kill_after_blocks", [3, 8])
def test_killed_at_any_point_and_resumed_it_ends_with_the_same_dataset(
    tmp_path, reference, kill_after_blocks
) -> None:
    out = tmp_path / "killed"
    process = subprocess.Popen([sys.executable, str(SCRIPT), str(out)], stderr=subprocess.DEVNULL)
    kill_after(process, out, kill_after_blocks)
    done = len(Dataset.open(out).done_blocks())
    assert kill_after_blocks <= done < rp.BUDGET
    order, frames = reference
    assert rp.main(out) == order  # the same decisions, from what is on disk
    np.testing.assert_array_equal(Dataset.open(out).frames[:], frames)
