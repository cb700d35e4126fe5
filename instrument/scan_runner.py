"""The scan runner: the raster scan of a ``ScanPlan`` into a ``Dataset``, run on the engine.

The engine (``engine/engine.py``) owns the state machine, retries, pauses, the journal and the laser; the
plan (``plans/raster_scan.py``) says what to acquire and skips what the dataset's journal lists as done,
so the same call starts a scan and resumes it (``dualstage scan --resume``); a resumed session numbers its
frames on from those written (``frame_audit.session_start``). ``run()`` scans in the
calling thread and returns the final state; ``start()`` in a worker thread. Progress goes to
``listener`` as ``RunEvent``s from the scanning thread (the GUI hands them to its own thread).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
from collections.abc import Callable

import numpy as np

from dualstage.processing import fisheye

from .calibration import Calibration
from .dataset import Dataset
from .dataset_lock import WriterLock, remove_partial_chunks
from .engine import messages as m
from .engine.engine import RunAborted, RunEngine
from .engine.events import RunEvent
from .engine.plan import Messages, Plan
from .engine.states import Reason, RunState
from .frame_audit import session_start
from .instrument import Instrument
from .plans.raster_scan import QuickLevel, raster_scan
from .scan_plan import ScanPlan


def quick_level(calibration: Calibration) -> QuickLevel:
    """The quick ``L_avg`` of the scan's telemetry under ``calibration`` (its ports count as black)."""
    calib = calibration.fisheye_calibration()
    weights = fisheye.solid_angle_map(calib)
    if calibration.ports():
        weights = np.where(fisheye.port_mask(calib, calibration.ports()), 0.0, weights)
    per_texel = (weights / (4 * np.pi)).astype(np.float32).reshape(-1)
    return QuickLevel(per_texel, calibration.camera.black_level_dn)


class ScanRunner:
    """Runs (or resumes) one scan on its own engine; ``dataset`` must be open for writing."""

    def __init__(
        self,
        instrument: Instrument,
        plan: ScanPlan,
        dataset: Dataset,
        calibration: Calibration,
        *,
        listener: Callable[[RunEvent], None] | None = None,
    ) -> None:
        self.plan = plan
        self.dataset = dataset

        def listen(event: RunEvent) -> None:
            if event.state.final:  # the plan's own release may not run: one that never started
                self._lock.release()
            if listener is not None:
                listener(event)

        self.engine = RunEngine(instrument, dataset=dataset, retries=plan.retries, listener=listen)
        self._level = quick_level(calibration)
        self._lock = WriterLock(dataset.path, "scan")
        #: What the start found and did: a stale lock taken over, half-written chunk files removed.
        self.notes: list[str] = []

    def scan_plan(self) -> Plan[None]:
        """The raster plan of what the dataset does not hold yet."""
        return raster_scan(
            self.plan,
            self.dataset.layout,
            self._level,
            done_blocks=self.dataset.done_blocks(),
            done_darks=self.dataset.done_darks(),
            session=session_start(self.dataset),
        )

    @property
    def state(self) -> RunState:
        return self.engine.state

    @property
    def reason(self) -> Reason:
        return self.engine.reason

    @property
    def message(self) -> str:
        return self.engine.message

    @property
    def error(self) -> Exception | None:
        return self.engine.error

    @property
    def alive(self) -> bool:
        """Whether the worker thread of ``start`` is still scanning."""
        return self.engine.alive

    def start(self) -> threading.Thread:
        """Scan in a worker thread; an unexpected error ends in ``failed`` and is kept in ``error``.
        ``DatasetLocked`` (raised here, before anything moves) when another writer holds the dataset."""
        plan = self._locked(self.scan_plan())
        try:
            return self.engine.start(plan)
        except BaseException:
            self._lock.release()
            raise

    def run(self) -> RunState:
        """Scan in this thread until done, aborted (idle) or failed (raised); the final state."""
        try:
            with contextlib.suppress(RunAborted):
                self.engine.run(self._locked(self.scan_plan()))
        finally:
            self._lock.release()
        return self.engine.state

    def _locked(self, plan: Plan[None]) -> Plan[None]:
        """``plan`` run under the dataset's writer lock (taken now, released when the plan ends); chunk
        files a killed writer left half-written (zarr's ``*.partial``) are removed once it is held. The
        blocks still being written behind the plan are waited for (``Flush``) before the lock goes."""
        self._lock.acquire()
        self.notes = [*self._lock.notes, *remove_partial_chunks(self.dataset.path)]
        lock, messages = self._lock, plan.messages

        def held() -> Messages[None]:
            try:
                yield from messages
                yield m.Flush()
            finally:
                lock.release()

        return dataclasses.replace(plan, messages=held())

    def pause(self) -> None:
        self.engine.pause()

    def resume(self) -> None:
        self.engine.resume()

    def abort(self) -> None:
        self.engine.abort()

    def wait(self, timeout: float | None = None) -> RunState:
        """Wait for the worker thread of ``start``; the state."""
        return self.engine.wait(timeout)
