"""Fixtures the headless GPU tests share."""

from __future__ import annotations

import pytest

from dualstage.app.preview.gl_context import GlUnavailableError, release_standalone, standalone_context


@pytest.fixture(scope="module")
def ctx():
    """A standalone OpenGL 4.3 context through EGL (Mesa llvmpipe here); the test is skipped, with the
    reason, on a machine without one."""
    try:
        context = standalone_context()
    except GlUnavailableError as exc:
        pytest.skip(str(exc))
    yield context
    release_standalone(context)
