"""Frame numbers from the camera's block IDs, so that a frame lost on the way shows as a gap.

Every frame a camera sends carries a block ID (pylon's ``GrabResult.GetBlockID()``) that counts up by one a
frame from the start of grabbing, whether the host then received it whole or not: a gap between two
frames that arrived is a frame lost in transport, and a frame that arrived incomplete keeps its number. The
first ID depends on the transport: USB 3 Vision and pylon's emulator count from 0 in 64 bits; GigE Vision
counts 1 .. 65535 in 16 bits and wraps to 1 (0 is reserved).
"""

from __future__ import annotations

from dataclasses import dataclass

#: The largest block ID of GigE Vision's 16-bit counter.
GIGE_MAX_BLOCK_ID = 0xFFFF


@dataclass(frozen=True)
class BlockIds:
    """How a transport numbers its blocks: the first ID after grabbing starts, and the largest one before
    it wraps back to ``first`` (None: it does not wrap)."""

    first: int = 0
    last: int | None = None

    @classmethod
    def for_device_class(cls, device_class: str) -> BlockIds:
        """The numbering of a pylon device class (``BaslerGigE``, ``BaslerUsb``, ``BaslerCamEmu``)."""
        if "gige" in device_class.lower():
            return cls(first=1, last=GIGE_MAX_BLOCK_ID)
        return cls()


class FrameCounter:
    """Numbers the frames of one grab session from 0 by their block IDs, and counts the gaps.

    ``advance(block_id)`` returns the frame's number in the session: the frames before it, received or
    not. ``missed`` counts the numbers skipped so far (frames the camera sent that never arrived).
    """

    def __init__(self, ids: BlockIds) -> None:
        self._ids = ids
        self._next = 0  # the number the next frame should have
        self._last_id: int | None = None
        self.missed = 0

    @property
    def expected(self) -> int:
        """The number the next frame will have if none is lost."""
        return self._next

    def advance(self, block_id: int) -> int:
        """The session number of the frame with ``block_id``; ``ValueError`` for an ID that goes back
        (the camera restarted its count: a reconnect, which starts a new session)."""
        if self._last_id is None:
            step = block_id - self._ids.first + 1
        else:
            step = block_id - self._last_id
            if step <= 0 and self._ids.last is not None:  # the 16-bit counter wrapped
                step += self._ids.last - self._ids.first + 1
        if step <= 0:
            raise ValueError(f"block ID {block_id} after {self._last_id}: the camera's count went back")
        number = self._next + step - 1
        self.missed += step - 1
        self._next = number + 1
        self._last_id = block_id
        return number
