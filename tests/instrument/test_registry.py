"""The plugin registry over real distributions: entry points found by importlib.metadata on sys.path.

Each test installs small packages with a ``*.dist-info`` folder into a temporary folder on ``sys.path``
(``install_distribution`` in tests/conftest.py), the way pip leaves a third party's plugin.
"""

import pytest

from dualstage.instrument.devices import Camera, Galvo, Laser
from dualstage.instrument.instrument import Instrument
from dualstage.instrument.plugin import PluginKind
from dualstage.instrument.registry import PluginError, PluginRegistry, discover

DEVICES = '''
    """Devices that satisfy the dualstage Protocols and do nothing: enough for the registry to build them."""

    from dualstage.instrument.devices import DEFAULT_TIMEOUT, TriggerMode
    from dualstage.instrument.instrument import Instrument
    from dualstage.instrument.limits import CameraLimits, GalvoLimits, LaserLimits
    from dualstage.instrument.plugin import PluginKind, PluginSpec, check_options

    OPTIONS = {"colour": "what colour to paint it"}


    class Device:
        def __init__(self, name, options):
            check_options(name, options, OPTIONS)
            self.name, self.options, self.connected = name, dict(options), False

        def connect(self, *, timeout=DEFAULT_TIMEOUT):
            self.connected = True

        def close(self):
            self.connected = False

        def describe(self):
            return {"model": self.name, **self.options}


    class Galvo(Device):
        limits, supports_waveform = GalvoLimits(), False

        def move(self, x, y, *, timeout=DEFAULT_TIMEOUT): pass
        def wait_settled(self, *, timeout=DEFAULT_TIMEOUT): pass
        def position(self, *, timeout=DEFAULT_TIMEOUT): return (0, 0)
        def arm_waveform(self, points, *, dwell, trigger=True, timeout=DEFAULT_TIMEOUT): pass
        def start_waveform(self, *, timeout=DEFAULT_TIMEOUT): pass
        def wait_waveform(self, *, timeout): pass


    class Camera(Device):
        shape, bit_depth, limits = (2, 2, 3), 8, CameraLimits(1e-3, 1.0)
        exposure, gain, trigger_mode = 0.01, 1.0, TriggerMode.SOFTWARE

        def set_exposure(self, seconds, *, timeout=DEFAULT_TIMEOUT): return seconds
        def set_gain(self, gain, *, timeout=DEFAULT_TIMEOUT): return gain
        def set_trigger(self, mode, *, timeout=DEFAULT_TIMEOUT): pass
        def grab(self, *, timeout=DEFAULT_TIMEOUT): raise NotImplementedError


    class Laser(Device):
        limits, enabled, power = LaserLimits(max_power=0.005), False, 0.0

        def set_power(self, watts, *, timeout=DEFAULT_TIMEOUT): return watts
        def set_enabled(self, on, *, timeout=DEFAULT_TIMEOUT): pass
        def interlock_closed(self, *, timeout=DEFAULT_TIMEOUT): return True


    def spec(name, kind, make, version="1.0"):
        summary = f"a test {kind.value}"
        return PluginSpec(
            name=name, kind=kind, version=version, summary=summary, create=make, options=OPTIONS
        )


    def stage(options):
        check_options("test-stage", options, OPTIONS)
        parts = (Galvo("stage galvo", {}), Camera("stage camera", {}), Laser("stage laser", {}))
        return Instrument(*parts, description={"bench": "simulated", **options})


    GALVO = spec("test-galvo", PluginKind.GALVO, lambda o: Galvo("test galvo", o))
    CAMERA = spec("test-camera", PluginKind.CAMERA, lambda o: Camera("test camera", o))
    LASER = spec("test-laser", PluginKind.LASER, lambda o: Laser("test laser", o))
    STAGE = spec("test-stage", PluginKind.INSTRUMENT, stage, version="2.0")
    NOT_A_GALVO = spec("test-not-a-galvo", PluginKind.GALVO, lambda o: Laser("a laser", o))
    NOT_AN_INSTRUMENT = spec("test-not-an-instrument", PluginKind.INSTRUMENT, lambda o: Galvo("a galvo", o))
    NOT_A_SPEC = {"name": "test-not-a-spec"}
'''

BROKEN = '''
    """A plugin module whose import fails, as one with a missing dependency does."""

    import ds_test_a_dependency_nobody_installed  # noqa: F401

    PLUGIN = None
'''


@pytest.fixture
def registry(install_distribution):
    install_distribution(
        "ds-test-devices",
        {"ds_test_devices": DEVICES},
        {
            name: f"ds_test_devices:{attribute}"
            for name, attribute in (
                ("test-galvo", "GALVO"),
                ("test-camera", "CAMERA"),
                ("test-laser", "LASER"),
                ("test-stage", "STAGE"),
                ("test-not-a-galvo", "NOT_A_GALVO"),
                ("test-not-an-instrument", "NOT_AN_INSTRUMENT"),
                ("test-not-a-spec", "NOT_A_SPEC"),
            )
        },
        version="1.5",
    )
    install_distribution(
        "ds-test-broken", {"ds_test_broken": BROKEN}, {"test-broken": "ds_test_broken:PLUGIN"}, version="0.3"
    )
    return PluginRegistry()


def test_discover_finds_the_installed_plugins_with_kind_version_and_distribution(registry):
    found = {info.name: info for info in discover()}
    galvo = found["test-galvo"]
    assert galvo.loaded
    assert galvo.kind is PluginKind.GALVO
    assert galvo.version == "1.0"  # the spec's own version, not the distribution's
    assert galvo.distribution == "ds-test-devices"
    assert galvo.target == "ds_test_devices:GALVO"
    assert galvo.summary == "a test galvo"
    assert galvo.error is None
    assert found["test-stage"].kind is PluginKind.INSTRUMENT
    assert found["opencv-camera"].distribution == "dualstage"  # ours sit beside them, registered the same way
    assert list(found) == sorted(found)


