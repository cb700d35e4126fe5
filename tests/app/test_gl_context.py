"""The standalone EGL context leaves nothing current behind it (a Qt GLX widget opened later must work)."""

from __future__ import annotations

import ctypes
import ctypes.util

import pytest

from dualstage.app.preview.gl_context import GlUnavailableError, release_standalone, standalone_context


def test_releasing_a_standalone_context_unbinds_it_from_the_thread() -> None:
    try:
        ctx = standalone_context()
    except GlUnavailableError as exc:
        pytest.skip(str(exc))
    egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
    egl.eglGetCurrentContext.restype = ctypes.c_void_p
    assert egl.eglGetCurrentContext()  # moderngl made it current
    release_standalone(ctx)
    # moderngl's release alone leaves it current, and libglvnd then refuses a GLX makeCurrent: a
    # QOpenGLWidget opened afterwards in this process stayed blank
    assert not egl.eglGetCurrentContext()
