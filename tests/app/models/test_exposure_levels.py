"""The fisheye monitor's levels by exposure time (Qt-free)."""

from dualstage.app.models.exposure_levels import ExposureLevels, same_exposure


def test_levels_are_kept_per_exposure_and_forgotten_together():
    levels = ExposureLevels()
    assert levels.levels_for(5e-4) is None
    levels.keep(5e-4, (0.0, 100.0))
    levels.keep(4e-3, (0.0, 800.0))
    assert levels.levels_for(5e-4) == (0.0, 100.0)
    assert levels.levels_for(5.0002e-4) == (0.0, 100.0)  # the camera's rounding of the same time
    assert levels.levels_for(2e-6) is None
    levels.keep(5e-4, (10.0, 20.0))
    assert levels.levels_for(5e-4) == (10.0, 20.0)
    levels.forget()
    assert levels.levels_for(4e-3) is None
    assert same_exposure(1e-3, 1.0005e-3) and not same_exposure(1e-3, 1.01e-3)
