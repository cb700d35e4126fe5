"""The basler-camera plugin's declaration and options, the registry building it, and the pure parts of the
driver: choosing a camera from pylon's list, frame numbers from block IDs, pixel formats as RGB."""

from importlib.metadata import version

import numpy as np
import pytest

# The plugin's package loads pypylon (with the SWIG warnings it gives at import silenced: under the suite's
# warnings-as-errors they crash the interpreter), so it is imported before pypylon itself.
pytest.importorskip(
    "dualstage.plugins.basler_camera",
    reason="pypylon is not installed (the basler extra: make install installs it)",
    exc_type=ImportError,
)

from pypylon import pylon

from dualstage.instrument.devices import Camera
from dualstage.instrument.errors import DeviceDisconnected
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.plugins.basler_camera import BaslerCamera
from dualstage.plugins.basler_camera.discovery import Selector, choose
from dualstage.plugins.basler_camera.frame_counter import BlockIds, FrameCounter
from dualstage.plugins.basler_camera.pixel_formats import FORMATS, lookup, saturated_fraction, to_rgb
from dualstage.plugins.basler_camera.plugin import PLUGIN, settings_from_options


def test_the_spec_names_itself_and_its_options():
    assert (PLUGIN.name, PLUGIN.kind, PLUGIN.version) == (
        "basler-camera",
        PluginKind.CAMERA,
        version("dualstage"),
    )
    assert {"serial", "user_name", "index", "pixel_format", "exposure", "gain", "black_level"} <= set(
        PLUGIN.options
    )
    specs = PLUGIN.option_specs
    assert specs["trigger_line"].default == "Line1" and "Line3" in specs["trigger_line"].choices
    assert specs["trigger_edge"].choices == ("rising", "falling")
    assert specs["buffers"].default == 32
    assert {"Mono12", "RGB8", "BayerRG12"} <= set(specs["pixel_format"].choices)


def test_options_as_text_or_typed_values_become_settings():
    settings = settings_from_options(
        {"serial": 40012345, "pixel_format": "Mono12", "width": "384", "height": 384, "exposure": "2e-4"}
    )
    assert settings.selector == Selector(serial="40012345")
    assert settings.pixel_format == FORMATS["Mono12"]
    assert (settings.roi.width, settings.roi.height) == (384, 384)
    assert settings.exposure == 2e-4 and settings.gain is None and settings.buffers == 32
    camera = PLUGIN.create({"user_name": "fisheye", "trigger_edge": "falling"})
    assert isinstance(camera, BaslerCamera) and isinstance(camera, Camera)
    assert not camera.connected and camera.name == "basler camera 'fisheye'"


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"serail": "1"}, "unknown option serail"),
        ({"serial": ""}, "option serial"),
        ({"serial": "1", "user_name": "a"}, "options serial, user_name: give the serial number"),
        ({"index": -1}, "option index"),
        ({"index": 1.5}, "option index"),
        ({"pixel_format": "Mono14"}, "option pixel_format must be one of Mono8"),
        ({"width": 0}, "option width"),
        ({"offset_x": "left"}, "option offset_x"),
        ({"exposure": 0}, "option exposure must be a positive number"),
        ({"gain": "nan"}, "option gain"),
        ({"black_level": -1}, "option black_level"),
        ({"trigger_line": "Line9"}, "option trigger_line must be one of Line1"),
        ({"trigger_edge": "both"}, "option trigger_edge"),
        ({"buffers": 1}, "option buffers must be an integer from 2 to 1024"),
    ],
)
def test_a_bad_option_is_named(options, named):
    with pytest.raises(ValueError, match=named) as error:
        PLUGIN.create(options)
    assert str(error.value).startswith("plugin basler-camera: ")


def test_the_registry_finds_it_and_builds_a_camera_on_the_emulator(monkeypatch):
    monkeypatch.setenv("PYLON_CAMEMU", "1")
    info = PluginRegistry().info("basler-camera")
    assert info.loaded, info.error
    assert info.distribution == "dualstage"
    camera = PluginRegistry().create_device("basler-camera", PluginKind.CAMERA, {"width": 32, "height": 16})
    camera.connect()
    try:
        assert camera.grab().image.shape == (16, 32, 3)
    finally:
        camera.close()


