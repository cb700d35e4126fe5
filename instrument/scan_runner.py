"""The scan runner: runs a ``ScanPlan`` on an ``Instrument`` into a ``Dataset``; it owns the state machine.

States: idle -> running -> (pausing -> paused -> running)* -> done, or -> stopping -> idle (aborted), or
failed. Pause and abort take effect at the next checkpoint, between scan points, never inside a bracket.
A device timeout is retried ``plan.retries`` times; then, and on any other device error or a failed write,
the runner pauses with the error in its message, holding the data not yet written, and ``resume()`` tries
again. Nothing is written for a block until all its frames are in; a block is journaled only once it is
on disk (``Dataset.write_block``), so an abort or a crash loses at most the block being acquired, and
``dualstage scan --resume`` acquires exactly the blocks the journal does not list.

``run()`` scans in the calling thread; ``start()`` in a worker thread. Progress goes to ``listener`` as
``ScanEvent``s from the scanning thread (the GUI hands them to its own thread).
"""

from __future__ import annotations

import collections
import contextlib
import functools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from dualstage.processing import fisheye

from .calibration import Calibration
from .dataset import Dataset, DatasetWriteError
from .devices import Frame, TriggerMode
from .errors import DeviceError, DeviceTimeout
from .instrument_bundle import Instrument
from .scan_plan import ScanPlan

T = TypeVar("T")
log = logging.getLogger(__name__)


class ScanState(StrEnum):
    IDLE = "idle"
    RUNNING = "running"
    PAUSING = "pausing"
    PAUSED = "paused"
    STOPPING = "stopping"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class ScanEvent:
    """A progress report: counts, rates, the last frame's quick ``L_avg`` (DN/s) and saturation."""

    state: ScanState
    points_done: int
    points_total: int
    frames_per_second: float
    eta_s: float | None
    l_avg: tuple[float, ...] | None = None
    saturated: float | None = None
    message: str = ""
    frame: Frame | None = None
    pixel: tuple[int, int, int] | None = None  # (exposure, row, col) of ``frame``
    retakes: int = 0  # grabs of ``frame`` beyond the first: frames lost (dropped) and taken again


class _Aborted(Exception):
    pass


