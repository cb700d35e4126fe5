"""Setting up, recording and reopening scans, for an instrument plugin and for separate device plugins.

A rig of separate plugins is built here as a third party would ship it: three entry points (galvo, camera,
laser) in an installed distribution, whose devices are the virtual stage's (one rig shared between them).
"""

from __future__ import annotations

import pytest

from dualstage.instrument.engine.states import RunState
from dualstage.instrument.registry import PluginRegistry
from dualstage.instrument.scan_plan import plan_from_dict
from dualstage.instrument.scan_runner import ScanRunner
from dualstage.instrument.scan_setup import (
    build_recorded,
    create_scan_dataset,
    default_calibration,
    recorded_plugins,
    reopen_scan,
)

RIG_PARTS = """
from dualstage.instrument.plugin import PluginKind, PluginSpec
from dualstage.plugins.virtual_stage.config import stage_config
from dualstage.plugins.virtual_stage.plugin import build_virtual_stage

_RIGS = {}


def _part(kind):
    def create(options):
        seed = int(options.get("seed", 0))
        if seed not in _RIGS:  # the three devices of one seed share one simulated rig
            _RIGS[seed] = build_virtual_stage(stage_config({"seed": seed, "scene": "diffuse-sphere"}))
        return getattr(_RIGS[seed], kind)
    return create


def forget():
    _RIGS.clear()


GALVO = PluginSpec("part-galvo", PluginKind.GALVO, "1.0", "galvo part", _part("galvo"), {"seed": "seed"})
CAMERA = PluginSpec("part-camera", PluginKind.CAMERA, "1.0", "camera part", _part("camera"), {"seed": "seed"})
LASER = PluginSpec("part-laser", PluginKind.LASER, "1.0", "laser part", _part("laser"), {"seed": "seed"})
"""

PLAN = {"rows": 4, "cols": 4, "exposures": [5e-4, 4e-3], "block": [2, 2], "dark_frames": 1}


@pytest.fixture
def parts_registry(install_distribution):
    install_distribution(
        "rig-parts",
        {"rig_parts": RIG_PARTS},
        {"part-galvo": "rig_parts:GALVO", "part-camera": "rig_parts:CAMERA", "part-laser": "rig_parts:LASER"},
    )
    return PluginRegistry()


def _calibration(registry):
    stage = registry.build_instrument("virtual-stage", options={"virtual-stage": {"scene": "diffuse-sphere"}})
    return default_calibration(registry, "virtual-stage", stage)


def test_recorded_plugins_name_an_instrument_or_all_three_devices():
    whole = {"plugins": {"instrument": {"name": "virtual-stage", "version": "1", "options": {"seed": 2}}}}
    assert recorded_plugins(whole) == {"instrument": {"name": "virtual-stage", "options": {"seed": 2}}}
    parts = {
        "plugins": {kind: {"name": f"p-{kind}", "version": "1"} for kind in ("galvo", "camera", "laser")}
    }
    assert recorded_plugins(parts)["camera"] == {"name": "p-camera", "options": {}}
    with pytest.raises(ValueError, match="does not say which instrument plugin"):
        recorded_plugins({"plugins": {"galvo": {"name": "p-galvo"}}})
    with pytest.raises(ValueError, match="does not say which instrument plugin"):
        recorded_plugins({"kind": "home-made"})


def test_a_scan_on_separate_device_plugins_is_recorded_and_resumes_on_the_same_plugins(
    parts_registry, tmp_path
):
    import rig_parts  # noqa: PLC0415 - installed by the fixture

    registry = parts_registry
    instrument = registry.build_instrument(
        galvo="part-galvo",
        camera="part-camera",
        laser="part-laser",
        options={"part-galvo": {"seed": 5}, "part-camera": {"seed": 5}, "part-laser": {"seed": 5}},
    )
    out = tmp_path / "scan"
    setup = create_scan_dataset(
        out, plan_from_dict(PLAN), instrument, _calibration(registry), instrument_name=None, options={}
    )
    assert setup.plugins == {
        kind: {"name": f"part-{kind}", "options": {"seed": 5}} for kind in ("galvo", "camera", "laser")
    }
    instrument.connect()
    stopped = {"blocks": 0}

    def listen(event):
        if event.frame is not None and len(setup.dataset.done_blocks()) >= 2 and not stopped["blocks"]:
            stopped["blocks"] = 1
            runner.abort()

    runner = ScanRunner(instrument, setup.plan, setup.dataset, setup.calibration, listener=listen)
    assert runner.run() is RunState.IDLE
    instrument.close()
    rig_parts.forget()
    written = setup.dataset.done_blocks()
    assert 2 <= len(written) < len(setup.dataset.all_blocks())

    again = reopen_scan(out, registry)
    assert again.plugins == setup.plugins
    assert again.instrument.camera is not instrument.camera  # new devices from the same plugins and options
    again.instrument.connect()
    final = ScanRunner(again.instrument, again.plan, again.dataset, again.calibration).run()
    again.instrument.close()
    assert final is RunState.DONE
    assert again.dataset.is_complete()


def test_a_dataset_that_names_no_plugin_cannot_be_resumed(tmp_path, parts_registry):
    registry = parts_registry
    stage = registry.build_instrument("virtual-stage")
    stage.description.pop("plugins", None)
    with pytest.raises(ValueError, match="does not say which instrument plugin"):
        create_scan_dataset(
            tmp_path / "scan",
            plan_from_dict(PLAN),
            stage,
            _calibration(registry),
            instrument_name=None,
            options={},
        )
    assert not (tmp_path / "scan").exists()  # refused before anything was written


def test_build_recorded_rebuilds_an_instrument_plugin_with_its_options():
    registry = PluginRegistry()
    instrument = build_recorded(
        registry, {"instrument": {"name": "virtual-stage", "options": {"scene": "mirror-sphere"}}}
    )
    assert instrument.description["scene"]["name"] == "mirror-sphere"
