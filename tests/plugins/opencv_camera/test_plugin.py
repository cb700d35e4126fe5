"""The opencv-camera plugin: its spec, its options, and the registry building a camera from it."""

from importlib.metadata import version

import pytest

from dualstage.instrument.devices import Camera
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginRegistry
from dualstage.plugins.opencv_camera import OpenCVCamera
from dualstage.plugins.opencv_camera.plugin import PLUGIN


def test_the_spec_names_itself_and_its_options():
    assert PLUGIN.name == "opencv-camera"
    assert PLUGIN.kind is PluginKind.CAMERA
    assert PLUGIN.version == version("dualstage")
    assert set(PLUGIN.options) == {"source", "exposure", "gain"}
    assert PLUGIN.summary


def test_the_factory_makes_an_unconnected_camera(videos):
    camera = PLUGIN.create({"source": str(videos.write()), "exposure": "0.01", "gain": 2})
    assert isinstance(camera, OpenCVCamera)
    assert isinstance(camera, Camera)
    assert not camera.connected
    assert (camera.exposure, camera.gain) == (0.01, 2.0)


@pytest.mark.parametrize(("given", "name"), [({}, "opencv camera 0"), ({"source": " 2 "}, "opencv camera 2")])
def test_a_number_is_a_camera_index(given, name):
    assert PLUGIN.create(given).name == name


@pytest.mark.parametrize(
    ("options", "named"),
    [
        ({"sorce": "0"}, "sorce"),
        ({"source": ""}, "source"),
        ({"source": True}, "source"),
        ({"source": -1}, "source"),
        ({"source": 1.5}, "source"),
        ({"exposure": "-0.01"}, "exposure"),
        ({"exposure": 0}, "exposure"),
        ({"exposure": "fast"}, "exposure"),
        ({"gain": "nan"}, "gain"),
        ({"gain": -1}, "gain"),
    ],
)
def test_a_bad_option_is_named(options, named):
    with pytest.raises(ValueError, match=named) as error:
        PLUGIN.create(options)
    assert "opencv-camera" in str(error.value)


def test_the_registry_finds_it_through_the_entry_point_and_builds_a_camera(videos):
    registry = PluginRegistry()
    info = registry.info("opencv-camera")
    assert info.loaded, info.error
    assert info.distribution == "dualstage"
    camera = registry.create_device("opencv-camera", PluginKind.CAMERA, {"source": str(videos.write())})
    assert isinstance(camera, Camera)
    camera.connect()
    try:
        assert camera.grab().image.shape == (videos.height, videos.width, 3)
    finally:
        camera.close()
