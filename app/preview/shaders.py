"""The preview's GLSL sources, read from ``dualstage.resources`` (``resources/shaders``)."""

from __future__ import annotations

from importlib import resources


def shader_source(name: str) -> str:
    """The text of ``resources/shaders/NAME`` (installed as package data)."""
    return resources.files("dualstage.resources").joinpath("shaders", name).read_text("utf-8")
