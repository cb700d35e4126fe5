"""The engine writes blocks behind the plan: what it waits for, and when, on a real dataset on disk.

Each test slows one step of the writer down (a short sleep in the writer's own thread, which widens the
window a missing flush would leave open; nothing is timed) and checks the journal's order: every block
handed over is journaled before the run's ``pause``, ``abort``, ``error`` or ``done``, a ``ReadBlock``
sees the block just written, and a write that failed in the background pauses the run and is written
again on resume, in order.
"""

from __future__ import annotations

import errno
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dualstage.instrument.dataset import Dataset, StagedWrite
from dualstage.instrument.engine import messages as m
from dualstage.instrument.engine.engine import RunAborted, RunEngine
from dualstage.instrument.engine.events import RunEvent
from dualstage.instrument.engine.plan import Messages, Plan
from dualstage.instrument.engine.states import Reason, RunState
from dualstage.instrument.journal import Journal
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage

from ..test_dataset import block_data, create, layout

CAMERA = {"width": 32, "height": 32, "cx": 16.2, "cy": 15.8, "radius": 15.0}
WAIT_S = 30
SLOW_S = 0.05  # a step's delay: long beside the engine's own work, so an unflushed journal line would lead


@pytest.fixture
def instrument():
    stage = build_virtual_stage(stage_config({"scene": "empty", "seed": 1, "camera": CAMERA}))
    stage.connect()
    yield stage
    stage.close()


@pytest.fixture
def dataset(tmp_path: Path) -> Dataset:
    return create(
        tmp_path / "scan",
        layout(exposures=1, rows=1, cols=4, block=(1, 1), dark_frames=0, exposure_times=(0.001,)),
    )


def slowed(dataset: Dataset, step: str) -> None:
    """Delay ``step`` (``store`` or ``make_durable``) of every write, in the writer's thread."""
    real = getattr(dataset, step)

    def slow(staged: StagedWrite) -> None:
        time.sleep(SLOW_S)
        real(staged)

    setattr(dataset, step, slow)


def events(dataset: Dataset) -> list[str]:
    """The journal's lines as ``event`` or ``block bj``, read afresh."""
    lines = Journal(dataset.path / "journal.jsonl").read()
    return [f"block {e['block'][1]}" if e["event"] == "block" else e["event"] for e in lines]


def writes(dataset: Dataset, cols: range, *, before: Any = None) -> Messages[None]:
    """The beam on, then block (0, bj) for each of ``cols``, each after a checkpoint (``before(bj)`` runs
    just ahead of it: a test's pause or abort request)."""
    yield m.Beam(on=True, power_w=0.01)
    for bj in cols:
        if before is not None:
            before(bj)
        yield m.Checkpoint()
        yield m.WriteBlock(0, 0, bj, *block_data(dataset.layout, 0, 0, bj))


def test_the_end_of_a_run_waits_for_every_block_before_done(instrument, dataset) -> None:
    slowed(dataset, "make_durable")
    engine = RunEngine(instrument, dataset=dataset)
    engine.run(Plan("writes", writes(dataset, range(4))))
    assert engine.state is RunState.DONE
    assert events(dataset) == ["start", "block 0", "block 1", "block 2", "block 3", "done"]


def test_a_pause_waits_for_the_blocks_in_flight_before_it_is_journaled(instrument, dataset) -> None:
    slowed(dataset, "make_durable")
    at_pause: list[list[str]] = []

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            at_pause.append(events(dataset))

    engine = RunEngine(instrument, dataset=dataset, listener=listen)
    engine.start(Plan("writes", writes(dataset, range(4), before=lambda bj: bj == 2 and engine.pause())))
    deadline = time.monotonic() + WAIT_S
    while engine.state is not RunState.PAUSED and time.monotonic() < deadline:
        time.sleep(0.01)
    assert engine.state is RunState.PAUSED
    assert at_pause == [["start", "block 0", "block 1", "pause"]]
    engine.resume()
    assert engine.wait(WAIT_S) is RunState.DONE
    assert events(dataset)[-3:] == ["block 2", "block 3", "done"]


def test_an_abort_waits_for_the_blocks_in_flight_and_an_error_too(instrument, dataset) -> None:
    slowed(dataset, "make_durable")
    engine = RunEngine(instrument, dataset=dataset)
    with pytest.raises(RunAborted):
        engine.run(Plan("writes", writes(dataset, range(4), before=lambda bj: bj == 2 and engine.abort())))
    assert events(dataset) == ["start", "block 0", "block 1", "abort"]

    def failing() -> Messages[None]:
        yield from writes(dataset, range(2, 3))
        raise ValueError("the plan broke")

    with pytest.raises(ValueError, match="the plan broke"):
        engine.run(Plan("failing", failing()))
    assert events(dataset)[-3:] == ["start", "block 2", "error"]
    assert not instrument.laser.enabled


def test_read_block_sees_the_block_just_handed_over(instrument, dataset) -> None:
    slowed(dataset, "store")  # without the flush, the read would find the chunk not yet written: zeros
    frames, telemetry = block_data(dataset.layout, 0, 0, 1)

    def plan() -> Messages[Any]:
        yield m.WriteBlock(0, 0, 1, frames, telemetry)
        return (yield m.ReadBlock(0, 0, 1))

    read = RunEngine(instrument, dataset=dataset).run(Plan("read back", plan()))
    np.testing.assert_array_equal(read, frames)


def test_a_failed_fsync_in_the_background_pauses_and_the_resume_writes_it_again_in_order(
    instrument, dataset
) -> None:
    real_sync = dataset._durable.sync
    calls = {"n": 0}

    def sync(files: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 2:  # block 1's fsync, once
            raise OSError(errno.EIO, "Input/output error")
        real_sync(files)

    dataset._durable.sync = sync  # type: ignore[method-assign]
    paused = threading.Event()
    at_pause: list[tuple[Reason, str, list[str]]] = []

    def listen(event: RunEvent) -> None:
        if event.state is RunState.PAUSED:
            at_pause.append((event.reason, event.message, events(dataset)))
            paused.set()

    engine = RunEngine(instrument, dataset=dataset, listener=listen)
    engine.start(Plan("writes", writes(dataset, range(4))))
    assert paused.wait(WAIT_S)
    [(reason, message, journal)] = at_pause
    assert reason is Reason.WRITE_FAILURE
    assert "block (0, 1) of exposure 0: making it durable failed" in message and "Input/output" in message
    assert journal == ["start", "block 0", "pause"]  # nothing after the failed block
    engine.resume()
    assert engine.wait(WAIT_S) is RunState.DONE
    assert events(dataset) == ["start", "block 0", "pause", "block 1", "block 2", "block 3", "done"]
    reopened = Dataset.open(dataset.path)
    for bj in range(4):
        np.testing.assert_array_equal(reopened.read_block(0, 0, bj), block_data(dataset.layout, 0, 0, bj)[0])
