"""What the engine runs: a ``Plan``, a named generator of messages with what its progress counts.

A plan's generator yields ``messages.Msg`` and receives each one's reply (``reply = yield Move(x, y)``),
so it can decide its next step from the data it has read (a feedback scan, the calibration's power
search). Its ``return`` value is what ``RunEngine.run`` returns. Plans drive no device themselves: the
engine executes every message, and alone owns retries, pauses, the journal and the laser's state.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from .messages import Msg

R = TypeVar("R")

#: A plan's generator: yields messages, receives their replies, returns the plan's result.
Messages = Generator[Msg, Any, R]


@dataclass
class Plan(Generic[R]):
    """``messages`` to run under ``name``; ``points_total`` scan points in all, ``points_done`` of them
    already on disk (a resumed scan; 0 for plans that count no points, such as a calibration step).
    ``resuming``: the run continues a dataset that holds part of it (the journal says "resume")."""

    name: str
    messages: Messages[R]
    points_total: int = 0
    points_done: int = 0
    resuming: bool = False
