"""One scan as the desktop application runs it (Qt-free): the runner, its record, the display hand-off.

The runner scans in its own thread and reports every event to ``_listen``, in that thread. Frame events
go to the ``ScanRecord`` (the monitors' series and progress image) and to a ``LatestValue`` the display
takes from at its own rate; events without a frame (state changes, a few per scan) go to ``on_state``
in order, so none is lost. Storage is the runner's: the display can drop frames, the dataset never does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.states import RunState
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.instrument.scan_setup import ScanSetup

from .latest_value import LatestValue
from .scan_record import ScanRecord
from .scan_status import FrameCounts


class ScanSession:
    """The scan of ``setup`` (its instrument already connected); see the module docstring.

    Made in a worker thread: ``start_counts`` (what the dataset held when the session was made) reads the
    dataset's journal.
    """

    def __init__(
        self, setup: ScanSetup, *, saturation_dn: float, on_state: Callable[[RunEvent], None]
    ) -> None:
        self.setup = setup
        plan = setup.plan
        black = setup.calibration.camera.black_level_dn
        self.record = ScanRecord(
            plan.rows,
            plan.cols,
            black_dn=black,
            saturation_dn=saturation_dn,
            exposures=len(plan.exposures),
            bracket=plan.bracket,
        )
        self.start_counts = FrameCounts.of(plan, setup.dataset)
        self.latest = LatestValue[RunEvent]()
        self._on_state = on_state
        self.runner = ScanRunner(
            setup.instrument, plan, setup.dataset, setup.calibration, listener=self._listen
        )

    def _listen(self, event: RunEvent) -> None:  # the scan thread
        if event.frame is not None:
            self.record.add(event)
            self.latest.put(event)
        else:
            self._on_state(event)

    def seed_from_dataset(self) -> None:
        """Fill the energy image with the frames an interrupted scan already wrote (reads the dataset's
        telemetry: call it in a worker thread, before ``start``)."""
        dataset, plan = self.setup.dataset, self.setup.plan
        done = np.zeros((len(plan.exposures), plan.rows, plan.cols), dtype=bool)
        for e, bi, bj in dataset.done_blocks():
            rows, cols = plan.block_slices(bi, bj)
            done[e, rows, cols] = True
        if not done.any():
            return
        self.record.seed_energy(
            np.asarray(dataset.telemetry("l_avg")[...]),
            np.asarray(dataset.telemetry("exposure")[...]),
            np.asarray(dataset.telemetry("saturated")[...]),
            done,
        )

    def start(self) -> None:
        self.runner.start()

    def pause(self) -> None:
        self.runner.pause()

    def resume(self) -> None:
        self.runner.resume()

    def abort(self) -> None:
        self.runner.abort()

    @property
    def state(self) -> RunState:
        return self.runner.state

    @property
    def active(self) -> bool:
        """Whether the scan thread is still at work (or about to be)."""
        return self.runner.alive or self.runner.state.active
