"""`dualstage info` on the frames of a real scan: which session wrote how many, and what was taken again."""

from __future__ import annotations

import json
import shutil

from dualstage.app.cli import main as cli
from dualstage.instrument.dataset import Dataset
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.scan_runner import ScanRunner

from ..instrument.test_scan_runner import _pause_listener, _run, _setup


def _scan_with_a_fault_and_a_resume(tmp_path):
    """A 4 x 6 scan (2 exposures, 2 x 2 blocks) whose 2nd block is found dark and taken again, aborted in
    its 5th block and resumed by a second session to the end."""
    instrument, plan, dataset, calibration = _setup(tmp_path)
    rig, frames = instrument.laser.rig, {"n": 0}

    def act(event: RunEvent) -> None:
        if event.frame is not None:
            frames["n"] += 1
            if frames["n"] == 6:
                rig.set_interlock(False)
            if frames["n"] == 22:  # the 5th block after the 2nd was taken again
                runner.abort()

    paused, _, listen = _pause_listener(act)
    runner = ScanRunner(instrument, plan, dataset, calibration, listener=listen)
    runner.start()
    assert paused.wait(30)
    rig.set_interlock(True)
    runner.resume()
    assert runner.wait(60) is RunState.IDLE
    instrument.close()
    instrument, _, _, _ = _setup(tmp_path, "unused")
    assert (
        _run(instrument, plan, Dataset.open(dataset.path, writable=True), calibration).state is RunState.DONE
    )
    instrument.close()
    return dataset.path


def test_info_says_which_session_wrote_the_frames_and_what_was_taken_again(tmp_path, capsys):
    path = _scan_with_a_fault_and_a_resume(tmp_path)
    cli.main(["info", str(path)])
    lines = dict(line.split(maxsplit=1) for line in capsys.readouterr().out.splitlines()[1:])
    # Session 0 kept its first 4 blocks (16 frames; the dark one taken again), session 1 the other 8.
    assert lines["sessions"] == ("2 sessions; frames written by session 0: 16, 1: 32; every frame_index once")
    assert lines["retaken"] == "4 frames discarded and taken again after a fault"
    cli.main(["info", str(path), "--json"])
    audit = json.loads(capsys.readouterr().out)["frame_audit"]
    assert [(s["session"], s["frames"], s["first_index"], s["discarded"]) for s in audit["sessions"]] == [
        (0, 16, 0, 4),
        (1, 32, 20, 0),
    ]


def test_info_of_a_dataset_from_before_sessions_says_drops_cannot_be_told(tmp_path, capsys):
    path = _scan_with_a_fault_and_a_resume(tmp_path)
    shutil.rmtree(path / "telemetry" / "session")
    cli.main(["info", str(path)])
    sessions = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("sessions"))
    assert "written before frames recorded their session" in sessions
    assert "0 frame_index values held by more than one frame" in sessions
