"""``dualstage truth --resolution stage|full`` and ``--alpha`` on a small virtual-stage scan."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from dualstage.app.cli.main import main
from dualstage.instrument.truth_dataset import truth_coverage, truth_dataset
from dualstage.processing.envmap import read_envmap
from dualstage.processing.envmap.io import read_alpha
from dualstage.processing.rotation import euler_to_matrix

from ..virtual_datasets import record

ENV = ["--env", "builtin:sun-sky", "--rotate=40"]


@pytest.fixture(scope="module")
def scan(tmp_path_factory) -> Path:
    """A 3 x 3 scan of the mirror ball: the ball in the middle row and column, the wall at the corners."""
    dataset, _ = record(
        tmp_path_factory.mktemp("cli-truth") / "scan", scene="mirror-sphere", exposures=(2e-6,)
    )
    return dataset.path


def _expected(scan: Path, **options: Any) -> np.ndarray:
    yaw = euler_to_matrix(math.radians(40.0))
    return truth_dataset(scan, "builtin:sun-sky", rotation=yaw, **options)


def test_resolution_picks_the_truths_look_up(scan, tmp_path, capsys) -> None:
    stage, full = tmp_path / "stage.exr", tmp_path / "full.exr"
    assert main(["truth", str(scan), *ENV, "--out", str(stage)]) == 0
    assert main(["truth", str(scan), *ENV, "--resolution", "full", "--out", str(full)]) == 0
    out = capsys.readouterr().out
    assert f"{stage}: 3 x 3 ground truth (stage resolution) under builtin:sun-sky" in out
    assert f"{full}: 3 x 3 ground truth (full resolution) under builtin:sun-sky" in out
    # EXR is float32: the image as rendered to float precision.
    np.testing.assert_allclose(read_envmap(stage), _expected(scan), rtol=1e-6)
    np.testing.assert_allclose(read_envmap(full), _expected(scan, resolution="full"), rtol=1e-6)
    assert read_alpha(full) is None


def test_alpha_is_the_beam_coverage_over_the_object_alone(scan, tmp_path) -> None:
    exr, png = tmp_path / "alpha.exr", tmp_path / "alpha.png"
    assert main(["truth", str(scan), *ENV, "--resolution", "full", "--alpha", "--out", str(exr)]) == 0
    coverage = truth_coverage(scan)
    matte = read_alpha(exr)
    assert matte is not None
    np.testing.assert_allclose(matte, coverage, atol=1e-7)
    assert matte[1, 1] == 1.0 and matte[0, 0] == 0.0
    # OpenEXR's colour is premultiplied: the object alone over black, the background left out.
    alone = _expected(scan, resolution="full", background=False)
    np.testing.assert_allclose(read_envmap(exr), alone, rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(read_envmap(exr)[0, 0], 0.0)
    assert main(["truth", str(scan), *ENV, "--alpha", "--out", str(png)]) == 0
    rgba = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert rgba.shape == (3, 3, 4)
    np.testing.assert_array_equal(rgba[..., 3], np.round(coverage * 255.0))


def test_bad_resolution_is_one_line_and_help_names_the_default(scan, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["truth", str(scan), *ENV, "--resolution", "camera", "--out", str(tmp_path / "t.exr")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("dualstage truth: error: ") and "invalid choice: 'camera'" in err[-1], err
    assert not (tmp_path / "t.exr").exists()
    with pytest.raises(SystemExit) as exc:
        main(["truth", "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--resolution {stage,full}" in text and "(stage, the default)" in text and "--alpha" in text
