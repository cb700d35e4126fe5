"""scan -> process -> render against truth, on the virtual stage, as an operator would run them.

The commands run in this process (``dualstage.app.cli.main.main``, the console script's entry point): the
same code, without an interpreter's start-up per command. tests/app/test_cli_scan.py and
test_cli_process.py run them as subprocesses.

The bounds are the issue's: relative L2 at most 3 % for the diffuse and glossy spheres and the sphere on a
plane, at most 5 % for the mirror sphere under the sun-and-sky map. The measured errors are printed (run
with -s) and quoted in the closing note.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualstage.app.cli.main import main
from dualstage.processing.envmap import read_envmap

CAMERA = json.dumps({"camera": {"width": 192, "height": 192, "cx": 96.8, "cy": 95.4, "radius": 93.7}})
PLAN = "rows = 12\ncols = 12\nblock = [4, 4]\nexposures = [2e-7, 0.0005, 0.004, 0.032]\ndark_frames = 2\n"


def _dualstage(*args: object) -> None:
    assert main([str(arg) for arg in args]) == 0


@pytest.mark.parametrize(
    ("scene", "env", "rotations", "bound"),
    [
        ("diffuse-sphere", "builtin:sun-sky", ("0,0,0", "70,0,0"), 0.03),
        ("glossy-sphere", "builtin:sun-sky", ("0,0,0", "70,0,0"), 0.03),
        ("sphere-on-plane", "builtin:sun-sky", ("0,0,0", "70,0,0"), 0.03),
        # The mirror sphere: tests/app/test_end_to_end_sharp.py, on its 16 x 16 scan (blurred and sharp).
    ],
)
def test_relit_scan_matches_the_ground_truth(tmp_path: Path, scene, env, rotations, bound) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    data = tmp_path / "scan"
    _dualstage(
        "scan", plan, "--scene", scene, "--seed", "1", "--option", f"overrides={CAMERA}", "--out", data
    )
    _dualstage("process", data)
    for rotate in rotations:
        # the paper's pipeline, as the fisheye sees background and spots, against the truth at the stage's
        # resolution (tests/app/test_end_to_end_sharp.py: the sharp ones against the full-resolution truth)
        blurred = ("--background", "blurred", "--delta", "blurred")
        _dualstage(
            "render", data, "--env", env, "--rotate", rotate, *blurred, "--out", tmp_path / "relit.exr"
        )
        _dualstage("truth", data, "--env", env, "--rotate", rotate, "--out", tmp_path / "truth.exr")
        relit = read_envmap(tmp_path / "relit.exr").astype(np.float64)
        truth = read_envmap(tmp_path / "truth.exr").astype(np.float64)
        error = float(np.linalg.norm(relit - truth) / np.linalg.norm(truth))
        print(f"{scene} under {env} rotated {rotate}: relative L2 {error:.4f}")
        assert error < bound
