"""File > Verify a dataset: a sound dataset says so; a damaged one names what is damaged and offers Repair,
which marks the damaged block to be scanned again and says, in the window's menus, what to do next."""

from __future__ import annotations

import json

import pytest
from PySide6.QtWidgets import QMessageBox

from dualstage.instrument.dataset import Dataset

from ...virtual_datasets import record
from .gui_helpers import dialog


@pytest.mark.gui
def test_verify_says_sound_or_names_the_damage_and_repair_marks_it_for_the_scan(qtbot, window, tmp_path):
    dataset, _ = record(tmp_path / "scan", rows=2, cols=3)
    window.verifier.verify(dataset.path)
    qtbot.waitUntil(lambda: dialog("verify-dialog") is not None, timeout=20000)
    box = dialog("verify-dialog")
    assert box.text() == "The dataset is sound." and "chunks" in box.informativeText()
    box.done(0)

    chunk = dataset.path / "raw" / "frames" / "c" / "1" / "0" / "1" / "0" / "0" / "0"
    chunk.write_bytes(chunk.read_bytes()[:100])  # exposure 1, block (0, 1): cut short
    window.verifier.verify(dataset.path)
    qtbot.waitUntil(
        lambda: (b := dialog("verify-dialog")) is not None and "damaged" in b.text(), timeout=20000
    )
    box = dialog("verify-dialog")
    assert "raw/frames/c/1/0/1/0/0/0: truncated or overwritten" in box.informativeText()
    assert "of exposure 1 (block 0, 1)" in box.informativeText() and "Repair removes" in box.informativeText()
    repair = next(b for b in box.buttons() if b.objectName() == "repair-button")
    repair.click()
    qtbot.waitUntil(lambda: dialog("repair-dialog") is not None, timeout=20000)
    done = dialog("repair-dialog")
    assert "block (0, 1) of exposure 1: its chunks removed" in done.informativeText()
    assert "File > Resume interrupted scan" in done.informativeText()
    assert done.icon() is QMessageBox.Icon.Information
    last = json.loads((dataset.path / "journal.jsonl").read_text().splitlines()[-1])
    assert last["event"] == "invalidated" and (last["exposure"], last["block"]) == (1, [0, 1])
    assert Dataset.open(dataset.path).missing_blocks() == [(1, 0, 1)]
    done.done(0)
