"""OpenGL contexts for the preview renderer: a headless one of its own (EGL), or the one a Qt widget made.

The renderer needs OpenGL 4.3 core (shader storage buffers, buffer textures, explicit bindings).
Headless uses (tests, ``dualstage render --method preview``, exports) make a standalone context through
EGL, which needs no display: Mesa's EGL (Debian's ``libegl1``, ``libegl-mesa0``, ``libgl1-mesa-dri``;
``make system-packages`` installs them) or a GPU driver's. A ``QOpenGLWidget`` makes its own context;
``wrap_current_context`` adopts it from inside ``initializeGL``.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import moderngl

#: OpenGL version the shaders are written for (``#version 430 core``).
REQUIRED_VERSION = 430

INSTALL_HINT = (
    "install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri, "
    "or `make system-packages` as root) or a GPU driver with EGL"
)


class GlUnavailableError(OSError):
    """No usable OpenGL context: the message says what is missing and how to get it."""


def standalone_context() -> moderngl.Context:
    """A headless OpenGL 4.3+ core context through EGL; :class:`GlUnavailableError` if there is none.

    The caller owns it: :func:`release_standalone` when done (not ``ctx.release()`` alone).
    """
    try:
        # moderngl's stub types **settings as Dict[str, Any] (each keyword a dict); it takes a str
        ctx = moderngl.create_standalone_context(backend="egl", require=REQUIRED_VERSION)  # type: ignore[arg-type]
    except Exception as exc:  # moderngl raises plain Exception (glcontext: ImportError, OSError)
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise GlUnavailableError(
            f"OpenGL 4.3 through EGL is not available: {INSTALL_HINT} ({reason})"
        ) from None
    return ctx


def release_standalone(ctx: moderngl.Context) -> None:
    """Release a :func:`standalone_context` and leave no EGL context current on this thread.

    moderngl's ``release`` (glcontext's EGL backend) frees the context but leaves it current, and with
    libglvnd a thread whose EGL context is still current cannot make a GLX context current: a
    ``QOpenGLWidget`` opened afterwards in the same process (an export, then the relighting window) would
    stay blank ("Failed to make context current"). ``eglReleaseThread`` unbinds it.
    """
    ctx.release()
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError:  # no libEGL: then standalone_context could not have made the context
        return
    egl.eglReleaseThread()


def wrap_current_context() -> moderngl.Context:
    """The OpenGL context current on this thread (a ``QOpenGLWidget``'s, in ``initializeGL``).

    moderngl does not own it: Qt keeps it alive, and the widget must make it current (Qt does before
    ``paintGL``) whenever the renderer draws. Qt's context on X11 is a GLX one (detected by default) unless
    ``QT_XCB_GL_INTEGRATION=xcb_egl``; the EGL backend is tried second. :class:`GlUnavailableError` if there
    is none or it is older than 4.3.
    """
    reasons = []
    for backend in (None, "egl"):
        try:
            if backend is None:
                return moderngl.create_context(require=REQUIRED_VERSION)
            # the stub types **settings as Dict[str, Any]; the backend is a name (str)
            return moderngl.create_context(require=REQUIRED_VERSION, backend=backend)  # type: ignore[arg-type]
        except Exception as exc:
            reasons.append(" ".join(str(exc).split()) or type(exc).__name__)
    raise GlUnavailableError(
        f"no usable current OpenGL context for the preview (it needs OpenGL 4.3 core): {'; '.join(reasons)}"
    )
