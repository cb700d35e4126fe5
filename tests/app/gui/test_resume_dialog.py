"""The resume dialog: the scan folder's datasets marked complete or incomplete, the chosen one's summary,
and Resume only for an incomplete one (a real dialog; the main window opens it on its scan folder)."""

import pytest
from PySide6.QtCore import Qt

from dualstage.app.qt.resume_dialog import QtResumeDialog
from tests.virtual_datasets import record

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scans")
    record(folder / "scan-a", rows=2, cols=2, block=(1, 2), exposures=(6e-5, 2e-3))
    record(folder / "scan-b", rows=2, cols=2, block=(1, 2), exposures=(6e-5, 2e-3), skip=((1, 1, 0),))
    return folder


def test_the_dialog_marks_the_incomplete_dataset_and_resumes_only_it(qtbot, scans):
    dialog = QtResumeDialog(scans)
    qtbot.addWidget(dialog)
    chosen = []
    dialog.chosen.connect(chosen.append)
    texts = [dialog.datasets.item(k).text() for k in range(dialog.datasets.count())]
    assert texts[0] == "scan-a \N{EM DASH} complete" and "incomplete" in texts[1]
    assert dialog.selected_path() == scans / "scan-b"  # the incomplete one is proposed
    assert dialog.summary_label.text().startswith("incomplete: can be resumed\n6 of 8 scan frames")
    assert "2 exposures" in dialog.summary_label.text() and "last written" in dialog.summary_label.text()
    assert dialog.resume_button.isEnabled()

    dialog.datasets.setCurrentRow(0)
    assert dialog.summary_label.text().startswith("complete: nothing to resume")
    assert not dialog.resume_button.isEnabled()
    dialog.accept()
    assert chosen == []  # a complete dataset is refused

    dialog.datasets.setCurrentRow(1)
    qtbot.mouseClick(dialog.resume_button, Qt.MouseButton.LeftButton)
    assert chosen == [scans / "scan-b"]


def test_the_window_opens_it_on_the_scan_folder_through_the_disk_queue(qtbot, window, scans):
    window.scan_panel.set_output_path(scans / "scan-new")
    requested = []
    window.scan_panel.resume_dataset_requested.connect(requested.append)
    window.actions_by_key["resume_dataset"].trigger()
    dialog = window.scan_panel.resume_dialog
    assert isinstance(dialog, QtResumeDialog) and dialog.folder == scans
    qtbot.waitUntil(dialog.resume_button.isEnabled, timeout=10_000)
    assert dialog.selected_path() == scans / "scan-b"
    dialog.reject()
    assert requested == []
