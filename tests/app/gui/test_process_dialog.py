"""Processing from the window: the Qt-free job (cancel, continue, the time left), the Process dialog on a
real dataset (process, cancel part way, continue, relight), and a dataset opened to relight before it
was processed."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import zarr
from PySide6.QtCore import Qt

from dualstage.app.models.processing_job import DatasetReadiness, JobState, ProcessingJob
from dualstage.instrument.dataset_info import field_state
from dualstage.instrument.process_dataset import process_dataset

from ...virtual_datasets import record
from .gui_helpers import StallMeter, dialog


@pytest.fixture
def scan(tmp_path):
    """A complete 4 x 4 scan (blocks of 2 x 2: four blocks), not processed."""
    dataset, _ = record(tmp_path / "scan", rows=4, cols=4)
    return dataset.path


def _gated(gate, reached):
    """``process_dataset`` that stops in its progress after the first block until ``gate`` is set."""

    def process(path, **kwargs):
        progress = kwargs.pop("progress")

        def held(done, total):
            progress(done, total)
            if done == 1 and not gate.is_set():
                reached.set()
                gate.wait(30)

        return process_dataset(path, progress=held, **kwargs)

    return process


def test_a_job_cancelled_part_way_continues_to_the_field_a_whole_run_makes(scan, tmp_path):
    readiness = DatasetReadiness.read(scan)
    assert readiness.problem == "" and readiness.field == "none" and readiness.blocks == 4
    assert "not processed yet" in readiness.text()
    gate, reached = threading.Event(), threading.Event()
    job = ProcessingJob(scan, process=_gated(gate, reached))
    assert job.status().text() == "Ready: press Process."
    job.start()
    assert reached.wait(60)
    status = job.status()
    assert status.state is JobState.RUNNING and (status.done, status.total) == (1, 4)
    assert status.text().startswith("Processing: 1 of 4 blocks")
    job.cancel()
    assert job.status().state is JobState.CANCELLING
    gate.set()
    assert job.wait(60)
    status = job.status()
    assert status.state is JobState.CANCELLED and status.done == 1
    assert "press Continue" in status.text()
    assert DatasetReadiness.read(scan).field == "interrupted"
    job.start()  # continue
    assert job.wait(60)
    status = job.status()
    assert status.state is JobState.DONE, status.error
    assert status.summary["resumed_blocks"] == 1 and status.resumed == 1
    assert "Press Relight" in status.text()
    continued = zarr.open_group(scan, mode="r")["field/reflectance"][...]
    whole, _ = record(tmp_path / "again", rows=4, cols=4)  # the same stage and seed, processed in one go
    process_dataset(whole.path)
    np.testing.assert_array_equal(continued, zarr.open_group(whole.path, mode="r")["field/reflectance"][...])


def test_a_failure_and_an_unfinished_scan_are_said_in_words(tmp_path):
    unfinished, _ = record(tmp_path / "scan", rows=2, cols=3, skip=((1, 0, 1),))
    readiness = DatasetReadiness.read(unfinished.path)
    assert "unfinished (1 of 6 blocks missing): resume it first" in readiness.problem
    assert "not a dualstage dataset" in DatasetReadiness.read(tmp_path).problem
    damaged, _ = record(tmp_path / "damaged", rows=2, cols=3)
    next(p for p in (damaged.path / "telemetry" / "l_avg" / "c").rglob("*") if p.is_file()).write_bytes(b"")
    problem = DatasetReadiness.read(damaged.path).problem
    assert (
        problem.startswith("damaged: 1 damaged chunk(s) (telemetry/l_avg/c/") and "empty (0 bytes)" in problem
    )
    assert f"`dualstage verify --repair {damaged.path}`" in problem
    (damaged.path / "journal.jsonl").unlink()
    assert DatasetReadiness.read(damaged.path).problem.startswith("journal.jsonl is missing")
    job = ProcessingJob(tmp_path, process=lambda path, **kw: (_ for _ in ()).throw(OSError("disk gone")))
    job.start()
    job.wait(10)
    assert job.status().state is JobState.FAILED and job.status().text() == "Failed: disk gone"


@pytest.mark.gui
def test_the_process_dialog_processes_cancels_continues_and_opens_relight(qtbot, window, scan):
    dialog_ = window.open_process_dialog(scan)
    assert window.open_process_dialog(scan) is dialog_  # one per dataset
    gate, reached = threading.Event(), threading.Event()
    dialog_.job = ProcessingJob(scan, process=_gated(gate, reached))
    assert "not processed yet" in dialog_.about_label.text()
    assert dialog_.process_button.text() == "Process" and not dialog_.relight_button.isEnabled()
    dialog_.cluster.setChecked(True)
    assert not dialog_.process_button.isEnabled()  # a cluster needs an address
    dialog_.address.setText("tcp://host")
    assert not dialog_.process_button.isEnabled() and "port" in dialog_.process_button.toolTip()
    assert dialog_.status_label.text().startswith("Cluster address: tcp://host: give the host and the port")
    dialog_.address.setText("localhost:8786")  # as dask reads it: tcp:// is the default
    assert dialog_.process_button.isEnabled() and dialog_.scheduler() == "tcp://localhost:8786"
    dialog_.address.setText("tcp://127.0.0.1:8786")
    assert dialog_.process_button.isEnabled() and dialog_.scheduler() == "tcp://127.0.0.1:8786"
    dialog_.threads.setChecked(True)
    qtbot.mouseClick(dialog_.process_button, Qt.MouseButton.LeftButton)
    assert reached.wait(60)
    qtbot.waitUntil(lambda: "1 of 4 blocks" in dialog_.status_label.text(), timeout=5_000)
    assert dialog_.cancel_button.isEnabled() and not dialog_.process_button.isEnabled()
    qtbot.mouseClick(dialog_.cancel_button, Qt.MouseButton.LeftButton)
    gate.set()
    qtbot.waitUntil(lambda: dialog_.job.status().state is JobState.CANCELLED, timeout=30_000)
    qtbot.waitUntil(lambda: dialog_.process_button.text() == "Continue", timeout=5_000)
    assert "Cancelled after 1 of 4 blocks" in dialog_.status_label.text()
    qtbot.mouseClick(dialog_.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(dialog_.relight_button.isEnabled, timeout=60_000)
    assert field_state(scan) == "processed" and dialog_.progress.value() == 4
    assert "Processed in" in dialog_.status_label.text()
    qtbot.mouseClick(dialog_.relight_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(window.relight_windows) == 1, timeout=10_000)
    assert window.relight_windows[0].dataset == scan
    window.relight_windows[0].close()


@pytest.mark.gui
def test_relighting_an_unprocessed_dataset_offers_to_process_it_first(qtbot, window, scan):
    assert window.open_relight_window(scan) is None and window.relight_windows == []
    box = dialog("confirm-dialog")
    assert box is not None and "has no reflectance field yet" in box.text()
    yes = next(b for b in box.buttons() if b.text() == "Process")
    qtbot.mouseClick(yes, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: scan.resolve() in window.process_dialogs, timeout=5_000)
    window.process_dialogs[scan.resolve()].close()


@pytest.mark.gui
def test_the_window_stays_responsive_while_a_dataset_is_processed(qtbot, window, tmp_path):
    dataset, _ = record(tmp_path / "big", rows=8, cols=8, scene="glossy-sphere")  # 16 blocks
    process = window.open_process_dialog(dataset.path)
    meter = StallMeter()
    meter.start()
    qtbot.mouseClick(process.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: process.job.status().state is JobState.DONE, timeout=120_000)
    stall_ms = meter.stop()
    status = process.job.status()
    print(
        f"longest event-loop stall while processing: {stall_ms:.1f} ms over {len(meter.gaps)} ticks; "
        f"processed in {status.elapsed_s:.1f} s"
    )
    # Not a speed test (as the scan's, docs/desktop-application.md): the window never waits for the
    # processing, which runs for seconds; a stall past 250 ms would mean it did.
    assert stall_ms < 250.0
    process.close()


@pytest.mark.gui
def test_a_failed_processing_says_why_and_the_bar_is_not_left_busy(qtbot, window, scan):
    dialog_ = window.open_process_dialog(scan)
    dialog_.job = ProcessingJob(scan, process=lambda path, **kw: (_ for _ in ()).throw(OSError("disk gone")))
    qtbot.mouseClick(dialog_.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: dialog_.status_label.text() == "Failed: disk gone", timeout=10_000)
    assert dialog_.progress.maximum() == 1 and dialog_.process_button.text() == "Process"
    dialog_.close()
