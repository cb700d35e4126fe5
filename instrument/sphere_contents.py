"""What the software can do about the object in the sphere: take it out for a calibration, put it back.

Every calibration step needs the sphere empty and closed (the bounce light of an empty sphere is uniform,
and an object hides the laser's spots on the wall), while scans need the object in. On most rigs the
operator does this by hand: the instrument has no ``SphereContents`` and the software can only ask and
wait for the operator's word. A simulator (the virtual stage) or a motorised mount offers one, and then the
calibration wizard, ``dualstage calibrate`` and the instrument panel move the object themselves.

``SphereContents`` is a structural ``Protocol``, like the devices (``instrument.devices``).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

#: What an operator must do before a calibration, and after it, on a rig without ``SphereContents``.
TAKE_OUT = "Take the object out of the sphere and close the sphere."
PUT_BACK = "Put the object back in the sphere and close the sphere."


@runtime_checkable
class SphereContents(Protocol):
    """An object holder the software drives. ``object_name`` names what it holds (the scene of a
    simulator) even while it is out; ``holds_object`` is whether it is in the sphere now."""

    @property
    def object_name(self) -> str: ...

    @property
    def has_object(self) -> bool:
        """Whether there is an object at all (a simulator's empty scene has none)."""

    @property
    def holds_object(self) -> bool: ...

    def take_out(self) -> None:
        """Take the object out of the sphere (nothing happens when it is out already)."""

    def put_back(self) -> None:
        """Put the object back in the sphere (nothing happens when it is in already)."""

    def describe(self) -> dict[str, Any]:
        """Keys of the instrument's description that depend on the contents (a dataset records them)."""


def object_out(contents: SphereContents | None) -> bool:
    """Whether the instrument took its object out of the sphere and has not put it back."""
    return contents is not None and contents.has_object and not contents.holds_object


def contents_text(contents: SphereContents | None) -> str:
    """One line for an operator: what the sphere holds now, or that the software cannot tell."""
    if contents is None:
        return "the software cannot see into this sphere: the operator takes the object out and puts it back"
    if not contents.has_object:
        return f"the sphere is empty: there is no object ({contents.object_name})"
    if contents.holds_object:
        return f"the sphere holds the object ({contents.object_name})"
    return f"the sphere is empty (the object, {contents.object_name}, is out)"
