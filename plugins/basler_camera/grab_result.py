"""One of pylon's grab results copied out as plain data, the result handed back to pylon at once.

A ``pylon.GrabResult`` holds one of the camera's buffers until it is released, so no result object leaves
this module. The wait is on the camera's grab-result wait object: on pypylon 26.9's emulator
``RetrieveResult`` with a timeout sometimes blocked far past it (seen on the hardware trigger, in a test
process after a frame had been lost), while the wait object kept its timeout every time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from numpy.typing import NDArray
from pypylon import genicam, pylon


@dataclass(frozen=True)
class Grabbed:
    """What a grab result said.

    Attributes
    ----------
    block_id : int
        The frame's block ID (``frame_counter``).
    succeeded : bool
        Whether the frame arrived whole; if not, ``error`` says why and ``raw`` is None.
    ticks : int
        The camera's timestamp of the exposure start, in its ticks (0: the camera gives none).
    raw : ndarray or None
        The frame as pylon delivers it: shape (H, W), or (H, W, 3) for packed RGB/BGR; uint8 or uint16.
    arrived : float
        ``time.monotonic()`` when pylon handed it over, seconds.
    """

    block_id: int
    succeeded: bool
    error: str
    ticks: int
    raw: NDArray[Any] | None
    arrived: float


def retrieve(camera: Any, timeout_ms: int) -> Grabbed | None:
    """The next grab result of ``camera`` (a grabbing ``pylon.InstantCamera``) within ``timeout_ms``
    milliseconds (0: only one already queued), or None when none came (pylon's ``TimeoutException``)."""
    if not camera.GetGrabResultWaitObject().Wait(timeout_ms):
        return None
    try:
        result = camera.RetrieveResult(0, pylon.TimeoutHandling_ThrowException)
    except genicam.TimeoutException:
        return None
    arrived = time.monotonic()
    try:
        if not result.IsValid():
            return None
        succeeded = bool(result.GrabSucceeded())
        return Grabbed(
            block_id=int(result.GetBlockID()),
            succeeded=succeeded,
            error="" if succeeded else str(result.GetErrorDescription()),
            ticks=int(result.GetTimeStamp()),
            raw=result.GetArray() if succeeded else None,
            arrived=arrived,
        )
    finally:
        result.Release()
