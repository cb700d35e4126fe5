"""BaslerCamera against pylon's own camera emulator (``PYLON_CAMEMU``): opening, formats and bit depths,
exposure and gain ranges from the node map, both triggers, frame numbers and lost frames, timeouts, a
removed camera and its reconnection.

pylon reads ``PYLON_CAMEMU`` on every enumeration (not once at import), so each test sets it with
monkeypatch before the camera connects. The emulator's images: its test pattern (Testimage1: the sample at
row r, column c is (r + c) mod 256 at 8 bits) or an image file written here (``emulator.serve_images``).
"""

import json
import time

import cv2
import numpy as np
import pytest

# The plugin's package loads pypylon (with the SWIG warnings it gives at import silenced: under the suite's
# warnings-as-errors they crash the interpreter), so it is imported before pypylon itself.
pytest.importorskip(
    "dualstage.plugins.basler_camera",
    reason="pypylon is not installed (the basler extra: make install installs it)",
    exc_type=ImportError,
)

from dualstage.instrument.devices import Camera, TriggerMode
from dualstage.instrument.errors import (
    CommandRefused,
    DeviceDisconnected,
    DeviceTimeout,
    OutOfLimits,
)
from dualstage.plugins.basler_camera import emulator
from dualstage.plugins.basler_camera.plugin import create

SMALL = {"width": 64, "height": 48}


@pytest.fixture(autouse=True)
def _two_emulated_cameras(monkeypatch):
    monkeypatch.setenv(emulator.CAMEMU, "2")


@pytest.fixture
def camera_on(request):
    """``camera_on(**options)`` -> a connected BaslerCamera (the plugin's options), closed after the test."""

    def connect(**options):
        camera = create({**SMALL, **options})
        camera.connect()
        request.addfinalizer(camera.close)
        return camera

    return connect


def _test_pattern(camera, bits):
    """The emulator's Testimage1 at ``bits`` bits: (row + col) mod 256, shifted up to the format's depth."""
    emulator.serve_images(camera, None)
    height, width, _ = camera.shape
    rows, cols = np.mgrid[:height, :width]
    return ((rows + cols) % 256) << (bits - 8)


@pytest.mark.parametrize(
    ("pixel_format", "bits"), [("Mono8", 8), ("Mono10", 10), ("Mono12", 12), ("Mono16", 16)]
)
def test_mono_formats_are_rgb_frames_with_their_true_bit_depth(camera_on, pixel_format, bits):
    camera = camera_on(pixel_format=pixel_format)
    assert isinstance(camera, Camera)
    assert camera.bit_depth == bits and camera.saturation == 2**bits - 1
    assert camera.shape == (48, 64, 3)
    expected = _test_pattern(camera, bits)
    frame = camera.grab()
    assert frame.image.dtype == (np.uint8 if bits == 8 else np.uint16)
    assert frame.image.shape == (48, 64, 3)
    for channel in range(3):  # the mono samples, unchanged, in each channel
        np.testing.assert_array_equal(frame.image[..., channel], expected)
    description = camera.describe()
    assert description["pixel_format"] == pixel_format and description["bit_depth"] == bits
    assert description["saturation_dn"] == 2**bits - 1


@pytest.mark.parametrize(
    "pixel_format", ["RGB8", "BGR8", "BayerRG8", "BayerBG8", "BayerGR8", "BayerGB8", "BayerRG12"]
)
def test_colour_and_bayer_frames_come_out_rgb(camera_on, tmp_path, pixel_format):
    # A flat colour file: the emulator delivers it packed RGB, packed BGR, or mosaiced in the Bayer
    # pattern; each must come out as the same RGB colour (the Bayer one demosaiced, exact on a flat field).
    colour = (200, 100, 50)
    path = tmp_path / "flat.png"
    cv2.imwrite(str(path), np.full((48, 64, 3), colour[::-1], np.uint8))  # OpenCV writes BGR
    camera = camera_on(pixel_format=pixel_format)
    emulator.serve_images(camera, path)
    image = camera.grab().image
    scale = 16 if pixel_format.endswith("12") else 1  # the emulator shifts 8-bit files up to 12 bits
    np.testing.assert_array_equal(image[2:-2, 2:-2], np.broadcast_to(np.multiply(colour, scale), (44, 60, 3)))
    assert camera.bit_depth == (12 if scale == 16 else 8)