def test_a_plugin_that_fails_to_import_is_listed_with_the_reason(registry):
    broken = registry.info("test-broken")
    assert not broken.loaded
    assert broken.kind is None
    assert broken.version == "0.3"  # the distribution's, since no spec loaded
    assert broken.distribution == "ds-test-broken"
    assert broken.error.startswith("import failed: ModuleNotFoundError")
    assert "ds_test_a_dependency_nobody_installed" in broken.error
    assert "\n" not in broken.error
    assert "Traceback" in broken.details
    assert "ds_test_broken.py" in broken.details
    with pytest.raises(PluginError, match="'test-broken' did not load: import failed"):
        registry.spec("test-broken", PluginKind.GALVO)


def test_an_entry_point_that_names_something_else_is_listed_not_loaded(registry):
    info = registry.info("test-not-a-spec")
    assert not info.loaded
    assert info.error == "ds_test_devices:NOT_A_SPEC is a dict, not a dualstage PluginSpec"
    assert info.version == "1.5"
    with pytest.raises(PluginError, match="did not load"):
        registry.create_device("test-not-a-spec", PluginKind.CAMERA)


def test_names_are_the_loaded_plugins_of_a_kind(registry):
    assert {"test-galvo", "test-not-a-galvo"} <= set(registry.names(PluginKind.GALVO))
    assert "test-camera" not in registry.names(PluginKind.GALVO)
    assert "test-broken" not in registry.names()
    assert "test-not-a-spec" not in registry.names()


def test_asking_for_the_wrong_kind_says_what_it_makes(registry):
    with pytest.raises(PluginError, match="'test-laser' makes a laser, not a galvo"):
        registry.create_device("test-laser", PluginKind.GALVO)
    with pytest.raises(PluginError, match="makes a galvo, not an instrument"):
        registry.build_instrument("test-galvo")


def test_a_missing_plugin_is_named_with_the_loaded_ones(registry):
    with pytest.raises(PluginError) as error:
        registry.spec("test-nothing", PluginKind.CAMERA)
    message = str(error.value)
    assert "'test-nothing' is not installed" in message
    loaded = message.split("loaded plugins: ")[1]
    assert "test-galvo" in loaded
    assert "opencv-camera" in loaded
    assert "test-broken" not in loaded
    with pytest.raises(PluginError, match="test-nothing"):
        registry.build_instrument(galvo="test-nothing", camera="test-camera", laser="test-laser")


def test_with_no_plugin_loaded_the_message_says_none():
    with pytest.raises(PluginError, match=r"loaded plugins: none"):
        PluginRegistry([]).info("anything")


def test_create_device_checks_the_protocol(registry):
    camera = registry.create_device("test-camera", PluginKind.CAMERA, {"colour": "red"})
    assert isinstance(camera, Camera)
    assert camera.options == {"colour": "red"}
    with pytest.raises(PluginError, match="'test-not-a-galvo' returned a Laser, which is not a galvo"):
        registry.create_device("test-not-a-galvo", PluginKind.GALVO)


def test_a_bad_option_reaches_the_caller_as_a_value_error_naming_it(registry):
    with pytest.raises(ValueError, match="unknown option color"):
        registry.create_device("test-galvo", PluginKind.GALVO, {"color": "red"})


def test_an_instrument_from_three_device_plugins(registry):
    options = {"test-camera": {"colour": "red"}}
    instrument = registry.build_instrument(
        galvo="test-galvo", camera="test-camera", laser="test-laser", options=options
    )
    assert isinstance(instrument, Instrument)
    assert isinstance(instrument.galvo, Galvo)
    assert isinstance(instrument.camera, Camera)
    assert isinstance(instrument.laser, Laser)
    assert instrument.description["plugins"] == {
        "galvo": {"name": "test-galvo", "version": "1.0", "options": {}},
        "camera": {"name": "test-camera", "version": "1.0", "options": {"colour": "red"}},
        "laser": {"name": "test-laser", "version": "1.0", "options": {}},
    }
    with instrument:
        assert all(device.connected for device in instrument.devices())
    assert not any(device.connected for device in instrument.devices())
    assert instrument.describe()["camera"] == {"model": "test camera", "colour": "red"}


def test_an_instrument_from_an_instrument_plugin(registry):
    instrument = registry.build_instrument("test-stage", options={"test-stage": {"colour": "blue"}})
    assert isinstance(instrument, Instrument)
    assert instrument.description == {
        "bench": "simulated",
        "colour": "blue",
        "plugins": {"instrument": {"name": "test-stage", "version": "2.0"}},
    }
    assert instrument.camera.name == "stage camera"


def test_an_instrument_plugin_must_return_an_instrument(registry):
    with pytest.raises(PluginError, match="returned a Galvo, not an Instrument"):
        registry.build_instrument("test-not-an-instrument")


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ({"instrument": "test-stage", "galvo": "test-galvo"}, "not both"),
        ({"galvo": "test-galvo", "camera": "test-camera"}, "needs a galvo, a camera and a laser"),
    ],
)
def test_an_instrument_needs_one_plugin_or_all_three_devices(registry, arguments, message):
    with pytest.raises(PluginError, match=message):
        registry.build_instrument(**arguments)


def test_a_registry_can_be_given_its_plugins(registry):
    only = [info for info in registry.plugins if info.name == "test-laser"]
    assert PluginRegistry(only).names() == ["test-laser"]
