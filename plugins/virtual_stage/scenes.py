"""The built-in virtual scenes, each a few shapes with materials, centred in the sphere.

Sizes are in sphere radii (0.70 m by default, so a ball of 0.16 is 11 cm across). ``Scene.describe()`` lists
every geometric and material parameter; datasets record it. The object stands at the centre, so the
fisheye camera sees it in the middle of its image and cannot see the wall below it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .materials import Glass, Glossy, Lambert, Material, Mirror
from .shapes import Ball, Disc, Shape


@dataclass(frozen=True)
class SceneObject:
    name: str
    shape: Shape
    material: Material


@dataclass(frozen=True)
class Scene:
    name: str
    summary: str
    objects: tuple[SceneObject, ...]

    @property
    def bounding_radius(self) -> float:
        """Radius about the centre that holds every object, sphere radii (0 for the empty sphere)."""
        return max((obj.shape.bounding_radius() for obj in self.objects), default=0.0)

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "summary": self.summary,
            "units": "sphere radii",
            "bounding_radius": self.bounding_radius,
            "objects": [
                {"name": o.name, **o.shape.describe(), "material": o.material.describe()}
                for o in self.objects
            ],
        }


UP = (0.0, 0.0, 1.0)
BALL = 0.16


def _single(name: str, summary: str, material: Material) -> Scene:
    return Scene(name, summary, (SceneObject("ball", Ball((0.0, 0.0, 0.0), BALL), material),))


def _sphere_on_plane() -> Scene:
    ball = SceneObject("ball", Ball((0.0, 0.0, 0.0), 0.10), Lambert((0.80, 0.80, 0.80)))
    floor = SceneObject("floor", Disc((0.0, 0.0, -0.10), UP, 0.22), Lambert((0.70, 0.60, 0.50)))
    return Scene("sphere-on-plane", "a white diffuse ball on a diffuse disc: hard shadows", (ball, floor))


def _still_life() -> Scene:
    floor_z = -0.09
    objects = (
        SceneObject("floor", Disc((0.0, 0.0, floor_z), UP, 0.23), Lambert((0.60, 0.60, 0.55))),
        SceneObject(
            "glossy ball", Ball((0.0, 0.07, floor_z + 0.07), 0.07), Glossy((0.60, 0.10, 0.08), 0.04, 0.15)
        ),
        SceneObject("chrome ball", Ball((0.06, -0.08, floor_z + 0.045), 0.045), Mirror((0.90, 0.90, 0.90))),
        SceneObject("glass ball", Ball((-0.08, -0.05, floor_z + 0.05), 0.05), Glass(1.5)),
        SceneObject("matte ball", Ball((-0.10, 0.10, floor_z + 0.04), 0.04), Lambert((0.15, 0.35, 0.70))),
    )
    return Scene("still-life", "a glossy, a chrome, a glass and a matte ball on a diffuse disc", objects)


_BUILDERS: dict[str, Callable[[], Scene]] = {
    "empty": lambda: Scene("empty", "the empty sphere: every laser ray lights the wall", ()),
    "diffuse-sphere": lambda: _single("diffuse-sphere", "a Lambertian ball", Lambert((0.80, 0.60, 0.45))),
    "mirror-sphere": lambda: _single("mirror-sphere", "a chrome ball", Mirror((0.90, 0.90, 0.90))),
    "glossy-sphere": lambda: _single(
        "glossy-sphere", "a red plastic ball (GGX coat)", Glossy((0.70, 0.15, 0.10), 0.04, 0.20)
    ),
    "glass-sphere": lambda: _single("glass-sphere", "a clear glass ball, index 1.5", Glass(1.5)),
    "sphere-on-plane": _sphere_on_plane,
    "still-life": _still_life,
}


def scene_names() -> tuple[str, ...]:
    return tuple(_BUILDERS)


def build_scene(name: str) -> Scene:
    """The built-in scene ``name``; ``ValueError`` listing the names for an unknown one."""
    try:
        return _BUILDERS[name]()
    except KeyError:
        raise ValueError(f"scene: unknown scene {name!r} (built in: {', '.join(_BUILDERS)})") from None