def test_the_saturated_fraction_counts_samples_at_the_clip_level(camera_on, tmp_path):
    image = np.full((48, 64), 100, np.uint8)
    image[:12] = 255  # a quarter of the frame clipped
    path = tmp_path / "quarter.png"
    cv2.imwrite(str(path), image)
    camera = camera_on(pixel_format="Mono8")
    emulator.serve_images(camera, path)
    assert camera.grab().meta.saturated_fraction == pytest.approx(0.25)


def test_it_opens_by_serial_number_or_index_and_names_what_it_found_otherwise(camera_on):
    assert camera_on(serial="0815-0001").describe()["serial"] == "0815-0001"
    assert camera_on(index=1).describe()["serial"] == "0815-0001"
    assert camera_on().describe()["serial"] == "0815-0000"
    for options, named in [({"serial": "40012345"}, "serial 40012345"), ({"index": 2}, "index 2")]:
        camera = create(options)
        with pytest.raises(DeviceDisconnected, match=f"no camera with {named}") as error:
            camera.connect()
        assert "found: 0815-0000 (Emulation), 0815-0001 (Emulation)" in str(error.value)
        assert not camera.connected


def test_no_camera_at_all_says_how_to_get_the_emulator(monkeypatch):
    monkeypatch.setenv(emulator.CAMEMU, "0")
    with pytest.raises(DeviceDisconnected, match=r"no camera found.*PYLON_CAMEMU=1"):
        create({}).connect()


def test_a_format_or_region_the_camera_refuses_is_named(camera_on):
    with pytest.raises(CommandRefused, match=r"set width 5000: the camera takes 1 to \d+ now"):
        camera_on(width=5000)
    camera = camera_on(offset_x=16, offset_y=8)
    assert camera.instant_camera.OffsetX.GetValue() == 16


def test_exposure_range_is_the_cameras_and_values_come_back_as_it_rounds_them(camera_on):
    camera = camera_on(exposure=0.002)
    limits = camera.limits
    node = camera.instant_camera.ExposureTime
    assert (limits.exposure_min, limits.exposure_max) == (node.GetMin() * 1e-6, node.GetMax() * 1e-6)
    assert camera.exposure == pytest.approx(0.002)
    assert camera.set_exposure(123.456e-6) == pytest.approx(123e-6)  # the emulator's whole microseconds
    assert node.GetValue() == pytest.approx(123.0)
    assert camera.grab().meta.exposure == pytest.approx(123e-6)
    for outside in (limits.exposure_min / 2, limits.exposure_max * 2):
        with pytest.raises(OutOfLimits, match=r"exposure must be in \[1e-06, 10\] s"):
            camera.set_exposure(outside)
    assert node.GetValue() == pytest.approx(123.0)  # nothing was sent


def test_gain_is_a_multiplier_of_the_cameras_gain_in_db(camera_on):
    camera = camera_on(gain=2.0)
    assert camera.instant_camera.Gain.GetValue() == pytest.approx(20 * np.log10(2.0), abs=1e-3)
    assert camera.gain == pytest.approx(2.0, rel=1e-4)
    top = 10 ** (camera.instant_camera.Gain.GetMax() / 20)
    assert (camera.limits.gain_min, camera.limits.gain_max) == (pytest.approx(1.0), pytest.approx(top))
    with pytest.raises(OutOfLimits, match="gain must be in"):
        camera.set_gain(0.5)
    assert camera.set_gain(1.0) == pytest.approx(1.0, abs=1e-4)


def test_black_level_is_set_and_recorded(camera_on):
    camera = camera_on(black_level=12)
    assert camera.instant_camera.BlackLevel.GetValue() == pytest.approx(12, abs=0.1)
    assert camera.describe()["black_level"] == pytest.approx(12, abs=0.1)


def test_software_grabs_are_numbered_without_gaps_and_a_lost_frame_is_a_timeout_that_leaves_one(camera_on):
    camera = camera_on()
    assert camera.trigger_mode is TriggerMode.SOFTWARE
    assert camera.instant_camera.TriggerMode.GetValue() == "On"  # one exposure per grab, never free-running
    assert camera.instant_camera.TriggerSource.GetValue() == "Software"
    frames = [camera.grab() for _ in range(5)]
    assert [f.meta.index for f in frames] == [0, 1, 2, 3, 4]
    stamps = [f.meta.timestamp for f in frames]
    assert stamps == sorted(stamps) and frames[0].meta.extra["timestamp_source"] == "host"
    emulator.lose_next_frame(camera)
    with pytest.raises(DeviceTimeout, match="frame 5 lost on the way") as error:
        camera.grab()
    assert error.value.kind == "timeout"  # what the engine retries, counting the attempt
    assert camera.grab().meta.index == 6
    assert camera.frames_lost == 1 and camera.describe()["frames_lost"] == 1


