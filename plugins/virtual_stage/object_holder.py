"""The virtual stage's ``SphereContents``: it takes the scene's object out of the sphere and puts it back.

A real rig's operator lifts the object out for a calibration; the virtual stage does it on request, so
that the calibration wizard and ``dualstage calibrate`` work on the default stage (the glossy sphere)
without reconnecting it with another scene. While the object is out the camera sees the empty sphere,
and ``describe`` says so: a dataset scanned then records the empty scene, and its truth is the empty
sphere's.
"""

from __future__ import annotations

from typing import Any

from .simulated_rig import SimulatedRig


class VirtualObjectHolder:
    """``instrument.sphere_contents.SphereContents`` over one ``SimulatedRig``."""

    def __init__(self, rig: SimulatedRig) -> None:
        self.rig = rig

    @property
    def object_name(self) -> str:
        scene = self.rig.config.scene
        return "the virtual stage's scene is empty" if scene == "empty" else f"the {scene} scene's object"

    @property
    def has_object(self) -> bool:
        return bool(self.rig.config.scene != "empty")

    @property
    def holds_object(self) -> bool:
        return self.rig.holds_object

    def take_out(self) -> None:
        self.rig.take_out_object()

    def put_back(self) -> None:
        self.rig.put_back_object()

    def describe(self) -> dict[str, Any]:
        optics = self.rig.optics
        return {
            "scene": optics.scene.describe(),
            "virtual_stage": optics.config.to_dict(),
            "object_in_sphere": self.rig.holds_object,
        }
