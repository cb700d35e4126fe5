"""The resume dialog's model: which datasets of a folder are complete, and what one holds (Qt-free)."""

from __future__ import annotations

import pytest

from dualstage.app.models.resume_choice import resume_summary, scan_folder_datasets
from tests.virtual_datasets import record


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scans")
    record(folder / "scan-a", rows=2, cols=2, block=(1, 2), exposures=(6e-5, 2e-3))
    record(folder / "scan-b", rows=2, cols=2, block=(1, 2), exposures=(6e-5, 2e-3), skip=((1, 1, 0),))
    (folder / "notes").mkdir()  # not a dataset: not listed
    return folder


def test_the_folder_lists_its_datasets_marking_the_incomplete_ones(scans):
    listed = scan_folder_datasets(scans)
    assert [d.path.name for d in listed] == ["scan-a", "scan-b"]
    assert [d.complete for d in listed] == [True, False]
    assert listed[0].describe() == "scan-a \N{EM DASH} complete"
    assert listed[1].describe().startswith("scan-b \N{EM DASH} incomplete, ")


def test_the_summary_says_how_much_is_written_of_which_exposures_and_when(scans):
    summary = resume_summary(scans / "scan-b")
    assert summary.can_resume and not summary.complete
    lines = summary.text.splitlines()
    assert lines[0] == "incomplete: can be resumed"
    assert lines[1].startswith("6 of 8 scan frames and 2 of 2 dark frames written (")
    assert lines[2] == "2 exposures (60 \N{MICRO SIGN}s, 2 ms), bracket point"
    assert lines[3].startswith("last written 20")


def test_a_complete_dataset_cannot_be_resumed_and_the_summary_says_so(scans):
    summary = resume_summary(scans / "scan-a")
    assert not summary.can_resume
    assert summary.text.startswith("complete: nothing to resume")
    assert "8 of 8 scan frames" in summary.text and "dualstage process" in summary.text
