"""Small videos of known content, written with OpenCV in the test, and a stand-in for a live camera."""

import threading

import cv2
import numpy as np
import pytest

from dualstage.plugins.opencv_camera import driver


class Videos:
    """Writes small videos whose frame ``i`` is ``frame(i)``: one colour that changes with ``i``, and its top
    ``i`` rows white (clipped at 255), so that content, order and the saturated fraction are all known."""

    height, width, frames, fps = 24, 32, 10, 25.0

    def __init__(self, folder):
        self.folder = folder

    def frame(self, i):
        image = np.empty((self.height, self.width, 3), np.uint8)
        image[:] = (10 + 20 * i, 128, 240 - 20 * i)
        image[:i] = 255
        return image

    def write(self, codec="FFV1", frames=None):
        """A video of ``frames`` (default ``self.frames``) frames; FFV1 is lossless, MJPG is not."""
        path = self.folder / f"frames-{codec.strip()}.avi"
        size = (self.width, self.height)
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), self.fps, size)
        assert writer.isOpened(), f"this OpenCV cannot write {codec}"
        for i in range(self.frames if frames is None else frames):
            writer.write(self.frame(i)[..., ::-1])  # OpenCV writes BGR
        writer.release()
        return path


@pytest.fixture
def videos(tmp_path):
    return Videos(tmp_path)


class FakeLiveCapture:
    """Behaves like a ``cv2.VideoCapture`` on a live camera of backend ``backend``.

    Properties live in a dict; ``settable`` ones change on ``set``, ``ignored`` ones accept the call and keep
    their value (what many webcams do), the rest refuse it. ``block`` (an Event) holds every read until set.
    """

    def __init__(self, backend="V4L2", *, settable=None, ignored=(), frames=None, block=None):
        self.backend = backend
        every = {cv2.CAP_PROP_EXPOSURE, cv2.CAP_PROP_GAIN, cv2.CAP_PROP_AUTO_EXPOSURE}
        self.settable = every if settable is None else settable
        self.ignored = set(ignored)
        self.frames_left = frames
        self.block = block
        self.props = {
            cv2.CAP_PROP_EXPOSURE: 50.0,
            cv2.CAP_PROP_GAIN: 4.0,
            cv2.CAP_PROP_FPS: 30.0,
            cv2.CAP_PROP_AUTO_EXPOSURE: 3.0,
        }
        self.released = threading.Event()

    def isOpened(self):  # noqa: N802 (OpenCV's name)
        return True

    def getBackendName(self):  # noqa: N802
        return self.backend

    def read(self):
        if self.block is not None:
            self.block.wait(10)
        if self.frames_left is not None:
            if self.frames_left == 0:
                return False, None
            self.frames_left -= 1
        return True, np.full((4, 6, 3), (30, 20, 255), np.uint8)  # BGR: red with a little blue

    def get(self, prop):
        return self.props.get(prop, -1.0)

    def set(self, prop, value):
        if prop in self.ignored:
            return True
        if prop not in self.settable:
            return False
        self.props[prop] = float(value)
        return True

    def release(self):
        self.released.set()


@pytest.fixture
def live(monkeypatch):
    """``live(**kwargs)`` -> a FakeLiveCapture that the driver opens for camera index 0."""

    def install(**kwargs):
        capture = FakeLiveCapture(**kwargs)
        monkeypatch.setattr(driver, "open_capture", lambda source: capture)
        return capture

    return install