class ScanRunner:
    """Runs one plan; see the module docstring. ``dataset`` must be open for writing."""

    def __init__(
        self,
        instrument: Instrument,
        plan: ScanPlan,
        dataset: Dataset,
        calibration: Calibration,
        *,
        listener: Callable[[ScanEvent], None] | None = None,
    ) -> None:
        self.instrument = instrument
        self.plan = plan
        self.dataset = dataset
        self.listener = listener
        self._commands = plan.commands()
        self._state = ScanState.IDLE
        self._message = ""
        self._cond = threading.Condition()
        self._pause_requested = False
        self._abort_requested = False
        self._thread: threading.Thread | None = None
        self._finished = threading.Event()  # set when the worker thread of ``start`` has returned
        self.error: Exception | None = None
        self._frame_times: collections.deque[float] = collections.deque(maxlen=64)
        layout = dataset.layout
        self._points_total = plan.rows * plan.cols * len(plan.exposures)
        self._points_done = sum(_block_size(plan, bi, bj) for _, bi, bj in dataset.done_blocks())
        self._frames_left_at_start = self._points_total - self._points_done
        calib = calibration.fisheye_calibration()
        weights = fisheye.solid_angle_map(calib)
        if calibration.ports():
            weights = np.where(fisheye.port_mask(calib, calibration.ports()), 0.0, weights)
        self._l_avg_weights = (weights / (4 * np.pi)).astype(np.float32).reshape(-1)
        self._black = np.float32(calibration.camera.black_level_dn)
        del layout

    # --- control (any thread) ---------------------------------------------------------------------
    @property
    def state(self) -> ScanState:
        with self._cond:
            return self._state

    @property
    def message(self) -> str:
        with self._cond:
            return self._message

    def start(self) -> threading.Thread:
        """Scan in a worker thread; returns it. An unexpected error ends in ``failed`` and is kept in
        ``error`` (not raised in the worker)."""
        with self._cond:
            self._set(ScanState.RUNNING, "starting")

        def work() -> None:
            try:
                self.run()
            except Exception as exc:  # kept for the caller; the state and journal say "failed"
                self.error = exc
            finally:
                self._finished.set()

        self._finished.clear()

        self._thread = threading.Thread(target=work, name="scan-runner", daemon=True)
        self._thread.start()
        return self._thread

    @property
    def alive(self) -> bool:
        """Whether the worker thread of ``start`` is still scanning."""
        return self._thread is not None and not self._finished.is_set()

    def pause(self) -> None:
        with self._cond:
            if self._state is ScanState.RUNNING:
                self._pause_requested = True
                self._set(ScanState.PAUSING, "pausing after the current point")

    def resume(self) -> None:
        with self._cond:
            self._pause_requested = False
            if self._state in (ScanState.PAUSED, ScanState.PAUSING):
                self._set(ScanState.RUNNING, "")
            self._cond.notify_all()

    def abort(self) -> None:
        with self._cond:
            self._abort_requested = True
            if self._state in (ScanState.RUNNING, ScanState.PAUSING, ScanState.PAUSED):
                self._set(ScanState.STOPPING, "stopping after the current point")
            self._cond.notify_all()

    def wait(self, timeout: float | None = None) -> ScanState:
        """Wait for the worker thread to finish (``start``); returns the final state."""
        # An event, not Thread.join: a join that Ctrl-C interrupts (KeyboardInterrupt inside its lock wait)
        # can leave the thread marked as stopped while it still runs (CPython 3.11, bpo-45274's fix), and
        # every later join then returns at once: the command closed the instrument under the running scan
        # ("not connected", "cannot schedule new futures after shutdown") and never journaled its abort.
        if self._thread is not None:
            self._finished.wait(timeout)
        return self.state

    # --- the scan ---------------------------------------------------------------------------------
    def run(self) -> ScanState:
        """Scan until done, aborted or failed; returns the final state."""
        journal = self.dataset.journal
        with self._cond:
            self._set(ScanState.RUNNING, "")
        journal.append("resume" if self.dataset.done_blocks() or self.dataset.done_darks() else "start")
        try:
            self._retrying("switch the laser on", self._laser_on)
            if self.plan.bracket == "pass":
                for e in range(len(self.plan.exposures)):
                    self._darks(e)
                    for bi, bj in self.plan.block_order():
                        if (e, bi, bj) not in self.dataset.done_blocks():
                            self._block(bi, bj, [e])
            else:
                for e in range(len(self.plan.exposures)):
                    self._darks(e)
                done = self.dataset.done_blocks()
                for bi, bj in self.plan.block_order():
                    todo = [e for e in range(len(self.plan.exposures)) if (e, bi, bj) not in done]
                    if todo:
                        self._block(bi, bj, todo)
        except _Aborted:
            self._laser_off()
            journal.append("abort")
            with self._cond:
                self._set(ScanState.IDLE, "aborted: what was written is kept; resume to finish")
            return self.state
        except Exception as exc:
            self._laser_off()
            with self._cond:
                aborting = self._abort_requested
            if aborting:  # a failure while stopping (the process is shutting down) is part of the abort
                journal.append("abort", note=f"{type(exc).__name__}: {exc}")
                with self._cond:
                    self._set(ScanState.IDLE, "aborted: what was written is kept; resume to finish")
                return self.state
            journal.append("error", message=str(exc))
            with self._cond:
                self._set(ScanState.FAILED, f"{type(exc).__name__}: {exc}")
            raise
        self._laser_off()
        journal.append("done")
        with self._cond:
            self._set(ScanState.DONE, "complete")
        return self.state

    def _set(self, state: ScanState, message: str) -> None:
        self._state = state
        self._message = message
        self._emit()

    def _emit(self, **fields: Any) -> None:
        if self.listener is None:
            return
        fps = 0.0
        if len(self._frame_times) >= 2:
            span = self._frame_times[-1] - self._frame_times[0]
            fps = (len(self._frame_times) - 1) / span if span > 0 else 0.0
        left = self._points_total - self._points_done
        event = ScanEvent(
            state=self._state,
            points_done=self._points_done,
            points_total=self._points_total,
            frames_per_second=fps,
            eta_s=left / fps if fps > 0 else None,
            message=self._message,
            **fields,
        )
        try:
            self.listener(event)
        except Exception:  # a broken monitor must not stop the scan
            log.exception("scan listener failed on %s", event.state)

    # --- checkpoints, retries, pauses -------------------------------------------------------------
    def _checkpoint(self) -> None:
        """Between points: honour pause and abort requests."""
        with self._cond:
            if self._abort_requested:
                raise _Aborted
            if not self._pause_requested:
                return
        self._laser_off()  # no beam while nobody is scanning
        self.dataset.journal.append("pause", reason="operator")
        with self._cond:
            if self._pause_requested:
                self._set(ScanState.PAUSED, "paused")
        self._wait_for_resume()
        self._retrying("switch the laser on", self._laser_on)

    def _wait_for_resume(self) -> None:
        with self._cond:
            while self._pause_requested or self._state is ScanState.PAUSED:
                if self._abort_requested:
                    raise _Aborted
                self._cond.wait(0.1)
            if self._abort_requested:
                raise _Aborted
        self._frame_times.clear()  # the rate (and the time left) is the scanning's, not the pause's

    def _pause_for_error(self, what: str, exc: BaseException) -> None:
        while True:
            self._laser_off()
            self.dataset.journal.append("pause", reason=f"{what}: {exc}")
            with self._cond:
                self._pause_requested = True
                self._set(ScanState.PAUSED, f"paused: {what} failed: {exc}; fix it and resume (or abort)")
            self._wait_for_resume()
            try:
                for device in self.instrument.devices():  # a lost device may have been plugged back in
                    if not device.connected:
                        device.connect()
                self._laser_on()
                return
            except DeviceError as again:
                what, exc = "resume", again

    def _retrying(self, what: str, action: Callable[[], T]) -> T:
        """``action()``; device timeouts retried ``plan.retries`` times, then any error pauses the scan."""
        timeouts = 0
        while True:
            try:
                return action()
            except DeviceTimeout as exc:
                timeouts += 1
                if timeouts <= self.plan.retries:
                    continue
                self._pause_for_error(what, exc)
                timeouts = 0
            except (DeviceError, DatasetWriteError) as exc:
                self._pause_for_error(what, exc)

    # --- devices ----------------------------------------------------------------------------------
    def _laser_on(self) -> None:
        self.instrument.laser.set_power(self.plan.laser_power_w)
        self.instrument.laser.set_enabled(True)

    def _laser_off(self) -> None:
        # The laser may be the device that failed; closing the instrument switches it off too.
        with contextlib.suppress(DeviceError):
            self.instrument.laser.set_enabled(False)

    def _set_exposure(self, e: int) -> None:
        camera = self.instrument.camera
        self._retrying("set exposure", lambda: camera.set_exposure(self.plan.exposures[e]))
        if camera.gain != self.plan.gain:
            self._retrying("set gain", lambda: camera.set_gain(self.plan.gain))

    def _darks(self, e: int) -> None:
        if self.plan.dark_frames == 0 or e in self.dataset.done_darks():
            return
        self._checkpoint()
        self._laser_off()
        self._set_exposure(e)
        frames = [self._retrying("grab a dark frame", self._grab).image for _ in range(self.plan.dark_frames)]
        self._retrying("write dark frames", lambda: self.dataset.write_dark(e, np.stack(frames)))
        self._retrying("switch the laser on", self._laser_on)

    def _grab(self) -> Frame:
        return self.instrument.camera.grab(timeout=self.plan.grab_timeout_s)

    def _move(self, x: int, y: int) -> tuple[int, int]:
        galvo = self.instrument.galvo
        galvo.move(int(x), int(y))
        galvo.wait_settled(timeout=self.plan.settle_timeout_s)
        return galvo.position()

    # --- blocks -----------------------------------------------------------------------------------
    def _block(self, bi: int, bj: int, exposures: list[int]) -> None:
        rows, cols = self.plan.block_slices(bi, bj)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        layout = self.dataset.layout
        frames = {
            e: np.zeros((*shape, layout.height, layout.width, layout.channels), dtype=layout.dtype)
            for e in exposures
        }
        telemetry = {e: _empty_telemetry(shape) for e in exposures}
        if self.plan.trigger == "hardware":
            self._hardware_block(bi, bj, exposures[0], frames, telemetry)
        else:
            if len(exposures) == 1:
                self._set_exposure(exposures[0])
            for i, j in self.plan.pixel_order(bi, bj):
                self._checkpoint()
                x, y = (int(v) for v in self._commands[i, j])
                readback = self._retrying(f"move to ({x}, {y})", functools.partial(self._move, x, y))
                for e in exposures:
                    if len(exposures) > 1:
                        self._set_exposure(e)
                    frame, attempts = self._grab_counted()
                    at = (i - rows.start, j - cols.start)
                    l_avg = self._store(frames[e], telemetry[e], at, frame, (x, y), readback, attempts)
                    self._progress(frame, (e, i, j), l_avg, attempts - 1)
        laser = self.instrument.laser
        # ``enabled`` may be a driver's own record; the interlock is asked of the device itself.
        if not self._retrying("read the laser's state", lambda: laser.enabled and laser.interlock_closed()):
            # The beam went off during the block (an interlock opened, the laser tripped): its frames are
            # dark, so none is written; once the operator has fixed it the block is taken again.
            off = DeviceError(laser.name, "scan", "the laser went off during the block (interlock open?)")
            self._pause_for_error(f"block ({bi}, {bj})", off)
            self._block(bi, bj, exposures)
            return
        for e in exposures:
            write = functools.partial(self.dataset.write_block, e, bi, bj, frames[e], telemetry[e])
            self._retrying(f"write block ({bi}, {bj}) of exposure {e}", write)

    def _grab_counted(self) -> tuple[Frame, int]:
        attempts = 0

        def grab() -> Frame:
            nonlocal attempts
            attempts += 1
            return self._grab()

        return self._retrying("grab", grab), attempts

    def _hardware_block(
        self,
        bi: int,
        bj: int,
        e: int,
        frames: dict[int, NDArray[Any]],
        telemetry: dict[int, dict[str, NDArray[Any]]],
    ) -> None:
        """One waveform over the block's points with a trigger each; lost frames re-acquired by software."""
        rows, cols = self.plan.block_slices(bi, bj)
        pixels = self.plan.pixel_order(bi, bj)
        points = np.array([self._commands[i, j] for i, j in pixels], dtype=np.int32)
        camera, galvo = self.instrument.camera, self.instrument.galvo
        self._checkpoint()
        self._set_exposure(e)
        t = self.plan.exposures[e]
        dwell = 1.25 * t + 1e-3  # the exposure, and room for the camera to be ready for the next pulse
        got: dict[int, Frame] = {}

        def play() -> None:
            camera.set_trigger(TriggerMode.HARDWARE)
            galvo.arm_waveform(points, dwell=dwell)
            galvo.start_waveform()
            while True:
                try:
                    frame = camera.grab(timeout=self.plan.grab_timeout_s)
                except DeviceTimeout:
                    break
                got[frame.meta.index] = frame
            galvo.wait_waveform(timeout=self.plan.settle_timeout_s + dwell * len(points))

        self._retrying(f"play the waveform of block ({bi}, {bj})", play)
        self._retrying("set software trigger", lambda: camera.set_trigger(TriggerMode.SOFTWARE))
        for k, (i, j) in enumerate(pixels):
            x, y = points[k]
            if k in got:
                frame, attempts, readback = got[k], 1, (int(x), int(y))
            else:  # lost on the way: take it again by software
                self._checkpoint()
                move = functools.partial(self._move, int(x), int(y))
                readback = self._retrying(f"move to ({x}, {y})", move)
                frame, attempts = self._grab_counted()
                attempts += 1
            l_avg = self._store(
                frames[e], telemetry[e], (i - rows.start, j - cols.start), frame, (x, y), readback, attempts
            )
            self._progress(frame, (e, i, j), l_avg, attempts - 1)

    def _store(  # noqa: PLR0917 - one frame's worth of values, each named at the call
        self,
        frames: NDArray[Any],
        telemetry: dict[str, NDArray[Any]],
        at: tuple[int, int],
        frame: Frame,
        command: tuple[int, int],
        readback: tuple[int, int],
        attempts: int,
    ) -> NDArray[np.float32]:
        """Put one frame and its telemetry into the block being acquired; returns its quick ``L_avg``."""
        frames[at] = frame.image
        meta = frame.meta
        telemetry["command"][at] = command
        telemetry["readback"][at] = readback
        telemetry["timestamp"][at] = meta.timestamp
        telemetry["exposure"][at] = meta.exposure
        telemetry["saturated"][at] = meta.saturated_fraction
        l_avg = self._quick_l_avg(frame)
        telemetry["l_avg"][at] = l_avg
        telemetry["frame_index"][at] = meta.index
        telemetry["attempts"][at] = attempts
        return l_avg

    def _quick_l_avg(self, frame: Frame) -> NDArray[np.float32]:
        """Solid-angle mean over the circle of (raw - black) / t, DN/s: no fill, no flat field."""
        values = frame.image.reshape(-1, frame.image.shape[-1]).astype(np.float32) - self._black
        return np.asarray(self._l_avg_weights @ values / np.float32(frame.meta.exposure), dtype=np.float32)

    def _progress(
        self, frame: Frame, pixel: tuple[int, int, int], l_avg: NDArray[np.float32], retakes: int
    ) -> None:
        self._points_done += 1
        self._frame_times.append(time.monotonic())
        with self._cond:
            self._emit(
                frame=frame,
                pixel=pixel,
                l_avg=tuple(float(v) for v in l_avg),
                saturated=frame.meta.saturated_fraction,
                retakes=retakes,
            )


def _block_size(plan: ScanPlan, bi: int, bj: int) -> int:
    rows, cols = plan.block_slices(bi, bj)
    return int((rows.stop - rows.start) * (cols.stop - cols.start))


def _empty_telemetry(shape: tuple[int, int]) -> dict[str, NDArray[Any]]:
    return {
        "command": np.zeros((*shape, 2), dtype=np.int32),
        "readback": np.zeros((*shape, 2), dtype=np.int32),
        "timestamp": np.zeros(shape, dtype=np.float64),
        "exposure": np.zeros(shape, dtype=np.float32),
        "saturated": np.zeros(shape, dtype=np.float32),
        "l_avg": np.zeros((*shape, 3), dtype=np.float32),
        "frame_index": np.zeros(shape, dtype=np.int64),
        "attempts": np.zeros(shape, dtype=np.int16),
    }
