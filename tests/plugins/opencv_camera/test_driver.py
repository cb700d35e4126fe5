"""OpenCVCamera on video files written in the test, and on a stand-in for a live camera."""

import json
import math
import threading
import time

import cv2
import numpy as np
import pytest

from dualstage.instrument.devices import Camera, TriggerMode
from dualstage.instrument.errors import (
    CommandRefused,
    DeviceDisconnected,
    DeviceError,
    DeviceTimeout,
    OutOfLimits,
)
from dualstage.plugins.opencv_camera import OpenCVCamera


@pytest.fixture
def camera_on(request):
    """``camera_on(source, **options)`` -> a connected OpenCVCamera, closed after the test."""

    def connect(source, **options):
        camera = OpenCVCamera(source, **options)
        camera.connect()
        request.addfinalizer(camera.close)
        return camera

    return connect


@pytest.mark.parametrize(
    ("codec", "tolerance"),
    # FFV1 is lossless; MJPG is JPEG per frame, within a few levels on flat colour.
    [("FFV1", 0), ("MJPG", 6)],
)
def test_a_video_file_plays_back_as_rgb_frames_in_order(videos, camera_on, codec, tolerance):
    camera = camera_on(videos.write(codec))
    assert camera.shape == (videos.height, videos.width, 3)
    assert camera.bit_depth == 8
    for i in range(videos.frames):
        frame = camera.grab()
        assert frame.image.shape == camera.shape
        assert frame.image.dtype == np.uint8
        expected = videos.frame(i).astype(int)
        # The rows below the white band hold the frame's colour: R, G, B in that order (not OpenCV's BGR).
        colour = frame.image[i + 2 :].reshape(-1, 3).mean(axis=0)
        np.testing.assert_allclose(colour, expected[-1, 0], atol=tolerance + 0.5)
        if tolerance == 0:
            np.testing.assert_array_equal(frame.image, expected)
        meta = frame.meta
        assert meta.index == i
        assert meta.timestamp == pytest.approx(i / videos.fps)
        assert meta.exposure == pytest.approx(1 / videos.fps)  # a file records none: the frame period
        assert meta.gain == 1.0
        assert meta.trigger is TriggerMode.SOFTWARE
        if tolerance == 0:
            assert meta.saturated_fraction == pytest.approx(i / videos.height)  # the i white rows


def test_end_of_file_is_a_disconnection_that_says_so(videos, camera_on):
    camera = camera_on(videos.write(frames=3))
    for _ in range(3):
        camera.grab()
    for _ in range(2):  # and stays so
        with pytest.raises(DeviceDisconnected, match="end of file") as error:
            camera.grab()
        assert error.value.device == camera.name
        assert error.value.kind == "disconnected"


def test_a_file_keeps_its_recorded_exposure_and_gain(videos, camera_on):
    camera = camera_on(videos.write(), exposure=0.004, gain=2.0)
    assert (camera.exposure, camera.gain) == (0.004, 2.0)
    assert camera.set_exposure(0.004) == 0.004  # asking for what it has is fine
    with pytest.raises(CommandRefused, match="recorded"):
        camera.set_exposure(0.01)
    with pytest.raises(CommandRefused, match="recorded"):
        camera.set_gain(1.0)
    frame = camera.grab()
    assert (frame.meta.exposure, frame.meta.gain) == (0.004, 2.0)
    description = camera.describe()
    assert "declared" in description["exposure_origin"]
    assert "declared" in description["gain_origin"]


def test_only_the_software_trigger(videos, camera_on):
    camera = camera_on(videos.write())
    camera.set_trigger(TriggerMode.SOFTWARE)
    with pytest.raises(CommandRefused, match="software trigger only"):
        camera.set_trigger(TriggerMode.HARDWARE)
    assert camera.trigger_mode is TriggerMode.SOFTWARE


def test_describe_is_json_and_says_where_the_exposure_came_from(videos):
    camera = OpenCVCamera(videos.write())
    json.dumps(camera.describe(), allow_nan=False)  # before connect too
    camera.connect()
    try:
        description = camera.describe()
    finally:
        camera.close()
    json.loads(json.dumps(description, allow_nan=False))
    assert description["source_kind"] == "file"
    assert description["frame_count"] == videos.frames
    assert description["frame_rate"] == pytest.approx(videos.fps)
    assert description["shape"] == [videos.height, videos.width, 3]
    assert description["exposure"] == pytest.approx(1 / videos.fps)
    assert "frame period" in description["exposure_origin"]


def test_a_missing_file_is_named(tmp_path):
    missing = tmp_path / "nowhere.avi"
    camera = OpenCVCamera(missing)
    with pytest.raises(DeviceDisconnected, match="no such file") as error:
        camera.connect()
    assert str(missing) in str(error.value)
    assert not camera.connected


def test_a_file_that_is_no_video_is_named(tmp_path):
    junk = tmp_path / "junk.avi"
    junk.write_text("not a video\n" * 100)
    with pytest.raises(DeviceDisconnected, match=r"junk\.avi"):
        OpenCVCamera(junk).connect()


def test_a_camera_index_that_does_not_exist_is_named():
    with pytest.raises(DeviceDisconnected, match="camera index 97"):
        OpenCVCamera(97).connect()


