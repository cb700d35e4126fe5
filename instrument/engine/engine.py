"""The engine: executes any ``Plan`` on an ``Instrument`` and alone owns what makes a run safe.

It owns device retries (a timeout is retried ``retries`` times; then, and on any other device error or a
failed write, the run pauses with the error, holding what the plan has not yet written, and ``resume()``
tries the same step again), the journal (start or resume, pauses with their reason, abort, error, done;
the dataset journals each block itself once it is durably written), pause/resume/abort at the plan's
checkpoints, the beam (the plan says which beam it wants with ``Beam``; after a pause the engine restores
it, and on every exit, an error, an abort or the plan's end, it switches the laser off), and the run's
state (``states.RunState``, every change checked against the transition table) and events.

Blocks are written behind the plan (``dataset_write_behind.WriteBehind``): ``WriteBlock`` and ``WriteDark``
hand the frames over and return while the last block is still being fsync'ed, and the dataset journals each
one, in order, once it is durable. The engine waits for every write in flight (``flush``) before it pauses
at a checkpoint, before ``ReadBlock`` and ``Flush``, and when the plan ends; a write that failed in the
background pauses the run at the next checkpoint or write, like one that failed in the foreground, and the
resume writes it (and those in flight after it, set aside) again. On an abort or a failure the writes in
flight are waited for and what did not reach the journal stays missing, for a resume.

A device fault that pauses the run may have cost the devices their state (a controller that reset and
switched the laser off, a camera that came back after a disconnect with its settings lost), so frames
taken around it are not trusted: ``BeamIntact``, which a plan yields before writing a block, answers False
after any device-fault pause since the block began, and the plan takes the block again whole. It asks the
laser's device first (a driver learns of a reset there) and pauses for a beam found off.

``run()`` executes in the calling thread and returns the plan's result; an aborted run raises
``RunAborted``, a failed one re-raises its error. ``start()`` runs in a worker thread: the result is
``result``, the error ``error``. Events go to ``listener`` from the running thread (the GUI hands them to
its own). One plan at a time; the engine may run any number of plans one after another.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from ..dataset import Dataset, DatasetWriteError, StagedWrite
from ..dataset_write_behind import WriteBehind
from ..devices import Frame, TriggerMode
from ..errors import DeviceError, DeviceTimeout
from ..instrument import Instrument
from . import messages as m
from .events import RunEvent
from .plan import Plan
from .states import Reason, RunState, check_transition

T = TypeVar("T")
log = logging.getLogger(__name__)

ABORTED_MESSAGE = "aborted: what was written is kept; resume to finish"


class RunAborted(Exception):
    """The run was aborted (``RunEngine.abort``) before its plan ended; what it wrote is kept."""


class RunEngine:
    """See the module docstring. ``dataset`` (open for writing) takes the plan's writes and journal; a
    plan that writes nothing (a calibration step) runs without one. ``pause_on_fault``: a device error
    that outlasts its retries pauses the run for the operator (a scan); False: it fails the run, raised
    from ``run`` (a calibration step, which the operator runs again once the rig is fixed)."""

    def __init__(
        self,
        instrument: Instrument,
        *,
        dataset: Dataset | None = None,
        retries: int = 2,
        pause_on_fault: bool = True,
        listener: Callable[[RunEvent], None] | None = None,
    ) -> None:
        self.instrument = instrument
        self.dataset = dataset
        self.retries = retries
        self.pause_on_fault = pause_on_fault
        self.listener = listener
        self._state = RunState.IDLE
        self._reason = Reason.DONE
        self._message = ""
        self._cond = threading.Condition()
        self._pause_requested = False
        self._abort_requested = False
        self._beam: m.Beam | None = None  # the beam the plan wants; None: off
        self._hardware_trigger = False  # the camera was left on its hardware trigger by the plan
        self._disturbed = False  # a device fault paused the run since the last BeamIntact or Beam on
        self._writer: WriteBehind | None = None  # the run's writes in flight; None without a dataset
        self._thread: threading.Thread | None = None
        self._finished = threading.Event()
        self._frame_times: collections.deque[float] = collections.deque(maxlen=64)
        self._points_total = 0
        self._points_done = 0
        self.result: Any = None
        self.error: Exception | None = None

    # --- control (any thread) ---------------------------------------------------------------------
    @property
    def state(self) -> RunState:
        with self._cond:
            return self._state

    @property
    def reason(self) -> Reason:
        """Why the state is what it is (the last transition's reason)."""
        with self._cond:
            return self._reason

    @property
    def message(self) -> str:
        with self._cond:
            return self._message

    @property
    def alive(self) -> bool:
        """Whether the worker thread of ``start`` is still running its plan."""
        return self._thread is not None and not self._finished.is_set()

    def pause(self) -> None:
        """Pause at the plan's next checkpoint (the beam goes off while paused)."""
        with self._cond:
            if self._state is RunState.RUNNING:
                self._pause_requested = True
                self._set(RunState.PAUSING, Reason.PAUSE_REQUESTED, "pausing after the current point")

    def resume(self) -> None:
        """Go on after a pause (the operator's or a fault's: the failed step is tried again)."""
        with self._cond:
            self._pause_requested = False
            if self._state in (RunState.PAUSED, RunState.PAUSING):
                self._set(RunState.RUNNING, Reason.RESUMED, "")
            self._cond.notify_all()

    def abort(self) -> None:
        """Stop at the next checkpoint (at once when paused); what was written is kept."""
        with self._cond:
            self._abort_requested = True
            if self._state in (RunState.RUNNING, RunState.PAUSING, RunState.PAUSED):
                self._set(RunState.STOPPING, Reason.ABORT_REQUESTED, "stopping after the current point")
            self._cond.notify_all()

    def wait(self, timeout: float | None = None) -> RunState:
        """Wait for the worker thread of ``start`` to end; returns the state."""
        # An event, not Thread.join: a join that Ctrl-C interrupts (KeyboardInterrupt inside its lock wait)
        # can leave the thread marked as stopped while it still runs (CPython 3.11, bpo-45274's fix), and
        # every later join then returns at once: the command closed the instrument under the running scan.
        if self._thread is not None:
            self._finished.wait(timeout)
        return self.state

    def start(self, plan: Plan[Any]) -> threading.Thread:
        """Run ``plan`` in a worker thread (the state is ``running`` when this returns)."""
        self._begin(plan)

        def work() -> None:
            try:
                self.result = self._execute_plan(plan)
            except RunAborted:
                pass
            except Exception as exc:  # kept for the caller; the state and the journal say "failed"
                self.error = exc
            finally:
                self._finished.set()

        self._finished.clear()
        self._thread = threading.Thread(target=work, name=f"engine: {plan.name}", daemon=True)
        self._thread.start()
        return self._thread

    def run(self, plan: Plan[T]) -> T:
        """Run ``plan`` in this thread; its result. ``RunAborted`` when aborted; a failure re-raised."""
        self._begin(plan)
        return self._execute_plan(plan)

    # --- the run ----------------------------------------------------------------------------------
    def _begin(self, plan: Plan[Any]) -> None:
        with self._cond:
            if self._state.active:
                raise RuntimeError(f"{plan.name}: the engine is already running a plan ({self._state})")
            self._pause_requested = self._abort_requested = False
            self._points_total, self._points_done = plan.points_total, plan.points_done
            self._frame_times.clear()
            self.result, self.error = None, None
            self._beam = None
            self._hardware_trigger = False
            self._disturbed = False
            self._set(RunState.RUNNING, Reason.STARTED, "")

    def _journal(self, event: str, **fields: Any) -> None:
        if self.dataset is not None:
            self.dataset.journal.append(event, **fields)

    def _execute_plan(self, plan: Plan[T]) -> T:
        gen = plan.messages
        try:
            self._journal("resume" if plan.resuming else "start")
            reply: Any = None
            while True:
                try:
                    msg = gen.send(reply)
                except StopIteration as stop:
                    result: T = stop.value
                    break
                reply = self._execute(msg)
            self._flush("write the last blocks")
            self._leave_safe()
            self._journal("done")
        except RunAborted:
            self._leave_safe()
            self._drain_writes()
            self._journal_if_possible("abort")
            self._end_aborted()
            raise
        except BaseException as exc:  # laser off on every exit, a KeyboardInterrupt included
            self._leave_safe()
            self._drain_writes()
            with self._cond:
                aborting = self._abort_requested
            if aborting and isinstance(exc, Exception):  # a failure while stopping is part of the abort
                self._journal_if_possible("abort", note=f"{type(exc).__name__}: {exc}")
                self._end_aborted()
                raise RunAborted(str(exc)) from exc
            self._journal_if_possible("error", message=str(exc))
            with self._cond:
                self._set(RunState.FAILED, Reason.FAILED, f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._close_writes()
            gen.close()
        with self._cond:
            self._set(RunState.DONE, Reason.DONE, "complete")
        return result

    # --- the writes in flight ---------------------------------------------------------------------
    def _flush(self, what: str) -> None:
        """Wait until every write handed over is durable and journaled; a failure pauses (and is redone)."""
        if self._writer is not None:
            self._retrying(what, self._writer.flush)

    def _drain_writes(self) -> None:
        """On the way out of an aborted or failed run: wait for the writes in flight, raising nothing (what
        failed stays missing, for a resume), so that the journal's last line comes after them."""
        if self._writer is not None:
            self._writer.drain()

    def _close_writes(self) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except Exception:  # only on an aborted or failed run: a finished one was flushed before "done"
            log.exception("a write in flight failed as the run ended; its block stays missing, for a resume")

    def _submit(self, what: str, dataset: Dataset, staged: StagedWrite) -> None:
        """Hand ``staged`` to the run's writer (made at the run's first write); a failure of an earlier
        write pauses the run, and the resume writes it and this one."""
        if self._writer is None:
            self._writer = WriteBehind(dataset)
        writer = self._writer
        self._retrying(what, lambda: writer.submit(staged))

    def _journal_if_possible(self, event: str, **fields: Any) -> None:
        """Journal on the way out of a failed run: a journal that cannot be written (the disk that
        failed) must not hide the error that ended the run."""
        try:
            self._journal(event, **fields)
        except OSError:
            log.exception("could not journal %r", event)

    def _end_aborted(self) -> None:
        with self._cond:
            if self._state is not RunState.STOPPING:  # the plan itself stopped (not through ``abort``)
                self._set(RunState.STOPPING, Reason.ABORT_REQUESTED, "stopping")
            self._set(RunState.IDLE, Reason.ABORTED, ABORTED_MESSAGE)

    def _set(self, state: RunState, reason: Reason, message: str) -> None:
        """Change state (the caller holds ``_cond``); the transition table is checked."""
        check_transition(self._state, state)
        self._state, self._reason, self._message = state, reason, message
        self._emit(reason)

    def _emit(self, reason: Reason, **fields: Any) -> None:
        if self.listener is None:
            return
        fps = 0.0
        if len(self._frame_times) >= 2:
            span = self._frame_times[-1] - self._frame_times[0]
            fps = (len(self._frame_times) - 1) / span if span > 0 else 0.0
        left = self._points_total - self._points_done
        event = RunEvent(
            state=self._state,
            reason=reason,
            points_done=self._points_done,
            points_total=self._points_total,
            frames_per_second=fps,
            eta_s=left / fps if fps > 0 else None,
            message=self._message,
            **fields,
        )
        try:
            self.listener(event)
        except Exception:  # a broken monitor must not stop the run
            log.exception("run listener failed on %s", event.state)

    # --- the messages -----------------------------------------------------------------------------
    def _execute(self, msg: m.Msg) -> Any:
        camera, laser = self.instrument.camera, self.instrument.laser
        match msg:
            case m.Checkpoint():
                self._checkpoint()
                return None
            case m.Move(x=x, y=y):
                return self._retrying(f"move to ({x}, {y})", lambda: self._move(msg))
            case m.SetExposure(seconds=seconds):
                return self._retrying("set exposure", lambda: camera.set_exposure(seconds))
            case m.SetGain(gain=gain):
                if camera.gain == gain:
                    return camera.gain
                return self._retrying("set gain", lambda: camera.set_gain(gain))
            case m.SetTrigger(mode=mode):
                self._retrying(f"set {mode.value} trigger", lambda: camera.set_trigger(mode))
                self._hardware_trigger = mode is TriggerMode.HARDWARE
                return None
            case m.Grab(timeout_s=timeout, label=label):
                return self._grab_counted(timeout, label)
            case m.Beam(on=True, power_w=power):
                self._disturbed = False  # what a BeamIntact is asked about starts here
                if self._beam is not None:  # on already: only its power changes
                    self._beam = m.Beam(on=True, power_w=power if power is not None else self._beam.power_w)
                    if power is None:
                        return laser.power
                    return self._retrying("set the laser power", lambda: laser.set_power(power))
                self._beam = msg
                return self._retrying("switch the laser on", self._laser_on)
            case m.Beam(on=False):
                self._disturbed = False  # what an Undisturbed is asked about (dark frames) starts here
                self._beam = None
                self._retrying("switch the laser off", lambda: laser.set_enabled(False))
                return laser.power
            case m.BeamIntact(what=what):
                return self._beam_intact(what)
            case m.Undisturbed():
                disturbed, self._disturbed = self._disturbed, False
                return not disturbed
            case m.PlayWaveform(label=label):
                return self._retrying(label, lambda: self._play(msg))
            case m.Fault(device=role, what=what, message=text):
                device = getattr(self.instrument, role)
                self._pause_for_error(what, DeviceError(device.name, "scan", text))
                return None
            case m.WriteBlock(exposure=e, bi=bi, bj=bj):
                dataset = self._dataset(msg)
                staged = dataset.stage_block(e, bi, bj, msg.frames, msg.telemetry)
                self._submit(f"write block ({bi}, {bj}) of exposure {e}", dataset, staged)
                return None
            case m.WriteDark(exposure=e, frames=frames):
                dataset = self._dataset(msg)
                self._submit("write dark frames", dataset, dataset.stage_dark(e, frames))
                return None
            case m.ReadBlock(exposure=e, bi=bi, bj=bj):
                dataset = self._dataset(msg)
                self._flush("write the blocks in flight")  # the block read may be one of them
                return dataset.read_block(e, bi, bj)
            case m.Flush():
                self._flush("write the blocks in flight")
                return None
            case m.Progress():
                self._progress(msg)
                return None
        raise TypeError(f"the engine does not know the message {msg!r}")

    def _dataset(self, msg: m.Msg) -> Dataset:
        if self.dataset is None:
            raise RuntimeError(f"{type(msg).__name__}: this run has no dataset to write to or read from")
        return self.dataset

    def _move(self, msg: m.Move) -> tuple[int, int] | None:
        galvo = self.instrument.galvo
        galvo.move(int(msg.x), int(msg.y))
        if msg.settle_timeout_s is None:
            galvo.wait_settled()
        else:
            galvo.wait_settled(timeout=msg.settle_timeout_s)
        return galvo.position() if msg.read_back else None

    def _grab_counted(self, timeout: float | None, label: str) -> m.Taken:
        attempts = 0
        camera = self.instrument.camera

        def grab() -> Frame:
            nonlocal attempts
            attempts += 1
            return camera.grab() if timeout is None else camera.grab(timeout=timeout)

        frame = self._retrying(label, grab)
        return m.Taken(frame, attempts)

    def _play(self, msg: m.PlayWaveform) -> dict[int, Frame]:
        camera, galvo = self.instrument.camera, self.instrument.galvo
        got: dict[int, Frame] = {}
        self._hardware_trigger = True  # put back to software on any exit (a later grab would time out)
        camera.set_trigger(TriggerMode.HARDWARE)
        galvo.arm_waveform(msg.points, dwell=msg.dwell_s)
        galvo.start_waveform()
        while True:
            try:
                frame = camera.grab(timeout=msg.grab_timeout_s)
            except DeviceTimeout:
                break
            got[frame.meta.index] = frame
        galvo.wait_waveform(timeout=msg.settle_timeout_s + msg.dwell_s * len(msg.points))
        return got

    def _progress(self, msg: m.Progress) -> None:
        self._points_done += 1
        self._frame_times.append(time.monotonic())
        with self._cond:
            self._emit(
                Reason.PROGRESS,
                frame=msg.frame,
                pixel=msg.pixel,
                l_avg=msg.l_avg,
                saturated=msg.frame.meta.saturated_fraction,
                retakes=msg.retakes,
            )

    # --- the beam ---------------------------------------------------------------------------------
    def _beam_intact(self, what: str) -> bool:
        """``BeamIntact``: whether the frames since the last ``BeamIntact`` (or ``Beam`` on) can be kept.

        The device is asked first (the interlock), ``enabled`` after: ``enabled`` may be a driver's own
        record, which the question itself corrects (a serial controller's reset is noticed, and reported,
        on its next request). A device error pauses as any does; a beam found off pauses for it. Either
        pause, or one earlier since the block began, makes the answer False: the block is taken again."""
        laser = self.instrument.laser

        def lit() -> bool:
            closed = laser.interlock_closed()
            return closed and laser.enabled

        on = self._retrying("read the laser's state", lit)
        if not on:
            off = "the laser went off during the block (interlock open?); its frames are taken again"
            self._pause_for_error(what, DeviceError(laser.name, what, off))
        disturbed, self._disturbed = self._disturbed, False
        return on and not disturbed

    def _laser_on(self) -> float:
        laser, beam = self.instrument.laser, self._beam
        if beam is not None and beam.power_w is not None:
            laser.set_power(beam.power_w)
        laser.set_enabled(True)
        return laser.power

    def _restore_beam(self) -> None:
        if self._beam is not None:
            self._laser_on()

    def _laser_off(self) -> None:
        # The laser may be the device that failed; closing the instrument switches it off too.
        with contextlib.suppress(DeviceError):
            self.instrument.laser.set_enabled(False)

    def _leave_safe(self) -> None:
        """On every exit: the laser off, and the camera back on its software trigger if a waveform left
        it on the hardware one (a later software grab, a calibration's, would time out)."""
        self._laser_off()
        if self._hardware_trigger:
            with contextlib.suppress(DeviceError):
                self.instrument.camera.set_trigger(TriggerMode.SOFTWARE)
                self._hardware_trigger = False

    # --- checkpoints, retries, pauses -------------------------------------------------------------
    def _checkpoint(self) -> None:
        """Honour pause and abort requests; a write that failed in the background pauses the run here."""
        if self._writer is not None:
            self._retrying("write a block", self._writer.check)
        with self._cond:
            if self._abort_requested:
                raise RunAborted
            if not self._pause_requested:
                return
        self._flush("write the blocks in flight")  # paused, the journal lists every block taken
        self._laser_off()  # no beam while nobody is scanning
        self._journal("pause", reason="operator")
        with self._cond:
            if self._pause_requested and self._state is RunState.PAUSING:
                self._set(RunState.PAUSED, Reason.PAUSED_BY_USER, "paused")
        self._wait_for_resume()
        self._retrying("switch the laser on", self._restore_beam)

    def _wait_for_resume(self) -> None:
        with self._cond:
            while self._pause_requested or self._state is RunState.PAUSED:
                if self._abort_requested:
                    raise RunAborted
                self._cond.wait(0.1)
            if self._abort_requested:
                raise RunAborted
        self._frame_times.clear()  # the rate (and the time left) is the scanning's, not the pause's

    def _pause_for_error(self, what: str, exc: Exception) -> None:
        if not self.pause_on_fault:
            raise exc
        reason = Reason.WRITE_FAILURE if isinstance(exc, DatasetWriteError) else Reason.DEVICE_FAULT
        if reason is Reason.DEVICE_FAULT:
            self._disturbed = True  # the devices may have lost their state: the block's frames are suspect
        self._drain_writes()  # the pause's journal line after the blocks in flight (a failure: raised later)
        while True:
            self._laser_off()
            with self._cond:
                if self._abort_requested:  # stopping anyway: no pause to journal
                    raise RunAborted
            self._journal("pause", reason=f"{what}: {exc}")
            with self._cond:
                if self._abort_requested:
                    raise RunAborted
                self._pause_requested = True
                text = f"paused: {what} failed: {exc}; fix it and resume (or abort)"
                self._set(RunState.PAUSED, reason, text)
            self._wait_for_resume()
            try:
                for device in self.instrument.devices():  # a lost device may have been plugged back in
                    if not device.connected:
                        device.connect()
                self._restore_beam()
                return
            except DeviceError as again:
                what, exc, reason = "resume", again, Reason.DEVICE_FAULT
                self._disturbed = True

    def _retrying(self, what: str, action: Callable[[], T]) -> T:
        """``action()``; device timeouts retried ``retries`` times, then any error pauses the run."""
        timeouts = 0
        while True:
            try:
                return action()
            except DeviceTimeout as exc:
                timeouts += 1
                if timeouts <= self.retries:
                    continue
                self._pause_for_error(what, exc)
                timeouts = 0
            except (DeviceError, DatasetWriteError) as exc:
                self._pause_for_error(what, exc)
