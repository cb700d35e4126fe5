"""File > Verify a dataset: the checksums of every chunk checked off the GUI thread, the report in a box,
and for a damaged dataset a Repair that marks what is damaged to be scanned or processed again.

The wording is ``models.verify_report``'s, the same as ``dualstage verify``; what to do next is said in
the window's own terms (File > Resume interrupted scan, File > Process a dataset).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import QMessageBox, QWidget

from dualstage.instrument.dataset_repair import RepairReport, repair_dataset
from dualstage.instrument.dataset_verify import VerifyReport, verify_dataset

from ..models.verify_report import repair_lines, report_lines
from .messages import show_error
from .tasks import QtTaskQueue

REPAIR_ADVICE = (
    "Repair removes the damaged chunks and marks them to be taken again: the scan's blocks by resuming "
    "the scan, the field's by processing it. If you have a copy of the dataset, restore the damaged files "
    "from it instead."
)


def window_next_steps(repaired: RepairReport) -> str:
    """What to do after ``repaired``, with the window's menus."""
    if repaired.rescan:
        return (
            f"Resume the scan (File > Resume interrupted scan) to take the {repaired.rescan} removed set(s) "
            "again, then process it (File > Process a dataset)."
        )
    if repaired.reprocess:
        return "Process the dataset (File > Process a dataset) to make its field again."
    return (
        "Nothing more to do." if not repaired.left else "Restore the files named from a copy of the dataset."
    )


class QtVerifier:
    """Verifies and repairs datasets for ``parent`` on ``tasks`` (the window's disk queue); the boxes it
    opens are named ``verify-dialog`` and ``repair-dialog``."""

    def __init__(self, parent: QWidget, tasks: QtTaskQueue) -> None:
        self.parent, self.tasks = parent, tasks
        self.box: QMessageBox | None = None

    def verify(self, dataset: Path) -> None:
        self.tasks.submit(
            lambda: verify_dataset(dataset),
            self._verified,
            lambda exc: self._failed(f"Verifying {dataset} failed", exc),
        )

    def _failed(self, what: str, exc: BaseException) -> None:
        self.box = show_error(self.parent, what, exc)

    def _verified(self, report: VerifyReport) -> None:
        lines = report_lines(report)
        if report.ok:
            box = QMessageBox(
                QMessageBox.Icon.Information, "Verify", "The dataset is sound.", parent=self.parent
            )
            box.setInformativeText(lines[0])
            box.addButton(QMessageBox.StandardButton.Close)
        else:
            box = QMessageBox(
                QMessageBox.Icon.Warning, "Verify", "The dataset is damaged.", parent=self.parent
            )
            damaged = [line.removeprefix("DAMAGED").strip() for line in lines if line.startswith("DAMAGED")]
            more = f"\n(and {len(damaged) - 3} more: Show Details)" if len(damaged) > 3 else ""
            box.setInformativeText("\n".join(damaged[:3]) + more + "\n\n" + REPAIR_ADVICE)
            box.setDetailedText("\n".join(lines))
            repair = box.addButton("Repair", QMessageBox.ButtonRole.DestructiveRole)
            repair.setObjectName("repair-button")
            box.addButton(QMessageBox.StandardButton.Close)
            box.buttonClicked.connect(lambda clicked: self.repair(report.path) if clicked is repair else None)
        box.setObjectName("verify-dialog")
        self.box = box
        box.open()

    def repair(self, dataset: Path) -> None:
        self.tasks.submit(
            lambda: repair_dataset(dataset),
            self._repaired,
            lambda exc: self._failed(f"Repairing {dataset} failed", exc),
        )

    def _repaired(self, repaired: RepairReport) -> None:
        lines = repair_lines(repaired)
        done = [line for line in lines if line.startswith(("repaired", "NOT MENDED"))]
        box = QMessageBox(
            QMessageBox.Icon.Information, "Repair", "The dataset was repaired.", parent=self.parent
        )
        box.setInformativeText("\n".join(done[:6]) + "\n\n" + window_next_steps(repaired))
        box.setDetailedText("\n".join(lines))
        box.addButton(QMessageBox.StandardButton.Close)
        box.setObjectName("repair-dialog")
        self.box = box
        box.open()
