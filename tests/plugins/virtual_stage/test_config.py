"""The virtual stage's TOML configuration: defaults, user files, and errors that name the key."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import pytest

from dualstage.plugins.virtual_stage.config import SCENES, StageConfig, load_stage_config, stage_config
from dualstage.plugins.virtual_stage.plugin import PLUGIN, stage_from_options
from dualstage.plugins.virtual_stage.scenes import scene_names


def test_defaults_hold_every_key_and_the_papers_values() -> None:
    text = resources.files("dualstage.resources").joinpath("config/virtual_stage.toml").read_text("utf-8")
    raw = tomllib.loads(text)
    config = stage_config()
    # Every model field has a default in the shipped file and nothing in the file is unknown (extra=forbid).
    for section in ("sphere", "laser", "galvo", "camera"):
        model = type(getattr(config, section))
        assert set(raw[section]) == set(model.model_fields), section
    assert set(raw) == set(StageConfig.model_fields)
    assert config.sphere.radius_m == 0.70
    assert config.sphere.albedo == (0.33, 0.33, 0.33)
    assert config.sphere.laser_port_elevation_deg == 15.0
    assert config.laser.beam_diameter_m == 0.001
    assert (config.camera.width, config.camera.height, config.camera.bit_depth) == (384, 384, 12)


def test_scene_names_agree() -> None:
    assert tuple(SCENES) == scene_names()


def test_user_file_changes_only_its_keys(tmp_path: Path) -> None:
    path = tmp_path / "stage.toml"
    path.write_text('scene = "mirror-sphere"\n[camera]\nbit_depth = 8\nblack_level_dn = 0\n')
    config = load_stage_config(path, {"seed": 7})
    assert config.scene == "mirror-sphere"
    assert config.camera.bit_depth == 8
    assert config.seed == 7
    assert config.camera.radius == stage_config().camera.radius


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"camera": {"radius": -3}}, "camera.radius: Input should be greater than 0"),
        ({"camera": {"radiuss": 3}}, "camera.radiuss: unknown key"),
        ({"laser": {"rgb_weights": [0.5, 0.5, 0.5]}}, "laser: rgb_weights must sum to 1"),
        ({"laser": {"power_w": 1.0}}, "laser: power_w must not exceed max_power_w"),
        ({"galvo": {"limit_x": [100, -100]}}, "galvo: limit_x: the lower limit 100 exceeds the upper -100"),
        ({"scene": "teapot"}, "scene: Input should be"),
        ({"camera": {"bit_depth": 10}}, "camera.bit_depth"),
    ],
)
def test_errors_name_the_key(overrides: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match="virtual stage options: ") as info:
        stage_config(overrides)  # type: ignore[arg-type]
    assert message in str(info.value)


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera\n")
    with pytest.raises(ValueError, match=r"bad\.toml: not valid TOML"):
        load_stage_config(bad)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[sphere]\nalbedo = [0.3, 1.2, 0.3]\n")
    with pytest.raises(ValueError, match=r"wrong\.toml: sphere\.albedo\.1"):
        load_stage_config(wrong)
    with pytest.raises(FileNotFoundError, match=r"missing\.toml"):
        load_stage_config(tmp_path / "missing.toml")


def test_plugin_options_are_checked() -> None:
    assert stage_from_options({"scene": "empty", "seed": 3}).seed == 3
    with pytest.raises(ValueError, match="unknown option scen"):
        stage_from_options({"scen": "empty"})
    with pytest.raises(ValueError, match="overrides must be a mapping"):
        stage_from_options({"overrides": 3})
    assert PLUGIN.kind.value == "instrument"
