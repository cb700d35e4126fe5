"""Frames numbered over a whole scan, sessions recorded per frame, and the audit read from them: real scans
on the virtual stage into Zarr datasets on disk, aborted and resumed through the runner."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.errors import DeviceTimeout
from dualstage.instrument.frame_audit import frame_audit, session_start
from dualstage.instrument.plans.frame_stamps import FrameStamps, SessionStart
from dualstage.instrument.process_dataset import process_dataset
from dualstage.instrument.scan_runner import ScanRunner

from .test_scan_runner import _pause_listener, _run, _setup

FRAMES = 4 * 6 * 2  # _setup's plan: 4 x 6 points, two exposures, 2 x 2 blocks


def _aborted_after(instrument, plan, dataset, calibration, frames: int) -> None:
    """Run a session of the scan and abort it once it has taken ``frames`` frames."""
    taken = {"n": 0}

    def listen(event: RunEvent) -> None:
        if event.frame is not None:
            taken["n"] += 1
            if taken["n"] == frames:
                runner.abort()

    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert runner.wait(60) is RunState.IDLE and runner.reason is Reason.ABORTED


def _telemetry(dataset: Dataset, name: str) -> np.ndarray:
    return np.asarray(Dataset.open(dataset.path).telemetry(name)[...])


def test_three_sessions_number_their_frames_on_and_record_their_session(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path)
    starts = [time.time()]
    _aborted_after(instrument, plan, dataset, calibration, 14)  # in the 4th block (pass 0)
    instrument.close()
    for frames in (15, None):  # two more sessions, each a new instrument as a new process has
        instrument, _, _, _ = _setup(tmp_path, f"unused{frames}")
        reopened = Dataset.open(dataset.path, writable=True)
        starts.append(time.time())
        if frames is None:
            assert _run(instrument, plan, reopened, calibration).state is RunState.DONE
        else:
            _aborted_after(instrument, plan, reopened, calibration, frames)
        instrument.close()
    starts.append(time.time())

    index, session = _telemetry(dataset, "frame_index"), _telemetry(dataset, "session")
    stamps = _telemetry(dataset, "timestamp")
    assert index.size == FRAMES and np.unique(index).size == FRAMES  # every frame_index once
    assert set(np.unique(session).tolist()) == {0, 1, 2}
    # Each session continues from the largest index the ones before wrote: the scan's order is the index's.
    first = 0
    for s in range(3):
        mine = np.sort(index[session == s])
        assert mine[0] == first, s
        np.testing.assert_array_equal(mine, np.arange(mine[0], mine[0] + mine.size))  # nothing discarded
        first = mine[-1] + 1
        # Unix time: this session's first frame arrived after it started, its exposures in index order.
        order = np.argsort(index[session == s])
        times = stamps[session == s][order]
        assert starts[s] <= times[0] <= starts[s + 1]
        assert np.all(np.diff(times) > 0)
    audit = frame_audit(Dataset.open(dataset.path))
    assert audit.journaled_sessions == 3 and audit.has_sessions
    assert [s.session for s in audit.sessions] == [0, 1, 2]
    assert sum(s.frames for s in audit.sessions) == audit.frames == FRAMES
    assert (audit.duplicate_indices, audit.discarded, audit.lost, audit.regrabbed) == (0, 0, 0, 0)
    assert audit.rewritten_blocks == ()


def test_a_block_taken_again_after_the_beam_went_off_is_counted_as_discarded(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path)
    rig = instrument.laser.rig
    frames = {"n": 0}

    def open_sphere(event: RunEvent) -> None:
        if event.frame is not None:
            frames["n"] += 1
            if frames["n"] == 6:  # inside the second block (2 x 2 points, one exposure per pass)
                rig.set_interlock(False)

    paused, _, listen = _pause_listener(open_sphere)
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    rig.set_interlock(True)
    runner.resume()
    assert runner.wait(60) is RunState.DONE
    instrument.close()
    audit = frame_audit(Dataset.open(dataset.path))
    # The second block's four frames were taken, found dark and not kept: a gap of four in session 0.
    assert audit.discarded == 4 and audit.sessions[0].discarded == 4
    assert audit.sessions[0].last_index - audit.sessions[0].first_index + 1 == FRAMES + 4
    assert audit.duplicate_indices == 0 and audit.rewritten_blocks == ()


def test_lost_grabs_are_the_grabs_that_failed(tmp_path: Path, monkeypatch) -> None:
    instrument, plan, dataset, calibration = _setup(
        tmp_path, camera={"dropped_frame_rate": 0.2}, retries=10, dark_frames=0
    )
    camera, original, failed = instrument.camera, instrument.camera.grab, {"n": 0}

    def counted(**kwargs: Any):
        try:
            return original(**kwargs)
        except DeviceTimeout:
            failed["n"] += 1
            raise

    monkeypatch.setattr(camera, "grab", counted)
    assert _run(instrument, plan, dataset, calibration).state is RunState.DONE
    instrument.close()
    audit = frame_audit(Dataset.open(dataset.path))
    assert audit.lost == failed["n"] > 0
    assert audit.regrabbed == int((_telemetry(dataset, "attempts") > 1).sum())
    assert audit.discarded == 0  # a lost grab is made again at once: no frame_index is skipped


def test_a_dataset_written_before_sessions_opens_resumes_and_processes(tmp_path: Path) -> None:
    instrument, plan, dataset, calibration = _setup(tmp_path)
    _aborted_after(instrument, plan, dataset, calibration, 20)
    instrument.close()
    # What an earlier dualstage wrote: no telemetry/session, and frame_index as the camera counted.
    shutil.rmtree(dataset.path / "telemetry" / "session")
    old = Dataset.open(dataset.path, writable=True)
    assert "session" not in old.telemetry_names
    written_before = int(np.asarray(old.telemetry("frame_index")[...]).max())
    assert session_start(old) == SessionStart(session=1, first_frame=written_before + 1)
    instrument, _, _, _ = _setup(tmp_path, "unused")
    assert _run(instrument, plan, old, calibration).state is RunState.DONE
    instrument.close()
    reopened = Dataset.open(dataset.path)
    assert reopened.is_complete() and not (dataset.path / "telemetry" / "session").exists()
    audit = frame_audit(reopened)
    assert (audit.has_sessions, audit.journaled_sessions, audit.frames) == (False, 2, FRAMES)
    assert audit.sessions == () and audit.duplicate_indices == 0
    summary = process_dataset(dataset.path)  # l_avg, attempts and the rest: all it reads is there
    assert summary["scan_pixels"] == 4 * 6 and summary["measured_texels"] > 0
    assert (dataset.path / "field" / "reflectance").is_dir()


def test_the_stamps_follow_the_camera_clock_and_start_again_when_it_goes_back() -> None:
    host = iter([1000.0, 2000.0])
    stamps = FrameStamps(SessionStart(session=3, first_frame=7), clock=lambda: next(host))
    assert stamps.stamp(5.0) == (7, 1000.0)
    assert stamps.stamp(5.25) == (8, 1000.25)  # the camera's interval, on the host's clock
    assert stamps.stamp(0.5) == (9, 2000.0)  # the camera restarted: placed on the host's clock again
    assert stamps.session == 3