def _device(serial, user_name="", model="acA1440-220um"):
    info = pylon.DeviceInfo()  # pylon's own device descriptions, as its enumeration returns them
    info.SetSerialNumber(serial)
    info.SetUserDefinedName(user_name)
    info.SetModelName(model)
    return info


def test_a_camera_is_chosen_by_serial_user_name_or_index():
    found = [_device("40012345", "fisheye"), _device("40012346", "side"), _device("40012347")]
    assert choose(found, Selector(serial="40012346"), "cam").GetSerialNumber() == "40012346"
    assert choose(found, Selector(user_name="fisheye"), "cam").GetSerialNumber() == "40012345"
    assert choose(found, Selector(index=2), "cam").GetSerialNumber() == "40012347"
    with pytest.raises(
        DeviceDisconnected, match="no camera with 'top'; found: 40012345 'fisheye' \\(acA1440"
    ):
        choose(found, Selector(user_name="top"), "cam")
    twins = [_device("1", "fisheye"), _device("2", "fisheye")]
    with pytest.raises(
        DeviceDisconnected, match="2 cameras are named 'fisheye': open one by its serial number"
    ):
        choose(twins, Selector(user_name="fisheye"), "cam")


def test_frame_numbers_follow_block_ids_and_count_the_gaps():
    counter = FrameCounter(BlockIds())  # USB 3 and the emulator: from 0, 64 bits
    assert [counter.advance(i) for i in (0, 1, 2, 5, 6)] == [0, 1, 2, 5, 6]
    assert counter.missed == 2 and counter.expected == 7
    late_start = FrameCounter(BlockIds())
    assert late_start.advance(2) == 2 and late_start.missed == 2  # the first two never arrived
    with pytest.raises(ValueError, match="went back"):
        counter.advance(6)


def test_gige_block_ids_start_at_1_and_wrap_past_65535_skipping_0():
    ids = BlockIds.for_device_class("BaslerGigE")
    assert ids == BlockIds(first=1, last=65535)
    counter = FrameCounter(ids)
    assert counter.advance(1) == 0
    for block_id in range(2, 65535):  # a long session
        counter.advance(block_id)
    assert [counter.advance(i) for i in (65535, 1, 3)] == [65534, 65535, 65537]
    assert counter.missed == 1
    assert BlockIds.for_device_class("BaslerUsb") == BlockIds() == BlockIds.for_device_class("BaslerCamEmu")


def test_pixel_formats_keep_their_samples_as_rgb():
    mono = np.arange(12, dtype=np.uint16).reshape(3, 4) * 300  # up to 3300: a 12-bit frame
    rgb = to_rgb(mono, FORMATS["Mono12"])
    assert rgb.shape == (3, 4, 3) and rgb.dtype == np.uint16 and rgb.flags.c_contiguous
    assert all(np.array_equal(rgb[..., c], mono) for c in range(3))
    bgr = np.zeros((2, 2, 3), np.uint8)
    bgr[..., 0] = 9  # blue
    assert to_rgb(bgr, lookup("BGR8Packed"))[0, 0].tolist() == [0, 0, 9]
    with pytest.raises(ValueError, match="Mono8 frame holds uint8 samples, got uint16"):
        to_rgb(mono, FORMATS["Mono8"])
    assert FORMATS["Mono12"].saturation == 4095 and FORMATS["BayerGB10"].saturation == 1023
    clipped = np.array([[4095, 0], [4095, 12]], np.uint16)
    assert saturated_fraction(clipped, FORMATS["Mono12"]) == 0.5
    assert lookup("RGB16Packed") is None and lookup("RGB8Packed") == FORMATS["RGB8"]


@pytest.mark.parametrize("pattern", ["RG", "BG", "GR", "GB"])
def test_a_bayer_mosaic_of_a_flat_colour_demosaics_to_that_colour(pattern):
    colour = {"R": 3000, "G": 1500, "B": 400}
    layout = {"RG": "RGGB", "BG": "BGGR", "GR": "GRBG", "GB": "GBRG"}[pattern]  # the 2 x 2 cell, row by row
    raw = np.empty((8, 10), np.uint16)
    for k, letter in enumerate(layout):
        raw[k // 2 :: 2, k % 2 :: 2] = colour[letter]
    image = to_rgb(raw, FORMATS[f"Bayer{pattern}12"])
    np.testing.assert_array_equal(image[2:-2, 2:-2], np.broadcast_to([3000, 1500, 400], (4, 6, 3)))
