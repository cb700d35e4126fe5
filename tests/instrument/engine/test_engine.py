"""The engine on the virtual stage: replies, the laser off on every exit, typed reasons, faults."""

from __future__ import annotations

import threading
from typing import Any

import pytest

from dualstage.instrument.engine import messages as m
from dualstage.instrument.engine.engine import RunAborted, RunEngine
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.plan import Messages, Plan
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.errors import DeviceDisconnected, DeviceTimeout
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage

CAMERA = {"width": 32, "height": 32, "cx": 16.2, "cy": 15.8, "radius": 15.0}


@pytest.fixture
def instrument():
    # no galvo jitter: the read-back is the command, so the replies can be checked exactly
    config = stage_config({"scene": "empty", "seed": 1, "camera": CAMERA, "galvo": {"jitter_units": 0.0}})
    stage = build_virtual_stage(config)
    stage.connect()
    yield stage
    stage.close()


def _spots(points: int, *, then: BaseException | None = None) -> Messages[list[tuple[int, int]]]:
    yield m.Beam(on=True, power_w=0.01)
    seen = []
    for k in range(points):
        yield m.Checkpoint()
        seen.append((yield m.Move(1000 * k, -500 * k)))
        yield m.SetExposure(0.001)
        taken: m.Taken = yield m.Grab()
        yield m.Progress(taken.frame, (0, 0, k), (0.0, 0.0, 0.0))
    if then is not None:
        raise then
    return seen


def test_a_plan_gets_its_replies_and_its_result_and_the_laser_ends_off(instrument) -> None:
    events: list[RunEvent] = []
    engine = RunEngine(instrument, listener=events.append)
    result = engine.run(Plan("spots", _spots(3), points_total=3))
    assert result == [(0, 0), (1000, -500), (2000, -1000)]  # the galvo's read-back
    assert engine.state is RunState.DONE and engine.reason is Reason.DONE
    assert not instrument.laser.enabled
    assert [e.reason for e in events] == [Reason.STARTED, *[Reason.PROGRESS] * 3, Reason.DONE]
    assert [e.points_done for e in events if e.frame is not None] == [1, 2, 3]
    # the engine runs the next plan after a final state
    assert engine.run(Plan("again", _spots(1))) == [(0, 0)]


@pytest.mark.parametrize("error", [ValueError("no spot"), KeyboardInterrupt()])
def test_an_error_in_the_plan_fails_the_run_with_the_laser_off(instrument, error) -> None:
    engine = RunEngine(instrument)
    with pytest.raises(type(error)):
        engine.run(Plan("spots", _spots(2, then=error)))
    assert engine.state is RunState.FAILED and engine.reason is Reason.FAILED
    assert not instrument.laser.enabled


def test_abort_stops_at_the_next_checkpoint_with_the_laser_off(instrument) -> None:
    def listen(event: RunEvent) -> None:
        if event.points_done == 2 and event.frame is not None:
            assert instrument.laser.enabled
            engine.abort()

    engine = RunEngine(instrument, listener=listen)
    with pytest.raises(RunAborted):
        engine.run(Plan("spots", _spots(10), points_total=10))
    assert engine.state is RunState.IDLE and engine.reason is Reason.ABORTED
    assert not instrument.laser.enabled


def test_a_pause_turns_the_beam_off_and_resume_restores_it(instrument) -> None:
    paused, beam_while_paused = threading.Event(), []

    def listen(event: RunEvent) -> None:
        if event.points_done == 1 and event.frame is not None:
            engine.pause()
        if event.state is RunState.PAUSED:
            assert event.reason is Reason.PAUSED_BY_USER and not event.reason.fault
            beam_while_paused.append(instrument.laser.enabled)
            paused.set()

    engine = RunEngine(instrument, listener=listen)
    engine.start(Plan("spots", _spots(4), points_total=4))
    assert paused.wait(30)
    assert engine.state is RunState.PAUSED and beam_while_paused == [False]
    engine.resume()
    assert engine.wait(30) is RunState.DONE
    assert engine.result == [(0, 0), (1000, -500), (2000, -1000), (3000, -1500)]
    assert instrument.laser.power == pytest.approx(0.01)  # the plan's beam, set again after the pause


def test_timeouts_are_retried_then_a_fault_pauses_with_a_typed_reason(instrument, monkeypatch) -> None:
    camera, original, calls = instrument.camera, instrument.camera.grab, {"n": 0}

    def flaky(**kwargs: Any):
        calls["n"] += 1
        if calls["n"] in (2, 3):  # two timeouts: within the retries
            raise DeviceTimeout(camera.name, "grab", "no frame")
        if calls["n"] == 5:
            raise DeviceDisconnected(camera.name, "grab", "cable pulled")
        return original(**kwargs)

    monkeypatch.setattr(camera, "grab", flaky)
    faults: list[RunEvent] = []

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            faults.append(event)
            engine.resume()  # the operator fixed it

    engine = RunEngine(instrument, retries=2, listener=listen)
    engine.run(Plan("spots", _spots(3)))
    assert [e.reason for e in faults] == [Reason.DEVICE_FAULT]
    assert "cable pulled" in faults[0].message  # text for people; code used the reason
    # without pausing (a calibration step), the same fault fails the run
    calls["n"] = 4
    with pytest.raises(DeviceDisconnected, match="cable pulled"):
        RunEngine(instrument, pause_on_fault=False).run(Plan("spots", _spots(3)))
    assert not instrument.laser.enabled


def test_a_plan_found_fault_names_the_device_and_an_abort_while_paused_stops(instrument) -> None:
    def plan() -> Messages[None]:
        yield m.Beam(on=True)
        yield m.Fault("laser", "block (0, 0)", "the laser went off")

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            assert event.reason is Reason.DEVICE_FAULT
            assert instrument.laser.name in event.message
            engine.abort()

    engine = RunEngine(instrument, listener=listen)
    with pytest.raises(RunAborted):
        engine.run(Plan("fault", plan()))
    assert engine.state is RunState.IDLE and engine.reason is Reason.ABORTED


def test_a_second_plan_is_refused_while_one_runs_and_an_unknown_message_fails(instrument) -> None:
    gate = threading.Event()

    def slow() -> Messages[None]:
        yield m.Checkpoint()
        gate.wait(10)
        yield m.Checkpoint()

    engine = RunEngine(instrument)
    engine.start(Plan("slow", slow()))
    with pytest.raises(RuntimeError, match="already running"):
        engine.run(Plan("other", slow()))
    gate.set()
    assert engine.wait(10) is RunState.DONE

    def odd() -> Messages[None]:
        yield "move"  # type: ignore[misc]

    with pytest.raises(TypeError, match="does not know the message"):
        engine.run(Plan("odd", odd()))
    assert engine.state is RunState.FAILED
