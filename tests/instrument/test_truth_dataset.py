"""``truth_dataset`` at full resolution and ``truth_coverage`` along a recorded dataset's own rays."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from dualstage.instrument.environment import Environment, EnvironmentMap
from dualstage.instrument.plugin import PluginKind, PluginSpec
from dualstage.instrument.registry import PluginInfo, PluginRegistry
from dualstage.instrument.truth_dataset import truth_coverage, truth_dataset, truth_renderer
from dualstage.processing.errors import InputError

from ..virtual_datasets import record


@pytest.fixture(scope="module")
def mirror(tmp_path_factory):
    """A 3 x 3 scan of the mirror ball: the ball in the middle row and column, the wall at the corners."""
    dataset, _ = record(tmp_path_factory.mktemp("truth") / "scan", scene="mirror-sphere", exposures=(2e-6,))
    return dataset


@pytest.fixture(scope="module")
def sky() -> EnvironmentMap:
    return EnvironmentMap.load("builtin:sun-sky", size=128)


def test_coverage_is_the_plugins_per_scan_point(mirror) -> None:
    alpha = truth_coverage(mirror.path)
    assert alpha.shape == (3, 3)
    origins, directions = (np.asarray(a, dtype=np.float64) for a in mirror.rays())
    renderer: Any = truth_renderer(mirror)
    for r in range(3):
        np.testing.assert_array_equal(alpha[r], renderer.coverage(origins[r], directions[r]))
    assert alpha[1, 1] == 1.0 and alpha[0, 0] == alpha[0, 2] == alpha[2, 0] == alpha[2, 2] == 0.0


def test_full_resolution_truth_along_the_rays(mirror, sky) -> None:
    origins, directions = (np.asarray(a, dtype=np.float64) for a in mirror.rays())
    renderer: Any = truth_renderer(mirror)
    full = truth_dataset(mirror.path, sky, resolution="full", exposure_ev=-1.0)
    alone = truth_dataset(mirror.path, sky, resolution="full", background=False)
    for r in range(3):
        row = renderer.render(origins[r], directions[r], sky, resolution="full")
        np.testing.assert_allclose(full[r], 0.5 * row, rtol=1e-12)
    # Where no beam ray meets the ball (the corners) the object alone is nothing; on the ball all of it.
    np.testing.assert_array_equal(alone[0, 0], 0.0)
    np.testing.assert_allclose(alone[1, 1], 2.0 * full[1, 1], rtol=1e-12)
    with pytest.raises(InputError, match="resolution: expected one of stage, full"):
        truth_dataset(mirror.path, sky, resolution="camera")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="at: expected one of wall, infinity"):
        truth_dataset(mirror.path, sky, at="moon")  # type: ignore[arg-type]


class _ThinTruth:
    """A plugin's truth with only the required render: an empty scene with its environment at infinity."""

    def render(self, origins: np.ndarray, directions: np.ndarray, environment: Environment) -> np.ndarray:
        return environment.radiance(directions)


def test_a_truth_without_the_optional_abilities_is_refused_by_name(mirror, sky) -> None:
    spec = PluginSpec(
        "virtual-stage",
        PluginKind.INSTRUMENT,
        "1",
        "a third party's thin simulator",
        create=lambda options: None,
        extras={"truth": lambda description: _ThinTruth()},
    )
    info = PluginInfo("virtual-stage", "thin:spec", None, True, PluginKind.INSTRUMENT, "1", "", spec=spec)
    registry = PluginRegistry([info])
    image = truth_dataset(mirror.path, sky, registry=registry)
    np.testing.assert_allclose(image[1, 1], sky.radiance(np.asarray(mirror.rays()[1])[1, 1][None, :])[0])
    with pytest.raises(InputError, match="'virtual-stage' cannot render with resolution='full'"):
        truth_dataset(mirror.path, sky, resolution="full", registry=registry)
    with pytest.raises(InputError, match="'virtual-stage' has no beam coverage"):
        truth_coverage(mirror.path, registry=registry)
