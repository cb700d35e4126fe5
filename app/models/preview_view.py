"""What the relighting preview shows, without Qt: the environment's pose, exposure, tone curve, and when
the exact relight should replace the GPU preview.

Every change of the pose bumps ``revision``. The GPU preview draws every revision at once; once the pose
has rested for ``refine_after_s`` the exact relight (seconds: the whole field is read) is started for that
revision, and shown only if the pose is still the same when it arrives (``exact_ready``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dualstage.processing.rotation import check_rotation, euler_to_matrix, matrix_to_euler

from .arcball import ViewFrame, axis_angle_matrix

FloatArray = NDArray[np.float64]
TONEMAPS = ("linear", "srgb", "filmic")
KEY_STEP_DEG = 5.0  # an arrow key turns this much; with Shift, FINE_STEP_DEG
FINE_STEP_DEG = 1.0


@dataclass
class PreviewView:
    """The pose and the display settings; ``frame`` is the relit view's (for drags and arrow keys)."""

    frame: ViewFrame
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    exposure_ev: float = 0.0
    tonemap: str = "srgb"
    background: bool = False
    refine_after_s: float = 0.3
    revision: int = 0
    moved_at: float = 0.0
    exact_revision: int = -1  # the revision the exact image shown belongs to
    requested_revision: int = -1  # the revision an exact relight was last started for

    # --- the pose ---------------------------------------------------------------------------------
    def set_rotation(self, rotation: FloatArray, now: float) -> None:
        self.rotation = check_rotation(rotation)
        self.revision += 1
        self.moved_at = now

    def turn(self, rotation: FloatArray, now: float) -> None:
        """Turn the environment further by ``rotation`` (world frame, after the present pose)."""
        self.set_rotation(np.asarray(rotation) @ self.rotation, now)

    def euler_deg(self) -> tuple[float, float, float]:
        """Yaw, pitch, roll of the pose, degrees (``rotation.euler_to_matrix`` order)."""
        return tuple(math.degrees(a) for a in matrix_to_euler(self.rotation))  # type: ignore[return-value]

    def set_euler_deg(self, yaw: float, pitch: float, roll: float, now: float) -> None:
        self.set_rotation(euler_to_matrix(*(math.radians(a) for a in (yaw, pitch, roll))), now)

    def key_turn(self, key: str, now: float, *, fine: bool = False) -> None:
        """``left``/``right`` turn about the view's up, ``up``/``down`` about its right, ``cw``/``ccw``
        about the view axis; ``KEY_STEP_DEG`` each (``FINE_STEP_DEG`` when ``fine``)."""
        step = math.radians(FINE_STEP_DEG if fine else KEY_STEP_DEG)
        axes = {
            "left": (self.frame.up, -step),
            "right": (self.frame.up, step),
            "up": (self.frame.right, -step),
            "down": (self.frame.right, step),
            "ccw": (self.frame.back, step),
            "cw": (self.frame.back, -step),
        }
        if key not in axes:
            raise ValueError(f"key_turn: {key!r} is not one of {', '.join(axes)}")
        axis, angle = axes[key]
        self.turn(axis_angle_matrix(axis, angle), now)

    # --- display settings -------------------------------------------------------------------------
    def set_tonemap(self, name: str) -> None:
        if name not in TONEMAPS:
            raise ValueError(f"tone map {name!r}: not one of {', '.join(TONEMAPS)}")
        self.tonemap = name

    # --- refinement -------------------------------------------------------------------------------
    def exact_due(self, now: float) -> bool:
        """Whether to start the exact relight now: the pose has rested long enough and none was started
        for it."""
        return self.requested_revision != self.revision and now - self.moved_at >= self.refine_after_s

    def exact_started(self) -> int:
        """Record that the exact relight of the present pose was started; returns its revision."""
        self.requested_revision = self.revision
        return self.revision

    def exact_ready(self, revision: int) -> bool:
        """An exact image of ``revision`` arrived: True if it is still the pose shown (then it is)."""
        if revision != self.revision:
            return False
        self.exact_revision = revision
        return True

    @property
    def showing_exact(self) -> bool:
        return self.exact_revision == self.revision
