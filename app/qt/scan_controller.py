"""Starting, steering and finishing scans for the desktop application.

Creating or reopening a dataset touches the disk and the devices, so it runs in the device queue; the
scan itself runs in the runner's thread (``ScanSession``). The runner's state changes arrive here as a
queued Qt signal, in order, and leave as ``state_changed``; ``finished`` fires once per scan with its
last event (done, aborted or failed).
"""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QObject, Signal, Slot

from dualstage.instrument.calibration import Calibration
from dualstage.instrument.dataset_lock import DatasetLocked
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.scan_plan import ScanPlan
from dualstage.instrument.scan_setup import ScanSetup, create_scan_dataset, reopen_scan

from ..models.device_session import ConnectedInstrument, DeviceSession, InstrumentChoice
from ..models.scan_session import ScanSession
from .tasks import QtTaskQueue

log = logging.getLogger(__name__)


class QtScanController(QObject):
    """See the module docstring."""

    started = Signal(object)  # the ScanSession
    state_changed = Signal(object)  # a RunEvent without a frame
    finished = Signal(object)  # the last RunEvent
    failed_to_start = Signal(str, object, str)  # what, the exception, what to do
    instrument_adopted = Signal(object)  # ConnectedInstrument of a resumed dataset
    _from_scan = Signal(object)

    def __init__(self, devices: DeviceSession, tasks: QtTaskQueue, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.devices, self.tasks = devices, tasks
        self.session: ScanSession | None = None
        self.preparing = False
        self._from_scan.connect(self._on_scan_event)

    @property
    def active(self) -> bool:
        """A scan is being prepared or runs (paused included)."""
        return self.preparing or (self.session is not None and self.session.active)

    # --- starting ---------------------------------------------------------------------------------
    def start_new(
        self, plan: ScanPlan, out: Path, connected: ConnectedInstrument, calibration: Calibration
    ) -> None:
        """Create the dataset at ``out`` (in the device thread) and scan ``plan`` into it."""
        if self.active:
            raise RuntimeError("a scan is already running")
        choice = connected.choice
        self.preparing = True

        def work() -> ScanSession:
            # From separate device plugins the instrument's description records each with its options.
            options = choice.options.get(choice.instrument, {}) if choice.instrument else {}
            name = choice.instrument
            setup = create_scan_dataset(
                out,
                plan,
                connected.instrument,
                calibration,
                instrument_name=name,
                options=options,
                field="output",
                resume="finish it with Resume interrupted scan",
            )
            return self._session(setup, connected.saturation_dn)

        todo = "Choose a new output directory (or correct what the message names) and start again."
        failed = lambda exc: self._not_started(f"Creating {out} failed", exc, todo)  # noqa: E731
        self.tasks.submit(work, self._begin, failed)

    def resume_dataset(self, path: Path) -> None:
        """Reopen an interrupted dataset, connect the instrument it records, fill the progress image
        with what was written, and scan what is missing."""
        if self.active:
            raise RuntimeError("a scan is already running")
        self.preparing = True

        def work() -> tuple[ConnectedInstrument, ScanSession]:
            setup = reopen_scan(path, self.devices.registry)
            if setup.dataset.is_complete():
                raise ValueError(f"{path}: already complete: nothing to resume")
            choice = InstrumentChoice.from_recorded(setup.plugins)
            connected = self.devices.adopt(choice, setup.instrument)
            session = self._session(setup, connected.saturation_dn)
            session.seed_from_dataset()
            return connected, session

        def done(result: tuple[ConnectedInstrument, ScanSession]) -> None:
            connected, session = result
            self.instrument_adopted.emit(connected)
            self._begin(session)

        todo = "Choose a dataset whose scan was interrupted (dualstage info DATASET says how complete it is)."
        self.tasks.submit(work, done, lambda exc: self._not_started(f"Resuming {path} failed", exc, todo))

    def _session(self, setup: ScanSetup, saturation_dn: float) -> ScanSession:
        return ScanSession(setup, saturation_dn=saturation_dn, on_state=self._from_scan.emit)

    def _begin(self, session: ScanSession) -> None:
        try:
            session.start()  # takes the dataset's writer lock: another writer is refused here
        except DatasetLocked as exc:
            self._not_started("The scan did not start", exc, "Wait until the other writer has finished.")
            return
        self.preparing = False
        self.session = session
        written = session.start_counts.written_text()
        log.info("scanning into %s (%s already written)", session.setup.dataset.path, written)
        for note in session.runner.notes:
            log.info("%s", note)
        self.started.emit(session)  # its events are queued to this thread: they come after this

    def _not_started(self, what: str, exc: BaseException, todo: str) -> None:
        self.preparing = False
        self.failed_to_start.emit(what, exc, todo if isinstance(exc, ValueError) else "")

    # --- steering ---------------------------------------------------------------------------------
    def pause(self) -> None:
        if self.session is not None:
            self.session.pause()

    def resume(self) -> None:
        if self.session is not None:
            self.session.resume()

    def abort(self) -> None:
        if self.session is not None:
            self.session.abort()

    @Slot(object)
    def _on_scan_event(self, event: RunEvent) -> None:
        self.state_changed.emit(event)
        if event.state.final and self.session is not None:
            log.info("scan %s: %s", event.state.value, event.message)
            self.finished.emit(event)
