"""`dualstage demo` (what `make run` shows without a display) writes its images and checks its albedo."""

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from dualstage.processing.envmap import read_envmap

DUALSTAGE = Path(sys.executable).with_name("dualstage")


def test_demo_writes_images_and_the_albedo_check_holds(tmp_path):
    out = tmp_path / "demo"
    result = subprocess.run(
        [DUALSTAGE, "demo", "--out", str(out), "--pixels", "12", "--texels", "48"],
        capture_output=True,
        text=True,
        check=True,
    )
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 16
    assert len(sorted(out.glob("*.exr"))) == 16
    image = cv2.imread(str(pngs[0]))
    assert image.shape == (12, 12, 3)
    error = float(re.search(r"albedo within ([0-9.e+-]+)", result.stdout).group(1))
    assert error < 2e-3  # midpoint-rule error of the cosine lobe at 48 texels (4 deg wide): O(h^2)
    # The white environment lights the background (rays that miss the ball) at exactly its radiance 1.
    white = read_envmap(out / "diffuse-ball_white_yaw000.exr")
    np.testing.assert_allclose(white[0, 0], 1.0, rtol=1e-5)


def test_demo_refuses_bad_sizes_in_one_line(tmp_path):
    result = subprocess.run(
        [DUALSTAGE, "demo", "--out", str(tmp_path), "--pixels", "1"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "--pixels" in result.stderr
    assert "Traceback" not in result.stderr