def test_close_is_safe_twice_and_unconnected_calls_refuse(videos):
    camera = OpenCVCamera(videos.write())
    camera.close()
    with pytest.raises(DeviceDisconnected, match="not connected"):
        camera.grab()
    with pytest.raises(DeviceDisconnected, match="not connected"):
        camera.set_exposure(0.01)
    camera.connect()
    camera.grab()
    camera.close()
    camera.close()
    assert not camera.connected
    camera.connect()  # a new connection plays from the start
    try:
        assert camera.grab().meta.index == 0
    finally:
        camera.close()


def test_it_satisfies_the_camera_protocol_before_and_after_connect(videos):
    camera = OpenCVCamera(videos.write())
    assert isinstance(camera, Camera)
    camera.connect()
    try:
        assert isinstance(camera, Camera)
    finally:
        camera.close()


# -- live sources (a stand-in for a V4L2 or other camera) ------------------------------------------------


def test_a_live_frame_is_rgb_with_timestamps_since_connect(live, camera_on):
    live()
    before = time.monotonic()
    camera = camera_on(0)
    frames = [camera.grab() for _ in range(3)]
    assert [f.meta.index for f in frames] == [0, 1, 2]
    stamps = [f.meta.timestamp for f in frames]
    assert 0 <= stamps[0] <= stamps[1] <= stamps[2] <= time.monotonic() - before
    np.testing.assert_array_equal(frames[0].image[0, 0], (255, 20, 30))  # BGR (30, 20, 255) as RGB
    assert frames[0].meta.saturated_fraction == pytest.approx(1 / 3)  # the red channel is clipped


def test_v4l2_exposure_is_set_in_its_units_and_read_back(live, camera_on):
    capture = live(backend="V4L2")
    camera = camera_on(0)
    assert camera.exposure == pytest.approx(50 * 100e-6)  # read at connect, 100 us units
    assert camera.set_exposure(0.01) == pytest.approx(0.01)
    assert capture.props[cv2.CAP_PROP_EXPOSURE] == pytest.approx(100)
    assert capture.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1  # manual, or V4L2 ignores the exposure
    assert camera.set_gain(8) == 8
    frame = camera.grab()
    assert (frame.meta.exposure, frame.meta.gain) == (pytest.approx(0.01), 8)
    with pytest.raises(OutOfLimits):
        camera.set_exposure(-1)


def test_options_are_applied_at_connect(live, camera_on):
    capture = live(backend="V4L2")
    camera = camera_on(0, exposure=0.002, gain=3)
    assert capture.props[cv2.CAP_PROP_EXPOSURE] == pytest.approx(20)
    assert (camera.exposure, camera.gain) == (pytest.approx(0.002), 3)


@pytest.mark.parametrize(
    "capture",
    [
        {"settable": set()},  # set() returns False
        {"ignored": {cv2.CAP_PROP_EXPOSURE, cv2.CAP_PROP_GAIN}},  # set() returns True, nothing changes
    ],
)
def test_settings_the_backend_does_not_take_are_refused(live, camera_on, capture):
    live(**capture)
    camera = camera_on(0)
    with pytest.raises(CommandRefused, match="does not support setting the exposure"):
        camera.set_exposure(0.01)
    with pytest.raises(CommandRefused, match="does not support setting the gain"):
        camera.set_gain(2)


def test_an_exposure_in_an_unknown_unit_is_refused_not_guessed(live, camera_on):
    capture = live(backend="GSTREAMER")
    camera = camera_on(0)
    assert math.isnan(camera.exposure)
    assert "unknown" in camera.describe()["exposure_origin"]
    with pytest.raises(CommandRefused, match="unit"):
        camera.set_exposure(0.01)
    assert capture.props[cv2.CAP_PROP_EXPOSURE] == 50.0


def test_an_unsupported_exposure_option_fails_connect_and_releases(live):
    capture = live(settable=set())
    camera = OpenCVCamera(0, exposure=0.01)
    with pytest.raises(CommandRefused):
        camera.connect()
    assert not camera.connected
    assert capture.released.is_set()


def test_a_camera_that_stops_delivering_is_disconnected(live, camera_on):
    live(frames=2)
    camera = camera_on(0)  # connect reads one frame
    camera.grab()
    with pytest.raises(DeviceDisconnected, match="no frame"):
        camera.grab()


def test_a_read_that_blocks_times_out_and_the_camera_recovers(live, camera_on):
    capture = live()
    camera = camera_on(0)
    capture.block = threading.Event()
    start = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"0\.2 s"):
        camera.grab(timeout=0.2)
    assert time.monotonic() - start < 1.0
    with pytest.raises(DeviceTimeout):  # the first read still holds the capture
        camera.grab(timeout=0.1)
    capture.block.set()
    assert camera.grab(timeout=2).meta.index == 0  # the late frame was dropped, not counted


def test_close_while_a_read_blocks_releases_when_it_returns(live):
    capture = live()
    camera = OpenCVCamera(0)
    camera.connect()
    capture.block = threading.Event()
    with pytest.raises(DeviceTimeout):
        camera.grab(timeout=0.1)
    camera.close()
    assert not camera.connected
    assert not capture.released.is_set()  # never under a read in progress
    capture.block.set()
    assert capture.released.wait(2)


def test_an_exception_in_the_backend_is_a_device_error(live, camera_on):
    capture = live()
    camera = camera_on(0)

    def broken_read():
        raise cv2.error("backend crashed")

    capture.read = broken_read
    with pytest.raises(DeviceError, match="backend crashed") as error:
        camera.grab()
    assert error.value.device == "opencv camera 0"