def test_hardware_trigger_waits_for_pulses_on_the_configured_line_and_edge(camera_on):
    camera = camera_on(trigger_line="Line3", trigger_edge="falling")
    assert camera.grab().meta.index == 0
    camera.set_trigger(TriggerMode.HARDWARE)
    instant = camera.instant_camera
    assert (instant.TriggerSource.GetValue(), instant.TriggerActivation.GetValue()) == (
        "Line3",
        "FallingEdge",
    )
    assert instant.TriggerMode.GetValue() == "On"
    start = time.monotonic()
    with pytest.raises(DeviceTimeout, match=r"no triggered frame within 0\.2 s"):
        camera.grab(timeout=0.2)  # nothing drives the line
    assert 0.15 < time.monotonic() - start < 1.0
    assert camera.describe()["trigger"] == "hardware"


def test_triggered_frames_count_pulses_from_zero_and_a_lost_one_leaves_a_gap(camera_on):
    # The emulator has no input line: emulator.pulse stands in for the controller's pulse.
    camera = camera_on()
    for _ in range(3):
        camera.grab()
    camera.set_trigger(TriggerMode.HARDWARE)
    got = []
    for k in range(5):
        if k == 2:
            emulator.lose_next_frame(camera)  # the third pulse's frame arrives incomplete
        emulator.pulse(camera)
        if k != 2:
            got.append(camera.grab(timeout=1.0))
    assert [f.meta.index for f in got] == [0, 1, 3, 4]  # the engine maps index k to the waveform's k-th point
    assert all(f.meta.trigger is TriggerMode.HARDWARE for f in got)
    with pytest.raises(DeviceTimeout):
        camera.grab(timeout=0.1)
    camera.set_trigger(TriggerMode.SOFTWARE)
    assert camera.grab().meta.index == 3 + 5  # since connect: 3 software frames, 5 triggered
    assert camera.frames_lost == 1


def test_a_frame_that_arrives_after_its_grab_gave_up_is_never_handed_out(camera_on):
    # A grab that gives up before its frame arrives (3 ms: the emulator takes about 10 ms a frame); the
    # frame comes later, and the next grab must discard it and expose anew, not hand it out for its point.
    camera = camera_on()
    last = camera.grab().meta.index
    for _ in range(20):
        try:
            last = camera.grab(timeout=0.003).meta.index
        except DeviceTimeout as error:
            if "of the trigger" in str(error):
                break
    else:
        pytest.fail("the emulator delivered every frame within 3 ms")
    time.sleep(0.1)  # the late frame is queued by now
    frame = camera.grab()
    assert camera.describe()["frames_late"] == 1
    assert frame.meta.index == last + 2  # a new exposure: the late frame (last + 1) was discarded


def test_a_removed_camera_is_disconnected_then_reconnects_with_its_settings(camera_on):
    camera = camera_on(pixel_format="Mono12", exposure=0.003)
    camera.set_exposure(0.004)
    camera.grab()
    emulator.remove(camera)  # pylon's removal notice, as when the cable is pulled
    with pytest.raises(DeviceDisconnected, match="the camera was removed") as error:
        camera.grab()
    assert error.value.kind == "disconnected"
    assert not camera.connected and camera.instant_camera is None
    assert camera.describe()["removals"] == 1
    with pytest.raises(DeviceDisconnected, match="not connected"):
        camera.set_exposure(0.01)
    camera.connect()  # what the engine does on resume
    assert camera.exposure == pytest.approx(0.004)  # the last exposure set, not the camera's default
    assert camera.instant_camera.PixelFormat.GetValue() == "Mono12"
    frame = camera.grab()
    assert frame.meta.index == 0 and frame.image.dtype == np.uint16


def test_close_is_safe_twice_and_describe_is_json_before_and_after(camera_on):
    camera = create({"serial": "0815-0000", "pixel_format": "Mono12", **SMALL})
    assert camera.shape == (48, 64, 3) and camera.bit_depth == 12  # from the options, before connect
    json.dumps(camera.describe(), allow_nan=False)
    camera.close()
    camera.connect()
    description = camera.describe()
    camera.close()
    camera.close()
    json.loads(json.dumps(description, allow_nan=False))
    assert description["model"] == "Emulation" and description["device_class"] == "BaslerCamEmu"
    assert description["grab_strategy"] == "OneByOne" and description["buffers"] == 32
    assert description["exposure_range_s"][0] > 0
